"""The outcome of a JAD run against its no-JAD twin (proper / under / over), and
the numbers it rests on (arrival and plan error, time held up by the queue).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal, TypeAlias

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from jadsumo.analysis.travel import abv_vehicles
from jadsumo.analysis.twin import twin_comparison
from jadsumo.control.forecast import JAM_SPEED_MPS
from jadsumo.control.oracle import crossing_time
from jadsumo.rundir import read_table
from jadsumo.scenario.schema import Scenario

Outcome: TypeAlias = Literal["proper", "under", "over"]
"""The control outcome of an AbV that engaged and had a jam to absorb (paper Fig. 1)."""
RunOutcome: TypeAlias = Literal[
    "proper", "under", "over", "not-dispatched", "not-engaged", "no-jam", "none"
]
"""A JAD run's ``outcome`` in ``metrics.json``: an :data:`Outcome`, or ``not-dispatched`` (a
trigger dispatch that never fired: no AbV), ``not-engaged`` (the controller never drove the
AbV: no slow-in step), ``no-jam`` (in the twin the same vehicle never met a queue: its speed
between p_jst and p_ep stayed above :data:`JAM_SPEED_MPS`; nothing to absorb, and the AbV was
not late by more than the tolerance: one that was is ``over``), ``none`` (the AbV did not
reach p_ep in one of the two runs). Only ``proper`` is a success."""
SUCCESS: tuple[RunOutcome, ...] = ("proper",)

OUTCOME_TOLERANCE_S = 30.0
"""Default half-width [s] of the "proper" band of :func:`classify_outcome`.

