"""Does a co-simulation restored mid-run continue bit for bit like the run that never stopped?

``uv run python tools/state_restore.py OUT [PRESET] [--at T] [--until T] [--set K=V ...]``
runs PRESET (default ``paper-nojad``, seed 101, 2 400 s) twice into the new folder OUT:

1. **full**: from 0 to ``--until``; at ``--at`` (a loop period's end, default 1 200 s) it saves
   SUMO's state (``simulation.saveState`` with ``--save-state.precision 17`` and the random
   number generators) and the Python side of the run (the platoon mirror, the loops' meter and
   measurement model, the counters, the driver schedule, the AbV's state), pickled;
2. **restored**: a new SUMO on the same files loads that state, the Python side is unpickled,
   the vehicles are put under external control again with the speeds last sent (SUMO's state
   holds neither the speed mode nor an imposed speed), and it runs from ``--at`` to the end.

It prints whether the trajectories after ``--at`` are the same table and the largest
difference in every vehicle's arrival and fuel, and the wall time of both. Measured on
``paper-nojad`` at 0.01 s (seed 101): restored at 1 200 s of 2 400 s, the same trajectories
(224 502 rows, ``DataFrame.equals``), arrivals and fuel equal to 0.0; restored at 2 100 s of
3 000 s, inside the breakdown (``--at 2100 --until 3000``), the same (211 752 rows). Without
re-imposing the speed mode, the clock's synchronisation check stops the restored run at the
next loop period (a vehicle 274 m off). This is the ground a JAD run's start from its twin's
state stands on: a JAD run is its twin until its trigger fires.
"""

from __future__ import annotations

import argparse
import pickle
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from jadsumo.scenario.loading import load_scenario
from jadsumo.sim.clock import CoSimulation
from jadsumo.sim.network import build_network
from jadsumo.sim.sumo import SumoSession, sumo_command
from jadsumo.sim.sumo_files import SUMO_DIR, SumoOutputs

#: the Python side of a run between two steps, besides the recorder (whose rows up to the
#: restore are the full run's own) and the SUMO session
STATE = ("plat", "meter", "measurement", "stats", "kdriver", "changes", "abv_on_road",
         "abv_id", "abv_a", "x_abv", "mode")  # fmt: skip


def run(out: Path, preset: str, overrides: list[str], k_at: int, restore: bool) -> pd.DataFrame:
    """One run of the probe into ``out/{full,restored}``; returns its trajectories after the
    restore point (and writes its travel times beside them)."""
    s = load_scenario(preset, overrides)
    name = "restored" if restore else "full"
    folder = out / name
    folder.mkdir(parents=True)
    outputs = SumoOutputs(folder / SUMO_DIR, s.output.fcd_period_s)
    outputs.folder.mkdir()
    files = build_network(s, folder / "net", outputs.loop_file(folder / "net"))
    extra = [*outputs.options(), "--save-state.precision", "17", "--save-state.rng"]
    command = sumo_command(s, files.net, files.routes, files.loops, extra=extra)
    state_xml, state_pkl = out / "state.xml", out / "state.pkl"
    t0 = time.perf_counter()
    with SumoSession(command) as sim:
        co = CoSimulation(s, files, sim, record=True, sumo_drives=False, estimation=None,
                          jad=None, hooks=None)  # fmt: skip
        start = 0
        if restore:
            sim.api.simulation.loadState(str(state_xml))
            for key, value in pickle.loads(state_pkl.read_bytes()).items():
                setattr(co, key, value)
            sim.take_control(co.plat.ids)  # not in SUMO's state
            sim.set_speeds(co.plat.ids, np.arange(len(co.plat.ids)), co.plat.v_sumo)
            start = k_at
        for k in range(start, round(s.duration_s / s.sumo_step_s)):
            co.step(k)
            if not restore and k + 1 == k_at:
                sim.api.simulation.saveState(str(state_xml))
                state_pkl.write_bytes(pickle.dumps({a: getattr(co, a) for a in STATE}))
    print(f"{name}: wall {time.perf_counter() - t0:.1f} s")
    traj = co.rec.trajectory_table()
    co.rec.travel_times().to_parquet(folder / "travel_times.parquet")
    return traj[traj["t_s"] > k_at * s.sumo_step_s + 1e-9].reset_index(drop=True)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("preset", nargs="?", default="paper-nojad")
    ap.add_argument("--at", type=float, default=1200.0)
    ap.add_argument("--until", type=float, default=2400.0)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args(argv)
    if args.out.exists():
        print(f"{args.out}: exists; name a new folder", file=sys.stderr)
        return 2
    overrides = ["seed=101", f"duration_s={args.until}", *args.overrides]
    k_at = round(args.at / load_scenario(args.preset, overrides).sumo_step_s)
    full = run(args.out, args.preset, overrides, k_at, restore=False)
    restored = run(args.out, args.preset, overrides, k_at, restore=True)
    print(f"trajectories after {args.at:g} s: {len(full)} and {len(restored)} rows, "
          f"the same table: {full.equals(restored)}")  # fmt: skip
    a, b = (pd.read_parquet(args.out / n / "travel_times.parquet") for n in ("full", "restored"))
    j = a.merge(b, on="vehicle", suffixes=("_full", "_restored"))
    for col in ("arrive_s", "fuel_ml"):
        print(f"{col}: largest difference {(j[col + '_full'] - j[col + '_restored']).abs().max()}")
    return 0 if full.equals(restored) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
