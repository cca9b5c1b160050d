"""Stopped from outside: SIGTERM cleans up like Ctrl-C (the run directory stays absent, exit
143), and what a writer killed with SIGKILL left is removed at the next start."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from jadsumo.cli.commands import main
from jadsumo.rundir import remove_stale_temporaries, write_atomic
from jadsumo.sim.clock import CoSimulation

pytestmark = pytest.mark.sumo


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_sigterm_during_a_run_leaves_nothing_and_exits_143(tmp_path: Path) -> None:
    out = tmp_path / "r"
    cmd = [sys.executable, "-m", "jadsumo.cli", "run", "default", "--out", str(out),
           "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".r.tmp-*")) and time.monotonic() < deadline:
        time.sleep(0.1)  # wait until it writes
    assert list(tmp_path.glob(".r.tmp-*")), "the run never started writing"
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "jadsumo run: interrupted"
    assert list(tmp_path.iterdir()) == []  # complete or absent: absent


def test_a_sigterm_that_numbas_compiler_swallowed_still_stops_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """CI's failure on a fresh clone: SIGTERM arrived while numba compiled (its cache notifies
    through a ctypes callback, where Python drops the exception), and the run ended with 0."""
    original = CoSimulation.__init__

    def swallowing(self: CoSimulation, *args: Any, **kwargs: Any) -> None:
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):  # the handler raises here, and the "callback" drops it
                pass
        except KeyboardInterrupt:
            pass
        original(self, *args, **kwargs)

    monkeypatch.setattr(CoSimulation, "__init__", swallowing)
    argv = ["run", "ci-breakdown", "--out", str(tmp_path / "r"), "--set", "duration_s=120.0",
            "--no-progress"]  # fmt: skip
    assert main(argv) == 143
    assert capsys.readouterr().err.strip().splitlines()[-1] == "jadsumo run: interrupted"
    assert list(tmp_path.iterdir()) == []


def test_what_a_killed_writer_left_is_removed_at_the_next_start(tmp_path: Path) -> None:
    dead = _dead_pid()
    stale = tmp_path / f".r.tmp-{dead}"
    (stale / "net").mkdir(parents=True)
    (tmp_path / f".r.old-{dead}").mkdir()
    live = tmp_path / f".r.tmp-{os.getppid()}"  # a live process's: kept
    live.mkdir()
    other = tmp_path / f".rr.tmp-{dead}"  # another directory's: not ours to judge
    other.mkdir()
    argv = ["run", "ci-breakdown", "--out", str(tmp_path / "r"), "--set", "duration_s=120.0",
            "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["r", live.name, other.name])


def test_stale_file_temporaries_too(tmp_path: Path) -> None:
    dead = _dead_pid()
    (tmp_path / f".summary.csv.tmp-{dead}").write_text("half\n", encoding="utf-8")
    write_atomic(tmp_path / "summary.csv", b"case\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.csv"]
    assert remove_stale_temporaries(tmp_path / "summary.csv") == []
