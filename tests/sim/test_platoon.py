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


def _filled(n: int) -> Platoon:
    p = Platoon()
    ids = tuple(f"v{k}" for k in range(n))
    p.append(ids, np.linspace(900.0, 100.0, n), np.linspace(20.0, 25.0, n), np.full(n, 0.01))
    rng = np.random.default_rng(7)
    for name in ("accel", "fuel", "sumo_pos", "v_sumo"):
        setattr(p, name, rng.random(n))
    p.n_fresh = 2
    return p


@pytest.mark.parametrize("arrived", [("v0",), ("v1", "v0"), ("v0", "v1", "v2", "v3", "v4")])
def test_dropping_the_front_vehicles_equals_the_general_removal(arrived: tuple[str, ...]) -> None:
    """The front's fast path (slices) gives what the masks give for any arrival set."""
    fast, slow = _filled(5), _filled(5)
    fuel_fast = fast.drop_front(arrived)
    keep = np.array([i not in arrived for i in slow.ids])
    want = {v: float(f) for v, f, k in zip(slow.ids, slow.fuel, keep, strict=True) if not k}
    assert fuel_fast == want and list(fuel_fast) == list(want)
    assert fast.ids == [i for i in slow.ids if i not in arrived]
    for name in ("pos", "v", "gc", "accel", "fuel", "sumo_pos", "v_sumo"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name)[keep])
    assert fast.n_fresh == min(2, len(fast.ids))


def test_dropping_vehicles_not_at_the_front() -> None:
    p = _filled(4)
    fuel = p.drop_front(("v2",))
    assert p.ids == ["v0", "v1", "v3"] and list(fuel) == ["v2"] and p.pos.size == 3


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
