"""Input a hostile (or careless) user gives: every case exits 2 with one line naming the field
or file and what is allowed, and leaves every file that existed byte for byte as it was.

The groups follow the issue that found them: options that mean nothing for a command, corrupt
run directories, names the file system cannot take, sweep grids that would run forever.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from jadsumo.cli.commands import main
from tests.cli.test_cli_errors import _fixture_files, _snapshot

HOSTILE = [
    # estimate --set: only what a re-estimate of recorded loop data can honour
    (
        ["estimate", "fake", "--set", "road.length_m=5000.0"],
        "--set road.length_m: cannot change when re-estimating recorded loop data; only "
        "estimation.*, ctm.* fields can",
    ),
    (["estimate", "fake", "--set", "detectors.period_s=120.0"], "--set detectors.period_s: can"),
    (["estimate", "fake", "--set", "driver.T_s=1.5"], "--set driver.T_s: cannot change"),
    (["estimate", "fake", "--set", "jad.p_ep_m=9000.0"], "--set jad.p_ep_m: cannot change"),
    (["estimate", "fake", "--set", "seed=3"], "--set seed: cannot change"),
]


@pytest.mark.parametrize(("argv", "message"), HOSTILE, ids=[" ".join(a) for a, _ in HOSTILE])
def test_hostile_input_exit_2_one_line_nothing_changed(
    argv: list[str],
    message: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    _fixture_files(tmp_path)
    before = _snapshot(tmp_path)
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert _snapshot(tmp_path) == before
