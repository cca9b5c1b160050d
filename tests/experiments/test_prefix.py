"""A JAD run started from its twin's state at the trigger equals the run from 0.

Every table, ``metrics.json`` but the wall times, SUMO's tripinfo: the same. SUMO's own E1
readings (the ``*_sumo`` cross-check columns and ``e1.xml``) differ in the one loop period
after the start, and nowhere else: SUMO's saved state does not hold the vehicles standing on a
loop (SUMO 1.28 saves a loop's last detection time only), so SUMO's loop misses their entry.
The loop data a run uses come from jadsumo's own loops, which are in the checkpoint.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import jadsumo.experiments.run as run_module
from jadsumo.experiments.api import sweep
from jadsumo.experiments.prefix import TwinStart, shares_prefix, splice_sumo_outputs
from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario
from jadsumo.sim.checkpoint import COMPLETE
from jadsumo.sim.recorder import Recorder
from jadsumo.truth.loops import LoopReading

TRIGGER = ["jad.abv=true", "jad.enabled=true", "jad.dispatch='trigger'", "duration_s=1500"]
SUMO_COLUMNS = ["flow_sumo_veh_h", "occupancy_sumo_pct", "speed_sumo_mps"]


def _started_from(run: Path) -> dict[str, object] | None:
    doc = tomllib.loads((run / "scenario.toml").read_text("utf-8"))
    value = doc["provenance"].get("started_from")
    return value if isinstance(value, dict) else None


def _elements(path: Path, tag: str) -> list[str]:
    return [line for line in path.read_text("utf-8").splitlines() if f"<{tag} " in line]


def _assert_same_run(a: Path, b: Path, t_f: float | None, period_s: float) -> None:
    """``a`` (started from its twin at ``t_f``, None: from 0) and ``b`` (from 0) hold the same
    run (see the module docstring for the one exception)."""
    tables = sorted(p.relative_to(a) for p in a.rglob("*.parquet"))
    assert tables == sorted(p.relative_to(b) for p in b.rglob("*.parquet"))
    assert len(tables) >= 7
    for rel in tables:
        ta, tb = pd.read_parquet(a / rel), pd.read_parquet(b / rel)
        if rel.name == "detectors.parquet" and t_f is not None and rel.parent == Path():
            first = np.isclose(ta["t_s"], t_f + period_s)
            pd.testing.assert_frame_equal(
                ta.drop(columns=SUMO_COLUMNS), tb.drop(columns=SUMO_COLUMNS)
            )
            assert ta.loc[~first, SUMO_COLUMNS].equals(tb.loc[~first, SUMO_COLUMNS])
        else:
            assert ta.equals(tb), rel
    for rel in ("metrics.json", "twin/metrics.json"):
        ma, mb = (json.loads((d / rel).read_text("utf-8")) for d in (a, b))
        for m in (ma, mb):
            m.pop("wall_s"), m.pop("timings_s")
        assert ma == mb
    assert _elements(a / "sumo/tripinfo.xml", "tripinfo") == _elements(
        b / "sumo/tripinfo.xml", "tripinfo"
    )
    ea, eb = _elements(a / "sumo/e1.xml", "interval"), _elements(b / "sumo/e1.xml", "interval")
    assert len(ea) == len(eb)
    if t_f is not None:
        after = f'begin="{t_f:.2f}"'
        ea, eb = ([e for e in x if after not in e] for x in (ea, eb))
    assert ea == eb


@pytest.mark.sumo
@pytest.mark.parametrize(
    "mode",
    [["driver.step_s=0.01", "sumo.step_s=0.1"], ["driver.step_s=0.1", "sumo.step_s=0"]],
    ids=["sub-stepped", "full-step"],
)
def test_a_jad_run_started_from_its_twin_equals_the_run_from_0(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, mode: list[str]
) -> None:
    s = load_scenario("ci-breakdown", [*TRIGGER, *mode])
    run_scenario(s, tmp_path / "shared", progress=False)
    start = _started_from(tmp_path / "shared")
    assert start is not None and start["twin"] == "twin"
    t_f = float(start["t_s"])  # type: ignore[arg-type]
    m = json.loads((tmp_path / "shared" / "metrics.json").read_text("utf-8"))
    assert m["abv_dispatch_s"] == t_f and 0 < t_f < s.duration_s  # at the trigger's period
    assert not (tmp_path / "shared" / ".twin-checkpoints").exists()
    with monkeypatch.context() as mp:
        mp.setattr(run_module, "shares_prefix", lambda *_: False)
        run_scenario(s, tmp_path / "zero", progress=False)
    assert _started_from(tmp_path / "zero") is None
    _assert_same_run(tmp_path / "shared", tmp_path / "zero", t_f, s.detectors.period_s)


@pytest.mark.sumo
def test_a_vehicle_leaving_in_the_step_after_the_start_is_booked_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The twin's SUMO state at the start still holds a vehicle that SUMO stamps as arriving
    at the start's time (it is removed in the next step): the new SUMO lets it arrive, and its
    tripinfo line is the new SUMO's, not the twin's too (found on this case and seed)."""
    s = load_scenario(
        "paper-oe-noda",
        ["duration_s=900.0", "driver.step_s=0.1", "seed=2",
         "demand.time_s=[0.0, 300.0, 540.0, 900.0]",
         "demand.flow_veh_h=[1200.0, 1200.0, 2200.0, 2200.0]"],
    )  # fmt: skip
    run_scenario(s, tmp_path / "shared", progress=False)
    start = _started_from(tmp_path / "shared")
    assert start is not None
    t_f = float(start["t_s"])  # type: ignore[arg-type]
    stamp = f'arrival="{t_f:.2f}"'
    assert any(stamp in e for e in _elements(tmp_path / "shared/sumo/tripinfo.xml", "tripinfo"))
    with monkeypatch.context() as mp:
        mp.setattr(run_module, "shares_prefix", lambda *_: False)
        run_scenario(s, tmp_path / "zero", progress=False)
    _assert_same_run(tmp_path / "shared", tmp_path / "zero", t_f, s.detectors.period_s)


