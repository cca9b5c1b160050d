"""Where a plan error comes from: the controller's prediction chain replayed offline
(jadsumo.analysis.plan_sources) reproduces the run's own predictions from its recorded inputs,
and the swaps take what they say from the twin."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jadsumo.analysis.plan_sources import (
    SOURCES,
    RunRecords,
    _count_scaled,
    plan_error_sources,
    replay_predictions,
)
from jadsumo.cli.commands import main
from jadsumo.estimation.ctm import CTMGrid
from jadsumo.scenario.schema import Scenario


def _records(flows: dict[float, list[float]], period_s: float = 60.0) -> RunRecords:
    """Records with only what the count scaling reads: loops at ``flows``' positions."""
    s = Scenario.preset("ci-breakdown")
    rows = [(period_s * (k + 1), pos, q) for pos, qs in flows.items() for k, q in enumerate(qs)]
    det = pd.DataFrame(rows, columns=["t_s", "pos_m", "flow_veh_h"])
    empty = pd.DataFrame()
    return RunRecords(s, CTMGrid.from_scenario(s), empty, empty, det, empty, empty, empty,
                      empty, empty, {})  # fmt: skip


def test_the_count_scaled_state_holds_what_the_loops_counted_between_them() -> None:
    rec = _records({0.0: [1800.0, 2400.0], 500.0: [1200.0, 1200.0], 1000.0: [600.0, math.nan]})
    rho = np.full(rec.grid.n_cells, 0.02)  # 2 vehicles per 100-m cell
    out = _count_scaled(rec, rho, 120.0)
    cells_per_500 = round(500.0 / rec.grid.cell_m)
    # 0-500 m: (30 + 40) - (20 + 20) = 30 vehicles; 500-1000 m: its lower count is missing
    assert out[:cells_per_500].sum() * rec.grid.cell_m == pytest.approx(30.0)
    np.testing.assert_array_equal(out[cells_per_500:], rho[cells_per_500:])
    np.testing.assert_allclose(out[:cells_per_500], 30.0 / 500.0)  # the shape is kept
    # after the first period only: 30 - 20 = 10 vehicles in 0-500, 20 - 10 in 500-1000
    first = _count_scaled(rec, rho, 60.0)
    assert first[:cells_per_500].sum() * rec.grid.cell_m == pytest.approx(10.0)
    assert first[cells_per_500 : 2 * cells_per_500].sum() * rec.grid.cell_m == pytest.approx(10.0)


