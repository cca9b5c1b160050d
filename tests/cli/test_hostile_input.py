"""Input a hostile (or careless) user gives: every case exits 2 with one line naming the field
or file and what is allowed, and leaves every file that existed byte for byte as it was.

The groups follow the issue that found them: options that mean nothing for a command, corrupt
run directories, names the file system cannot take, sweep grids that would run forever.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from jadsumo.cli.commands import main
from tests.cli.test_cli_errors import _fixture_files, _snapshot, assert_refused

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
    # an option that makes the scenario invalid is named, not the field it upsets
    (
        ["replay", "fake", "--until", "30"],
        "--until 30: does not fit the scenario: detectors.period_s = 60.0",
    ),
    (["bench", "--duration", "30"], "--duration 30: does not fit the scenario: detectors.period_s"),
    (["bench", "--duration", "nan"], "--duration nan: must be a finite number > 0"),
    (["bench", "--sweep-duration", "nan"], "--sweep-duration nan: must be a finite number > 0"),
    (["bench", "--sweep-duration", "-1"], "--sweep-duration -1.0: must be a finite number > 0"),
    (["bench", "--steps", "0.013"], "--steps 0.013: does not fit the scenario: "),
    # values the file system, SUMO or float arithmetic cannot take
    (
        ["run", "--set", "driver.step_s=0.0025"],
        "driver.step_s = 0.0025: must be a multiple of "
        "0.001 s (SUMO's time resolution) in [0.001, 1]",
    ),
    (["run", "--set", "driver.step_s=1e-300"], "driver.step_s = 1e-300: must be a multiple of"),
    (
        ["run", "--set", "estimation.flow_sd_veh_h=1e300"],
        "flow_sd_veh_h = 1e+300: must be in (0, 3600]",
    ),
    (
        ["run", "--set", "estimation.density_init_sd_veh_km=1e200"],
        "density_init_sd_veh_km = 1e+200: must be in (0, 142.9]",
    ),
    (["run", "--set", "estimation.v_fr_init_sd_mps=inf"], "expected a finite number, got inf"),
    (
        ["run", "--set", "name='" + "a" * 250 + "'"],
        "name = 'aaaaaaaaaaaaaaaaaaaa...': must be at most 120 characters, has 250",
    ),
    (["run", "newline_name.toml"], "name = 'a\\nb': must be a non-empty file name"),
    (["run", "--set", "name='../up'"], "name = '../up': must be a non-empty file name"),
    (["run", "--set", "name='a/b'"], "name = 'a/b': must be a non-empty file name"),
    (["run", "--set", "name='.'"], "name = '.': must be a non-empty file name"),
    (["run", "--set", "name='..'"], "name = '..': must be a non-empty file name"),
    # --set values and files that are not what they look like
    (["run", "--set", "seed=2\nduration_s=60.0"], "holds a line break or NUL; give one"),
    (
        ["run", "--set", "detectors.fault=nan"],
        "detectors.fault: expected one of 'none', "
        "'dropout', 'nan', 'stuck' (a string), got the float nan; quote it, e.g. "
        "detectors.fault='nan'",
    ),
    (
        ["run", "sag.net.xml"],
        "scenario: 'sag.net.xml' is not a scenario file; jadsumo expects "
        "a TOML scenario (*.toml) or a preset name (",
    ),
    (["sweep", "grid_huge.toml"], "the grid holds 100000000 cases, more than --max-runs 500"),
    (["sweep", "grid_reserved.toml"], "cases[0].name = 'summary.csv': is reserved for the files"),
    (
        ["sweep", "grid_ok.toml", "--max-runs", "1"],
        "the grid holds 2 cases, more than --max-runs 1;",
    ),
    (["sweep", "grid_ok.toml", "--max-runs", "0"], "--max-runs 0: must be >= 1"),
    (["sweep", "grid_ok.toml", "--run-timeout", "nan"], "--run-timeout nan: must be a finite"),
    (["paper", "--run-timeout", "-5"], "--run-timeout -5.0: must be a finite number of seconds"),
    (
        ["sweep", "grid_ok.toml", "--dry-run", "--out", "a_file"],
        "--out 'a_file': exists and is not",
    ),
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
    (tmp_path / "newline_name.toml").write_text('name = "a\\nb"\n', encoding="utf-8")
    (tmp_path / "sag.net.xml").write_text("<net/>\n", encoding="utf-8")
    huge = "".join(f'"seed{i}" = [{", ".join(map(str, range(10)))}]\n' for i in range(8))
    (tmp_path / "grid_huge.toml").write_text("[grid]\n" + huge, encoding="utf-8")
    (tmp_path / "grid_reserved.toml").write_text(
        '[[cases]]\nname = "summary.csv"\nseed = 2\n', encoding="utf-8"
    )
    assert_refused(argv, message, tmp_path, capsys)


# --------------------------------------------------------------------------- corrupt runs


def _corrupt(run: Path, how: str) -> None:
    import pandas as pd

    if how == "metrics-invalid":
        (run / "metrics.json").write_text("{not json", encoding="utf-8")
    elif how == "metrics-list":
        (run / "metrics.json").write_text("[1, 2]\n", encoding="utf-8")
    elif how == "detectors-column":
        det = pd.read_parquet(run / "detectors.parquet").drop(columns=["occupancy_pct"])
        det.to_parquet(run / "detectors.parquet", index=False)
    elif how == "trajectories-garbage":
        (run / "trajectories.parquet").write_bytes(b"PAR1 not really")
    elif how == "estimates-column":
        est = pd.read_parquet(run / "estimates.parquet").drop(columns=["density_veh_km"])
        est.to_parquet(run / "estimates.parquet", index=False)
    elif how.startswith("scenario:"):
        key, value = how.split(":", 1)[1].split("=")
        section, field = key.split(".")
        text = (run / "scenario.toml").read_text("utf-8")
        head, sep, tail = text.partition(f"[{section}]\n")
        lines = tail.splitlines(keepends=True)
        lines = [f"{field} = {value}\n" if ln.startswith(f"{field} =") else ln for ln in lines]
        (run / "scenario.toml").write_text(head + sep + "".join(lines), encoding="utf-8")


CORRUPT = [
    ("metrics-invalid", ["plot", "RUN"], "RUN/metrics.json: not valid JSON (JSONDecodeError)"),
    ("metrics-list", ["plot", "RUN"], "RUN/metrics.json: expected a JSON object, found list"),
    (
        "detectors-column",
        ["estimate", "RUN", "--method", "open-loop"],
        "RUN/detectors.parquet: missing column 'occupancy_pct' (not a jadsumo run table)",
    ),
    ("detectors-column", ["plot", "RUN"], "RUN/detectors.parquet: missing column 'occupancy_pct'"),
    ("trajectories-garbage", ["plot", "RUN"], "RUN/trajectories.parquet: not a readable Parquet"),
    ("trajectories-garbage", ["estimate", "RUN"], "RUN/trajectories.parquet: not a readable"),
    ("estimates-column", ["plot", "RUN"], "RUN/estimates.parquet: missing column 'density_veh_km'"),
    (
        "scenario:detectors.spacing_m=1000.0",
        ["estimate", "RUN"],
        "RUN/scenario.toml does not match RUN/detectors.parquet: 11 loops in the scenario, 21 in",
    ),
    (
        "scenario:detectors.period_s=120.0",
        ["estimate", "RUN"],
        "does not match RUN/detectors.parquet: periods end at 60..300 s, not every "
        "detectors.period_s = 120 s",
    ),
    ("scenario:detectors.spacing_m=1000.0", ["plot", "RUN"], "RUN/scenario.toml does not match"),
]


@pytest.fixture(scope="module")
def real_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("real") / "RUN"
    argv = ["run", "ci-breakdown", "--out", str(out), "--set", "duration_s=300.0", "--no-progress"]
    assert main(argv) == 0
    return out


@pytest.mark.sumo
@pytest.mark.parametrize(
    ("how", "argv", "message"), CORRUPT, ids=[f"{h} {a[0]}" for h, a, _ in CORRUPT]
)
def test_a_corrupt_run_directory_is_one_line_naming_the_file(
    how: str,
    argv: list[str],
    message: str,
    real_run: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import shutil

    shutil.copytree(real_run, tmp_path / "RUN")
    monkeypatch.chdir(tmp_path)
    _corrupt(tmp_path / "RUN", how)
    assert_refused(argv, message, tmp_path, capsys)


def test_dry_run_lists_the_runs_and_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    _fixture_files(tmp_path)
    before = _snapshot(tmp_path)
    assert main(["sweep", "grid_ok.toml", "--dry-run", "--out", "sw"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out == ["seed-1", "seed-2", "2 runs (2 cases, 0 shared no-JAD twins) into sw: "
                   "0 complete, 2 to run"]  # fmt: skip
    assert main(["paper", "--dry-run", "--out", "p"]) == 0  # the named cases at 10 seeds
    last = capsys.readouterr().out.splitlines()[-1]
    assert last == "71 runs (71 cases, 0 shared no-JAD twins) into p: 0 complete, 71 to run"
    assert main(["paper", "--dry-run", "--out", "p", "--full"]) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert last == "312 runs (312 cases, 0 shared no-JAD twins) into p: 0 complete, 312 to run"
    # sequential JAD: 3 cases at each of the 10 seeds, the oracle with a twin of its own
    assert main(["paper", "--dry-run", "--out", "p", "--full", "--sequential"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert (
        listed[-1] == "342 runs (342 cases, 0 shared no-JAD twins) into p: 0 complete, 342 to run"
    )
    assert sum(x.startswith("paper-seq-") for x in listed) == 30
    assert _snapshot(tmp_path) == before


def test_a_corrupt_sweep_lock_is_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from jadsumo.rundir import write_marker

    monkeypatch.chdir(tmp_path)
    _fixture_files(tmp_path)
    (tmp_path / "sw").mkdir()
    write_marker(tmp_path / "sw", "sweep")
    (tmp_path / "sw" / ".sweep.lock").write_bytes(b"\xff\xfe garbage")
    before = _snapshot(tmp_path)
    assert main(["sweep", "grid_ok.toml", "--out", "sw", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "jadsumo sweep: error: --out 'sw': .sweep.lock there is unreadable (not 'HOST PID'); "
        "remove it if no sweep is writing into that folder"
    )
    assert _snapshot(tmp_path) == before


def test_a_full_disk_leaves_no_half_written_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import errno

    from jadsumo.rundir import write_json

    def no_space(data: object, path: Path) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr("jadsumo.experiments.run.write_json", no_space)
    assert write_json is not no_space
    argv = ["run", "ci-breakdown", "--set", "duration_s=120.0", "--out", str(tmp_path / "r"),
            "--no-progress"]  # fmt: skip
    assert main(argv) == 1
    assert "No space left on device" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
