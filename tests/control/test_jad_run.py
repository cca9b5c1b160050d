"""Closed-loop JAD on a short real SUMO run (ci-breakdown truth), paired with its no-JAD twin, in
full-step mode at 0.1 s (SUMO, the truth and the controller on one step, so the AbV's speed is
the one commanded a step before); the default sub-stepped truth (0.01 s in SUMO's 0.1 s) is
tests/control/test_jad_substep.py."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jadsumo.scenario.loading import load_scenario

pytestmark = pytest.mark.sumo

# the run itself is tests/conftest.py's session fixture ``jad_run`` (its plan error is
# tests/analysis/test_plan_sources.py)


def test_jad_run_writes_the_contract_and_its_twin(jad_run: Path) -> None:
    for name in ("predictions.parquet", "abv.parquet", "twin/metrics.json"):
        assert (jad_run / name).is_file(), name
    assert not (jad_run / "twin" / "abv.parquet").exists()  # the twin has no controller
    m = json.loads((jad_run / "metrics.json").read_text())
    for key in ("t_ep_true_s", "t_ep_final_s", "arrival_s", "arrival_error_s", "delta_att_s"):
        assert isinstance(m[key], float), key
    assert m["outcome"] in ("proper", "under", "over")
    assert m["arrival_error_s"] == pytest.approx(m["arrival_s"] - m["t_ep_true_s"])
    assert m["collisions"] == 0 and m["safety_clips"] == 0
    twin = json.loads((jad_run / "twin" / "metrics.json").read_text())
    assert twin["collisions"] == 0
    # delta ATT over the vehicles that finished in both runs, recomputed from the tables
    tj = pd.read_parquet(jad_run / "travel_times.parquet").set_index("vehicle")
    tn = pd.read_parquet(jad_run / "twin" / "travel_times.parquet").set_index("vehicle")
    both = pd.concat([tj.travel_time_s, tn.travel_time_s], axis=1, keys=["j", "nj"]).dropna()
    assert m["delta_att_s"] == pytest.approx(both.nj.mean() - both.j.mean(), abs=1e-9)
    assert m["delta_att_vehicles"] == len(both) > 500
    assert m["outcome"] == ("over" if m["arrival_error_s"] > 30.0 else m["outcome"])
    assert m["abv_min_speed_mps"] >= 0.0
    # the plan: the last t_ep before arrival; held up: IDM+ braking beyond a_si_min, from the
    # AbV table (commanded acceleration over one truth step)
    assert m["plan_error_s"] == pytest.approx(m["t_ep_final_s"] - m["t_ep_true_s"])
    s = load_scenario(jad_run / "scenario.toml")
    abv = pd.read_parquet(jad_run / "abv.parquet")
    slow = abv[abv["mode"] == "slow-in"]
    a_cmd = (slow.v_cmd_mps - slow.speed_mps) / s.driver.step_s
    held = float((a_cmd < s.jad.a_si_min_mps2 - 1e-9).sum()) * s.jad.control_step_s
    assert m["abv_held_up_s"] == pytest.approx(held) and m["abv_held_up_s"] >= 0.0
    if m["outcome"] == "proper":
        assert m["abv_min_speed_mps"] >= s.jad.v_si_min_mps
        assert m["plan_error_s"] >= -30.0 or m["abv_held_up_s"] == 0.0


def test_abv_follows_the_jad_law(jad_run: Path) -> None:
    abv = pd.read_parquet(jad_run / "abv.parquet")
    s = load_scenario(jad_run / "scenario.toml")
    assert list(abv.columns) == [
        "abv", "vehicle", "t_s", "pos_m", "speed_mps", "v_cmd_mps", "mode"
    ]  # fmt: skip
    assert (abv["abv"] == 1).all() and (abv["vehicle"] == "abv").all()  # one AbV, the extra one
    assert set(abv["mode"]) <= {"free", "slow-in", "fast-out", "hold"}
    slow = abv[abv["mode"] == "slow-in"]
    assert len(slow) > 100
    # slow-in only between p_jst and p_jen, fast-out after p_jen
    assert slow.pos_m.between(s.jad.p_jst_m, s.jad.p_jen_m).all()
    assert (abv[abv["mode"] == "fast-out"].pos_m > s.jad.p_jen_m).all()
    # commanded speeds within [0, v_des], and the commanded acceleration within the bounds
    assert slow.v_cmd_mps.between(0.0, s.driver.v_des_mps).all()
    a_cmd = (slow.v_cmd_mps - slow.speed_mps) / s.jad.control_step_s
    # eq. 19 bounds the JAD acceleration by [a_si_min, a_si_max]; only crash avoidance (eq. 18,
    # the AbV's own IDM+ braking harder) may go below a_si_min
    assert (a_cmd <= s.jad.a_si_max_mps2 + 1e-9).all()
    # the speed the AbV has is the one commanded in the step before (setSpeed is exact)
    nxt = slow.set_index("t_s")["v_cmd_mps"]
    got = abv.set_index("t_s")["speed_mps"].reindex(np.round(nxt.index + 0.1, 6))
    ok = got.notna().to_numpy()
    np.testing.assert_allclose(got.to_numpy()[ok], nxt.to_numpy()[ok], atol=1e-9)


def test_predictions_carry_the_shadow(jad_run: Path) -> None:
    pred = pd.read_parquet(jad_run / "predictions.parquet")
    assert list(pred.columns) == ["abv", "t_s", "shadow_pos_m", "shadow_speed_mps", "t_ep_s"]
    assert (pred["abv"] == 1).all()
    assert len(pred) >= 3
    assert (np.diff(pred.t_s) == 60.0).all()
    assert (np.diff(pred.shadow_pos_m) > 0).all()  # the carried shadow moves downstream
    assert (pred.t_ep_s.dropna() > pred.t_s[pred.t_ep_s.notna()]).all()
