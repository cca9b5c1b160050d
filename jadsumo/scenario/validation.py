"""Validation of a built scenario: every field's range and the cross-field rules.

:func:`validate` raises a :class:`~jadsumo.scenario.errors.ScenarioError` on the first problem,
its message naming the field, the value and what is allowed (``"<field> = <value>: <allowed>"``).
It runs one validator per section, in a fixed order, each with the cross-field rules of its
section. The cross-field rules tie the grids together: SUMO's step ``sumo.step_s`` is a whole
multiple of the truth step ``driver.step_s``; the run, the loops' period, the CTM step, the
control step and the trajectory period are whole multiples of SUMO's step (named ``driver.step_s``
while ``sumo.step_s`` is 0: the truth step); loops sit on CTM cell boundaries; the EKF's
free-flow speed bounds keep the CFL condition ``v_fr·ctm.step_s <= ctm.cell_m``.
:func:`jadsumo.scenario.schema.build_scenario` calls it on every scenario it builds (so every
scenario :func:`jadsumo.scenario.loading.load_scenario` returns is validated).

Units are those of the field names (SI unless a name says veh/km, veh/h or percent).
"""

from __future__ import annotations

import dataclasses
import re
from typing import TYPE_CHECKING

from jadsumo.scenario.road_files import MIN_BEND, bends, file_alignment, file_field
from jadsumo.scenario.rules import (
    SUMO_TIME_RESOLUTION_S,
    fail,
    is_multiple,
    multiple,
    nonneg,
    on_sumo_step,
    positive,
)
from jadsumo.scenario.validation_models import (
    validate_ctm,
    validate_estimation,
    validate_jad,
    validate_output,
)

if TYPE_CHECKING:
    from jadsumo.scenario.schema import Scenario

__all__ = ["validate"]


_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
MAX_NAME_CHARS = 120
"""The longest name: a directory's, whose temporary sibling ``.<name>.tmp-<pid>`` must fit."""


def _validate_driver_changes(s: Scenario) -> None:
    """``driver.change_at_s`` / ``T_after_s`` / ``v_des_after_mps``: parallel lists, change
    times strictly increasing inside the run on the truth step, values in the ranges of
    ``driver.T_s`` and ``driver.v_des_mps``."""
    dr = s.driver
    n = len(dr.change_at_s)
    for name in ("T_after_s", "v_des_after_mps"):
        values = getattr(dr, name)
        if len(values) != n:
            fail(
                f"driver.{name}",
                list(values),
                f"must have as many values as driver.change_at_s ({n}), has {len(values)}",
            )
    for i, t in enumerate(dr.change_at_s):
        path = f"driver.change_at_s[{i}]"
        if not 0.0 < t < s.duration_s:
            fail(path, t, f"must lie inside the run (0, duration_s = {s.duration_s:g})")
        multiple(path, t, "driver.step_s", dr.step_s)
        if i and not t > dr.change_at_s[i - 1]:
            fail(path, t, "change times must be strictly increasing")
        positive(f"driver.T_after_s[{i}]", dr.T_after_s[i], 10.0)
        v = dr.v_des_after_mps[i]
        if not s.jad.v_si_min_mps <= v <= 40.0:
            fail(
                f"driver.v_des_after_mps[{i}]",
                v,
                f"must be in [jad.v_si_min_mps = {s.jad.v_si_min_mps:g}, 40]",
            )


def validate(s: Scenario) -> None:
    """Check every field and the cross-field rules; raise :class:`ScenarioError` on the first.

    The sections are checked in this order, each validator in its own field order; a
    section's cross-field rules are checked with it (so the first problem reported is the
    same whatever else is wrong).
    """
    _validate_top_level(s)
    _validate_road(s)
    _validate_demand(s)
    _validate_driver(s)
    _validate_sumo(s)
    _validate_detectors(s)
    _validate_loop_fault(s)
    validate_ctm(s)
    validate_estimation(s)
    validate_jad(s)
    validate_output(s)


