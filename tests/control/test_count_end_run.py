"""The count end time (jad.end_time = "count") on a short real SUMO run (ci-breakdown truth,
the trigger dispatch): the AbV's rank is the vehicles that entered before it, the offline
replay is the controller's own prediction, and the last end time is within the issue's 5 s of
the twin AbV's true one (the shadow's, on the same estimate, is not: it is 11.5 s early);
with the loops' waypoints (jad.waypoints = "loops") the AbV passes no loop before its waypoint."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jadsumo.analysis.outcome import vehicle_crossing
from jadsumo.analysis.plan_sources import RunRecords, re_estimated, replay_predictions
from jadsumo.analysis.waypoints import waypoint_arrivals
from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario

pytestmark = pytest.mark.sumo

COUNT = ["jad.abv=true", "jad.enabled=true", "jad.dispatch='trigger'", "jad.end_time='count'"]


@pytest.fixture(scope="module")
def count_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("count") / "run"
    run_scenario(load_scenario("ci-breakdown", COUNT), out, progress=False)
    return out


def test_the_abvs_rank_is_the_vehicles_that_entered_before_it(count_run: Path) -> None:
    m = json.loads((count_run / "metrics.json").read_text())
    travel = pd.read_parquet(count_run / "travel_times.parquet").set_index("vehicle")
    before = int((travel.depart_s < travel.loc[m["abv_vehicle"], "depart_s"]).sum())
    (rank,) = m["abv_ranks_veh"]
    assert before > 100 and abs(rank - before) <= 1  # the entrance loop at 10 m: one may be short


def test_the_replay_is_the_controllers_own_count_prediction(count_run: Path) -> None:
    rec = RunRecords.load(count_run, count_run / "twin")
    got = replay_predictions(rec)
    want = rec.predictions.sort_values("t_s")
    assert len(want) >= 3
    np.testing.assert_allclose(got["t_ep_s"], want["t_ep_s"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got["shadow_pos_m"], want["shadow_pos_m"], rtol=0, atol=1e-9)


def test_the_last_count_end_time_is_the_twins_within_5_s(count_run: Path) -> None:
    rec = RunRecords.load(count_run, count_run / "twin")
    m = json.loads((count_run / "metrics.json").read_text())
    true = vehicle_crossing(rec.twin_trajectories, m["abv_vehicle"], rec.scenario.jad.p_ep_m)
    assert true is not None and m["abv_min_speed_nj_mps"] < 15.0  # there was a jam to absorb
    counted = float(replay_predictions(rec)["t_ep_s"].iloc[-1])
    assert abs(counted - true) <= 5.0
    # the shadow's end time from the same estimate (what-if) misses by more
    shadow = re_estimated(rec, {"jad.end_time": "shadow"})
    missed = float(replay_predictions(shadow)["t_ep_s"].iloc[-1]) - true
    assert abs(missed) > abs(counted - true) + 5.0


@pytest.fixture(scope="module")
def loops_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("loops") / "run"
    run_scenario(load_scenario("ci-breakdown", [*COUNT, "jad.waypoints='loops'"]), out,
                 progress=False)  # fmt: skip
    return out


def test_with_the_loops_waypoints_the_abv_passes_no_loop_early(loops_run: Path) -> None:
    """Every loop the AbV reached, it reached no earlier than the waypoint of the last
    prediction before (within the 0.5 s that the bounded slow-in acceleration may take to
    settle on a new speed), and on at least one loop that waypoint, not (p_ep, t_ep), was
    what held it back (it arrived on its due time)."""
    rec = RunRecords.load(loops_run, loops_run / "twin")
    arrivals = waypoint_arrivals(rec)
    assert len(arrivals) >= 10 and arrivals["x_m"].max() == 9000.0  # the count loop too
    assert (arrivals["early_s"] <= 0.5).all(), arrivals.to_string()
    assert (arrivals["early_s"].abs() < 0.5).any()  # a waypoint bound the speed
    m = json.loads((loops_run / "metrics.json").read_text())
    assert m["outcome"] == "proper" and m["abv_held_up_s"] == 0.0


@pytest.fixture(scope="module")
def noisy_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Loops with the noise the EKF assumes, the count end time told of it."""
    out = tmp_path_factory.mktemp("noisy") / "run"
    noise = ["detectors.flow_noise_sd_veh_h=150.0", "detectors.occupancy_noise_sd_pct=1.0",
             "jad.count_sd_veh=2.5"]  # fmt: skip
    run_scenario(load_scenario("ci-breakdown", [*COUNT, *noise]), out, progress=False)
    return out


def test_the_replay_is_the_controllers_own_prediction_with_the_counts_combined(
    noisy_run: Path,
) -> None:
    """With ``jad.count_sd_veh`` the controller combines the counts with the estimate from the
    AbV's own position on; the replay from the recorded estimate and AbV track is exact, and
    it differs from the counts alone (the what-if with ``count_sd_veh = 0``)."""
    rec = RunRecords.load(noisy_run, noisy_run / "twin")
    got = replay_predictions(rec)
    want = rec.predictions.sort_values("t_s")
    assert len(want) >= 3
    np.testing.assert_allclose(got["t_ep_s"], want["t_ep_s"], rtol=0, atol=1e-9)
    alone = replay_predictions(re_estimated(rec, {"jad.count_sd_veh": 0.0}))
    assert np.nanmax(np.abs(alone["t_ep_s"].to_numpy() - want["t_ep_s"].to_numpy())) > 0.1
    m = json.loads((noisy_run / "metrics.json").read_text())
    assert not any("random walk" in w for w in m.get("jad_warnings", []))
