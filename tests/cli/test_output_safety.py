"""No command ever deletes or changes a user's files: ``--out`` writes a new directory, or
replaces one only if jadsumo wrote it (its marker names the kind) and the user asked for it.

Every refused case runs in a project folder holding the user's own files and a git repository,
next to a real (short) run directory, a sweep directory and a net folder; it must exit 2 with
one line naming the path and the way out, and leave every file byte for byte as it was.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from jadsumo.cli.commands import main
from jadsumo.rundir import MARKER, OutputRefused, atomic_dir, directory_kind, write_marker

pytestmark = pytest.mark.sumo

SHORT = ["--set", "duration_s=300.0"]


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A project folder: the user's files, a git repository, a real run, a sweep and a net."""
    root = tmp_path_factory.mktemp("project")
    (root / "notes.md").write_text("my notes\n", encoding="utf-8")
    study = root / "mystudy"
    (study / "data").mkdir(parents=True)
    (study / "data" / "measurements.csv").write_text("t,q\n0,1\n", encoding="utf-8")
    (study / "paper.tex").write_text("\\documentclass{article}\n", encoding="utf-8")
    subprocess.run(["git", "init", "-q", str(root)], check=True)
    git = ["git", "-C", str(root), "-c", "user.name=u", "-c", "user.email=u@x"]
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-qm", "mine"], check=True)
    assert main(["run", "ci-breakdown", "--out", str(root / "RUN"), *SHORT, "--no-progress"]) == 0
    assert main(["net", "--scenario", "ci-breakdown", "--out", str(root / "NET")]) == 0
    (root / "SWEEP").mkdir()
    write_marker(root / "SWEEP", "sweep")
    (root / "SWEEP" / "summary.csv").write_text("case\n", encoding="utf-8")
    (root / "grid.toml").write_text(
        'base = "ci-breakdown"\nset = ["duration_s=300.0"]\n[grid]\nseed = [1]\n', "utf-8"
    )
    (root / "empty").mkdir()
    return root


