"""Sub-stepping (issue 12): the truth at Δt_vt = 0.01 s with SUMO at 0.1 s against the full-step
mode (SUMO at 0.01 s too), on real SUMO runs with the same insertion times."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.schema import Scenario
from jadsumo.sim import clock as clock_module
from jadsumo.sim.clock import CoSimulation
from jadsumo.sim.network import build_network
from jadsumo.sim.substep import chunk_end
from jadsumo.sim.sumo import SumoSession, sumo_command

pytestmark = pytest.mark.sumo

# uniform arrivals at 1 800 veh/h: one every 2 s at 1, 3, 5, ... s, all on the 0.1-s SUMO grid, and
# never held at the entrance; 460 s take the first vehicles through the sag (8 600-8 900 m, where
# the +3 % grade slows them) to the exit
TRAFFIC = [
    "duration_s=460",
    "demand.time_s=[0.0]",
    "demand.flow_veh_h=[1800.0]",
    "demand.arrivals='uniform'",
    "driver.step_s=0.01",
]


def _run(
    s: Scenario, d: Path, shift_s: float = 0.0, every_step: bool = False
) -> tuple[dict[float, pd.DataFrame], pd.DataFrame, CoSimulation]:
    """The platoon (position, speed, fuel per vehicle) at every 0.1-s instant, the loop table;
    ``shift_s`` delays every departure in the routes; ``every_step``: every SUMO step, with the
    compensated gradients, accelerations and SUMO's positions too."""
    files = build_network(s, d)
    if shift_s:
        text = files.routes.read_text("utf-8")
        shift = lambda m: f'depart="{float(m[1]) + shift_s:.2f}"'  # noqa: E731
        files.routes.write_text(re.sub(r'depart="([0-9.]+)"', shift, text), "utf-8")
    per_01 = round(0.1 / s.sumo_step_s)
    states: dict[float, pd.DataFrame] = {}
    with SumoSession(sumo_command(s, files.net, files.routes, files.loops)) as sim:
        run = CoSimulation(
            s, files, sim, record=True, sumo_drives=False, estimation=None, jad=None, hooks=None
        )
        for k in range(round(s.duration_s / s.sumo_step_s)):
            run.step(k)
            if (k + 1) % per_01 == 0 and run.plat.ids:
                p = run.plat
                frame = {"pos": p.pos.copy(), "v": p.v.copy(), "fuel": p.fuel.copy()}
                if every_step:
                    frame.update(gc=p.gc.copy(), accel=p.accel.copy(), sumo=p.sumo_pos.copy())
                states[round((k + 1) * s.sumo_step_s, 6)] = pd.DataFrame(frame, index=p.ids)
    return states, run.rec.detector_table(), run


def test_substepped_truth_equals_the_full_step_truth(tmp_path: Path) -> None:
    """Same truth step, same insertion times: SUMO at 0.1 s with 10 truth sub-steps in between
    gives, at every 0.1-s instant, the positions, speeds and fuel of SUMO at 0.01 s to 1e-9,
    and the same loop readings; SUMO's state stays the truth's in both (sync check), with 10×
    fewer SUMO steps. SUMO inserts a vehicle due at T in its step from T, so it stands at its
    departure position at T + Δt_SUMO: the full-step run's departures are delayed by
    0.1 - 0.01 s so that every vehicle enters the truth at the same instant in both."""
    full = load_scenario("default", [*TRAFFIC, "sumo.step_s=0"])
    sub = load_scenario("default", [*TRAFFIC, "sumo.step_s=0.1"])
    assert full.sumo_step_s == 0.01 and sub.sumo_step_s == 0.1
    st_f, det_f, run_f = _run(full, tmp_path / "full", shift_s=0.09)
    st_s, det_s, run_s = _run(sub, tmp_path / "sub")
    assert st_f.keys() == st_s.keys() and len(st_f) == 4590  # from the first insertion, 1.1 s
    dep_f, dep_s = (pd.Series(r.rec.depart_s) for r in (run_f, run_s))
    assert (dep_f - dep_s).abs().max() < 1e-9 and dep_f.size == dep_s.size > 200
    worst = {"pos": 0.0, "v": 0.0, "fuel": 0.0}
    for t, a in st_f.items():
        b = st_s[t]
        # the same vehicles on the road, but for the front one SUMO removes at the exit at its
        # own step (0.01 s or 0.1 s): kept one step longer, it is beyond the exit, no one's leader
        only = a.index.symmetric_difference(b.index)
        assert len(only) <= 1 and set(only) <= {a.index[0], b.index[0]}, t
        a, b = a.drop(only, errors="ignore"), b.drop(only, errors="ignore")
        assert list(a.index) == list(b.index), t
        for col in worst:
            worst[col] = max(worst[col], float((a[col] - b[col]).abs().max()))
    assert worst["pos"] < 1e-9 and worst["v"] < 1e-9 and worst["fuel"] < 1e-9, worst
    last = st_s[max(st_s)]
    # the traffic did something: vehicles slowed on the uphill and burnt fuel, some left
    assert last.v.min() < 26.0 and last.fuel.max() > 100.0 and len(run_s.rec.arrive_s) > 0
    # the loop readings the estimator gets (the truth's, every truth step in both)
    cols = ["flow_raw_veh_h", "occupancy_raw_pct", "speed_mps"]
    assert len(det_f) == len(det_s) > 0 and det_f.flow_raw_veh_h.sum() > 0
    np.testing.assert_allclose(det_s[cols].to_numpy(), det_f[cols].to_numpy(), rtol=0, atol=1e-9)
    for run in (run_f, run_s):  # SUMO equals the truth at every check, to round-off
        assert run.stats.max_sync_error_m < 1e-9 and run.stats.max_sync_error_mps < 1e-9
        assert run.stats.collisions == 0
    # the same truth steps, but for up to 9 more of each vehicle that left (beyond the exit)
    extra = run_s.stats.vehicle_steps - run_f.stats.vehicle_steps
    assert 0 <= extra <= 9 * len(run_s.rec.arrive_s)
    assert run_s.stats.speed_commands < run_f.stats.speed_commands


