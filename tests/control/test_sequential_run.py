"""Sequential JAD on a short real SUMO run (the ci-breakdown truth, whose jam lasts ~14 min):
AbVs of the stream one after another, each dispatched by the trigger after the last has passed
``jad.release_m``, one at a time on the slow-in section, scored one by one against the twin;
and the oracle, whose first AbV steers for the twin's own end time."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario

pytestmark = pytest.mark.sumo

SEQ = [
    "jad.abv=true", "jad.enabled=true", "jad.dispatch='trigger'", "jad.mode='sequential'",
    "jad.max_abvs=3",
]  # fmt: skip


@pytest.fixture(scope="module")
def seq_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("seq") / "run"
    run_scenario(load_scenario("ci-breakdown", SEQ), out, progress=False)
    return out


def _crossing(traj: pd.DataFrame, vehicle: str, x: float) -> float:
    v = traj[traj.vehicle == vehicle].sort_values("t_s")
    return float(v.t_s.to_numpy()[np.flatnonzero(v.pos_m.to_numpy() >= x)[0]])


def test_abvs_go_one_after_another(seq_run: Path) -> None:
    m = json.loads((seq_run / "metrics.json").read_text())
    s = load_scenario(seq_run / "scenario.toml")
    assert 2 <= m["n_abvs"] <= s.jad.max_abvs  # the jam outlasts one AbV
    vids, fired = m["abv_vehicles"], m["abv_dispatches_s"]
    assert len(vids) == len(fired) == m["n_abvs"] == len(m["abvs"])
    travel = pd.read_parquet(seq_run / "travel_times.parquet").set_index("vehicle")
    traj = pd.read_parquet(seq_run / "trajectories.parquet")
    assert sorted(set(traj.loc[traj.is_abv, "vehicle"])) == sorted(vids)
    for k, (vid, t) in enumerate(zip(vids, fired, strict=True)):
        assert t % s.detectors.period_s == 0.0  # after an analysis
        later = travel[travel.depart_s > t].sort_values("depart_s", kind="stable")
        assert later.index[0] == vid  # the first vehicle to enter after the trigger
        if k:  # not before the last AbV passed release_m
            assert t >= _crossing(traj, vids[k - 1], s.jad.release_point_m)
    assert m["collisions"] == 0 and m["n_not_inserted"] == 0


def test_one_abv_at_a_time_on_the_slow_in_section(seq_run: Path) -> None:
    m = json.loads((seq_run / "metrics.json").read_text())
    abv = pd.read_parquet(seq_run / "abv.parquet")
    pred = pd.read_parquet(seq_run / "predictions.parquet")
    assert sorted(set(abv.abv)) == sorted(set(pred.abv)) == list(range(1, m["n_abvs"] + 1))
    slow = abv[abv["mode"] == "slow-in"].groupby("abv")["t_s"].agg(["min", "max"])
    assert (slow["min"].to_numpy()[1:] > slow["max"].to_numpy()[:-1]).all()
    assert (abv.groupby("abv")["vehicle"].nunique() == 1).all()
    assert abv.groupby("abv")["vehicle"].first().tolist() == m["abv_vehicles"]
    for a in m["abvs"]:  # each scored on its own vehicle in the twin
        assert a["outcome"] in ("proper", "under", "over", "no-jam", "not-engaged", "none")
        assert a["controller_engaged"] and a["t_ep_true_s"] is not None
    first = {k: v for k, v in m["abvs"][0].items() if k != "abv"}
    assert {k: m[k] for k in first} == first  # the top-level keys are the first AbV's
    counts = sum(m[f"n_abv_{o}"] for o in ("proper", "under", "over", "no_jam"))
    assert counts + m["n_abv_not_engaged"] + m["n_abv_none"] == m["n_abvs"]


def test_the_delay_reduction_is_the_twins_delay_taken_away(seq_run: Path) -> None:
    m = json.loads((seq_run / "metrics.json").read_text())
    assert m["delay_nj_veh_h"] > 0.0
    want = 100.0 * (m["delay_nj_veh_h"] - m["delay_j_veh_h"]) / m["delay_nj_veh_h"]
    assert m["delay_reduction_pct"] == pytest.approx(want, rel=1e-12)
    assert m["delta_tts_veh_h"] == pytest.approx(m["delay_nj_veh_h"] - m["delay_j_veh_h"])


def test_the_oracles_first_abv_steers_for_the_twins_end_time(tmp_path: Path) -> None:
    s = load_scenario("ci-breakdown", [*SEQ, "jad.max_abvs=1", "jad.prediction='oracle'"])
    m = run_scenario(s, tmp_path / "run", progress=False)
    assert m["n_abvs"] == 1
    twin = pd.read_parquet(tmp_path / "run" / "twin" / "trajectories.parquet")
    t_true = _crossing(twin, m["abv_vehicle"], s.jad.p_ep_m)  # sampled every 1 s
    pred = pd.read_parquet(tmp_path / "run" / "predictions.parquet").dropna(subset=["t_ep_s"])
    assert len(pred) > 3 and pred.t_ep_s.nunique() == 1  # the truth does not change
    assert abs(pred.t_ep_s.iloc[0] - t_true) <= s.output.trajectory_period_s
    assert m["plan_error_s"] == pytest.approx(0.0, abs=1e-9)  # the plan is the true end time
    # dispatched when the twin's next vehicle to enter is delayed by trigger_delay_s or more
    travel = pd.read_parquet(tmp_path / "run" / "twin" / "travel_times.parquet")
    nxt = travel[travel.depart_s > m["abv_dispatch_s"]].sort_values("depart_s").iloc[0]
    delay = t_true - m["abv_dispatch_s"] - s.jad.p_ep_m / s.driver.v_des_mps
    assert nxt.vehicle == m["abv_vehicle"] and delay >= s.jad.trigger_delay_s - 1.0


def test_the_figure_shows_every_abv_beside_the_twin(seq_run: Path) -> None:
    from jadsumo.analysis.plots import jad_and_twin
    from jadsumo.experiments.report import run_figures

    m = json.loads((seq_run / "metrics.json").read_text())
    s = load_scenario(seq_run / "scenario.toml")
    traj = pd.read_parquet(seq_run / "trajectories.parquet")
    twin = pd.read_parquet(seq_run / "twin" / "trajectories.parquet")
    pred = pd.read_parquet(seq_run / "predictions.parquet")
    fig = jad_and_twin(traj, twin, s, pred, every_nth_vehicle=5)
    ax_n, ax_j = fig.axes[:2]
    for ax in (ax_n, ax_j):  # one track per AbV on each side, the same vehicles
        tracks = [ln.get_gid() for ln in ax.get_lines() if str(ln.get_gid()).startswith("abv")]
        assert tracks == [f"abv-{k}" for k in range(1, m["n_abvs"] + 1)]
    ends = [ln for ln in ax_n.get_lines() if ln.get_label().startswith("true end point")]
    assert len(ends) == 1 and len(ends[0].get_xdata()) == m["n_abvs"]  # type: ignore[arg-type]
    want = sorted(a["t_ep_true_s"] for a in m["abvs"])
    got = sorted(60.0 * np.asarray(ends[0].get_xdata(), dtype=float))
    assert np.allclose(got, want, atol=s.output.trajectory_period_s)
    assert "jad_and_twin.png" in run_figures(seq_run)
