"""Jam-absorption driving: the slow-in/fast-out control law and the control outcome.

Pure numpy, no SUMO import (paper §III-C, eqs. 17-21; reference/models.md §5). The prediction
of the absorbing end time t_ep it steers for (eqs. 13-16: equilibrium speed, predicted states,
the shadow walk and its carry) is :mod:`jadsumo.control.shadow`; its public names are re-exported
here.

**Control (eqs. 17-21).** Between ``p_jst`` and ``p_jen`` the AbV drives at the slow-in speed
``v_si = min{v_des, max{v_si_min, (p_ep − p)/(t_ep − t)}}`` through a bounded acceleration,
min'ed with its own IDM+ acceleration when that brakes (:func:`abv_acceleration`); elsewhere it
drives by IDM+ ("free" before, "fast-out" after).

Choices where the paper is silent (all documented at the functions; those of the prediction are
listed in :mod:`jadsumo.control.shadow`):

* ``t_ep <= t`` (the shadow has already reached p_ep, the AbV is late): ``v_si = v_des``, the
  limit of eq. 21 as ``t_ep − t → 0+``.
* no prediction (``t_ep is None``: the shadow does not reach p_ep within the horizon, or there is
  no estimate yet): :attr:`JADParams.fallback`, default ``"idm"`` (no control, mode "free").
* control outcome tolerance: :data:`OUTCOME_TOLERANCE_S` (half an observation period).

Units: SI throughout (m, s, m/s, m/s², veh/m, veh/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, TypeAlias

__all__ = [
    "Fallback",
    "JADParams",
    "Mode",
    "abv_acceleration",
    "jad_acceleration",
    "slow_in_speed",
]

Mode: TypeAlias = Literal["free", "slow-in", "fast-out", "hold"]
"""What drives the AbV: IDM+ before JAD ("free"), the JAD law ("slow-in"), IDM+ after p_jen
("fast-out"), or the "hold" fallback (keep the current speed) when there is no prediction."""
Fallback: TypeAlias = Literal["idm", "hold"]


_FALLBACKS: tuple[Fallback, ...] = ("idm", "hold")


# --------------------------------------------------------------------------------------------
# Control law (eqs. 17-21)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class JADParams:
    """Parameters of the JAD controller (paper §IV-A values as defaults).

    Attributes:
        p_jst_m: Start of JAD p_jst [m].
        p_jen_m: End of JAD p_jen [m] (slow-in on [p_jst, p_jen], eq. 17).
        p_ep_m: Absorbing end point p_ep [m] (> p_jen).
        a_si_min_mps2: Lower acceleration bound of slow-in [m/s²] (< 0).
        a_si_max_mps2: Upper acceleration bound of slow-in [m/s²] (> 0).
        v_si_min_mps: Lower bound of the slow-in speed [m/s] (eq. 21).
        v_des_mps: Desired speed of IDM+ [m/s] (upper bound in eqs. 19 and 21).
        control_step_s: Control step Δt_c [s].
        fallback: What the AbV does on [p_jst, p_jen] while there is no prediction
            (``t_ep is None``): ``"idm"`` drives by IDM+ (mode "free", no control until a
            prediction exists); ``"hold"`` keeps the current speed (eq. 19 with v_si = v, i.e.
            0 unless IDM+ brakes; mode "hold"). Proposed; the paper always has a prediction.
    """

    p_jst_m: float = 0.0
    p_jen_m: float = 8900.0
    p_ep_m: float = 9200.0
    a_si_min_mps2: float = -1.0
    a_si_max_mps2: float = 1.0
    v_si_min_mps: float = 5.0
    v_des_mps: float = 27.0
    control_step_s: float = 0.1
    fallback: Fallback = "idm"

    def __post_init__(self) -> None:
        for name in (
            "p_jst_m",
            "p_jen_m",
            "p_ep_m",
            "a_si_min_mps2",
            "a_si_max_mps2",
            "v_si_min_mps",
            "v_des_mps",
            "control_step_s",
        ):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"jad.{name}: {getattr(self, name)!r}, must be finite")
        if not self.p_jst_m < self.p_jen_m < self.p_ep_m:
            raise ValueError(
                f"jad: need p_jst_m < p_jen_m < p_ep_m, got {self.p_jst_m:g}, "
                f"{self.p_jen_m:g}, {self.p_ep_m:g} m"
            )
        if not self.a_si_min_mps2 < 0.0 < self.a_si_max_mps2:
            raise ValueError(
                f"jad: need a_si_min_mps2 < 0 < a_si_max_mps2, got {self.a_si_min_mps2:g}, "
                f"{self.a_si_max_mps2:g} m/s²"
            )
        if not 0.0 < self.v_si_min_mps <= self.v_des_mps:
            raise ValueError(
                f"jad.v_si_min_mps: {self.v_si_min_mps:g} m/s, must be in "
                f"(0, v_des_mps = {self.v_des_mps:g}]"
            )
        if not self.control_step_s > 0.0:
            raise ValueError(f"jad.control_step_s: {self.control_step_s:g} s, must be > 0")
        if self.fallback not in _FALLBACKS:
            raise ValueError(f"jad.fallback: {self.fallback!r}, must be one of {_FALLBACKS}")


def slow_in_speed(
    p_abv: float, t: float, t_ep: float, p_ep: float, v_des: float, v_si_min: float
) -> float:
    """Slow-in speed v_si = min{v_des, max{v_si_min, (p_ep − p_abv)/(t_ep − t)}} [m/s] (eq. 21).

    If ``t_ep <= t`` (the predicted end time is now or past: the AbV is late) the result is
    ``v_des``, the limit of eq. 21 as ``t_ep − t → 0+``. An AbV at or past ``p_ep`` with
    ``t_ep > t`` gets ``v_si_min`` (cannot happen on [p_jst, p_jen] since p_jen < p_ep).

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
    return min(v_des, max(v_si_min, (p_ep - p_abv) / gap))


