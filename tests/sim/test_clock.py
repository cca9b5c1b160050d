"""Scenario tests on short real SUMO runs: the harness, loops, reproducibility, faults."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import jadsumo.sim.clock
from jadsumo.cli.commands import main
from jadsumo.experiments.run import run_scenario
from jadsumo.rundir import MARKER
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.schema import Scenario
from jadsumo.sim.clock import simulate
from jadsumo.sim.network import LaneGeometry, build_network, loop_chainages
from jadsumo.sim.sumo import SumoError, SumoSession, sumo_command

pytestmark = pytest.mark.sumo

SHORT = ["duration_s=600", "demand.time_s=[0.0]", "demand.flow_veh_h=[1800.0]"]
# full-step mode at 0.1 s: SUMO steps at the truth step, so the trajectories can be sampled at
# every truth step and a patched full-step law (advance_platoon) drives every vehicle
FULL_STEP = ["driver.step_s=0.1", "sumo.step_s=0"]


def _sim(s: Scenario, d: Path, **kw: bool) -> pd.DataFrame:
    files = build_network(s, d)
    rec, stats, _ = simulate(s, files, sumo_command(s, files.net, files.routes, files.loops), **kw)
    assert stats.collisions == 0
    return rec.trajectory_table()


@pytest.mark.parametrize("dt", [0.1, 0.01])
def test_harness_with_idm_law_reproduces_sumos_idm(dt: float, tmp_path: Path) -> None:
    """With driver.model = "idm" and no gradient term the external harness imposes exactly
    SUMO's IDM law. SUMO is configured with stepping = Δt (one Euler iteration per step), so
    both integrate the same equations; what remains is floating-point round-off in SUMO's
    formulation, accumulating to a few µm over 600 s: tolerance 1e-5 m and 1e-7 m/s.
    A Poisson platoon at 1800 veh/h gives plenty of car-following interaction."""
    full_step = [f"driver.step_s={dt}", "sumo.step_s=0"]  # SUMO at the truth step
    s = load_scenario(
        "default", [*SHORT, *full_step, "driver.model='idm'", "driver.theta_mps2=0.0"]
    )
    ours = _sim(s, tmp_path / "a", progress=False)
    theirs = _sim(s, tmp_path / "b", progress=False, sumo_drives=True)
    m = ours.merge(theirs, on=["t_s", "vehicle"], suffixes=("_h", "_s"))
    assert len(m) == len(ours) == len(theirs) > 50_000
    assert (m.pos_m_h - m.pos_m_s).abs().max() < 1e-5
    assert (m.speed_mps_h - m.speed_mps_s).abs().max() < 1e-7
    # and the platoon did interact: plenty of vehicles below v_des
    assert (theirs.speed_mps < 26.0).mean() > 0.2


def test_gradient_makes_the_difference(tmp_path: Path) -> None:
    """The same platoon with the gradient term on: vehicles slow on the +3 % uphill, unlike in
    SUMO's slope-blind IDM."""
    s = load_scenario("default", [*SHORT, "driver.model='idm'"])
    ours = _sim(s, tmp_path / "a", progress=False)
    theirs = _sim(s, tmp_path / "b", progress=False, sumo_drives=True)
    up = lambda df: df[(df.pos_m > 9300) & (df.pos_m < 9900)].speed_mps.mean()  # noqa: E731
    assert up(theirs) - up(ours) > 1.0


def _crossing_times(traj: pd.DataFrame, x: float) -> pd.Series:
    """Per vehicle, the time its front reaches chainage x (linear between samples)."""
    t = traj.t_s.to_numpy()
    p = traj.pos_m.to_numpy()
    veh = traj.vehicle.to_numpy()
    hit = (veh[1:] == veh[:-1]) & (p[:-1] < x) & (p[1:] >= x)
    i = np.flatnonzero(hit)
    tc = t[i] + (x - p[i]) / (p[i + 1] - p[i]) * (t[i + 1] - t[i])
    return pd.Series(tc, index=veh[i])