Proposed (the paper classifies Fig. 1's cases by eye): half an observation period ΔT_m = 60 s.
t_ep is re-predicted only once per period and the slow-in speed then changes by a bounded
acceleration, so arrival errors below ΔT_m/2 cannot be attributed to the prediction; at the sag's
discharge rate (≈ 1750 veh/h) 30 s is about 15 vehicles, one short platoon, whereas Fig. 1(b)/(c)
failures are a visible stop in the jam or a vacant gap of minutes.
"""


def held_up_time(
    speed_mps: ArrayLike,
    v_cmd_mps: ArrayLike,
    a_si_min_mps2: float,
    step_s: float,
    control_step_s: float | None = None,
) -> float:
    """Time [s] the AbV was braked harder than slow-in ever brakes (evidence of a jam ahead).

    Eq. 19 bounds the slow-in deceleration by ``a_si_min``; only the AbV's own IDM+ (crash
    avoidance, eq. 18) or the truth model's safety clip brake it harder, i.e. only slower
    traffic right ahead. Per control step the commanded acceleration is
    ``(v_cmd − v)/Δt_vt`` (the command is the speed after one truth step Δt_vt); steps where
    it is below ``a_si_min`` (by more than 1e-9 m/s²) count ``Δt_c`` each.

    Args:
        speed_mps: AbV speed at each slow-in control step [m/s].
        v_cmd_mps: Speed commanded for the next truth step [m/s] (same length).
        a_si_min_mps2: Slow-in deceleration bound a_si_min [m/s²] (< 0).
        step_s: Truth step Δt_vt [s].
        control_step_s: Control step Δt_c [s] (the time one row stands for); default
            ``step_s``.
    """
    v = np.asarray(speed_mps, dtype=np.float64)
    cmd = np.asarray(v_cmd_mps, dtype=np.float64)
    if v.shape != cmd.shape:
        raise ValueError(f"speed_mps, v_cmd_mps: shapes {v.shape} and {cmd.shape} differ")
    if not (step_s > 0.0 and math.isfinite(step_s)):
        raise ValueError(f"step_s: {step_s!r} s, must be finite and > 0")
    dt_c = step_s if control_step_s is None else control_step_s
    a = (cmd - v) / step_s
    n = int(np.count_nonzero(a < a_si_min_mps2 - 1e-9))  # NaN commands (no control) never count
    return n * dt_c


def classify_outcome(
    arrival_s: float,
    t_ep_true_s: float,
    tolerance_s: float = OUTCOME_TOLERANCE_S,
    *,
    planned_s: float | None = None,
    held_up: bool = False,
    crawled: bool = False,
) -> Outcome:
    """Control outcome from the AbV's arrival at p_ep vs the true end time (paper Fig. 1).

    With ``e = arrival − t_ep_true``:

    * ``e > +tolerance``: "over" (the end point was overestimated: the AbV left a gap);
    * ``e < −tolerance``: "under" (it arrived early, i.e. it passed the jam's front before the
      jam had dissolved; impossible on one lane, where the AbV cannot pass the vehicles ahead);
    * ``crawled`` (its speed fell below v_si_min, lower than slow-in ever commands): "under";
    * ``planned_s < t_ep_true − tolerance`` and ``held_up``: "under". On one lane an AbV that
      steers for an end time ``planned_s`` (its last prediction) more than the tolerance before
      the true one runs into the jam's tail and queues behind it, arriving *on* time, not early;
      ``held_up`` is the evidence that it did (its own IDM+ braked it harder than slow-in ever
      does, eq. 18). Without that evidence (e.g. no jam at all) an early plan is not a failure;
    * else "proper" (the band edges are "proper").

    Args:
        arrival_s: Time the controlled AbV reached p_ep [s].
        t_ep_true_s: True absorbing end time [s] (the uncontrolled AbV of the no-JAD twin).
        tolerance_s: Half-width of the proper band [s]; default :data:`OUTCOME_TOLERANCE_S`.
        planned_s: The AbV's planned end time [s]: the last t_ep the controller steered for
            before the AbV arrived; ``None`` if there was none.
        held_up: Whether the AbV's own IDM+ braked it harder than ``a_si_min`` during slow-in
            (crash avoidance, eq. 18: it ran into slower traffic).
        crawled: Whether its speed between p_jst and p_ep fell below ``v_si_min``.
    """
    if not (math.isfinite(arrival_s) and math.isfinite(t_ep_true_s)):
        raise ValueError(f"arrival_s, t_ep_true_s: {arrival_s!r}, {t_ep_true_s!r}, must be finite")
    if not (math.isfinite(tolerance_s) and tolerance_s >= 0.0):
        raise ValueError(f"tolerance_s: {tolerance_s!r} s, must be finite and >= 0")
    if planned_s is not None and not math.isfinite(planned_s):
        raise ValueError(f"planned_s: {planned_s!r}, must be finite or None")
    e = arrival_s - t_ep_true_s
    if e > tolerance_s:
        return "over"
    if e < -tolerance_s or crawled:
        return "under"
    if held_up and planned_s is not None and planned_s - t_ep_true_s < -tolerance_s:
        return "under"
    return "proper"


def vehicle_crossing(traj: pd.DataFrame, vehicle: str, x: float) -> float | None:
    """When ``vehicle``'s front reaches chainage x in a trajectory table (linear between
    samples, :func:`jadsumo.control.oracle.crossing_time`), or None."""
    tr = traj[traj["vehicle"] == vehicle].sort_values("t_s")
    return crossing_time(tr["t_s"].to_numpy(), tr["pos_m"].to_numpy(), x)


def _min_speed(traj: pd.DataFrame, vehicle: str, lo_m: float, hi_m: float) -> float | None:
    """``vehicle``'s lowest sampled speed [m/s] with its front in [lo_m, hi_m], or None."""
    abv = traj[traj["vehicle"] == vehicle]
    on = abv[abv["pos_m"].between(lo_m, hi_m)]
    return float(on["speed_mps"].min()) if len(on) else None


