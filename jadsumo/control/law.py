"""Jam-absorption driving: the slow-in/fast-out control law (paper §III-C, eqs. 17-21).

Pure numpy, no SUMO import (reference/models.md §5). The prediction of the absorbing end time
t_ep it steers for (eqs. 13-16: equilibrium speed, predicted states, the shadow walk and its
carry) is :mod:`jadsumo.control.shadow`; the stateful controller that runs both every period
and control step is :mod:`jadsumo.control.controller`; the control outcome is
:mod:`jadsumo.analysis.outcome`.

**Control (eqs. 17-21).** Between ``p_jst`` and ``p_jen`` the AbV drives at the slow-in speed
``v_si = min{v_des, max{v_si_min, (p_ep − p)/(t_ep − t)}}`` through a bounded acceleration,
min'ed with its own IDM+ acceleration when that brakes (:func:`abv_acceleration`); elsewhere it
drives by IDM+ ("free" before, "fast-out" after).

**Parameters.** The law's parameters are the scenario's ``[jad]`` section itself,
:class:`jadsumo.scenario.model_sections.JAD` (SI units, validated with the scenario: p_jst < p_jen <
p_ep, a_si_min < 0 < a_si_max, 0 < v_si_min <= every v_des, Δt_c > 0). The desired speed
v_des is an argument: the one in force at the time, which a mid-run driver change alters.

Choices where the paper is silent (all documented at the functions; those of the prediction are
listed in :mod:`jadsumo.control.shadow`):

* ``t_ep <= t`` (the shadow has already reached p_ep, the AbV is late): ``v_si = v_des``, the
  limit of eq. 21 as ``t_ep − t → 0+``.
* no prediction (``t_ep is None``: the shadow does not reach p_ep within the horizon, or there is
  no estimate yet): the ``fallback`` of :func:`abv_acceleration`, default ``"idm"`` (no
  control, mode "free").

Units: SI throughout (m, s, m/s, m/s², veh/m, veh/s).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, TypeAlias

from jadsumo.scenario.model_sections import JAD

__all__ = [
    "Fallback",
    "Mode",
    "abv_acceleration",
    "jad_acceleration",
    "slow_in_speed",
]

Mode: TypeAlias = Literal["free", "slow-in", "fast-out", "hold"]
"""What drives the AbV: IDM+ before JAD ("free"), the JAD law ("slow-in"), IDM+ after p_jen
("fast-out"), or the "hold" fallback (keep the current speed) when there is no prediction."""
Fallback: TypeAlias = Literal["idm", "hold"]
"""What the AbV does on [p_jst, p_jen] while there is no prediction (``t_ep is None``):
``"idm"`` drives by IDM+ (mode "free", no control until a prediction exists); ``"hold"`` keeps
the current speed (eq. 19 with v_si = v, i.e. 0 unless IDM+ brakes; mode "hold"). Proposed;
the paper always has a prediction."""


def slow_in_speed(
    p_abv: float,
    t: float,
    t_ep: float,
    p_ep: float,
    v_des: float,
    v_si_min: float,
    waypoints: Sequence[tuple[float, float]] = (),
) -> float:
    """Slow-in speed v_si = min{v_des, max{v_si_min, (p_ep − p_abv)/(t_ep − t)}} [m/s] (eq. 21).

    If ``t_ep <= t`` (the predicted end time is now or past: the AbV is late) the result is
    ``v_des``, the limit of eq. 21 as ``t_ep − t → 0+``. An AbV at or past ``p_ep`` with
    ``t_ep > t`` gets ``v_si_min`` (cannot happen on [p_jst, p_jen] since p_jen < p_ep).

    ``waypoints`` (``jad.waypoints = "loops"``): further ``(x_m, t_s)`` points the AbV is to
    reach no earlier than ``t_s``; the speed is the least of eq. 21's quotient over (p_ep,
    t_ep) and those ahead of it (``x > p_abv``) not yet due (``t_s > t``), so its straight
    line passes every one of them no earlier (proposed: a moving jam upstream of p_ep). A
    waypoint already due puts no bound: the AbV's uncontrolled self would be past it.

    Args:
        p_abv: AbV position [m].
        t: Current time [s].
        t_ep: Predicted absorbing end time [s] (callers handle "no prediction", see
            :func:`abv_acceleration`).
        p_ep: Absorbing end point [m].
        v_des: Desired speed [m/s].
        v_si_min: Lower bound of the slow-in speed [m/s].
    """
    gap = t_ep - t
    if not gap > 0.0:
        return v_des
    v = (p_ep - p_abv) / gap
    for x, due in waypoints:
        if x > p_abv and due > t:
            v = min(v, (x - p_abv) / (due - t))
    return min(v_des, max(v_si_min, v))


def jad_acceleration(
    v_abv: float, v_si: float, a_des: float, jad: JAD, v_des: float, dt_c: float | None = None
) -> float:
    """JAD acceleration a_jad [m/s²] (paper eqs. 18-20).

    ``a_si = (v_si − v)/Δt_c`` (eq. 20); the temporary acceleration (eq. 19) is
    ``max{a_si, a_si_min, −v/Δt_c}`` if ``v_si < v``, ``min{a_si, a_si_max, (v_des − v)/Δt_c}``
    if ``v_si > v``, else 0; then ``a_jad = min{a_des, temp}`` if ``a_des < 0`` (crash
    avoidance) else ``temp`` (eq. 18).

    Args:
        v_abv: AbV speed v [m/s].
        v_si: Slow-in speed [m/s] (eq. 21, :func:`slow_in_speed`).
        a_des: The AbV's own IDM+ acceleration [m/s²].
        jad: The controller's parameters (the acceleration bounds, Δt_c).
        v_des: Desired speed of IDM+ in force [m/s] (upper bound in eq. 19).
        dt_c: Control step Δt_c [s]; default ``jad.control_step_s``.
    """
    dt = jad.control_step_s if dt_c is None else dt_c
    a_si = (v_si - v_abv) / dt
    if v_si < v_abv:
        temp = max(a_si, jad.a_si_min_mps2, -v_abv / dt)
    elif v_si > v_abv:
        temp = min(a_si, jad.a_si_max_mps2, (v_des - v_abv) / dt)
    else:
        temp = 0.0
    return min(a_des, temp) if a_des < 0.0 else temp


def abv_acceleration(
    p_abv: float,
    v_abv: float,
    t: float,
    t_ep: float | None,
    a_des: float,
    jad: JAD,
    v_des: float,
    dt_c: float | None = None,
    *,
    active: bool = True,
    fallback: Fallback = "idm",
    waypoints: Sequence[tuple[float, float]] = (),
) -> tuple[float, Mode]:
    """Acceleration of the AbV [m/s²] and what produced it (paper eq. 17).

    * not ``active`` (JAD not started) or ``p_abv < p_jst``: ``(a_des, "free")``;
    * ``p_abv > p_jen``: ``(a_des, "fast-out")``;
    * ``p_jst <= p_abv <= p_jen`` with a prediction: eqs. 18-21, mode "slow-in";
    * ... without one (``t_ep is None``): ``fallback`` — ``"idm"`` gives ``(a_des, "free")``,
      ``"hold"`` gives eq. 18-19 with ``v_si = v`` (mode "hold").

    Args:
        p_abv: AbV position [m].
        v_abv: AbV speed [m/s].
        t: Current time [s].
        t_ep: Predicted absorbing end time [s] or ``None`` (no prediction).
        a_des: IDM+ acceleration of the AbV [m/s²].
        jad: The controller's parameters (the scenario's ``[jad]``).
        v_des: Desired speed of IDM+ in force at ``t`` [m/s] (upper bound in eqs. 19, 21).
        dt_c: Control step [s]; default ``jad.control_step_s``.
        active: Whether JAD has started.
        fallback: What to do without a prediction (:data:`Fallback`).
        waypoints: ``(x_m, t_s)`` points to reach no earlier than ``t_s`` besides (p_ep,
            t_ep) (:func:`slow_in_speed`); none: eq. 21 as the paper has it.
    """
    if not active or p_abv < jad.p_jst_m:
        return a_des, "free"
    if p_abv > jad.p_jen_m:
        return a_des, "fast-out"
    if t_ep is None:
        if fallback == "idm":
            return a_des, "free"
        if fallback == "hold":
            return jad_acceleration(v_abv, v_abv, a_des, jad, v_des, dt_c), "hold"
        raise ValueError(f"jad.fallback: {fallback!r}, must be one of ('idm', 'hold')")
    v_si = slow_in_speed(p_abv, t, t_ep, jad.p_ep_m, v_des, jad.v_si_min_mps, waypoints)
    return jad_acceleration(v_abv, v_si, a_des, jad, v_des, dt_c), "slow-in"
