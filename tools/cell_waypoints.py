"""Where a JAD run's AbV was held up, and whether waypoints at every cell boundary would have
bound it there: the diagnosis of ``docs/experiments.md`` ("Held up by a jam between loops").

``uv run python tools/cell_waypoints.py RUN TWIN`` replays every prediction of the run's first
AbV (as :mod:`jadsumo.analysis.waypoints` does the loops' waypoints) with a waypoint at every
cell boundary between the AbV and p_ep, not only at the loops: the vehicles ahead of it not
yet past boundary b are the count at the last loop at or before b (the rank minus that loop's
cumulative count) plus the estimate's vehicles between that loop and b, and the CTM's flux
across b carries them. For each boundary it prints the last waypoint made before the AbV got
there (``due``), when the AbV passed (``arrival``) and when its uncontrolled self in the twin
did (``true``): ``due_err = due − true`` < 0 is a waypoint that lets the AbV run into the
queue; ``gap = arrival − true`` near 0 is the AbV at its uncontrolled self's place, behind the
same leader. Then where the slow-in steps braked harder than ``a_si_min`` (held up).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from jadsumo.analysis.loop_counts import LoopCounts
from jadsumo.analysis.outcome import vehicle_crossing
from jadsumo.analysis.plan_sources import RunRecords, predicted_states
from jadsumo.control.count_end import HALF_VEHICLE, boundary_flows, count_end_time
from jadsumo.estimation.ctm import CTMGrid
from jadsumo.numeric import FloatArray


def cell_waypoints(
    states: FloatArray, theta: FloatArray, grid: CTMGrid, t_s: float, p_ep_m: float,
    loops: list[int], cumulative: FloatArray, rank: float, x_abv_m: float,
) -> list[tuple[float, float, bool]]:  # fmt: skip
    """``(x_m, due_s, at_a_loop)`` for every interior boundary in (x_abv, p_ep]."""
    rows = np.atleast_2d(states)
    out = []
    last = min(math.floor(p_ep_m / grid.cell_m + 1e-9), grid.n_cells - 1)  # b·Δx ≤ p_ep
    for b in range(1, last + 1):
        x = b * grid.cell_m
        up = [j for j, bj in enumerate(loops) if 1 <= bj <= b]
        if x <= x_abv_m or not up:
            continue
        j = up[-1]
        between = float(np.sum(rows[0, loops[j] : b]) * grid.cell_m)  # past loop j, not yet b
        ahead = rank - float(cumulative[j]) + between
        if not (math.isfinite(ahead) and ahead >= 0.0):
            continue
        due = count_end_time(
            boundary_flows(rows[:-1], theta, grid, b), grid.step_s, t_s, ahead + HALF_VEHICLE
        )
        if due is not None:
            out.append((x, due, b == loops[j]))
    return out


def study(run: Path, twin: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The per-boundary table and the held-up slow-in steps of the run's first AbV."""
    rec = RunRecords.load(run, twin)
    counts = LoopCounts.of(rec.scenario, rec.grid, rec.detectors, rec.dispatches_s, 1)
    track = rec.abv[rec.abv["abv"] == 1]
    vehicle = str(track["vehicle"].dropna().iloc[0])
    loops = [int(b) for b in counts.layout.boundary_index]
    ways = []
    for t in rec.predictions[rec.predictions["abv"] == 1]["t_s"].to_numpy(dtype=float):
        before = track[track["t_s"] <= t + 1e-6]
        if before.empty:
            continue
        states, theta = predicted_states(rec, t)
        cum = counts.cumulative_veh[counts.period(t)]
        for x, due, at_loop in cell_waypoints(
            states, theta, rec.grid, t, rec.scenario.jad.p_ep_m, loops, cum, counts.rank_veh,
            float(before["pos_m"].iloc[-1]),
        ):  # fmt: skip
            ways.append((t, x, due, at_loop))
    w = pd.DataFrame(ways, columns=["t_s", "x_m", "due", "loop"])
    rows = []
    for x in sorted(set(w["x_m"])):
        arrival = vehicle_crossing(track, vehicle, x)
        true = vehicle_crossing(rec.twin_trajectories, vehicle, x)
        at = w[(w["x_m"] == x) & (w["t_s"] <= (arrival or -1.0))]
        if arrival is None or true is None or at.empty:
            continue
        rows.append((x, at["t_s"].iloc[-1], at["due"].iloc[-1], arrival, true, at["loop"].iloc[-1]))
    d = pd.DataFrame(rows, columns=["x_m", "predicted_at_s", "due", "arrival", "true", "loop"])
    d["due_err"] = d["due"] - d["true"]
    d["gap"] = d["arrival"] - d["true"]
    slow = track[track["mode"] == "slow-in"]
    accel = (slow["v_cmd_mps"] - slow["speed_mps"]) / rec.scenario.driver.step_s
    return d, slow[accel < rec.scenario.jad.a_si_min_mps2 - 1e-9]


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    d, held = study(Path(argv[0]), Path(argv[1]))
    pd.set_option("display.width", 160)
    if len(held):
        print(
            f"held up {len(held)} control steps at {held['pos_m'].min():.0f}-"
            f"{held['pos_m'].max():.0f} m, {held['t_s'].min():.1f}-{held['t_s'].max():.1f} s"
        )
    print(d.round(1).to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
