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
