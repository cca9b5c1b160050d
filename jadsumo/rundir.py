"""Run directories that are complete or absent.

Everything is written into a hidden temporary sibling ``.<name>.tmp-<pid>``; only when all files
are there is it renamed to its final name. On any error the temporary directory is removed.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pandas as pd
import tomli_w


@contextmanager
def atomic_dir(final: Path) -> Iterator[Path]:
    """Yield a temporary directory that becomes ``final`` when the block succeeds.

    An existing ``final`` is replaced only after the new one is complete.
    """
    final = final.resolve()
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / f".{final.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if final.exists():
        old = final.parent / f".{final.name}.old-{os.getpid()}"
        final.rename(old)
        tmp.rename(final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(final)


def write_parquet(df: pd.DataFrame, path: Path) -> None:
    """Parquet without the pandas index; deterministic for identical frames."""
    df.to_parquet(path, index=False, engine="pyarrow", compression="zstd")


def write_json(data: dict[str, Any], path: Path) -> None:
    path.write_text(json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n", "utf-8")


def write_toml(data: dict[str, Any], path: Path) -> None:
    path.write_text(tomli_w.dumps(data), encoding="utf-8")


def require_run_dir(path: Path, needs: tuple[str, ...] = ("scenario.toml",)) -> Path:
    """Check that ``path`` is a finished run directory; raise FileNotFoundError otherwise."""
    if not path.is_dir():
        raise FileNotFoundError(f"RUN_DIR {str(path)!r}: not a directory")
    for name in needs:
        if not (path / name).is_file():
            raise FileNotFoundError(
                f"RUN_DIR {str(path)!r}: missing {name} (not a finished jadsumo run directory)"
            )
    return path
