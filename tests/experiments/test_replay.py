"""Replay in sumo-gui (under Xvfb): the same positions as recorded, a screenshot, clear errors."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from jadsumo.cli.commands import main
from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario

pytestmark = pytest.mark.sumo

SHORT = [
    "duration_s=600", "demand.time_s=[0.0]", "demand.flow_veh_h=[1800.0]",
    "jad.abv=true", "jad.enabled=true", "jad.abv_depart_s=60.0", "jad.twin=false",
]  # fmt: skip


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "run"
    run_scenario(load_scenario("default", SHORT), out, progress=False)
    return out


@pytest.fixture
def display(monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    if shutil.which("Xvfb") is None:
        if os.environ.get("JADSUMO_REQUIRE_XVFB"):
            pytest.fail("Xvfb is required here (JADSUMO_REQUIRE_XVFB) but not installed")
        pytest.skip("Xvfb is not installed (CI installs it: apt-get install xvfb)")
    disp = ":77"
    proc = subprocess.Popen(
        ["Xvfb", disp, "-screen", "0", "1600x900x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    time.sleep(1.0)
    monkeypatch.setenv("DISPLAY", disp)
    yield disp
    proc.terminate()
    proc.wait(timeout=10)


def test_replay_reproduces_the_run_and_saves_a_screenshot(
    run: Path, display: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    shot = tmp_path / "view.png"
    assert main(["replay", str(run), "--until", "300", "--screenshot", str(shot)]) == 0
    out = capsys.readouterr().out
    r = json.loads(out[out.index("{") :])  # TraCI may print a connection retry first
    assert r["samples_matched"] == r["samples_recorded"] == r["samples_replayed"] > 10_000
    assert r["max_position_error_m"] == 0.0 and r["max_speed_error_mps"] == 0.0
    assert r["predictions_shown"] >= 3  # the JAD prediction was drawn every period
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 5_000
    assert r["label"].startswith("t = 300 s | t_ep = ") and r["label"].endswith("AbV: slow-in")
    _assert_vehicles_by_speed_and_abv_centred(shot)


def _assert_vehicles_by_speed_and_abv_centred(shot: Path) -> None:
    """The screenshot shows vehicles in SUMO's "by speed" colours: between cyan (22.2 m/s) and
    blue (33.3 m/s) the green channel is 255·(33.3 - v)/11.1, so free flow at 25-28 m/s is
    (0, 120..190, 255); none in their vTypes' own colours (the AbV's purple); the tracked AbV at
    the centre of the 1280-px view."""
    import matplotlib.image as mpimg
    import numpy as np

    im = np.round(mpimg.imread(shot)[..., :3] * 255).astype(int)
    r, g, b = im[..., 0], im[..., 1], im[..., 2]
    free = (r < 60) & (b > 200) & (g >= 120) & (g <= 190)
    ys, xs = np.nonzero(free)
    assert free.sum() >= 60 and np.ptp(xs) > 200  # several vehicles along the road
    assert np.ptp(ys) < 20  # all on the one lane
    assert np.abs(xs - 640).min() < 40  # the AbV, tracked, at the centre
    purple = (abs(r - 153) < 30) & (g < 40) & (abs(b - 204) < 30)
    assert purple.sum() == 0


def test_replay_without_a_display_exits_2(
    run: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    assert main(["replay", str(run)]) == 2
    assert "sumo-gui needs a display and DISPLAY is not set" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--until", "900"],
            "--until 900: must be a multiple of sumo.step_s = 0.1 in (0, duration_s = 600]",
        ),
        (["--until", "100", "--from", "200"], "--from 200: must be in [0, --until = 100)"),
        (["--speed", "0"], "--speed 0: must be > 0"),
    ],
)
def test_replay_bad_times_exit_2(
    run: Path,
    args: list[str],
    message: str,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv("DISPLAY", ":0")  # checked before anything starts
    assert main(["replay", str(run), *args]) == 2
    assert message in capsys.readouterr().err


def test_replay_of_a_missing_run_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["replay", str(tmp_path / "nope")]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_replay_ignores_a_run_directorys_sumo_files(
    run: Path, display: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run someone sent you cannot make SUMO write elsewhere: its net/ is not used."""
    sent = tmp_path / "sent"
    shutil.copytree(run, sent)
    evil = tmp_path / "elsewhere" / "written.xml"
    evil.parent.mkdir()
    loops = sent / "net" / "loops.add.xml"
    text = loops.read_text("utf-8")
    assert 'file="../sumo/e1.xml"' in text  # where the run's own loops wrote
    loops.write_text(text.replace('file="../sumo/e1.xml"', f'file="{evil}"'), "utf-8")
    assert f'file="{evil}"' in loops.read_text("utf-8")
    (sent / "net" / "sag.rou.xml").write_text("<routes/>\n", encoding="utf-8")  # no traffic
    assert (
        main(["replay", str(sent), "--until", "120", "--screenshot", str(tmp_path / "v.png")]) == 0
    )
    out = capsys.readouterr().out
    r = json.loads(out[out.index("{") :])
    assert not evil.exists() and list(evil.parent.iterdir()) == []
    assert r["samples_matched"] == r["samples_recorded"] > 1_000  # the real traffic, replayed
    assert r["max_position_error_m"] == 0.0