def run_outcome(
    t_arr: float | None,
    t_true: float | None,
    *,
    engaged: bool,
    twin_min_speed: float | None,
    **evidence: Any,
) -> RunOutcome:
    """The :data:`RunOutcome` of a JAD run: ``not-engaged`` first (whatever the arrival);
    then, if the twin's AbV met no jam, ``over`` when the AbV still arrived more than the
    tolerance late (it slowed for a jam that was not there and left the gap of Fig. 1(c):
    the overestimated control's failure, jam or not) and ``no-jam`` otherwise; then ``none``
    without both crossings, else :func:`classify_outcome` with the ``evidence``
    (``planned_s``, ``held_up``, ``crawled``; ``tolerance_s`` too)."""
    if not engaged:
        return "not-engaged"
    if twin_min_speed is None or twin_min_speed >= JAM_SPEED_MPS:
        tol = float(evidence.get("tolerance_s", OUTCOME_TOLERANCE_S))
        late = t_arr is not None and t_true is not None and t_arr - t_true > tol
        return "over" if late else "no-jam"
    if t_true is None or t_arr is None:
        return "none"
    return classify_outcome(t_arr, t_true, **evidence)


def jad_metrics(scenario: Scenario, run: Path, twin: Path) -> dict[str, Any]:
    """Control outcome of a JAD run against its no-JAD twin.

    ``t_ep_true_s``: when the uncontrolled AbV (twin) reaches p_ep; ``arrival_s``: when the
    controlled one does; ``arrival_error_s`` = arrival − true end time; ``t_ep_final_s``: the
    last prediction made before the AbV arrived (the end time it steered for);
    ``plan_error_s`` = t_ep_final − true end time; ``abv_min_speed_mps`` (``_nj_mps``: in the
    twin): its lowest speed between p_jst and p_ep; ``abv_held_up_s``: how long its own IDM+
    braked it harder than slow-in ever does (``a_si_min``; crash avoidance, eq. 18: slower
    traffic right ahead); ``controller_engaged``: whether any control step was slow-in.

    ``outcome`` (:func:`run_outcome`): ``not-engaged``, ``no-jam`` (``over`` if the AbV with
    no jam to absorb still arrived more than the tolerance late), or by
    :func:`classify_outcome` (tolerance ``OUTCOME_TOLERANCE_S``): ``over`` if the AbV arrived
    more than the tolerance late (a gap left behind the jam); ``under`` if it ran into the jam —
    on a single lane it cannot pass the vehicles ahead, so an early AbV does not arrive early,
    it queues: this is detected as its speed dropping below ``jad.v_si_min_mps`` (lower than
    slow-in ever commands) or as a plan more than the tolerance early together with IDM+
    braking harder than slow-in (``abv_held_up_s`` > 0) — else ``proper``. Plus the travel
    metrics of :func:`twin_comparison` (``delta_att_s`` = ATT_nj − ATT_j, ``delta_afc_ml`` =
    AFC_nj − AFC_j over the vehicle set of :mod:`jadsumo.analysis.travel`, common to both
    runs, …).

    These keys are the first AbV's; ``n_abvs`` counts the AbVs. A sequential run
    (``jad.mode = "sequential"``) adds ``abvs``, the same keys for every AbV in the order
    dispatched, ``n_abv_<outcome>`` counts, and its ``outcome`` is
    :func:`sequence_outcome` of theirs. The twin drives the same vehicles uncontrolled, so
    each AbV's true end time is its own vehicle's crossing in the twin: exact for the first AbV;
    a later AbV meets a jam the earlier ones have already changed, so its ``arrival_error_s``
    is against the no-JAD traffic (its ``under`` still rests on the physics: held up, crawled).
    """
    cols = ["t_s", "vehicle", "pos_m", "speed_mps"]
    traj_j = read_table(run / "trajectories.parquet", [*cols, "is_abv"])
    traj_n = read_table(twin / "trajectories.parquet", cols)
    vids = abv_vehicles(traj_j)
    travel = twin_comparison(scenario, run, twin)
    if not vids:  # a trigger that never fired: nothing was dispatched
        return {"outcome": "not-dispatched", "controller_engaged": False, "abv_vehicle": None,
                "n_abvs": 0, **travel}  # fmt: skip
    pred = read_table(run / "predictions.parquet")
    abv = read_table(run / "abv.parquet")
    results = [
        abv_result(scenario, traj_j, traj_n, _of(pred, k, vid), _of(abv, k, vid), vid)
        for k, vid in enumerate(vids, start=1)
    ]
    out = {**results[0], "n_abvs": len(vids), **travel}
    if scenario.jad.mode == "sequential":
        out["abvs"] = [{"abv": k, **r} for k, r in enumerate(results, start=1)]
        outcomes = [r["outcome"] for r in results]
        out["outcome"] = sequence_outcome(outcomes)
        for name in ("proper", "under", "over", "no-jam", "not-engaged", "none"):
            out[f"n_abv_{name.replace('-', '_')}"] = outcomes.count(name)
    return out