@pytest.fixture
def project(template: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = tmp_path / "project"
    shutil.copytree(template, root, symlinks=True)
    monkeypatch.chdir(root)
    return root


REFUSED = [
    # the current directory, its parent, the empty name: never
    (["run", "ci-breakdown", "--out", "."], "--out '.': is (or holds) the current directory"),
    (["run", "ci-breakdown", "--out", ""], "--out '.': is (or holds) the current directory"),
    (["run", "ci-breakdown", "--out", ".."], "--out '..': is (or holds) the current directory"),
    (["run", "ci-breakdown", "--out", ".", "--force"], "is (or holds) the current directory"),
    (["net", "--out", "."], "--out '.': is (or holds) the current directory"),
    (["sweep", "grid.toml", "--out", "."], "--out '.': is (or holds) the current directory"),
    (["paper", "--out", "."], "--out '.': is (or holds) the current directory"),
    (["estimators", "--out", "."], "--out '.': is (or holds) the current directory"),
    # a folder of the user's (files, a git repository): never, not even with --force
    (["run", "ci-breakdown", "--out", "mystudy"], "--out 'mystudy': exists and holds files"),
    (["run", "ci-breakdown", "--out", "mystudy", "--force"], "exists and holds files"),
    (["run", "ci-breakdown", "--out", "mystudy/"], "--out 'mystudy': exists and holds files"),
    (["run", "ci-breakdown", "--out", ".git"], "--out '.git': exists and holds files"),
    (["run", "ci-breakdown", "--out", "mystudy/data"], "exists and holds files"),
    (["net", "--out", "mystudy"], "--out 'mystudy': exists and holds files that jadsumo"),
    (["net", "--out", "mystudy", "--force"], "exists and holds files that jadsumo did not"),
    (["sweep", "grid.toml", "--out", "mystudy"], "--out 'mystudy': exists and holds files"),
    (["paper", "--out", "mystudy"], "--out 'mystudy': exists and holds files"),
    (["estimators", "--out", "mystudy"], "--out 'mystudy': exists and holds files"),
    (["estimate", "RUN", "--out", "mystudy"], "--out 'mystudy': exists and holds files"),
    (["estimate", "RUN", "--out", "mystudy", "--force"], "exists and holds files"),
    # a file, or a path through a file
    (["run", "ci-breakdown", "--out", "notes.md"], "--out 'notes.md': exists and is not a dir"),
    (["run", "ci-breakdown", "--out", "notes.md/sub"], "notes.md' is a file, not a directory"),
    (["net", "--out", "notes.md"], "--out 'notes.md': exists and is not a directory"),
    # another run's directory: not its estimate, not its net, nothing inside it
    (
        ["estimate", "RUN", "--method", "open-loop", "--out", "RUN"],
        "--out 'RUN': is a jadsumo run directory, not an estimate directory",
    ),
    (
        ["estimate", "RUN", "--method", "open-loop", "--out", "RUN", "--force"],
        "is a jadsumo run directory, not an estimate directory",
    ),
    (["run", "ci-breakdown", "--out", "RUN/net"], "lies inside the jadsumo run directory"),
    (["run", "ci-breakdown", "--out", "RUN/twin/x"], "lies inside the jadsumo run directory"),
    (["net", "--out", "RUN/net"], "--out 'RUN/net': lies inside the jadsumo run directory"),
    (["net", "--out", "RUN/net", "--force"], "lies inside the jadsumo run directory"),
    (["estimate", "RUN", "--out", "RUN/net/est"], "lies inside the jadsumo run directory"),
    (["sweep", "grid.toml", "--out", "RUN/sweep"], "lies inside the jadsumo run directory"),
    (["run", "ci-breakdown", "--out", "NET/run"], "lies inside the jadsumo net directory"),
    (["net", "--out", "RUN"], "--out 'RUN': is a jadsumo run directory, not a net directory"),
    (["sweep", "grid.toml", "--out", "RUN"], "is a jadsumo run directory, not a sweep directory"),
    (["estimators", "--out", "RUN"], "is a jadsumo run directory, not an estimators directory"),
    (["estimators", "--out", "RUN/est"], "lies inside the jadsumo run directory"),
    (["estimators", "--out", "SWEEP"], "is a jadsumo sweep directory, not an estimators"),
    (["run", "ci-breakdown", "--out", "SWEEP"], "is a jadsumo sweep directory, not a run"),
    (["run", "ci-breakdown", "--out", "NET", "--force"], "is a jadsumo net directory, not a run"),
    (["estimate", "RUN", "--out", "NET"], "is a jadsumo net directory, not an estimate"),
    # a run of another scenario: only with --force
    (
        ["run", "ci-breakdown", "--out", "RUN", "--set", "duration_s=360.0"],
        "holds a jadsumo run of a different scenario (duration_s: 300.0 there, 360.0 here); "
        "pass --force",
    ),
    (
        ["run", "ci-breakdown", "--out", "RUN", *SHORT, "--set", "seed=2"],
        "(seed: 1 there, 2 here); pass --force to replace it",
    ),
]


def _snapshot(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() if p.is_file() else b"<dir>"
        for p in sorted(root.rglob("*"))
    }


@pytest.mark.parametrize(("argv", "message"), REFUSED, ids=[" ".join(a) for a, _ in REFUSED])
def test_refused_output_exit_2_one_line_and_nothing_changed(
    argv: list[str], message: str, project: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = _snapshot(project)
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert _snapshot(project) == before  # nothing of theirs (or of the run's) changed


def test_the_refusal_table_is_big_and_distinct() -> None:
    assert len(REFUSED) >= 30
    assert len({tuple(a) for a, _ in REFUSED}) == len(REFUSED)


def test_a_run_of_the_same_scenario_is_kept_not_rewritten(
    project: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = _snapshot(project)
    mtime = (project / "RUN" / "trajectories.parquet").stat().st_mtime_ns
    assert main(["run", "ci-breakdown", "--out", "RUN", *SHORT, "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "RUN: a complete run of the same scenario is there; kept" in out
    assert _snapshot(project) == before
    assert (project / "RUN" / "trajectories.parquet").stat().st_mtime_ns == mtime


def test_force_replaces_a_jadsumo_run_and_only_that(project: Path) -> None:
    notes = _snapshot(project / "mystudy")
    old = (project / "RUN" / "scenario.toml").read_text("utf-8")
    argv = ["run", "ci-breakdown", "--out", "RUN", "--set", "duration_s=360.0", "--force"]
    assert main([*argv, "--no-progress"]) == 0
    new = (project / "RUN" / "scenario.toml").read_text("utf-8")
    assert "duration_s = 300.0" in old and "duration_s = 360.0" in new
    assert directory_kind(project / "RUN") == "run"
    assert directory_kind(project / "RUN" / "twin") is None  # ci-breakdown has no JAD twin
    assert _snapshot(project / "mystudy") == notes
    assert not list(project.glob(".RUN.*"))  # no temporary or old sibling left


def test_an_empty_directory_becomes_the_run(project: Path) -> None:
    assert main(["run", "ci-breakdown", "--out", "empty", *SHORT, "--no-progress"]) == 0
    assert directory_kind(project / "empty") == "run"
    assert (project / "empty" / "metrics.json").is_file()


def test_estimate_default_place_kept_then_forced(
    project: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["estimate", "RUN", "--method", "open-loop"]) == 0
    est = project / "RUN" / "estimate-open-loop"
    assert directory_kind(est) == "estimate"
    first = _snapshot(project)
    assert main(["estimate", "RUN", "--method", "open-loop"]) == 0
    assert "an estimate with the same settings is there; kept" in capsys.readouterr().out
    assert _snapshot(project) == first
    argv = ["estimate", "RUN", "--method", "open-loop", "--set", "ctm.v_fr_mps=25.0"]
    assert main(argv) == 2
    assert "holds a jadsumo estimate of a different scenario" in capsys.readouterr().err
    assert main([*argv, "--force"]) == 0
    assert "v_fr_mps = 25.0" in (est / "scenario.toml").read_text("utf-8")


def test_net_regenerates_its_own_folder_but_not_a_user_file_in_it(
    project: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    net = project / "NET"
    assert main(["net", "--scenario", "ci-breakdown", "--out", "NET"]) == 0
    (net / "my.sumocfg").write_text("<configuration/>\n", encoding="utf-8")
    before = _snapshot(project)
    assert main(["net", "--scenario", "ci-breakdown", "--out", "NET"]) == 2
    err = capsys.readouterr().err
    assert "also holds files jadsumo net did not write (my.sumocfg); move them" in err
    assert _snapshot(project) == before
    assert main(["net", "--scenario", "ci-breakdown", "--out", "NET", "--force"]) == 0
    assert not (net / "my.sumocfg").exists()
    assert directory_kind(net) == "net"


def test_the_committed_sumo_net_is_a_net_folder() -> None:
    repo_net = Path(__file__).resolve().parents[2] / "sumo_net"
    assert directory_kind(repo_net) == "net"


def test_a_directory_written_meanwhile_by_another_process_is_kept(tmp_path: Path) -> None:
    final = tmp_path / "out"
    with pytest.raises(OutputRefused, match="holds a run directory of jadsumo's already"):
        with atomic_dir(final, "run") as tmp:
            (tmp / "mine.txt").write_text("this process\n", encoding="utf-8")
            final.mkdir()  # the other writer finished first
            (final / "theirs.txt").write_text("other process\n", encoding="utf-8")
            write_marker(final, "run")
    assert sorted(p.name for p in final.iterdir()) == [MARKER, "theirs.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # the temporary is gone


def test_a_user_folder_appearing_meanwhile_is_never_replaced(tmp_path: Path) -> None:
    final = tmp_path / "out"
    with pytest.raises(OutputRefused, match="exists and holds files that jadsumo did not write"):
        with atomic_dir(final, "run", replace=True) as tmp:
            (tmp / "mine.txt").write_text("this process\n", encoding="utf-8")
            final.mkdir()
            (final / "user.txt").write_text("the user's\n", encoding="utf-8")
    assert [p.name for p in final.iterdir()] == ["user.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_a_sweep_into_a_run_folder_of_its_own_resumes(project: Path) -> None:
    assert main(["sweep", "grid.toml", "--out", "SW", "--jobs", "1", "--no-progress"]) == 0
    assert directory_kind(project / "SW") == "sweep"
    runs = [p for p in (project / "SW").iterdir() if p.is_dir()]
    assert runs and all(directory_kind(r) == "run" for r in runs)
    before = _snapshot(project / "SW")
    assert main(["sweep", "grid.toml", "--out", "SW", "--jobs", "1", "--no-progress"]) == 0
    after = _snapshot(project / "SW")
    assert {k for k in after if k.endswith(".parquet") and "/" in k} == {
        k for k in before if k.endswith(".parquet") and "/" in k
    }
    for key, data in before.items():
        if key.endswith("trajectories.parquet"):
            assert after[key] == data  # the complete run was kept, not run again
