"""Output directories that are complete or absent, and never someone else's files.

Everything is written into a hidden temporary sibling ``.<name>.tmp-<pid>``; only when all files
are there is it renamed to its final name. On any error the temporary directory is removed.

Every directory jadsumo writes carries a marker file, :data:`MARKER`, naming its kind (``run``,
``estimate``, ``net``, ``sweep``, ``estimators``). :func:`claim_output` decides whether a path
may be written:

- a path that does not exist, or an empty directory: yes;
- a directory holding files but no marker (the user's own folder, ``.``, a git repository): never;
- a jadsumo directory of another kind, or any path inside a ``run``/``estimate``/``net``
  directory (``--out RUN/net``), or the current directory or one that holds it: never (the one
  exception is an estimate's documented place, ``RUN/estimate-<method>``);
- a jadsumo directory of the same kind: only when the caller says so (``--force``, or a rule of
  the command such as "a run of the same resolved scenario is kept").

A refusal raises :class:`OutputRefused` before anything is written (exit status 2 on the CLI).
"""

from __future__ import annotations

import errno
import json
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd
import tomli_w

if TYPE_CHECKING:
    import pandas as pd

#: the file that names what kind of jadsumo directory holds it
MARKER = ".jadsumo"
KINDS = ("run", "estimate", "net", "sweep", "estimators")
#: kinds whose directories no other output may be written into
_SEALED = ("run", "estimate", "net")


class OutputRefused(Exception):
    """An output path that jadsumo will not write (the user's files, another run's folder)."""


def directory_kind(path: Path) -> str | None:
    """The kind named by ``path``'s marker, or None if ``path`` is no jadsumo directory."""
    try:
        doc = json.loads((path / MARKER).read_text("utf-8"))
    except (OSError, ValueError):
        return None
    kind = doc.get("kind") if isinstance(doc, dict) else None
    return kind if kind in KINDS else None


def write_marker(path: Path, kind: str) -> None:
    """Mark ``path`` as a jadsumo directory of ``kind`` (deterministic bytes)."""
    (path / MARKER).write_text(json.dumps({"kind": kind, "written_by": "jadsumo"}) + "\n", "utf-8")


def _a(word: str) -> str:
    return f"{'an' if word[0] in 'aeiou' else 'a'} {word}"


def _is_empty_dir(path: Path) -> bool:
    """An empty directory, or one that another writer moved away while we looked (nothing
    left to protect there)."""
    try:
        return path.is_dir() and next(path.iterdir(), None) is None
    except FileNotFoundError:  # renamed by a concurrent writer between the two calls
        return True


def claim_output(final: Path, kind: str, *, replace: bool = False, option: str = "--out") -> None:
    """Raise :class:`OutputRefused` unless jadsumo may write a ``kind`` directory at ``final``.

    ``replace``: the caller allows replacing an existing jadsumo directory of the same kind.
    """
    shown = f"{option} {str(final)!r}"
    path = final.resolve()
    cwd = Path.cwd().resolve()
    if path == cwd or path in cwd.parents:
        raise OutputRefused(f"{shown}: is (or holds) the current directory; name a new directory")
    for parent in path.parents:
        sealed = directory_kind(parent)
        if sealed in _SEALED:
            documented = kind == "estimate" and sealed == "run" and parent == path.parent
            if not documented:
                raise OutputRefused(
                    f"{shown}: lies inside the jadsumo {sealed} directory {str(parent)!r}; "
                    "choose a path outside it"
                )
        elif parent.exists() and not parent.is_dir():
            raise OutputRefused(f"{shown}: {str(parent)!r} is a file, not a directory")
    if not path.exists() and not path.is_symlink():
        return
    if not path.is_dir() or path.is_symlink():
        raise OutputRefused(f"{shown}: exists and is not a directory; name a new directory")
    if _is_empty_dir(path):
        return
    found = directory_kind(path)
    if found is None and not path.exists():
        return  # another writer moved it away meanwhile: nothing there to protect
    if found is None:
        raise OutputRefused(
            f"{shown}: exists and holds files that jadsumo did not write; nothing was changed, "
            "name a new or empty directory"
        )
    if found != kind:
        raise OutputRefused(
            f"{shown}: is a jadsumo {found} directory, not {_a(kind)} directory; "
            "name another directory"
        )
    if not replace:
        raise OutputRefused(
            f"{shown}: holds {_a(kind)} directory of jadsumo's already; pass --force to "
            "replace it, or name another directory"
        )


@contextmanager
def atomic_dir(final: Path, kind: str, *, replace: bool = False) -> Iterator[Path]:
    """Yield a temporary directory that becomes the ``kind`` directory ``final`` on success.

    :func:`claim_output` is checked first (nothing is written if it refuses) and again just
    before the rename, so a directory another process wrote meanwhile is never replaced unless
    ``replace`` allows it. An existing ``final`` is replaced only after the new one is complete.
    """
    claim_output(final, kind, replace=replace)
    final = final.resolve()
    final.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(final)
    tmp = final.parent / f".{final.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        yield tmp
        write_marker(tmp, kind)
        _commit(tmp, final, kind, replace)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def remove_stale_temporaries(final: Path) -> list[Path]:
    """Remove what writers of ``final`` that no longer run left beside it (killed with
    SIGKILL, a lost machine): ``.<name>.tmp-<pid>`` and ``.<name>.old-<pid>`` whose process is
    gone. Live writers' temporaries are kept. Returns what was removed."""
    removed = []
    for p in final.parent.glob(f".{final.name}.*-*"):
        stem, _, pid = p.name.rpartition("-")
        if stem not in (f".{final.name}.tmp", f".{final.name}.old") or not pid.isdigit():
            continue
        if int(pid) != os.getpid() and not pid_alive(int(pid)):
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
            removed.append(p)
    return removed