@pytest.mark.sumo
def test_the_replay_from_the_recorded_inputs_is_the_runs_own_prediction(jad_run: Path) -> None:
    rec = RunRecords.load(jad_run, jad_run / "twin")
    pred = rec.predictions
    chain = replay_predictions(rec)
    assert len(chain) == len(pred) >= 3
    np.testing.assert_allclose(chain["shadow_pos_m"], pred["shadow_pos_m"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(chain["t_ep_s"], pred["t_ep_s"], rtol=0, atol=1e-9)
    assert np.isfinite(pred["shadow_speed_mps"].iloc[0])  # the AbV's speed at JAD start


@pytest.mark.sumo
def test_each_source_takes_its_input_from_the_twin(jad_run: Path) -> None:
    rec = RunRecords.load(jad_run, jad_run / "twin")
    table = plan_error_sources(rec)
    assert list(table["source"]) == list(SOURCES)
    m = json.loads((jad_run / "metrics.json").read_text())
    got = table.set_index("source")["plan_error_s"]
    assert got["recorded"] == pytest.approx(m["plan_error_s"], abs=1e-9)
    # a twin whose truth is the estimate, and whose loops' FD is the estimate's final θ at
    # every analysis, changes nothing: the swaps read the twin and nothing else
    same = rec.twin_estimates.copy()
    est = rec.estimates.set_index(["t_s", "cell"])["density_veh_km"]
    same["true_density_veh_km"] = est.reindex(
        pd.MultiIndex.from_frame(same[["t_s", "cell"]])
    ).to_numpy()
    params = rec.parameters.copy()
    params.loc[:, ["v_fr_mps", "rho_cr_nor_veh_km", "rho_cr_sag_veh_km"]] = params.iloc[-1][
        ["v_fr_mps", "rho_cr_nor_veh_km", "rho_cr_sag_veh_km"]
    ].to_numpy()
    final = params.iloc[-1]
    fd = {k: float(final[k]) for k in ("v_fr_mps", "rho_cr_nor_veh_km", "rho_cr_sag_veh_km")}
    mirror = replace(rec, twin_estimates=same, parameters=params, fd_true=fd)
    base = replay_predictions(mirror)
    for state, parameters in (("truth", "estimate"), ("estimate", "loops"), ("truth", "loops")):
        swapped = replay_predictions(mirror, state=state, parameters=parameters)
        np.testing.assert_allclose(swapped["t_ep_s"], base["t_ep_s"], rtol=0, atol=1e-9)
    # and the real twin's truth does change the prediction
    assert not np.allclose(replay_predictions(rec, state="truth")["t_ep_s"], _recorded_t_ep(rec))


def _recorded_t_ep(rec: RunRecords) -> np.ndarray:
    return replay_predictions(rec)["t_ep_s"].to_numpy()


@pytest.mark.sumo
def test_the_command_prints_each_source_and_refuses_a_run_without_jad(
    jad_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = tmp_path / "sources.csv"
    assert main(["plan-error", str(jad_run), "--csv", str(csv)]) == 0
    out = capsys.readouterr().out
    for name in SOURCES:
        assert name in out
    long = pd.read_csv(csv)
    assert list(long["source"]) == list(SOURCES) and set(long["run"]) == {jad_run.name}
    assert main(["plan-error", str(jad_run / "twin")]) == 2
    assert "plan-error needs a JAD run" in capsys.readouterr().err
    assert main(["plan-error", str(jad_run), str(jad_run), "--twin", str(jad_run / "twin")]) == 2
    assert main(["plan-error", str(jad_run), "--csv", str(csv)]) == 0  # its own table: replaced
    theirs = tmp_path / "notes.csv"
    theirs.write_text("my,own\n1,2\n", encoding="utf-8")
    capsys.readouterr()
    assert main(["plan-error", str(jad_run), "--csv", str(theirs)]) == 2
    assert "exists and is not a plan-error table; nothing was changed" in capsys.readouterr().err
    assert theirs.read_text(encoding="utf-8") == "my,own\n1,2\n"
    assert main(["plan-error", str(jad_run), "--csv", str(tmp_path / "no" / "x.csv")]) == 2


def test_the_results_section_gives_each_case_and_the_pooled_runs() -> None:
    from jadsumo.experiments.plan_sources_section import plan_sources_markdown

    rows = []
    for case, errors in (("paper-proper-da", [-2.0, 4.0]), ("paper-oe-da", [1.0, 3.0])):
        for seed, e in zip((101, 102), errors, strict=True):
            for k, source in enumerate(SOURCES):
                value = e + (0.5 if source == "measured inflow" and seed == 102 else 0.0)
                rows.append((case, seed, source, value if k != 5 else 2 * e))
    text = plan_sources_markdown(pd.DataFrame(rows, columns=["case", "seed", "source",
                                                             "plan_error_s"]))  # fmt: skip
    lines = text.splitlines()
    assert lines[0] == "## Where the plan error comes from"
    proper = next(ln for ln in lines if ln.startswith("| paper-proper-da (2) |"))
    assert proper.split("|")[2].strip() == "+1.0 (4.2)"  # mean and sd of −2 and +4
    assert next(ln for ln in lines if ln.startswith("| pooled (4) |")).split("|")[2].strip() == (
        "+1.5 (2.6)"
    )
    assert "by more than 0.5 s" in text
    # "all true" is twice the error: (−4, 8, 2, 6); true state = recorded, so the state's is 0
    assert "(all true, pooled): +3.0 (5.3) s" in text
    assert "(recorded − true state): +0.0 (0.0) s" in text
    assert plan_sources_markdown(pd.DataFrame()) == ""


@pytest.mark.sumo
def test_the_estimate_made_again_from_the_loop_data_is_the_runs_own(jad_run: Path) -> None:
    from jadsumo.analysis.plan_sources import re_estimated
    from jadsumo.scenario.errors import ScenarioError

    rec = RunRecords.load(jad_run, jad_run / "twin")
    again = re_estimated(rec, {})
    np.testing.assert_allclose(
        again.estimates["density_veh_km"], rec.estimates["density_veh_km"], rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(replay_predictions(again)["t_ep_s"], rec.predictions["t_ep_s"],
                               rtol=0, atol=1e-9)  # fmt: skip
    other = re_estimated(rec, {"estimation.rho_cr_init_sd_veh_km": 0.5})
    assert other.scenario.estimation.rho_cr_init_sd_veh_km == 0.5
    assert not np.allclose(
        other.parameters["rho_cr_sag_veh_km"], rec.parameters["rho_cr_sag_veh_km"]
    )
    with pytest.raises(ScenarioError, match=r"driver\.T_s: plan-error changes only the estimate"):
        re_estimated(rec, {"driver.T_s": 1.3})
    with pytest.raises(ScenarioError, match="cannot move the cells"):
        re_estimated(rec, {"ctm.cell_m": 250.0, "ctm.sag_cells_from_m": 9000.0})
    with pytest.raises(ScenarioError, match=r"estimation\.flow_sd_veh_h = -1\.0"):
        re_estimated(rec, {"estimation.flow_sd_veh_h": -1.0})
    assert main(["plan-error", str(jad_run), "--set", "driver.T_s=1.3"]) == 2