def jad_acceleration(
    v_abv: float, v_si: float, a_des: float, params: JADParams, dt_c: float | None = None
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
        params: Controller parameters (bounds, v_des).
        dt_c: Control step Δt_c [s]; default ``params.control_step_s``.
    """
    dt = params.control_step_s if dt_c is None else dt_c
    a_si = (v_si - v_abv) / dt
    if v_si < v_abv:
        temp = max(a_si, params.a_si_min_mps2, -v_abv / dt)
    elif v_si > v_abv:
        temp = min(a_si, params.a_si_max_mps2, (params.v_des_mps - v_abv) / dt)
    else:
        temp = 0.0
    return min(a_des, temp) if a_des < 0.0 else temp


def abv_acceleration(
    p_abv: float,
    v_abv: float,
    t: float,
    t_ep: float | None,
    a_des: float,
    params: JADParams,
    dt_c: float | None = None,
    *,
    active: bool = True,
) -> tuple[float, Mode]:
    """Acceleration of the AbV [m/s²] and what produced it (paper eq. 17).

    * not ``active`` (JAD not started) or ``p_abv < p_jst``: ``(a_des, "free")``;
    * ``p_abv > p_jen``: ``(a_des, "fast-out")``;
    * ``p_jst <= p_abv <= p_jen`` with a prediction: eqs. 18-21, mode "slow-in";
    * ... without one (``t_ep is None``): ``params.fallback`` — ``"idm"`` gives
      ``(a_des, "free")``, ``"hold"`` gives eq. 18-19 with ``v_si = v`` (mode "hold").

    Args:
        p_abv: AbV position [m].
        v_abv: AbV speed [m/s].
        t: Current time [s].
        t_ep: Predicted absorbing end time [s] or ``None`` (no prediction).
        a_des: IDM+ acceleration of the AbV [m/s²].
        params: Controller parameters.
        dt_c: Control step [s]; default ``params.control_step_s``.
        active: Whether JAD has started.
    """
    if not active or p_abv < params.p_jst_m:
        return a_des, "free"
    if p_abv > params.p_jen_m:
        return a_des, "fast-out"
    if t_ep is None:
        if params.fallback == "idm":
            return a_des, "free"
        return jad_acceleration(v_abv, v_abv, a_des, params, dt_c), "hold"
    v_si = slow_in_speed(p_abv, t, t_ep, params.p_ep_m, params.v_des_mps, params.v_si_min_mps)
    return jad_acceleration(v_abv, v_si, a_des, params, dt_c), "slow-in"


# --------------------------------------------------------------------------------------------
# Outcome
# --------------------------------------------------------------------------------------------
