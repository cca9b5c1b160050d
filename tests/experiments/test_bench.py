"""``jadsumo bench``'s report: the sub-stepped truth beside full-step mode and plain SUMO at both
steps, in one run on the same traffic. Structure and signs only: speed is measured by the
benchmark, never asserted."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest

from jadsumo.cli.commands import main
from jadsumo.experiments.bench import format_report, run_bench
from jadsumo.experiments.bench_prefix import bench_prefix, format_prefix
from jadsumo.scenario.loading import load_scenario

pytestmark = pytest.mark.sumo

PARTS = {"sumo_step", "model", "loops", "set_speed", "bookkeeping", "sample", "other"}
OF_WHICH = {"kernel", "estimation", "control"}


def _positive_summary(r: Any) -> None:
    assert set(r) == {"min", "median", "max"}
    assert all(math.isfinite(v) and v > 0 for v in r.values()), r
    assert r["min"] <= r["median"] <= r["max"]


def _split(split: dict[str, float]) -> None:
    assert set(split) == PARTS | OF_WHICH
    assert all(math.isfinite(v) for v in split.values())
    assert sum(split[k] for k in PARTS) == pytest.approx(1.0, abs=1e-3)
    assert split["kernel"] <= split["model"] + 1e-4  # the compiled calls are part of the model


@pytest.fixture(scope="module")
def report() -> dict[str, Any]:
    base = load_scenario("default")
    return run_bench(base, [0.01, 0.1], duration_s=60.0, repeat=2)


def test_bench_reports_sub_stepped_full_step_and_plain_sumo_at_both_steps(
    report: dict[str, Any],
) -> None:
    sub, full = report["results"]
    assert (sub["step_s"], sub["sumo_step_s"], sub["mode"]) == (0.01, 0.1, "sub-stepped")
    assert (full["step_s"], full["sumo_step_s"], full["mode"]) == (0.1, 0.1, "full-step")
    want = {"plain", "jadsumo", "idm", "jadsumo_full_step", "plain_sumo_step"}
    assert set(sub["wall_s"]) == want
    assert set(full["wall_s"]) == {"plain", "jadsumo", "idm"}
    for r in (sub, full):
        for w in r["wall_s"].values():
            _positive_summary(w)
        for key in ("ratio", "ratio_sumo_step", "ratio_idm_harness", "ratio_per_vehicle_step"):
            _positive_summary(r[key])
        _split(r["jadsumo_time_split"])
        assert r["jadsumo_timings_s"]["kernel"] > 0.0
    _positive_summary(sub["ratio_full_step"])
    _split(sub["jadsumo_full_step_time_split"])
    assert full["ratio_full_step"] is None and "jadsumo_full_step_time_split" not in full
    assert full["ratio_sumo_step"] == full["ratio"]  # not sub-stepped: the same step
    # the truth's vehicle-steps: sub-stepped as many as in full-step mode, give or take the
    # vehicles SUMO inserts and removes at its own step
    n_sub, n_full = sub["vehicle_steps"]["jadsumo"], sub["vehicle_steps"]["jadsumo_full_step"]
    assert n_sub > 10_000 and abs(n_sub - n_full) < 0.05 * n_full
    # the headline numbers: ratios at the first truth step, against the same and SUMO's step
    assert report["ratio_median"] == sub["ratio"]["median"]
    assert report["ratio_median_sumo_step"] == sub["ratio_sumo_step"]["median"]
    assert report["ratio_median_worst"] == max(sub["ratio"]["median"], full["ratio"]["median"])
    text = format_report(report)
    for line in ("plain sumo at SUMO's step", "jadsumo full-step", "ratio vs sumo@0.1"):
        assert line in text
    assert "ratio_median_sumo_step = " in text


def test_bench_json_without_the_full_step_runs(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "--json", "--duration", "60", "--repeat", "1", "--steps", "0.01"]
    assert main([*argv, "--sweep", "0", "--no-full-step"]) == 0
    report = json.loads(capsys.readouterr().out)
    (r,) = report["results"]
    assert set(r["wall_s"]) == {"plain", "jadsumo", "plain_sumo_step"}
    assert r["ratio_full_step"] is None and r["ratio_idm_harness"] is None
    _positive_summary(r["ratio"])
    _positive_summary(r["ratio_sumo_step"])
    assert report["ratio_median"] == r["ratio"]["median"]
    assert report["ratio_median_sumo_step"] == r["ratio_sumo_step"]["median"]


def test_every_jadsumo_row_runs_on_its_own_network(monkeypatch: pytest.MonkeyPatch) -> None:
    """The vType's ``stepping`` is SUMO's step of the row's scenario: the sub-stepped row's
    SUMO IDM iterates once per SUMO step (0.1 s), as in a run, not once per truth step."""
    from jadsumo.experiments import bench

    seen: list[tuple[float, str]] = []
    harness = bench._harness

    def checked(scenario: Any, files: Any, command: list[str]) -> Any:
        text = files.routes.read_text(encoding="utf-8")
        seen.append((scenario.sumo_step_s, text))
        return harness(scenario, files, command)

    monkeypatch.setattr(bench, "_harness", checked)
    bench.bench_step(load_scenario("default"), 0.01, 60.0, 1, full_step=True)
    assert sorted(s for s, _ in seen) == [0.01, 0.01, 0.1]  # IDM law, full-step, sub-stepped
    for step, text in seen:
        assert f'stepping="{step:g}"' in text and text.count("stepping=") == 1


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--sumo-step", "0"], "--sumo-step 0.0: must be a finite number > 0"),
        (["--sumo-step", "0.015"], "--sumo-step 0.015: does not fit the scenario: sumo.step_s"),
    ],
)
def test_bench_rejects_a_bad_sumo_step(
    extra: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["bench", "--steps", "0.01", "--duration", "60", *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err


def test_the_prefix_bench_times_a_jad_run_from_0_and_from_its_twin() -> None:
    """Structure only: the four runs, their ratios, the start time (speed is not asserted)."""
    short = {"jad.abv": True, "jad.enabled": True, "jad.dispatch": "trigger",
             "duration_s": 1200.0, "driver.step_s": 0.1, "sumo.step_s": 0.0}  # fmt: skip
    p = bench_prefix(1, "ci-breakdown", 1, short)
    assert set(p["wall_s"]) == {"twin", "twin_checkpoints", "jad_from_0", "jad_from_twin"}
    assert all(v > 0 for v in p["wall_s"].values())
    assert p["ratio_start"] > 0 and p["ratio_checkpoints"] > 0
    assert 0 < p["started_at_s"] <= 1200.0 and p["started_at_s"] % 60.0 == 0
    assert "ratio_start" in format_prefix(p)


def test_bench_rejects_a_negative_prefix(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--prefix", "-1"]) == 2
    err = capsys.readouterr().err
    assert "--prefix -1: must be >= 0" in err and err.count("\n") == 1, err