_RACE = (errno.ENOTEMPTY, errno.EEXIST, errno.ENOENT)


def _lost_race(final: Path) -> OutputRefused:
    return OutputRefused(
        f"--out {str(final)!r}: another process wrote it while this one ran; its result is "
        "kept, this one is discarded"
    )


def _commit(tmp: Path, final: Path, kind: str, replace: bool) -> None:
    if final.exists() and not _is_empty_dir(final):
        claim_output(final, kind, replace=replace)  # written by someone else meanwhile?
        old = final.parent / f".{final.name}.old-{os.getpid()}"
        try:
            final.rename(old)
        except OSError as exc:  # another writer moved it first
            if exc.errno in _RACE:
                raise _lost_race(final) from None
            raise
        try:
            tmp.rename(final)
        except OSError as exc:
            if exc.errno in _RACE:
                shutil.rmtree(old, ignore_errors=True)  # the other writer's result stands
                raise _lost_race(final) from None
            old.rename(final)  # put the previous one back
            raise
        shutil.rmtree(old, ignore_errors=True)
        return
    try:
        tmp.rename(final)  # onto nothing, or onto an empty directory
    except OSError as exc:
        if exc.errno in _RACE:
            raise _lost_race(final) from None
        raise


def claim_collection_dir(out_dir: Path, kind: str = "sweep") -> None:
    """Make ``out_dir`` a directory of many runs, ``kind`` ``sweep`` or ``estimators`` (new,
    empty or already one of that kind, resumed); refuse anything else."""
    claim_output(out_dir, kind, replace=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    if directory_kind(out_dir) is None:
        write_marker(out_dir, kind)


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


def write_atomic(path: Path, data: bytes) -> None:
    """Write a file by rename, so a reader never sees half of it (temporaries of writers that
    died are removed first; on any error this one's is)."""
    remove_stale_temporaries(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def save_figure(fig: Any, path: Path, dpi: int) -> None:
    """A matplotlib figure as a PNG file, written atomically like every other output."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    write_atomic(path, buf.getvalue())


class RunDataError(ValueError):
    """A run directory's file that cannot be used: unreadable, or not what jadsumo writes there
    (exit status 2: the message names the file and what is wrong)."""


#: the columns every reader of a run's tables relies on (tables may hold more)
TABLE_COLUMNS: dict[str, tuple[str, ...]] = {
    "trajectories.parquet": ("t_s", "vehicle", "pos_m", "speed_mps", "accel_mps2", "is_abv"),
    "detectors.parquet": ("t_s", "detector", "pos_m", "flow_veh_h", "occupancy_pct", "speed_mps"),
    "estimates.parquet": ("t_s", "cell", "density_veh_km", "true_density_veh_km"),
    "parameters.parquet": ("t_s", "v_fr_mps", "rho_cr_nor_veh_km", "rho_cr_sag_veh_km"),
    "predictions.parquet": ("t_s", "shadow_pos_m", "t_ep_s"),
    "abv.parquet": ("t_s", "pos_m", "speed_mps", "v_cmd_mps", "mode"),
    "travel_times.parquet": ("vehicle", "depart_s", "arrive_s", "travel_time_s", "fuel_ml"),
}


def read_table(path: Path, columns: list[str] | None = None) -> pd.DataFrame:
    """A run's Parquet table, checked: readable, and holding the columns of
    :data:`TABLE_COLUMNS` (or ``columns``, which are then the ones read). Raises
    :class:`RunDataError` naming the file."""
    import pandas as pd

    need = list(columns) if columns is not None else list(TABLE_COLUMNS.get(path.name, ()))
    try:
        import pyarrow.parquet as pq

        have = pq.read_schema(path).names
    except (OSError, ValueError) as exc:
        raise RunDataError(f"{path}: not a readable Parquet table ({type(exc).__name__})") from None
    missing = [c for c in need if c not in have]
    if missing:
        raise RunDataError(f"{path}: missing column {missing[0]!r} (not a jadsumo run table)")
    try:
        return pd.read_parquet(path, columns=columns)
    except (OSError, ValueError) as exc:
        raise RunDataError(f"{path}: not a readable Parquet table ({type(exc).__name__})") from None


def read_metrics(path: Path) -> dict[str, Any]:
    """A run's ``metrics.json`` as a dict; :class:`RunDataError` naming the file otherwise."""
    try:
        data = json.loads(path.read_text("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise RunDataError(f"{path}: not valid JSON ({type(exc).__name__})") from None
    if not isinstance(data, dict):
        raise RunDataError(f"{path}: expected a JSON object, found {type(data).__name__}")
    return data
