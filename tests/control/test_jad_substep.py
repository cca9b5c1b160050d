"""Closed-loop JAD with the truth sub-stepped (issue 12): Δt_vt = 0.01 s inside SUMO's 0.1-s step,
the control step Δt_c = 0.1 s, on a short real SUMO run (the ci-breakdown truth at its default
step, written out here; tests/control/test_jad_run.py runs it full-step with its twin). The physics: SUMO stays on the truth, no
collision, the controller decides every Δt_c and its command holds over the control step's ten
truth steps, the slow-in law's speed floor and acceleration bounds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.schema import Scenario

pytestmark = pytest.mark.sumo

JAD = ["jad.abv=true", "jad.enabled=true", "jad.abv_depart_s=900.0", "jad.twin=false"]
SUB = ["driver.step_s=0.01", "sumo.step_s=0.1"]


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Scenario]:
    out = tmp_path_factory.mktemp("jad-sub") / "run"
    s = load_scenario("ci-breakdown", [*JAD, *SUB])
    assert (s.driver.step_s, s.sumo_step_s, s.jad.control_step_s) == (0.01, 0.1, 0.1)
    run_scenario(s, out, progress=False)
    return out, s


def test_sub_stepped_jad_run_stays_on_the_truth_without_collisions(
    run: tuple[Path, Scenario],
) -> None:
    out, _ = run
    m = json.loads((out / "metrics.json").read_text())
    assert m["max_sync_error_m"] < 1e-9 and m["max_sync_error_mps"] < 1e-9  # round-off
    assert m["collisions"] == 0 and m["sumo_collisions"] == 0 and m["safety_clips"] == 0
    assert m["n_vehicles"] > 500 and m["abv_travel_time_s"] > 0


def test_sub_stepped_jad_controls_every_control_step_and_holds_the_command(
    run: tuple[Path, Scenario],
) -> None:
    """One decision every Δt_c = 0.1 s (on the 0.1-s grid) from the AbV's entry to its exit; at
    every whole second in slow-in, the AbV's acceleration over the last truth step (the
    trajectories) is the one commanded at the control step that began 0.1 s (ten truth
    steps) earlier: the command held through the sub-steps."""
    out, s = run
    abv = pd.read_parquet(out / "abv.parquet")
    dt_c = s.jad.control_step_s
    assert np.allclose(np.diff(abv.t_s), dt_c, rtol=0, atol=1e-9)
    assert np.allclose(abv.t_s / dt_c, np.round(abv.t_s / dt_c), rtol=0, atol=1e-6)
    modes = set(abv["mode"])
    assert {"free", "slow-in", "fast-out"} <= modes
    traj = pd.read_parquet(out / "trajectories.parquet")
    on_road = traj[traj.is_abv]
    assert len(abv) == pytest.approx((on_road.t_s.max() - abv.t_s.min()) / dt_c, abs=11)
    cmd = abv.assign(a_cmd=(abv.v_cmd_mps - abv.speed_mps) / s.driver.step_s)
    cmd["t_next"] = np.round(cmd.t_s + dt_c, 6)
    held = cmd[cmd["mode"] == "slow-in"].merge(
        on_road.assign(t_next=np.round(on_road.t_s, 6)), on="t_next"
    )
    assert len(held) > 100
    np.testing.assert_allclose(held.accel_mps2, held.a_cmd, rtol=0, atol=1e-9)


def test_sub_stepped_jad_obeys_the_slow_in_law(run: tuple[Path, Scenario]) -> None:
    """In slow-in the AbV's speed stays at or above v_si_min and its commanded acceleration
    within [a_si_min, a_si_max], but where its own IDM+ brakes harder (held up by the queue;
    the law takes the min of the two)."""
    out, s = run
    j = s.jad
    abv = pd.read_parquet(out / "abv.parquet")
    slow = abv[abv["mode"] == "slow-in"]
    assert len(slow) > 1000
    assert slow.speed_mps.min() >= j.v_si_min_mps - 1e-9
    assert slow.v_cmd_mps.min() >= j.v_si_min_mps - 1e-9
    a_cmd = (slow.v_cmd_mps - slow.speed_mps) / s.driver.step_s
    assert a_cmd.max() <= j.a_si_max_mps2 + 1e-9
    held_up = a_cmd < j.a_si_min_mps2 - 1e-9
    assert held_up.mean() < 0.05  # a few control steps at the queue's tail
    assert a_cmd[~held_up].min() >= j.a_si_min_mps2 - 1e-9
    # the AbV slowed down for the jam: the law drove it well below the desired speed (to
    # 15.0 m/s on this truth)
    assert slow.speed_mps.min() < 0.75 * s.driver.v_des_mps