def test_substepped_insertions_wait_for_a_sumo_step(tmp_path: Path) -> None:
    """Poisson arrivals (times on no grid): sub-stepped, every vehicle enters the truth at the end
    of a SUMO step, on the 0.1-s grid, in the same order and later than with SUMO at the truth
    step. A free entrance adds up to one SUMO step; one held by the vehicle ahead is re-tried
    only every SUMO step, so the delay grows along a queue held there (0.63 s here)."""
    base = [*TRAFFIC[:3], "driver.step_s=0.01", "duration_s=120"]
    _, _, full = _run(load_scenario("default", [*base, "sumo.step_s=0"]), tmp_path / "f")
    _, _, sub = _run(load_scenario("default", [*base, "sumo.step_s=0.1"]), tmp_path / "s")
    dep_f, dep_s = (pd.Series(r.rec.depart_s).sort_index() for r in (full, sub))
    assert list(dep_f.index) == list(dep_s.index) and dep_f.size > 40
    added = (dep_s - dep_f).to_numpy()
    assert np.allclose(dep_s / 0.1, np.round(dep_s / 0.1))  # all on the SUMO grid
    assert added.min() > 0.0 and added.max() < 1.0
    assert np.mean(added <= 0.11 + 1e-9) > 0.1  # some entered at the next SUMO step


def _per_step_sub_steps(run: CoSimulation, k: int, t0: float) -> float:
    """The sub-stepped SUMO step before the fused kernel (one Python iteration, one kernel call
    and one loop call per truth step): the reference of :func:`jadsumo.sim.substep.sub_steps`."""
    plat = run.plat
    for m in range(run.sub):
        kt = k * run.sub + m
        run.driver_changes(kt)
        plat.v = run.advance(kt)[0]
        run.meter.step(plat.pos, plat.v, run.dt)
    n = len(plat.ids)
    v_sumo = np.maximum((plat.pos - plat.sumo_pos) / run.dt_sumo, 0.0)
    send = v_sumo != plat.v_sumo
    if plat.n_fresh:
        run.sim.take_control(plat.ids[n - plat.n_fresh :])
        send[n - plat.n_fresh :] = True
        plat.n_fresh = 0
    idx = np.flatnonzero(send)
    run.sim.set_speeds(plat.ids, idx, v_sumo)
    run.stats.speed_commands += idx.size
    plat.sumo_pos = plat.sumo_pos + v_sumo * run.dt_sumo
    plat.v_sumo = v_sumo
    return t0


def test_fused_substeps_equal_the_per_step_loop(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The compiled sub-steps against the per-step Python loop they replace, on a real SUMO run
    with a driver change in the middle of a SUMO step (the call is split there): positions,
    speeds, compensated gradients, accelerations, fuel and SUMO's positions after every SUMO
    step, the loop table and the counters, all exactly equal."""
    s = load_scenario(
        "default",
        [*TRAFFIC[:4], "duration_s=240", "driver.step_s=0.01", "sumo.step_s=0.1",
         "driver.change_at_s=[120.03]", "driver.T_after_s=[1.6]",
         "driver.v_des_after_mps=[22.0]"],
    )  # fmt: skip
    monkeypatch.setattr(clock_module, "sub_steps", _per_step_sub_steps)
    ref, det_ref, run_ref = _run(s, tmp_path / "ref", every_step=True)
    monkeypatch.undo()
    got, det_got, run_got = _run(s, tmp_path / "fused", every_step=True)
    assert ref.keys() == got.keys() and len(ref) > 2000
    for t, a in ref.items():
        b = got[t]
        assert list(a.index) == list(b.index), t
        assert (a.to_numpy().view(np.uint64) == b.to_numpy().view(np.uint64)).all(), t
    assert det_ref.equals(det_got) and det_ref.flow_raw_veh_h.sum() > 0
    assert run_ref.stats == run_got.stats and run_got.stats.vehicle_steps > 1e6
    assert run_ref.rec.depart_s == run_got.rec.depart_s
    # the change took effect mid-step: cruising vehicles slowed to the new desired speed
    assert got[max(got)].v.median() < 22.0 + 1e-9 < ref[120.0].v.median()


def test_a_sumo_step_is_split_at_driver_changes_and_control_steps() -> None:
    """The compiled calls of one SUMO step (truth steps 120-129) end where a driver change takes
    effect (step 125) or the controller decides, here every 4 truth steps (a control step
    shorter than SUMO's, which the scenario rules do not allow yet, is split the same way); no
    split without a controlled AbV on the road."""

    def chunks(**kw: object) -> list[tuple[int, int]]:
        run = SimpleNamespace(changes=[(125, None)], jad=object(), abv_on_road=True, **kw)
        out, kt = [], 120
        while kt < 130:
            m = chunk_end(run, kt, 130)  # type: ignore[arg-type]
            out.append((kt, m))
            kt = m
            run.changes = [c for c in run.changes if c[0] > kt]
        return out

    assert chunks(every_ctrl=4) == [(120, 124), (124, 125), (125, 128), (128, 130)]
    assert chunks(every_ctrl=10) == [(120, 125), (125, 130)]
    assert chunks(every_ctrl=20) == [(120, 125), (125, 130)]
    run = SimpleNamespace(changes=[], jad=None, abv_on_road=True, every_ctrl=4)
    assert chunk_end(run, 120, 130) == 130  # type: ignore[arg-type]
