"""SUMO's state must equal the truth to round-off at every check, or the run fails."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jadsumo.cli.commands import main
from jadsumo.sim.platoon import SYNC_TOLERANCE_M, Platoon, SyncError, sync_errors
from jadsumo.sim.sumo import SumoSession


def _platoon() -> Platoon:
    p = Platoon()
    p.append(("a", "b", "c"), np.array([300.0, 200.0, 100.0]), np.full(3, 25.0), np.zeros(3))
    return p


def test_round_off_passes_and_is_reported() -> None:
    p = _platoon()
    err, err_v = sync_errors(p, p.pos + np.array([0.0, 1e-12, 0.0]), p.v.copy(), 60.0)
    assert err == pytest.approx(1e-12, rel=0.01) and err_v == 0.0


def test_a_drift_above_round_off_names_the_vehicle_and_the_time() -> None:
    p = _platoon()
    off = p.pos + np.array([0.0, 0.0, 10 * SYNC_TOLERANCE_M])
    with pytest.raises(SyncError, match=r"at t = 120 s: vehicle c's position differs by 1e-05 m"):
        sync_errors(p, off, p.v.copy(), 120.0)
    with pytest.raises(SyncError, match=r"vehicle a's speed differs by nan m/s"):
        sync_errors(p, p.pos.copy(), np.array([np.nan, 25.0, 25.0]), 120.0)


@pytest.mark.sumo
def test_a_run_whose_sumo_drifts_fails_and_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    original = SumoSession.set_speeds

    def off_by_a_little(self: SumoSession, ids, idx, v):  # type: ignore[no-untyped-def]
        original(self, ids, idx, v + 1e-3)  # SUMO is told a slightly different speed

    monkeypatch.setattr(SumoSession, "set_speeds", off_by_a_little)
    out = tmp_path / "r"
    argv = ["run", "ci-breakdown", "--set", "duration_s=300.0", "--out", str(out),
            "--no-progress"]  # fmt: skip
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "failed: SyncError: SUMO's state left the truth at t = 60 s: vehicle v" in err
    assert list(tmp_path.iterdir()) == []
