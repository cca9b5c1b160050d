"""The local executor: one process per run, failures isolated, completed runs skipped."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from jadsumo.experiments import Case, run_cases

pytestmark = pytest.mark.sumo

SHORT = ("duration_s=300", "demand.time_s=[0.0]", "demand.flow_veh_h=[1500.0]")


def test_run_cases_isolates_failures_and_resumes(tmp_path: Path) -> None:
    cases = [
        Case("a", "default", SHORT),
        Case("b", "default", (*SHORT, "seed=2")),
        Case("bad", "default", (*SHORT, "driver.T_s=-1")),
    ]
    first = {r["case"]: r for r in run_cases(cases, tmp_path, jobs=2, progress=False)}
    assert first["a"]["status"] == first["b"]["status"] == "done"
    assert first["bad"]["status"] == "failed"
    assert "driver.T_s = -1.0: must be in (0, 10]" in first["bad"]["error"]
    assert not (tmp_path / "bad").exists()  # nothing half-written
    ma = json.loads((tmp_path / "a" / "metrics.json").read_text())
    mb = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert ma["n_inserted"] != mb["n_inserted"] or ma["att_s"] != mb["att_s"]
    stamp = (tmp_path / "a" / "metrics.json").stat().st_mtime_ns
    again = {r["case"]: r for r in run_cases(cases, tmp_path, jobs=2, progress=False)}
    assert again["a"]["status"] == again["b"]["status"] == "skipped (complete)"
    assert (tmp_path / "a" / "metrics.json").stat().st_mtime_ns == stamp  # not run again