def _validate_top_level(s: Scenario) -> None:
    """``name``, ``seed`` and ``duration_s``."""
    if not _NAME_RE.fullmatch(s.name):
        fail("name", s.name, "must be a non-empty file name of letters, digits, '.', '_', '-'")
    if len(s.name) > MAX_NAME_CHARS:
        fail(
            "name",
            f"{s.name[:20]}...",
            f"must be at most {MAX_NAME_CHARS} characters, has {len(s.name)}",
        )
    if not 0 <= s.seed < 2**31:
        fail("seed", s.seed, "must be in [0, 2147483647]")
    positive("duration_s", s.duration_s, 86400.0)


def _validate_file_road(s: Scenario) -> None:
    """A ``[road]`` from a file: one file, the route's edges with a network only, the sag
    fields left out, and the file's road (its first ``length_m``) with a sag."""
    r = s.road
    if r.profile_file and r.net_file:
        fail("road.net_file", r.net_file, "road.profile_file is set too; give one of them")
    field, value = file_field(r)
    if r.profile_file and r.route_edges:
        fail("road.route_edges", list(r.route_edges), "needs road.net_file, not profile_file")
    for f in dataclasses.fields(r)[1:5]:  # the parametric sag's fields
        if getattr(r, f.name) != f.default:
            fail(f"road.{f.name}", getattr(r, f.name), f"must be left out with {field} (the "
                 "road's gradient is the file's)")  # fmt: skip
    road = file_alignment(r)
    if not any(change > 0.0 for _, _, change in bends(road.chainage_m, road.z_m)):
        fail(field, value, f"has no sag in its first road.length_m = {r.length_m:g} m (no "
             f"place where the gradient rises by {100 * MIN_BEND:g} percentage points or "
             "more); the scenario needs one")  # fmt: skip


def _validate_road(s: Scenario) -> None:
    """``[road]``: the length, the sag inside the road, the grades (or the road's file)."""
    r = s.road
    positive("road.length_m", r.length_m, 100_000.0)
    if r.route_edges and not r.net_file:
        fail("road.route_edges", list(r.route_edges), "needs road.net_file (their network)")
    if r.from_file:
        _validate_file_road(s)
        return
    if not 0.0 < r.sag_begin_m < r.length_m:
        fail("road.sag_begin_m", r.sag_begin_m, f"must lie inside the road (0, {r.length_m:g})")
    if not r.sag_begin_m < r.sag_end_m < r.length_m:
        fail(
            "road.sag_end_m",
            r.sag_end_m,
            f"must lie in (road.sag_begin_m = {r.sag_begin_m:g}, road.length_m = {r.length_m:g})",
        )
    for name in ("grade_down", "grade_up"):
        g = getattr(r, name)
        if not -0.1 <= g <= 0.1:
            fail(f"road.{name}", g, "must be a fraction in [-0.1, 0.1] (0.03 means +3 %)")


def _validate_demand(s: Scenario) -> None:
    """``[demand]``: parallel lists, times from 0 strictly increasing, flows in [0, 3600]."""
    d = s.demand
    if len(d.time_s) != len(d.flow_veh_h):
        fail(
            "demand.flow_veh_h",
            list(d.flow_veh_h),
            f"must have as many values as demand.time_s ({len(d.time_s)}), has {len(d.flow_veh_h)}",
        )
    if len(d.time_s) == 0:
        fail("demand.time_s", [], "must have at least one value")
    if d.time_s[0] != 0.0:
        fail("demand.time_s", list(d.time_s), "must start at 0.0")
    for i in range(1, len(d.time_s)):
        if not d.time_s[i] > d.time_s[i - 1]:
            fail(f"demand.time_s[{i}]", d.time_s[i], "times must be strictly increasing")
    for i, q in enumerate(d.flow_veh_h):
        nonneg(f"demand.flow_veh_h[{i}]", q, 3600.0)