def _loops_from_trajectories(run: Path, s: Scenario, x: float) -> tuple[np.ndarray, np.ndarray]:
    """Counts and time occupancy [%] per period at the loop at chainage x, from trajectories
    sampled every step: a vehicle is counted in the period its front crosses the loop and
    covers it from then until its front reaches the loop + L (in SUMO's lane coordinate, as
    the loop measures it). A vehicle already on the loop at the start of the run, or still on
    it at the end, does not occur here: the road starts empty and the loops are far from it."""
    traj = pd.read_parquet(run / "trajectories.parquet").sort_values(["vehicle", "t_s"])
    geom = LaneGeometry.from_net(run / "net" / "sag.net.xml")
    loops = (run / "net" / "loops.add.xml").read_text()
    lane_pos = {
        float(m[0]): float(m[1]) for m in re.findall(r'id="loop_(\d+)".*?pos="([\d.]+)"', loops)
    }
    x_lane = lane_pos[round(x / s.detectors.spacing_m) * s.detectors.spacing_m]
    x, x_out = geom.to_chainage(np.array([x_lane, x_lane + s.driver.length_m]))
    period = s.detectors.period_s
    edges = np.arange(0, s.duration_s + period, period)
    t_in = _crossing_times(traj, x)
    t_out = _crossing_times(traj, x_out).reindex(t_in.index)
    t_out = t_out.fillna(s.duration_s)  # still on the loop at the end of the run
    counts = np.histogram(t_in.to_numpy(), bins=edges)[0]
    lo = np.maximum(t_in.to_numpy()[:, None], edges[None, :-1])
    hi = np.minimum(t_out.to_numpy()[:, None], edges[None, 1:])
    occ_pct = np.clip(hi - lo, 0, None).sum(axis=0) / period * 100
    return counts, occ_pct


def _check_loops(run: Path, s: Scenario, loops_m: np.ndarray) -> pd.DataFrame:
    """Loop readings vs the trajectories (exact: same positions, same sub-step geometry up to
    the chainage ↔ lane-position map, linear between the shape points); returns the loops'
    rows of detectors.parquet."""
    det = pd.read_parquet(run / "detectors.parquet")
    period = s.detectors.period_s
    rows = []
    for x in loops_m:
        counts, occ_pct = _loops_from_trajectories(run, s, x)
        d = det[np.isclose(det.pos_m, x)].sort_values("t_s")
        assert len(d) == len(counts) == round(s.duration_s / period)
        n_loop = d.flow_raw_veh_h.to_numpy() * period / 3600
        np.testing.assert_array_equal(n_loop, counts)
        np.testing.assert_allclose(d.occupancy_raw_pct.to_numpy(), occ_pct, rtol=0, atol=1e-6)
        rows.append(d)
    return pd.concat(rows)


def test_loops_match_the_trajectories_and_sumo_in_free_flow(tmp_path: Path) -> None:
    """Free flow (1800 veh/h): the loops' counts and time occupancies equal what the
    trajectories (sampled every step) imply, exactly; and SUMO's own E1 readings agree to within
    one vehicle per period (SUMO books a vehicle when its back leaves the loop, so the one on
    the loop at a period edge can fall into the next period: one vehicle's count, and its
    occupancy time L/v, v >= 20 m/s in free flow)."""
    s = load_scenario("default", [*SHORT, *FULL_STEP, "output.trajectory_period_s=0.1"])
    run = tmp_path / "run"
    run_scenario(s, run, progress=False)
    d = _check_loops(run, s, loop_chainages(s)[[0, 1, 4, 10, 17, 18, 20]])
    assert d.flow_raw_veh_h.sum() * s.detectors.period_s / 3600 > 700
    n_ours = d.flow_raw_veh_h * s.detectors.period_s / 3600
    n_sumo = d.flow_sumo_veh_h * s.detectors.period_s / 3600
    assert (n_ours - n_sumo).abs().max() <= 1
    assert (n_ours != n_sumo).any()  # the edges do differ sometimes: the test can fail
    one_vehicle_pct = s.driver.length_m / 20.0 / s.detectors.period_s * 100
    assert (d.occupancy_raw_pct - d.occupancy_sumo_pct).abs().max() <= one_vehicle_pct
    both = d.speed_mps.notna() & d.speed_sumo_mps.notna()
    assert (d.speed_mps[both] - d.speed_sumo_mps[both]).abs().max() < 0.5


