"""The trigger dispatch on a short real SUMO run (ci-breakdown truth): the estimate chooses the
AbV among the vehicles of the stream; its twin is the same traffic with that vehicle
uncontrolled."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jadsumo.analysis.outcome import SUCCESS
from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario

pytestmark = pytest.mark.sumo

TRIGGER = ["jad.abv=true", "jad.enabled=true", "jad.dispatch='trigger'"]


@pytest.fixture(scope="module")
def trigger_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("trigger") / "run"
    run_scenario(load_scenario("ci-breakdown", TRIGGER), out, progress=False)
    return out


def test_the_abv_is_the_first_vehicle_to_enter_after_the_trigger(trigger_run: Path) -> None:
    m = json.loads((trigger_run / "metrics.json").read_text())
    s = load_scenario(trigger_run / "scenario.toml")
    assert m["abv_dispatch"] == "trigger"
    t_fire, vid = m["abv_dispatch_s"], m["abv_vehicle"]
    assert t_fire % s.detectors.period_s == 0.0  # fired after an analysis
    assert m["abv_dispatch_delay_s"] >= s.jad.trigger_delay_s
    travel = pd.read_parquet(trigger_run / "travel_times.parquet").set_index("vehicle")
    assert vid.startswith("v") and vid in travel.index  # a vehicle of the stream: no extra one
    later = travel[travel.depart_s > t_fire].sort_values("depart_s", kind="stable")
    assert later.index[0] == vid
    assert m["n_not_inserted"] == 0 and m["collisions"] == 0


def test_the_twin_is_the_same_traffic_with_that_vehicle_uncontrolled(trigger_run: Path) -> None:
    m = json.loads((trigger_run / "metrics.json").read_text())
    tj = pd.read_parquet(trigger_run / "trajectories.parquet")
    tn = pd.read_parquet(trigger_run / "twin" / "trajectories.parquet")
    assert set(tj.loc[tj.is_abv, "vehicle"]) == {m["abv_vehicle"]}
    assert not tn.is_abv.any() and "abv" not in set(tn.vehicle)
    # until the AbV is on the road the two runs are one truth, to the bit
    depart = pd.read_parquet(trigger_run / "travel_times.parquet").set_index("vehicle")
    t0 = float(depart.loc[m["abv_vehicle"], "depart_s"])
    cols = ["t_s", "vehicle", "pos_m", "speed_mps"]
    a = tj[tj.t_s <= t0][cols].reset_index(drop=True)
    b = tn[tn.t_s <= t0][cols].reset_index(drop=True)
    assert len(a) > 1000 and a.equals(b)
    # the twin's same vehicle gives the true end time; the outcome is scored on it
    v = tn[tn.vehicle == m["abv_vehicle"]].sort_values("t_s")
    p_ep = load_scenario(trigger_run / "scenario.toml").jad.p_ep_m
    i = int(np.flatnonzero(v.pos_m.to_numpy() >= p_ep)[0])
    t, p = v.t_s.to_numpy(), v.pos_m.to_numpy()
    want = t[i - 1] + (p_ep - p[i - 1]) / (p[i] - p[i - 1]) * (t[i] - t[i - 1])
    assert m["t_ep_true_s"] == pytest.approx(want, abs=1e-9)
    assert m["abv_travel_time_nj_s"] == pytest.approx(
        float(pd.read_parquet(trigger_run / "twin" / "travel_times.parquet")
              .set_index("vehicle").loc[m["abv_vehicle"], "travel_time_s"])
    )  # fmt: skip
    # the ci-breakdown jam is there when the trigger fires: the AbV has one to absorb
    assert m["abv_min_speed_nj_mps"] < 15.0
    assert m["outcome"] in (*SUCCESS, "under", "over")
    abv = pd.read_parquet(trigger_run / "abv.parquet")
    assert abv.t_s.min() >= t0 and (abv["mode"] == "slow-in").any()
