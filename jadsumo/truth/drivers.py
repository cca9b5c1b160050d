"""Which driver parameters hold when: the scenario's ``[driver]`` and its mid-run changes
(``driver.change_at_s``, e.g. rain), as the :class:`~jadsumo.scenario.schema.Driver` the truth
model takes."""

from __future__ import annotations

import dataclasses
import math

from jadsumo.scenario.schema import Driver, Scenario


def driver_schedule(scenario: Scenario) -> list[tuple[int, Driver]]:
    """``(k, params)`` pairs, k ascending from 0: the truth step k (from t = k·Δt_vt to
    (k+1)·Δt_vt) and every later one until the next pair use ``params``. The first pair is
    the scenario's ``[driver]`` itself; each ``driver.change_at_s[i]`` adds one with ``T_s``
    and ``v_des_mps`` replaced by ``driver.T_after_s[i]`` and ``driver.v_des_after_mps[i]``."""
    base = scenario.driver
    out = [(0, base)]
    for t, T, v in zip(base.change_at_s, base.T_after_s, base.v_des_after_mps, strict=True):
        out.append((round(t / base.step_s), dataclasses.replace(base, T_s=T, v_des_mps=v)))
    return out


def driver_at(scenario: Scenario, t_s: float) -> Driver:
    """The driver parameters in force at time ``t_s`` [s]: the last entry of
    :func:`driver_schedule` whose first step k has k·Δt_vt <= t_s (to round-off)."""
    dt = scenario.driver.step_s
    k_now = math.floor(t_s / dt + 1e-9)
    params = scenario.driver
    for k, p in driver_schedule(scenario):
        if k <= k_now:
            params = p
    return params