def _of(table: pd.DataFrame, number: int, vehicle: str) -> pd.DataFrame:
    """The rows of the ``number``-th AbV (tables written before the ``abv`` column: all)."""
    if "abv" not in table.columns:
        return table
    return table[table["abv"].to_numpy() == number]


def sequence_outcome(outcomes: list[RunOutcome]) -> RunOutcome:
    """A sequential run's outcome from its AbVs': ``under`` if any AbV ran into a jam, else
    ``over`` if any left a gap, else ``proper`` if any absorbed one properly, else the first
    AbV's (``no-jam``, ``not-engaged``, ``none``)."""
    for name in ("under", "over", "proper"):
        if name in outcomes:
            return name
    return outcomes[0]


def abv_result(
    scenario: Scenario,
    traj_j: pd.DataFrame,
    traj_n: pd.DataFrame,
    pred: pd.DataFrame,
    abv: pd.DataFrame,
    vid: str,
) -> dict[str, Any]:
    """One AbV's outcome and the numbers it rests on (see :func:`jad_metrics`), with its
    predictions ``pred`` and control records ``abv``; the twin's same vehicle gives the true
    end time."""
    j = scenario.jad
    t_true = vehicle_crossing(traj_n, vid, j.p_ep_m)
    t_arr = vehicle_crossing(traj_j, vid, j.p_ep_m)
    v_min = _min_speed(traj_j, vid, j.p_jst_m, j.p_ep_m)
    v_min_nj = _min_speed(traj_n, vid, j.p_jst_m, j.p_ep_m)
    before = pred[(pred["t_s"] <= (t_arr if t_arr is not None else np.inf))]["t_ep_s"].dropna()
    t_final = float(before.iloc[-1]) if len(before) else None
    slow = abv[abv["mode"] == "slow-in"]
    held = held_up_time(
        slow["speed_mps"].to_numpy(),
        slow["v_cmd_mps"].to_numpy(),
        j.a_si_min_mps2,
        scenario.driver.step_s,
        j.control_step_s,
    )
    outcome = run_outcome(
        t_arr, t_true, engaged=len(slow) > 0, twin_min_speed=v_min_nj,
        planned_s=t_final, held_up=held > 0.0,
        crawled=v_min is not None and v_min < j.v_si_min_mps,
    )  # fmt: skip
    return {
        "abv_vehicle": vid,
        "t_ep_true_s": t_true,
        "t_ep_final_s": t_final,
        "arrival_s": t_arr,
        "arrival_error_s": None if t_true is None or t_arr is None else t_arr - t_true,
        "plan_error_s": None if t_true is None or t_final is None else t_final - t_true,
        "outcome": outcome,
        "outcome_tolerance_s": OUTCOME_TOLERANCE_S,
        "controller_engaged": len(slow) > 0,
        "abv_min_speed_mps": v_min,
        "abv_min_speed_nj_mps": v_min_nj,
        "abv_held_up_s": held,
    }
