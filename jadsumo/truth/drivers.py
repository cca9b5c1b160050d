"""Which driver parameters hold when: the truth model's parameters from the scenario's
``[driver]`` and its mid-run changes (``driver.change_at_s``, e.g. rain)."""

from __future__ import annotations

import dataclasses
import math

from jadsumo.scenario.schema import Scenario
from jadsumo.truth.idm import DriverParams


def driver_params(scenario: Scenario) -> DriverParams:
    """The truth model's parameters from the scenario's ``[driver]`` (before any change)."""
    d = dataclasses.asdict(scenario.driver)
    for key in ("step_s", "change_at_s", "T_after_s", "v_des_after_mps"):
        d.pop(key)
    return DriverParams(**d)


def driver_schedule(scenario: Scenario) -> list[tuple[int, DriverParams]]:
    """``(k, params)`` pairs, k ascending from 0: the truth step k (from t = k·Δt_vt to
    (k+1)·Δt_vt) and every later one until the next pair use ``params``. The first pair is
    :func:`driver_params`; each ``driver.change_at_s[i]`` adds one with ``T_s`` and
    ``v_des_mps`` replaced by ``driver.T_after_s[i]`` and ``driver.v_des_after_mps[i]``."""
    base = driver_params(scenario)
    d = scenario.driver
    out = [(0, base)]
    for t, T, v in zip(d.change_at_s, d.T_after_s, d.v_des_after_mps, strict=True):
        out.append((round(t / d.step_s), dataclasses.replace(base, T_s=T, v_des_mps=v)))
    return out


def driver_at(scenario: Scenario, t_s: float) -> DriverParams:
    """The driver parameters in force at time ``t_s`` [s]: the last entry of
    :func:`driver_schedule` whose first step k has k·Δt_vt <= t_s (to round-off)."""
    dt = scenario.driver.step_s
    k_now = math.floor(t_s / dt + 1e-9)
    params = driver_params(scenario)
    for k, p in driver_schedule(scenario):
        if k <= k_now:
            params = p
    return params
