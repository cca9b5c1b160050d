"""Where a JAD run's plan error comes from: the controller's predictions replayed offline with
its inputs swapped, one at a time, for the twin's true traffic.

A JAD run records everything its controller predicted from (``estimates.parquet``: the cell
densities after each analysis; ``parameters.parquet``: θ; ``detectors.parquet``: the entrance
flow that persistence carries; ``predictions.parquet``: where the shadow started), and its
no-JAD twin records what really happened (the truth's Edie densities in its
``estimates.parquet``, the loops' fundamental diagram ``fd_true`` in its ``metrics.json``, the
uncontrolled AbV in its trajectories). :func:`replay_predictions` re-runs the controller's
prediction chain (the CTM run ahead of :func:`jadsumo.control.forecast.predict_states`, the
shadow of :func:`jadsumo.control.shadow_bounded.shadow_through`, carried from period to period as
the controller carries it) from any mix of the two; with the run's own inputs it reproduces
``predictions.parquet``. :func:`plan_error_sources` gives the last prediction's error (t_ep −
the twin AbV's time at p_ep) for each mix in :data:`SOURCES`: what the plan error would be with
a perfect state, perfect parameters, a perfect inflow forecast, or all three (the error of the
prediction model itself). The traffic ahead of the shadow is the same in the run and in its
twin (a single lane; the AbV only changes the traffic behind it), so the swap is exact there.

``jadsumo plan-error RUN`` prints the table. SI units inside; veh/km only where the run
directory's tables use them.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from jadsumo.analysis.loop_counts import LoopCounts
from jadsumo.analysis.outcome import vehicle_crossing
from jadsumo.control.abv_plan import AbVPlan, Walk
from jadsumo.control.count_end import plan_end_time
from jadsumo.control.count_fusion import fused_cumulative
from jadsumo.control.forecast import InflowForecast, predict_states
from jadsumo.control.shadow import ShadowResult
from jadsumo.control.shadow_bounded import shadow_through
from jadsumo.estimation.ctm import CTMGrid
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.numeric import FloatArray
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.schema import Scenario
from jadsumo.units import veh_h_to_si

__all__ = [
    "SOURCES",
    "RunRecords",
    "plan_error_sources",
    "predicted_states",
    "re_estimated",
    "replay_predictions",
]

WHAT_IF_SECTIONS = ("estimation", "ctm")
"""The sections :func:`re_estimated` may change: the estimate and the CTM it runs on, not the
traffic (the truth, the loops, the controller's law are the run's)."""

WHAT_IF_FIELDS = ("jad.end_time", "jad.count_sd_veh")
"""Fields of other sections :func:`re_estimated` may change: how the end time is predicted
and the count error it assumes (they do not change the dispatch, nor the traffic ahead of the
AbV)."""

SOURCES: dict[str, tuple[str, str, str]] = {
    "recorded": ("estimate", "estimate", "persistence"),
    "true state": ("truth", "estimate", "persistence"),
    "count-scaled state": ("counts", "estimate", "persistence"),
    "loops' FD": ("estimate", "loops", "persistence"),
    "measured inflow": ("estimate", "estimate", "measured"),
    "all true": ("truth", "loops", "measured"),
}
"""Each row's (state, parameters, inflow): ``estimate``/``truth``/``counts`` (the estimate
scaled, section by section between loops, to the vehicles the loops' cumulative counts put
there); ``estimate``/``loops`` (the twin's ``fd_true``); ``persistence``/``measured`` (the
entrance flows the twin's first loop measured later)."""


@dataclass(frozen=True)
class RunRecords:
    """The tables of a JAD run and its twin that a replay reads (:meth:`load`)."""

    scenario: Scenario
    grid: CTMGrid
    estimates: pd.DataFrame
    parameters: pd.DataFrame
    detectors: pd.DataFrame
    predictions: pd.DataFrame
    abv: pd.DataFrame
    twin_estimates: pd.DataFrame
    twin_detectors: pd.DataFrame
    twin_trajectories: pd.DataFrame
    fd_true: dict[str, float]
    dispatches_s: tuple[float, ...] = ()

    @classmethod
    def load(cls, run: Path, twin: Path) -> RunRecords:
        """Read ``run`` (a JAD run directory) and ``twin`` (its no-JAD twin)."""
        for folder, name in ((run, "predictions.parquet"), (twin, "metrics.json")):
            if not (folder / name).is_file():
                raise FileNotFoundError(f"{folder}: no {name}; not a complete JAD run or twin")
        scenario = load_scenario(run / "scenario.toml")
        fd = json.loads((twin / "metrics.json").read_text("utf-8")).get("fd_true") or {}
        own = json.loads((run / "metrics.json").read_text("utf-8"))
        return cls(
            scenario=scenario,
            grid=CTMGrid.from_scenario(scenario),
            estimates=pd.read_parquet(run / "estimates.parquet"),
            parameters=pd.read_parquet(run / "parameters.parquet").set_index("t_s"),
            detectors=pd.read_parquet(run / "detectors.parquet"),
            predictions=pd.read_parquet(run / "predictions.parquet"),
            abv=pd.read_parquet(run / "abv.parquet"),
            twin_estimates=pd.read_parquet(twin / "estimates.parquet"),
            twin_detectors=pd.read_parquet(twin / "detectors.parquet"),
            twin_trajectories=pd.read_parquet(
                twin / "trajectories.parquet", columns=["t_s", "vehicle", "pos_m"]
            ),
            fd_true={k: float("nan") if v is None else float(v) for k, v in fd.items()},
            dispatches_s=tuple(float(t) for t in own.get("abv_dispatches_s") or ()),
        )


def re_estimated(rec: RunRecords, overrides: Mapping[str, Any]) -> RunRecords:
    """``rec`` with the estimate made again from the run's own loop data
    (``detectors.parquet``, through :class:`~jadsumo.estimation.periodic.PeriodicEstimation`,
    as ``jadsumo estimate`` does) under ``{"estimation.x": value, "ctm.y": value}``: the plan
    error these settings would have given, the AbV dispatched as it was. The traffic ahead of
    the AbV is the twin's whatever it did, so this is exact for the traffic the plan depends on
    and approximate only where the loops behind it feed the estimate ahead.

    Raises:
        ScenarioError: a field outside :data:`WHAT_IF_SECTIONS`, or one that moves the cells
            (the twin's truth is on the run's cells), or a bad value.
    """
    for key in overrides:
        if key.split(".")[0] not in WHAT_IF_SECTIONS and key not in WHAT_IF_FIELDS:
            raise ScenarioError(
                f"{key}: plan-error changes only the estimate ({', '.join(WHAT_IF_SECTIONS)}.*) "
                f"and {', '.join(WHAT_IF_FIELDS)}"
            )
    scenario = rec.scenario.replace(dict(overrides))
    grid = CTMGrid.from_scenario(scenario)
    if grid.n_cells != rec.grid.n_cells or grid.cell_m != rec.grid.cell_m:
        raise ScenarioError("ctm.cell_m: plan-error cannot move the cells (the twin's truth is "
                            "on the run's cells)")  # fmt: skip
    est = PeriodicEstimation(scenario)
    est.feed(rec.detectors)
    return dataclasses.replace(
        rec,
        scenario=scenario,
        grid=grid,
        estimates=est.estimates_table(),
        parameters=est.parameters_table().set_index("t_s"),
    )


def _cells(table: pd.DataFrame, t_s: float, column: str) -> FloatArray:
    """One analysis's cell column [veh/km] as densities [veh/m], in cell order."""
    rows = table[table["t_s"] == t_s].sort_values("cell")
    return rows[column].to_numpy(dtype=np.float64) / 1000.0


def _count_scaled(rec: RunRecords, rho: FloatArray, t_s: float) -> FloatArray:
    """``rho`` scaled in each section between two loops to the vehicles there by the loops'
    cumulative counts up to ``t_s`` (a section with a missing count is left as it is)."""
    period = rec.scenario.detectors.period_s
    d = rec.detectors[rec.detectors["t_s"] <= t_s + 1e-9]
    counts = (d.groupby("pos_m")["flow_veh_h"].agg(lambda q: q.sum(min_count=len(q)))) * (
        period / 3600.0
    )
    out = rho.copy()
    cell = rec.grid.cell_m
    pos = list(counts.index)
    for up, down in itertools.pairwise(pos):
        i0, i1 = round(up // cell), min(math.ceil(down / cell - 1e-9), rec.grid.n_cells)
        held = float(out[i0:i1].sum() * cell)
        n = float(counts[up] - counts[down])
        if math.isfinite(n) and held > 1e-9:
            out[i0:i1] *= max(n, 0.0) / held
    return np.minimum(out, rec.grid.rho_jam_vpm)


def _inputs(
    rec: RunRecords, state: str, parameters: str, inflow: str
) -> Callable[[float], tuple[FloatArray, FloatArray, float | InflowForecast]]:
    """``t -> (ρ, θ, inflow)`` the controller would have predicted from at analysis ``t``."""
    period, dt = rec.scenario.detectors.period_s, rec.grid.step_s
    first = rec.detectors["pos_m"].min()
    own = rec.detectors[rec.detectors["pos_m"] == first].set_index("t_s")["flow_veh_h"]
    own = own.ffill().fillna(0.0)  # the estimator keeps the last finite entrance flow
    tw = rec.twin_detectors
    later = tw[tw["pos_m"] == tw["pos_m"].min()].set_index("t_s")["flow_raw_veh_h"]
    fd = rec.fd_true

    def at(t_s: float) -> tuple[FloatArray, FloatArray, float | InflowForecast]:
        if state == "truth":
            rho = _cells(rec.twin_estimates, t_s, "true_density_veh_km")
        else:
            rho = _cells(rec.estimates, t_s, "density_veh_km")
            if state == "counts":
                rho = _count_scaled(rec, rho, t_s)
        p = rec.parameters.loc[t_s]
        theta = np.array(
            [p["v_fr_mps"], p["rho_cr_nor_veh_km"] / 1e3, p["rho_cr_sag_veh_km"] / 1e3]
        )
        if parameters == "loops":
            theta = np.array(
                [fd["v_fr_mps"], fd["rho_cr_nor_veh_km"] / 1e3, fd["rho_cr_sag_veh_km"] / 1e3]
            )
        q: float | InflowForecast = float(veh_h_to_si(float(own.loc[t_s])))
        if inflow == "measured":

            def q(k: int, t_s: float = t_s) -> float:  # the period that holds step k's middle
                key = period * math.ceil((t_s + (k + 0.5) * dt) / period - 1e-9)
                return float(veh_h_to_si(float(later.get(key, later.iloc[-1]))))

        return rho, theta, q

    return at


def _counted(
    rec: RunRecords, abv: int, ahead: Callable[[float], tuple[FloatArray, FloatArray]]
) -> Walk:
    """``walk`` with its t_ep from the loops' counts (``jad.end_time = "count"``), as the
    controller's (:func:`jadsumo.control.count_end.plan_end_time`) from the run's own loop data:
    the AbV's rank is the entrance loop's count at its dispatch."""
    sc, grid = rec.scenario, rec.grid
    c = LoopCounts.of(sc, grid, rec.detectors, rec.dispatches_s, abv)
    track = rec.abv[rec.abv["abv"] == abv].set_index("t_s")["pos_m"]
    period = sc.detectors.period_s

    def counts(t_s: float, k: int) -> FloatArray:
        """The counts as the controller combined them (count_end.fused_counts)."""
        at = track[np.abs(track.index - t_s) < 1e-6]
        return fused_cumulative(
            c.cumulative_veh[k], c.layout.boundary_index * grid.cell_m, c.rank_veh,
            sd_veh=sc.jad.count_sd_veh, periods_rank=round(rec.dispatches_s[abv - 1] / period),
            periods_now=round(t_s / period), rho_vpm=_cells(rec.estimates, t_s, "density_veh_km"),
            rho_sd_vpm=_cells(rec.estimates, t_s, "density_sd_veh_km"), edges_m=grid.edges_m,
            abv_m=float(at.iloc[-1]) if len(at) else None,
        )  # fmt: skip

    def counted(p0_m: float, v0_mps: float | None, t_s: float, carry_s: float) -> ShadowResult:
        states, theta = ahead(t_s)
        res = shadow_through(states, theta, sc, grid, p0_m, v0_mps, t_s, carry_s)
        k = c.period(t_s)
        t_ep = plan_end_time(
            states, theta, grid, t_s, p0_m, p_ep_m=sc.jad.p_ep_m,
            boundaries=c.layout.boundary_index, cumulative_veh=counts(t_s, k),
            rank_veh=c.rank_veh, flow_vps=c.flow_vps[k], occupancy=c.occupancy[k],
            l_eff_m=c.layout.l_eff_m,
        )  # fmt: skip
        return res if t_ep is None else dataclasses.replace(res, t_ep_s=t_ep)

    return counted


def predicted_states(rec: RunRecords, t_s: float) -> tuple[FloatArray, FloatArray]:
    """The CTM run ahead over ``jad.horizon_s`` from the run's own estimate at analysis
    ``t_s``, and its θ: the states the controller predicted from then."""
    rho, theta, q = _inputs(rec, "estimate", "estimate", "persistence")(t_s)
    steps = math.ceil(rec.scenario.jad.horizon_s / rec.scenario.ctm.step_s)
    return predict_states(rho, theta, rec.grid, q, steps), theta


def _start_speed(rec: RunRecords, pred: pd.DataFrame, abv: int) -> float | None:
    """The speed the first prediction's shadow started with: recorded, or (a run directory
    from before ``shadow_speed_mps``) the AbV's at that time; None for the paper's shadow."""
    if rec.scenario.jad.shadow == "paper":
        return None
    if "shadow_speed_mps" in pred and math.isfinite(float(pred["shadow_speed_mps"].iloc[0])):
        return float(pred["shadow_speed_mps"].iloc[0])
    rows = rec.abv[(rec.abv["abv"] == abv) & ((rec.abv["t_s"] - pred["t_s"].iloc[0]).abs() < 1e-6)]
    return float(rows["speed_mps"].iloc[-1]) if len(rows) else None


def replay_predictions(
    rec: RunRecords,
    abv: int = 1,
    *,
    state: str = "estimate",
    parameters: str = "estimate",
    inflow: str = "persistence",
) -> pd.DataFrame:
    """The prediction chain of AbV ``abv`` again: ``t_s, shadow_pos_m, t_ep_s``, one row per
    recorded prediction, the shadow seeded where the run seeded it and then carried along the
    replay's own predictions. The inputs are chosen as in :data:`SOURCES`."""
    pred = rec.predictions[rec.predictions["abv"] == abv].sort_values("t_s")
    if pred.empty:
        raise ValueError(f"abv {abv}: no predictions in this run")
    if parameters == "loops" and not math.isfinite(rec.fd_true.get("rho_cr_sag_veh_km", math.nan)):
        raise ValueError("parameters='loops': the twin's loops show no sag breakdown (fd_true)")
    at = _inputs(rec, state, parameters, inflow)
    steps = math.ceil(rec.scenario.jad.horizon_s / rec.scenario.ctm.step_s)
    jad = rec.scenario.jad

    def ahead(t_s: float) -> tuple[FloatArray, FloatArray]:
        rho, theta, q = at(t_s)
        return predict_states(rho, theta, rec.grid, q, steps), theta

    def shadow(p0_m: float, v0_mps: float | None, t_s: float, carry_s: float) -> ShadowResult:
        states, theta = ahead(t_s)
        return shadow_through(states, theta, rec.scenario, rec.grid, p0_m, v0_mps, t_s, carry_s)

    walk: Walk = _counted(rec, abv, ahead) if jad.end_time == "count" else shadow

    # the controller's own plan (seeding, carrying, keeping t_ep), driven at the recorded
    # prediction times: seeded where the run seeded it, then on the road short of p_jen
    plan = AbVPlan(abv, float(pred["t_s"].iloc[0]))
    seed = float(pred["shadow_pos_m"].iloc[0]), _start_speed(rec, pred, abv)
    for k, t_s in enumerate(pred["t_s"]):
        pos, v = seed if k == 0 else (jad.p_jst_m, None)
        plan.update(float(t_s), pos, v, jad, rec.scenario.detectors.period_s, walk)
    return plan.predictions_table()[["t_s", "shadow_pos_m", "t_ep_s"]]


def plan_error_sources(rec: RunRecords) -> pd.DataFrame:
    """One row per AbV and :data:`SOURCES` entry: ``abv, source, t_ep_s, plan_error_s``
    (the last prediction's t_ep minus the twin AbV's time at p_ep; NaN where there is none)."""
    out = []
    for number in sorted(rec.predictions["abv"].unique()):
        vehicles = rec.abv.loc[rec.abv["abv"] == number, "vehicle"].dropna()
        true = (
            vehicle_crossing(rec.twin_trajectories, str(vehicles.iloc[0]), rec.scenario.jad.p_ep_m)
            if len(vehicles)
            else None
        )
        for name, (state, parameters, inflow) in SOURCES.items():
            try:
                chain = replay_predictions(
                    rec, int(number), state=state, parameters=parameters, inflow=inflow
                )
                t_ep = float(chain["t_ep_s"].iloc[-1])  # the plan's t_ep at its end
            except ValueError:
                t_ep = math.nan
            error = t_ep - true if true is not None else math.nan
            out.append((int(number), name, t_ep, error))
    return pd.DataFrame(out, columns=["abv", "source", "t_ep_s", "plan_error_s"])
