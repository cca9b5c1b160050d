"""Validation of the model and output sections: ``[ctm]``, ``[estimation]``, ``[jad]`` and
``[output]``, each with its section's cross-field rules (the grids these sections share with
the truth: CTM cells on loop boundaries, periods on SUMO's step, the CFL bound of the EKF's
free-flow speed). :func:`jadsumo.scenario.validation.validate` calls them in this order, after
the truth's sections; messages follow its ``"<field> = <value>: <allowed>"`` form.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from jadsumo.scenario.plugins import CONTROLLERS_GROUP, ESTIMATORS_GROUP, check_plugin
from jadsumo.scenario.rules import (
    fail,
    is_multiple,
    multiple,
    on_sumo_step,
    positive,
)

if TYPE_CHECKING:
    from jadsumo.scenario.schema import Scenario

__all__ = ["MAX_ENSEMBLE", "validate_ctm", "validate_estimation", "validate_jad", "validate_output"]

MAX_ENSEMBLE = 10_000
"""The largest ``estimation.ensemble_size`` (each member is a copy of the state)."""


def validate_ctm(s: Scenario) -> None:
    """``[ctm]``'s grid: cells tiling the road with the loops on cell boundaries, a step of at
    most the loop period on the truth step, the sag cells from a cell boundary, the jam
    density. (The FD's initial values are checked against ``[estimation]``'s bounds.)"""
    r, det, c = s.road, s.detectors, s.ctm
    positive("ctm.cell_m", c.cell_m, r.length_m)
    if not is_multiple(r.length_m, c.cell_m):
        fail("ctm.cell_m", c.cell_m, f"cells must tile road.length_m = {r.length_m:g} exactly")
    # loops sit on cell boundaries
    multiple("detectors.spacing_m", det.spacing_m, "ctm.cell_m", c.cell_m)
    positive("ctm.step_s", c.step_s, det.period_s)
    on_sumo_step("ctm.step_s", c.step_s, s)
    # a road from a file has the sag cells after its sags (jadsumo.truth.profile)
    if not r.from_file and (
        not 0.0 <= c.sag_cells_from_m < r.length_m
        or not (c.sag_cells_from_m == 0.0 or is_multiple(c.sag_cells_from_m, c.cell_m))
    ):
        fail(
            "ctm.sag_cells_from_m",
            c.sag_cells_from_m,
            f"must be a cell boundary (multiple of ctm.cell_m = {c.cell_m:g}) inside the road",
        )
    positive("ctm.rho_jam_veh_km", c.rho_jam_veh_km, 500.0)


def validate_estimation(s: Scenario) -> None:
    """``[estimation]``: the estimator's name (:func:`jadsumo.scenario.plugins.check_plugin`),
    the ensemble size, the parameter bounds (the free-flow speed's keeping the CFL condition
    ``v_fr·ctm.step_s <= ctm.cell_m``), the CTM's initial FD values inside them, and positive
    noise levels."""
    c, e = s.ctm, s.estimation
    check_plugin("estimation.method", e.method, ESTIMATORS_GROUP)
    if not 2 <= e.ensemble_size <= MAX_ENSEMBLE:
        fail("estimation.ensemble_size", e.ensemble_size, f"must be in [2, {MAX_ENSEMBLE}]")
    v_hi = c.cell_m / c.step_s
    if e.v_fr_max_mps > v_hi + 1e-9:
        fail(
            "estimation.v_fr_max_mps",
            e.v_fr_max_mps,
            f"must be <= ctm.cell_m/ctm.step_s = {v_hi:.4g} m/s (CFL condition)",
        )
    if not 0.0 < e.v_fr_min_mps < e.v_fr_max_mps:
        fail(
            "estimation.v_fr_min_mps",
            e.v_fr_min_mps,
            f"must be in (0, estimation.v_fr_max_mps = {e.v_fr_max_mps:g})",
        )
    if not e.v_fr_min_mps <= c.v_fr_mps <= e.v_fr_max_mps:
        fail(
            "ctm.v_fr_mps",
            c.v_fr_mps,
            f"must be in [estimation.v_fr_min_mps, estimation.v_fr_max_mps] = "
            f"[{e.v_fr_min_mps:g}, {e.v_fr_max_mps:g}] (CFL: v_fr*ctm.step_s <= ctm.cell_m)",
        )
    if not 0.0 < e.rho_cr_min_veh_km < e.rho_cr_max_veh_km < c.rho_jam_veh_km:
        fail(
            "estimation.rho_cr_max_veh_km",
            e.rho_cr_max_veh_km,
            f"need 0 < rho_cr_min_veh_km ({e.rho_cr_min_veh_km:g}) < rho_cr_max_veh_km < "
            f"ctm.rho_jam_veh_km ({c.rho_jam_veh_km:g})",
        )
    for name in ("rho_cr_nor_veh_km", "rho_cr_sag_veh_km"):
        v = getattr(c, name)
        if not e.rho_cr_min_veh_km <= v <= e.rho_cr_max_veh_km:
            fail(
                f"ctm.{name}",
                v,
                f"must be in [estimation.rho_cr_min_veh_km, estimation.rho_cr_max_veh_km] = "
                f"[{e.rho_cr_min_veh_km:g}, {e.rho_cr_max_veh_km:g}]",
            )
    # noise levels up to their quantity's scale (a larger sd means nothing and overflows)
    upper = {
        "flow_sd_veh_h": 3600.0,
        "occupancy_sd_pct": 100.0,
        "density_process_sd_veh_km": c.rho_jam_veh_km,
        "v_fr_walk_sd_mps": 10.0,
        "rho_cr_walk_sd_veh_km": c.rho_jam_veh_km,
        "density_init_sd_veh_km": c.rho_jam_veh_km,
        "v_fr_init_sd_mps": 10.0,
        "rho_cr_init_sd_veh_km": c.rho_jam_veh_km,
    }
    for name, hi in upper.items():
        positive(f"estimation.{name}", getattr(e, name), hi)
    if not 0.0 <= e.count_sd_veh <= 1000.0:  # a NaN fails too
        fail("estimation.count_sd_veh", e.count_sd_veh, "must be in [0, 1000] (0: off)")
    if e.count_sd_veh > 0.0 and e.method != "ekf":
        need = f"needs estimation.method = 'ekf' (got {e.method!r}); 0 leaves the counts out"
        fail("estimation.count_sd_veh", e.count_sd_veh, need)


def validate_jad(s: Scenario) -> None:
    """``[jad]``: the AbV's departure inside the run, the jam section before the end point on
    the road, the slow-in limits, a control step on the truth step, an AbV to control."""
    j = s.jad
    check_plugin("jad.controller", j.controller, CONTROLLERS_GROUP)
    if not 0.0 <= j.abv_depart_s < (s.duration_s if j.extra_vehicle else math.inf):
        fail("jad.abv_depart_s", j.abv_depart_s, f"must be in [0, duration_s = {s.duration_s:g})")
    if not 0.0 <= j.p_jst_m < j.p_jen_m:
        fail("jad.p_jst_m", j.p_jst_m, f"must be in [0, jad.p_jen_m = {j.p_jen_m:g})")
    if not j.p_jen_m < j.p_ep_m < s.road.length_m:
        fail(
            "jad.p_ep_m",
            j.p_ep_m,
            f"must be in (jad.p_jen_m = {j.p_jen_m:g}, road.length_m = {s.road.length_m:g})",
        )
    if not -10.0 <= j.a_si_min_mps2 < 0.0:
        fail("jad.a_si_min_mps2", j.a_si_min_mps2, "must be in [-10, 0)")
    positive("jad.a_si_max_mps2", j.a_si_max_mps2, 10.0)
    positive("jad.v_si_min_mps", j.v_si_min_mps, s.driver.v_des_mps)
    positive("jad.control_step_s", j.control_step_s, s.detectors.period_s)
    on_sumo_step("jad.control_step_s", j.control_step_s, s)
    if j.enabled and not j.abv:
        fail("jad.enabled", True, "needs jad.abv = true (there is no vehicle to control)")
    positive("jad.horizon_s", j.horizon_s, 86400.0)
    if not 0.0 <= j.trigger_delay_s < j.horizon_s:
        fail(
            "jad.trigger_delay_s",
            j.trigger_delay_s,
            f"must be in [0, jad.horizon_s = {j.horizon_s:g})",
        )
    if j.trigger_confirm != "none" and j.dispatch != "trigger":
        fail(
            "jad.trigger_confirm",
            j.trigger_confirm,
            "needs jad.dispatch = 'trigger' (it confirms the trigger's jam); 'none' otherwise",
        )
    validate_sequence(s)


def validate_sequence(s: Scenario) -> None:
    """``[jad]``'s sequential and oracle fields: several AbVs come from the stream (trigger
    dispatch), one at a time on the slow-in section; the oracle needs the twin."""
    j = s.jad
    if not 1 <= j.max_abvs <= 100:
        fail("jad.max_abvs", j.max_abvs, "must be an integer in [1, 100]")
    if j.release_m != 0.0 and not j.p_jen_m <= j.release_m <= s.road.length_m:
        fail(
            "jad.release_m",
            j.release_m,
            f"must be 0 (= jad.p_jen_m) or in [jad.p_jen_m = {j.p_jen_m:g}, road.length_m = "
            f"{s.road.length_m:g}] (one AbV at a time on the slow-in section)",
        )
    if j.mode == "sequential" and j.dispatch != "trigger":
        fail("jad.mode", "sequential", "needs jad.dispatch = 'trigger' (AbVs of the stream)")
    if j.end_time == "count" and j.dispatch != "trigger":
        fail(
            "jad.end_time",
            "count",
            "needs jad.dispatch = 'trigger' (the AbV's rank is the entrance loop's count when "
            "it entered); 'shadow' otherwise",
        )
    if j.end_time == "count" and j.oracle_end:
        fail("jad.end_time", "count", f"has no effect with jad.prediction = {j.prediction!r} "
             "(the end time is the twin's); use 'shadow'")  # fmt: skip
    if j.end_time == "count" and s.detectors.spacing_m > j.p_ep_m:
        fail("jad.end_time", "count", f"needs a loop between the entrance and jad.p_ep_m = "
             f"{j.p_ep_m:g} (detectors.spacing_m = {s.detectors.spacing_m:g})")  # fmt: skip
    if j.waypoints == "loops" and j.end_time != "count":
        fail("jad.waypoints", "loops", "needs jad.end_time = 'count' (a loop's waypoint is when "
             "the counts say the AbV's uncontrolled self passes it); 'end' otherwise")  # fmt: skip
    if not 0.0 <= j.count_sd_veh <= 1000.0:  # a NaN fails too
        fail("jad.count_sd_veh", j.count_sd_veh, "must be in [0, 1000] veh (0: exact counts)")
    if j.count_sd_veh > 0.0 and j.end_time != "count":
        fail("jad.count_sd_veh", j.count_sd_veh, "needs jad.end_time = 'count' (it is the "
             "count end time's assumed count error); 0 otherwise")  # fmt: skip
    if j.uses_twin_traffic and j.enabled and not j.twin:
        fail("jad.prediction", j.prediction, "needs jad.twin = true (it predicts from the twin)")


def validate_output(s: Scenario) -> None:
    """``[output]``: the trajectory and FCD periods on SUMO's step, the ATT window in the run."""
    o = s.output
    positive("output.trajectory_period_s", o.trajectory_period_s, s.duration_s)
    on_sumo_step("output.trajectory_period_s", o.trajectory_period_s, s)
    step, step_name = s.sumo_step_s, "sumo.step_s" if s.sumo.step_s else "driver.step_s"
    if o.fcd_period_s != 0.0 and not (
        o.fcd_period_s <= s.duration_s and is_multiple(o.fcd_period_s, step)
    ):
        fail(
            "output.fcd_period_s",
            o.fcd_period_s,
            f"must be 0 (no FCD) or a whole multiple of {step_name} = {step:g} in "
            f"(0, duration_s = {s.duration_s:g}]",
        )
    w = o.att_window_s
    if w and not (len(w) == 2 and 0.0 <= w[0] < w[1] <= s.duration_s):
        fail(
            "output.att_window_s",
            list(w),
            f"must be [] (automatic) or [t0, t1] with 0 <= t0 < t1 <= duration_s = "
            f"{s.duration_s:g}",
        )