def _validate_driver(s: Scenario) -> None:
    """``[driver]``: the IDM+ parameters and the truth step, ``duration_s`` a whole number
    of truth steps, then the mid-run changes (:func:`_validate_driver_changes`)."""
    dr = s.driver
    positive("driver.v_des_mps", dr.v_des_mps, 40.0)
    positive("driver.alpha_mps2", dr.alpha_mps2, 10.0)
    positive("driver.beta_mps2", dr.beta_mps2, 10.0)
    positive("driver.delta", dr.delta, 20.0)
    positive("driver.s0_m", dr.s0_m, 20.0)  # s* >= s0 > 0: no 0/0 at standstill
    positive("driver.T_s", dr.T_s, 10.0)
    positive("driver.length_m", dr.length_m, 30.0)
    nonneg("driver.theta_mps2", dr.theta_mps2, 20.0)
    nonneg("driver.lambda_per_s", dr.lambda_per_s, 1.0)
    positive("driver.step_s", dr.step_s, 1.0)
    if not is_multiple(dr.step_s, SUMO_TIME_RESOLUTION_S):
        fail(
            "driver.step_s",
            dr.step_s,
            f"must be a multiple of {SUMO_TIME_RESOLUTION_S:g} s (SUMO's time resolution) "
            "in [0.001, 1]",
        )
    multiple("duration_s", s.duration_s, "driver.step_s", dr.step_s)
    _validate_driver_changes(s)


def _validate_sumo(s: Scenario) -> None:
    """``[sumo]``: 0 (the truth step) or a multiple of the truth step and of SUMO's 1 ms, and
    ``duration_s`` a whole number of SUMO steps."""
    st, dt = s.sumo.step_s, s.driver.step_s
    if st != 0.0 and not (
        0.0 < st <= 1.0 and is_multiple(st, dt) and is_multiple(st, SUMO_TIME_RESOLUTION_S)
    ):
        fail(
            "sumo.step_s",
            st,
            f"must be 0 (= driver.step_s) or a whole multiple of driver.step_s = {dt:g} and of "
            f"{SUMO_TIME_RESOLUTION_S:g} s (SUMO's time resolution) in (0, 1]",
        )
    on_sumo_step("duration_s", s.duration_s, s)


def _validate_detectors(s: Scenario) -> None:
    """``[detectors]``: loops dividing the road, a period on the truth and the CTM steps,
    noise levels, an entrance loop that inserted vehicles cross."""
    r, dr, det = s.road, s.driver, s.detectors
    positive("detectors.spacing_m", det.spacing_m, r.length_m)
    if not is_multiple(r.length_m, det.spacing_m):
        fail(
            "detectors.spacing_m",
            det.spacing_m,
            f"must divide road.length_m = {r.length_m:g} into whole intervals",
        )
    positive("detectors.period_s", det.period_s, s.duration_s)
    on_sumo_step("detectors.period_s", det.period_s, s)
    multiple("detectors.period_s", det.period_s, "ctm.step_s", s.ctm.step_s)
    nonneg("detectors.flow_noise_sd_veh_h", det.flow_noise_sd_veh_h, 3600.0)
    nonneg("detectors.occupancy_noise_sd_pct", det.occupancy_noise_sd_pct, 100.0)
    if not dr.length_m < det.end_offset_m < det.spacing_m / 2:
        fail(
            "detectors.end_offset_m",
            det.end_offset_m,
            f"must be in (driver.length_m = {dr.length_m:g}, detectors.spacing_m/2 = "
            f"{det.spacing_m / 2:g}) so that inserted vehicles cross the entrance loop",
        )


def _validate_loop_fault(s: Scenario) -> None:
    """A set ``detectors.fault``: at least one faulty loop, each a loop position, and a fault
    window inside the run."""
    det = s.detectors
    if det.fault == "none":
        return
    loops = set(s.loop_positions_m)
    for i, x in enumerate(det.fault_loops_m):
        if x not in loops:
            fail(
                f"detectors.fault_loops_m[{i}]",
                x,
                f"must be a loop position (multiples of detectors.spacing_m = "
                f"{det.spacing_m:g} in [0, {s.road.length_m:g}])",
            )
    if not det.fault_loops_m:
        fail("detectors.fault_loops_m", [], "must name at least one loop when fault is set")
    if not 0.0 <= det.fault_from_s < det.fault_until_s <= s.duration_s:
        fail(
            "detectors.fault_until_s",
            det.fault_until_s,
            f"need 0 <= detectors.fault_from_s ({det.fault_from_s:g}) < fault_until_s <= "
            f"duration_s ({s.duration_s:g})",
        )