def test_loops_read_a_standing_queue(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The front vehicle stops at ~5.2 km from its arrival there until t = 330 s: a queue of
    standing vehicles grows back over the 5000-m and 4500-m loops and then travels upstream as
    a wave. The loops still equal the trajectories exactly; a loop under the standing queue
    reads ~90 % (flow and speed ~0), where SUMO's own E1 interval, which books a vehicle only
    when it leaves the loop, reads a few percent."""
    real = jadsumo.sim.clock.advance_platoon
    steps = [0]

    def stopping_front(pos, v, gc, *args):  # type: ignore[no-untyped-def]
        dt, v_new, changed = args[3], args[7], args[9]
        p0, v0 = float(pos[0]), float(v[0])
        n_changed, n_clip, n_neg = real(pos, v, gc, *args)
        steps[0] += 1
        if steps[0] * dt <= 330.0 and p0 > 5200.0:  # the front vehicle brakes at 3 m/s² to 0
            v_new[0] = max(0.0, v0 - 3.0 * dt)
            pos[0] = p0 + v_new[0] * dt
            changed[n_changed] = 0
            n_changed += 1
        return n_changed, n_clip, n_neg

    monkeypatch.setattr(jadsumo.sim.clock, "advance_platoon", stopping_front)
    s = load_scenario("default", [*SHORT, *FULL_STEP, "output.trajectory_period_s=0.1"])
    run = tmp_path / "run"
    m = run_scenario(s, run, progress=False)
    assert m["collisions"] == 0 and m["max_sync_error_m"] == 0.0
    d = _check_loops(run, s, loop_chainages(s)[[8, 9, 10, 11]])
    at = d.set_index(["pos_m", "t_s"])
    for pos, t in ((5000.0, 360.0), (4500.0, 480.0), (4500.0, 540.0)):
        under = at.loc[(pos, t)]
        assert under.occupancy_raw_pct > 85.0 and under.flow_raw_veh_h <= 240.0
        assert under.speed_mps < 0.5
    # SUMO's own interval misses the standing vehicles: 3.1 % instead of 90 % at 5000 m
    assert (
        at.loc[(5000.0, 360.0)].occupancy_sumo_pct < 0.1 * at.loc[(5000.0, 360.0)].occupancy_raw_pct
    )
    # the queue moves on upstream: at 5000 m the traffic is free again at the end
    assert at.loc[(5000.0, 600.0)].speed_mps > 20.0 and at.loc[(4000.0, 600.0)].speed_mps < 5.0


def test_same_scenario_and_seed_give_identical_files(tmp_path: Path) -> None:
    s = load_scenario("default", ["duration_s=900"])
    a, b = tmp_path / "a", tmp_path / "b"
    ma = run_scenario(s, a, progress=False)
    mb = run_scenario(s, b, progress=False)
    for name in ("trajectories.parquet", "detectors.parquet", "travel_times.parquet"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert (a / "scenario.toml").read_text() == (b / "scenario.toml").read_text()
    volatile = {"wall_s", "timings_s"}
    assert {k: v for k, v in ma.items() if k not in volatile} == {
        k: v for k, v in mb.items() if k not in volatile
    }
    assert ma["collisions"] == 0 and ma["safety_clips"] == 0
    assert ma["max_sync_error_m"] == 0.0 and ma["max_sync_error_mps"] == 0.0
    # a different seed gives different traffic
    mc = run_scenario(s.replace({"seed": 2}), tmp_path / "c", progress=False)
    assert mc["att_s"] != ma["att_s"]
    # the resolved scenario re-creates the run
    assert load_scenario(a / "scenario.toml") == s
    assert json.loads((a / "metrics.json").read_text())["n_vehicles"] == ma["n_vehicles"]


def test_collision_counter_can_fail(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A law that ignores the leader (everyone at v_des) while the front vehicle brakes to a stop
    collides, and the run counts it (the counters are not checks that cannot fail)."""
    real = jadsumo.sim.clock.advance_platoon
    calls = [0]

    def blind(pos, v, gc, *args):  # type: ignore[no-untyped-def]
        dt, v_new, changed = args[3], args[7], args[9]
        p_old = pos.copy()
        _, n_clip, n_neg = real(pos, v, gc, *args)
        calls[0] += 1
        v_new[:] = 27.0
        if calls[0] * dt > 100.0:  # the front vehicle (then near 2.7 km) stops
            v_new[0] = max(0.0, v[0] - 3.0 * dt)
        pos[:] = p_old + v_new * dt
        changed[: len(pos)] = np.arange(len(pos))
        return len(pos), n_clip, n_neg

    monkeypatch.setattr(jadsumo.sim.clock, "advance_platoon", blind)
    s = load_scenario(
        "default",
        ["duration_s=600", "demand.time_s=[0.0]", "demand.flow_veh_h=[2400.0]", *FULL_STEP],
    )
    m = run_scenario(s, tmp_path / "r", progress=False)
    assert m["collisions"] > 0 and m["sumo_collisions"] > 0


def test_sumo_failing_mid_run_leaves_no_run_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    real_step = SumoSession.step

    def failing(self: SumoSession) -> None:
        if self.time() >= 100.0:
            import libsumo

            libsumo.close()  # SUMO goes away under the running co-simulation
        real_step(self)

    monkeypatch.setattr(SumoSession, "step", failing)
    out = tmp_path / "runs" / "x"
    with pytest.raises(SumoError, match=r"SUMO failed while stepping at t = 100\.00 s"):
        run_scenario(load_scenario("default", ["duration_s=300"]), out, progress=False)
    assert not out.exists()
    assert list((tmp_path / "runs").iterdir()) == []
    # through the command line: exit 1 with one clear line, nothing written
    assert main(["run", "--set", "duration_s=300", "--out", str(out), "--no-progress"]) == 1
    assert "failed" in capsys.readouterr().err
    assert not out.exists()


def test_session_reports_sumo_errors_as_sumo_error(tmp_path: Path) -> None:
    with pytest.raises(SumoError, match="starting"):
        with SumoSession(["sumo", "--net-file", str(tmp_path / "missing.net.xml")]):
            pass
    assert not SumoSession._active


def test_cli_run_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r"
    assert main(["run", "--set", "duration_s=600", "--out", str(out), "--no-progress"]) == 0
    assert {p.name for p in out.iterdir()} >= {
        "scenario.toml",
        "trajectories.parquet",
        "detectors.parquet",
        "metrics.json",
        "net",
    }
    assert main(["plot", str(out)]) == 0
    assert (out / "time_space.png").stat().st_size > 10_000
    assert (out / "loop_speeds.png").stat().st_size > 5_000
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [MARKER]


def test_bench_json_reports_side_by_side_ratios(capsys: pytest.CaptureFixture[str]) -> None:
    argv = [
        "bench",
        "--json",
        "--duration",
        "120",
        "--repeat",
        "2",
        "--steps",
        "0.1",
        "--sweep",
        "0",
    ]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    r = report["results"][0]
    assert report["ratio_median"] == r["ratio"]["median"] > 0
    assert r["ratio"]["min"] <= r["ratio"]["median"] <= r["ratio"]["max"]
    assert r["vehicle_steps"]["jadsumo"] > 1000
    assert set(r["wall_s"]) == {"plain", "jadsumo", "idm"}
    assert report["estimator"]["period_ms"] > 0