@pytest.mark.sumo
def test_a_trigger_that_never_fires_starts_at_the_end(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No dispatch: the JAD run is its twin to the end; it starts from the last checkpoint."""
    s = load_scenario(
        "ci-breakdown",
        [
            *TRIGGER,
            "duration_s=600",
            "jad.trigger_delay_s=1700",
            "driver.step_s=0.1",
            "sumo.step_s=0",
        ],
    )
    run_scenario(s, tmp_path / "shared", progress=False)
    assert _started_from(tmp_path / "shared") == {"twin": "twin", "t_s": 600.0}
    with monkeypatch.context() as mp:
        mp.setattr(run_module, "shares_prefix", lambda *_: False)
        run_scenario(s, tmp_path / "zero", progress=False)
    _assert_same_run(tmp_path / "shared", tmp_path / "zero", None, s.detectors.period_s)


@pytest.mark.sumo
def test_a_twin_without_finished_checkpoints_leaves_the_run_from_0(tmp_path: Path) -> None:
    s = load_scenario(
        "ci-breakdown", [*TRIGGER, "duration_s=600", "driver.step_s=0.1", "sumo.step_s=0"]
    )
    twin = tmp_path / "twin"
    run_scenario(s.replace({"jad.enabled": False}), twin, progress=False)
    folder = tmp_path / "checkpoints"
    folder.mkdir()  # no COMPLETE marker: a twin that stopped halfway
    run_scenario(
        s.replace({"jad.twin": False}), tmp_path / "run", progress=False,
        start=TwinStart(twin, folder),
    )  # fmt: skip
    assert _started_from(tmp_path / "run") is None


@pytest.mark.sumo
def test_a_sweep_starts_its_jad_runs_from_the_shared_twin_and_removes_the_checkpoints(
    tmp_path: Path,
) -> None:
    spec = {
        "base": "ci-breakdown",
        "set": ["duration_s=1200", "driver.step_s=0.1", "sumo.step_s=0", "jad.abv=true",
                "jad.dispatch='trigger'"],
        "cases": [{"name": "nojad", "jad.enabled": False}, {"name": "jad", "jad.enabled": True}],
    }  # fmt: skip
    summary = sweep(spec, tmp_path / "sw", jobs=1)
    assert set(summary["status"]) == {"complete"}
    start = _started_from(tmp_path / "sw" / "jad")
    assert start is not None and start["twin"] == "../nojad"
    assert not (tmp_path / "sw" / ".checkpoints").exists()


def test_only_a_trigger_dispatch_with_the_twins_loops_and_outputs_shares() -> None:
    jad = load_scenario("paper-proper-da")
    twin = load_scenario("paper-nojad")
    assert shares_prefix(jad, twin)
    assert shares_prefix(load_scenario("paper-oe-noda"), twin)  # another CTM and estimator
    assert not shares_prefix(twin, twin)  # no JAD
    assert not shares_prefix(jad.replace({"jad.dispatch": "fixed"}), twin)
    assert not shares_prefix(jad.replace({"output.fcd_period_s": 1.0}), twin)
    assert not shares_prefix(jad.replace({"detectors.flow_noise_sd_veh_h": 50.0}), twin)
    assert not shares_prefix(jad.replace({"seed": 2}), twin)


def test_a_recorder_rebuilt_from_its_tables_stands_where_it_stood(tmp_path: Path) -> None:
    s = load_scenario("ci-breakdown")
    ids, pos = ["l0", "l1"], np.array([10.0, 500.0])

    def reading(k: int) -> LoopReading:
        f = np.array([100.0 + k, 200.0 / 3.0])
        return LoopReading(f, f / 7.0, f / 11.0, f, f / 7.0, np.array(["ok", "dropout"]))

    def record(upto: int) -> Recorder:
        rec = Recorder(s, pos, ids)
        for k in range(1, upto + 1):
            t = k * 0.1
            rec.departures((f"v{k}",), t)
            vs = [f"v{j}" for j in range(max(1, k - 2), k + 1)]
            x = np.linspace(0.1, 1.0, len(vs)) * k / 3.0
            rec.trajectories(t, vs, x, x / 7.0, -x)
            if k > 3:
                rec.arrivals((f"v{k - 3}",), t, {f"v{k - 3}": k / 9.0})
            if k % 5 == 0:
                rec.detectors(
                    t,
                    reading(k),
                    (np.array([1.0, 2.0]), np.array([0.5, 0.1]), np.array([20.0, np.nan])),
                )
        return rec

    full, part = record(20), record(10)
    for name in ("trajectory_table", "detector_table", "travel_times"):
        getattr(full, name)().to_parquet(tmp_path / f"{name}.parquet")
    tables = tuple(
        pd.read_parquet(tmp_path / f"{n}.parquet")
        for n in ("trajectory_table", "detector_table", "travel_times")
    )
    rebuilt = Recorder.from_tables(s, pos, ids, tables, 10 * 0.1)  # type: ignore[arg-type]
    for name in ("trajectory_table", "detector_table", "travel_times"):
        assert getattr(rebuilt, name)().equals(getattr(part, name)()), name


def test_splice_puts_the_twins_early_elements_in_front(tmp_path: Path) -> None:
    twin, own = tmp_path / "twin", tmp_path / "own"
    twin.mkdir(), own.mkdir()
    head = '<?xml version="1.0"?>\n<!-- x -->\n'

    def trips(times: list[float], who: str) -> str:
        rows = "".join(f'    <tripinfo id="{who}{t:g}" arrival="{t:.2f}" x="1"/>\n' for t in times)
        return f"{head}<tripinfos a='b'>\n{rows}</tripinfos>\n"

    def loops(ends: list[float], who: str) -> str:
        rows = "".join(
            f'    <interval begin="{e - 60:.2f}" end="{e:.2f}" id="{who}"/>\n' for e in ends
        )
        return f"{head}<detector a='b'>\n{rows}</detector>\n"

    # SUMO's arrival at the start's time was written after the twin saved its state
    (twin / "tripinfo.xml").write_text(trips([5.0, 59.9, 60.0, 61.0, 99.0], "t"))
    (own / "tripinfo.xml").write_text(trips([60.0, 80.0], "o"))
    (twin / "e1.xml").write_text(loops([60.0, 120.0], "t"))
    (own / "e1.xml").write_text(loops([120.0], "o"))
    splice_sumo_outputs(twin, own, 60.0)
    assert _elements(own / "tripinfo.xml", "tripinfo") == [
        '    <tripinfo id="t5" arrival="5.00" x="1"/>',
        '    <tripinfo id="t59.9" arrival="59.90" x="1"/>',
        '    <tripinfo id="o60" arrival="60.00" x="1"/>',
        '    <tripinfo id="o80" arrival="80.00" x="1"/>',
    ]
    text = (own / "tripinfo.xml").read_text()
    assert text.startswith(head + "<tripinfos a='b'>\n") and text.endswith("</tripinfos>\n")
    assert _elements(own / "e1.xml", "interval") == [
        '    <interval begin="0.00" end="60.00" id="t"/>',
        '    <interval begin="60.00" end="120.00" id="o"/>',
    ]
    (own / "e1.xml").write_text(loops([60.0], "o"))  # an element of its own before the start
    with pytest.raises(ValueError, match="ends before the start"):
        splice_sumo_outputs(twin, own, 60.0)


def test_an_unfinished_checkpoint_folder_has_no_step(tmp_path: Path) -> None:
    from jadsumo.sim.checkpoint import saved_steps

    (tmp_path / "00000600.pkl").write_bytes(b"")
    (tmp_path / "00000600.xml.gz").write_bytes(b"")
    assert saved_steps(tmp_path) == []
    (tmp_path / COMPLETE).write_text("")
    assert saved_steps(tmp_path) == [600]


def test_a_twin_still_being_written_leaves_the_run_from_0(tmp_path: Path) -> None:
    """A sweep's JAD run may start while its twin is between finishing its checkpoints and
    renaming its run directory: no start (and nothing read)."""
    from jadsumo.experiments.prefix import start_point

    s = load_scenario("ci-breakdown", [*TRIGGER, "duration_s=600"])
    folder = tmp_path / "ckpt"
    folder.mkdir()
    for k in range(600, 6001, 600):  # every loop period's checkpoint of a 600-s run at 0.1 s
        (folder / f"{k:08d}.pkl").write_bytes(b"")
        (folder / f"{k:08d}.xml.gz").write_bytes(b"")
    (folder / COMPLETE).write_text("")
    twin = tmp_path / "twin"  # no metrics.json: not a complete run directory yet
    twin.mkdir()
    assert start_point(s, TwinStart(twin, folder), None, None) is None  # type: ignore[arg-type]
