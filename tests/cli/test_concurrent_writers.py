"""Many writers of the same output directory at once: one complete directory at the end, a
clear refusal for each of the others, and no temporary left behind (not one OSError)."""

from __future__ import annotations

import multiprocessing as mp
import time
from pathlib import Path

import pytest

from jadsumo.rundir import MARKER, OutputRefused, atomic_dir, write_atomic

N_WRITERS = 24


def _write(final: str, k: int, replace: bool, start: float) -> str:
    while time.monotonic() < start:  # all begin together
        time.sleep(0.001)
    try:
        with atomic_dir(Path(final), "run", replace=replace) as tmp:
            for i in range(20):
                (tmp / f"part{i}.txt").write_text(f"writer {k}\n", encoding="utf-8")
            time.sleep(0.002 * (k % 5))
        return "ok"
    except OutputRefused as exc:
        return f"refused: {exc}"
    except Exception as exc:  # what must never happen
        return f"ERROR {type(exc).__name__}: {exc}"


def _write_file(path: str, k: int, start: float) -> str:
    while time.monotonic() < start:
        time.sleep(0.001)
    try:
        write_atomic(Path(path), f"writer {k}\n".encode() * 1000)
        return "ok"
    except Exception as exc:
        return f"ERROR {type(exc).__name__}: {exc}"


def _run_all(target, args_of):  # type: ignore[no-untyped-def]
    ctx = mp.get_context("fork")
    start = time.monotonic() + 1.0
    with ctx.Pool(8) as pool:
        return pool.starmap(target, [(*args_of(k), start) for k in range(N_WRITERS)])


@pytest.mark.parametrize("replace", [False, True])
def test_concurrent_writers_of_one_directory(tmp_path: Path, replace: bool) -> None:
    final = tmp_path / "out"
    results = _run_all(_write, lambda k: (str(final), k, replace))
    assert not [r for r in results if r.startswith("ERROR")], results
    ok = [r for r in results if r == "ok"]
    if not replace:
        assert len(ok) == 1  # the first to finish; the others are told, their work discarded
        assert all("another process wrote it" in r or "already" in r for r in results if r != "ok")
    assert ok
    files = sorted(p.name for p in final.iterdir())
    assert files == sorted([MARKER, *(f"part{i}.txt" for i in range(20))])
    writers = {(final / f"part{i}.txt").read_text() for i in range(20)}
    assert len(writers) == 1  # one writer's complete directory, not a mixture
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporaries left


def test_concurrent_writers_of_one_file(tmp_path: Path) -> None:
    path = tmp_path / "summary.csv"
    results = _run_all(_write_file, lambda k: (str(path), k))
    assert results == ["ok"] * N_WRITERS
    text = path.read_text()
    assert len(set(text.splitlines())) == 1 and len(text.splitlines()) == 1000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.csv"]


def test_a_directory_moved_away_while_it_is_checked_is_nothing_to_protect(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The two windows the concurrent writers above hit now and then (a writer with --force
    renames ``out`` away between another's checks): once between ``is_dir`` and listing it,
    once between listing it and reading its marker. Neither is an error or a false refusal."""
    import jadsumo.rundir as rundir

    out = tmp_path / "out"
    out.mkdir()
    rundir.write_marker(out, "run")
    (out / "part0.txt").write_text("x", encoding="utf-8")
    real_iterdir = Path.iterdir

    def vanished(self: Path):  # type: ignore[no-untyped-def]
        if self == out.resolve():
            raise FileNotFoundError(2, "No such file or directory", str(self))
        return real_iterdir(self)

    monkeypatch.setattr(Path, "iterdir", vanished)
    rundir.claim_output(out, "run", replace=True)  # listed after it was moved: no error
    monkeypatch.setattr(Path, "iterdir", real_iterdir)
    real_kind = rundir.directory_kind

    def moved_then_read(path: Path) -> str | None:
        if path == out.resolve() and path.exists():
            path.rename(tmp_path / ".out.old-1")  # the other writer's rename
        return real_kind(path)

    monkeypatch.setattr(rundir, "directory_kind", moved_then_read)
    rundir.claim_output(out, "run", replace=True)  # not "holds files jadsumo did not write"
