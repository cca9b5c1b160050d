"""Sweeps: a grid of scenarios, their shared no-JAD twins, execution with resume, a summary.

A grid file (TOML)::

    base = "paper-proper-da"          # a preset or a scenario file (relative to this file)
    set = ["duration_s=3600.0"]       # optional: overrides applied to every case
    [grid]                            # the cartesian product of these lists ...
    "ctm.v_fr_mps" = [24.0, 27.0, 30.0]
    seed = [1, 2]
    # ... or an explicit list of cases instead of [grid]:
    # [[cases]]
    # name = "ue"                     # optional
    # "ctm.v_fr_mps" = 30.0

Every case is resolved and validated before anything runs, so a bad grid writes nothing. A JAD
case is scored against a no-JAD twin (same truth, the AbV driving by IDM+); cases whose truths
are identical share one twin, run once: the truth does not depend on the estimator, the CTM, the
loops' noise and faults or the controller's settings (``truth_key``). A case that is itself a
no-JAD run of the same truth serves as the twin.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
import socket
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from jadsumo.executors import Executor, Result, Run, by_name
from jadsumo.rundir import OutputRefused, claim_output, claim_sweep_dir
from jadsumo.scenario import (
    CTM,
    JAD,
    Detectors,
    Estimation,
    Scenario,
    ScenarioError,
    first_difference,
    load_scenario,
)

GRID_KEYS = ("base", "set", "grid", "cases", "name")
#: the metrics.json keys copied into a sweep's summary (when the run has them)
SUMMARY_METRICS = (
    "att_s",
    "afc_ml",
    "n_vehicles",
    "tts_veh_h",
    "delay_veh_h",
    "tts_total_veh_h",
    "delay_total_veh_h",
    "abv_travel_time_s",
    "abv_stops",
    "abv_fuel_ml",
    "density_rmse_veh_km",
    "density_rmse_congested_veh_km",
    "v_fr_final_mps",
    "rho_cr_nor_final_veh_km",
    "rho_cr_sag_final_veh_km",
    "wall_s",
)
#: what jad_metrics adds for a JAD case, scored against its twin
JAD_METRICS = (
    "outcome",
    "arrival_error_s",
    "t_ep_true_s",
    "t_ep_final_s",
    "abv_min_speed_mps",
    "plan_error_s",
    "abv_held_up_s",
    "delta_att_s",
    "delta_afc_ml",
    "delta_att_vehicles",
    "delta_tts_veh_h",
    "delta_delay_total_veh_h",
    "abv_travel_time_nj_s",
    "abv_stops_nj",
)


class SweepError(ScenarioError):
    """A bad grid or output folder (exit status 2, nothing written)."""


@dataclass(frozen=True)
class SweepCase:
    """One case of a sweep: its name, resolved scenario and the grid values that made it."""

    name: str
    scenario: Scenario
    values: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class Plan:
    """What a sweep runs: the cases plus the twins they need, and which twin scores which case."""

    cases: tuple[SweepCase, ...]
    runs: tuple[Run, ...]
    twin_of: dict[str, str]


# --------------------------------------------------------------------------- the grid file


def _flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"ctm": {"v_fr_mps": 1}}`` and ``{"ctm.v_fr_mps": 1}`` both become the dotted form."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        full = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, f"{full}."))
        else:
            out[full] = value
    return out


def _toml_value(value: Any) -> str:
    """A value as TOML text for a ``--set`` override."""
    import tomli_w

    return tomli_w.dumps({"v": value}).split("=", 1)[1].strip()


def _override(key: str, value: Any) -> str:
    return f"{key}={_toml_value(value)}"


def _short(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, str) else value
    return "".join(c if c.isalnum() or c in ".-_" else "_" for c in text)


def case_name(values: dict[str, Any]) -> str:
    """A readable, file-system-safe run name from the grid values, e.g. ``v_fr_mps-24.0_seed-2``."""
    shorts = [k.rsplit(".", 1)[-1] for k in values]
    keys = shorts if len(set(shorts)) == len(shorts) else list(values)
    name = "_".join(f"{k}-{_short(v)}" for k, v in zip(keys, values.values(), strict=True))
    if len(name) > 120 or not name:
        digest = hashlib.sha1(json.dumps(values, sort_keys=True).encode()).hexdigest()[:10]
        name = f"case-{digest}"
    return name


def load_grid(path: Path) -> list[SweepCase]:
    """Read and expand a grid file into validated cases (raises :class:`SweepError`)."""
    where = str(path)
    if not path.is_file():
        raise SweepError(f"GRID {where!r}: no such file")
    try:
        data = tomllib.loads(path.read_text("utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(f"GRID {where!r}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"GRID {where!r}: malformed TOML: {exc}") from None
    return expand_grid(data, path.parent, where)


def expand_grid(data: dict[str, Any], root: Path, where: str = "GRID") -> list[SweepCase]:
    """Expand the grid's data (see the module docstring) into validated cases."""
    unknown = sorted(set(data) - set(GRID_KEYS))
    if unknown:
        raise SweepError(f"{where}: {unknown[0]}: unknown key; allowed: {', '.join(GRID_KEYS)}")
    base = data.get("base", "default")
    if not isinstance(base, str):
        raise SweepError(f"{where}: base = {base!r}: must be a preset name or a scenario file")
    if base.endswith(".toml") and not Path(base).is_absolute():
        base = str(root / base)
    common = data.get("set", [])
    if not isinstance(common, list) or not all(isinstance(s, str) for s in common):
        raise SweepError(f"{where}: set: must be a list of 'section.key=value' strings")
    if ("grid" in data) == ("cases" in data):
        raise SweepError(f"{where}: give exactly one of [grid] (cartesian) or [[cases]] (a list)")
    combos: list[tuple[str | None, dict[str, Any]]] = []
    if "grid" in data:
        if not isinstance(data["grid"], dict) or not data["grid"]:
            raise SweepError(f"{where}: [grid]: must be a table of field = [values, ...]")
        grid = _flatten(data["grid"])
        for key, values in grid.items():
            if not isinstance(values, list) or not values:
                raise SweepError(
                    f"{where}: grid.{key} = {values!r}: must be a non-empty list of values"
                )
        for combo in itertools.product(*grid.values()):
            combos.append((None, dict(zip(grid, combo, strict=True))))
    else:
        if not isinstance(data["cases"], list) or not data["cases"]:
            raise SweepError(f"{where}: [[cases]]: must be a non-empty array of tables")
        for i, entry in enumerate(data["cases"]):
            if not isinstance(entry, dict):
                raise SweepError(f"{where}: cases[{i}]: must be a table of field = value")
            entry = dict(entry)
            name = entry.pop("name", None)
            if name is not None and (not isinstance(name, str) or not _safe_name(name)):
                raise SweepError(
                    f"{where}: cases[{i}].name = {name!r}: must be a non-empty name of "
                    "letters, digits, '.', '-', '_'"
                )
            combos.append((name, _flatten(entry)))
    cases: list[SweepCase] = []
    for i, (name, values) in enumerate(combos):
        label = name or (case_name(values) if values else f"case-{i:03d}")
        overrides = [*common, *(_override(k, v) for k, v in values.items()), f"name='{label}'"]
        try:
            scenario = load_scenario(base, overrides)
        except ScenarioError as exc:
            raise SweepError(f"{where}: case {label!r}: {exc}") from None
        cases.append(SweepCase(label, scenario, tuple(values.items())))
    names = [c.name for c in cases]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise SweepError(f"{where}: case name {dupes[0]!r} appears more than once")
    return cases


def _safe_name(name: str) -> bool:
    return bool(name) and not name.startswith(".") and all(c.isalnum() or c in ".-_" for c in name)


# --------------------------------------------------------------------------- twins


def truth_key(s: Scenario) -> str:
    """A digest of what the uncontrolled truth of ``s`` depends on.

    The twin of a JAD run is the same scenario with the controller off. Its traffic does not
    depend on the estimator, the CTM, the loops' noise and faults or the controller settings,
    so those are reset to their defaults before hashing (the AbV and its departure stay).
    """
    data = _twin(s).to_dict()
    data.pop("name")
    return hashlib.sha1(json.dumps(data, sort_keys=True).encode()).hexdigest()[:10]


def _twin(s: Scenario) -> Scenario:
    """The no-JAD twin of ``s``, with the truth-neutral sections reset (see truth_key)."""
    jad = dataclasses.replace(JAD(), abv=s.jad.abv, abv_depart_s=s.jad.abv_depart_s, enabled=False)
    twin = dataclasses.replace(
        s, ctm=CTM(), estimation=Estimation(), detectors=Detectors(), jad=jad, name=s.name
    )
    try:
        return twin.replace({})  # validated: the defaults may not fit an unusual road
    except ScenarioError:
        return s.replace({"jad.enabled": False})


def plan(cases: list[SweepCase]) -> Plan:
    """The runs of a sweep: every case, plus one shared twin per distinct truth of JAD cases.

    JAD cases are run without their own twin (``jad.twin = false``) and scored against the
    shared one; a no-JAD case with the AbV on the road is used as the twin of its truth.
    """
    twins: dict[str, str] = {}
    for c in cases:
        if not c.scenario.jad.enabled and c.scenario.jad.abv:
            twins.setdefault(truth_key(c.scenario), c.name)
    runs = []
    twin_of: dict[str, str] = {}
    extra: dict[str, Run] = {}
    for c in cases:
        s = c.scenario
        if s.jad.enabled:
            key = truth_key(s)
            if key not in twins:
                name = f"twin-{key}"
                twins[key] = name
                extra[name] = Run(name, _twin(s).replace({"name": name}))
            twin_of[c.name] = twins[key]
            s = s.replace({"jad.twin": False})
        runs.append(Run(c.name, s))
    clash = {r.name for r in runs} & set(extra)
    if clash:
        raise SweepError(f"case name {sorted(clash)[0]!r} is reserved for a twin")
    return Plan(tuple(cases), (*extra.values(), *runs), twin_of)


# --------------------------------------------------------------------------- running


def check_out_dir(out_dir: Path, runs: tuple[Run, ...]) -> None:
    """Refuse a folder that is not a sweep directory (the user's own files, a run), and one
    whose complete runs were made from other scenarios. Raises before anything is written."""
    try:
        claim_output(out_dir, "sweep", replace=True)
    except OutputRefused as exc:
        raise SweepError(str(exc)) from None
    for run in runs:
        done = out_dir / run.name
        if not (done / "metrics.json").is_file():
            continue
        try:
            old = load_scenario(done / "scenario.toml").to_dict()
        except ScenarioError as exc:
            raise SweepError(f"--out {str(out_dir)!r}: run {run.name!r}: {exc}") from None
        new = run.scenario.to_dict()
        diff = first_difference(old, new)
        if diff is not None:
            raise SweepError(
                f"--out {str(out_dir)!r}: run {run.name!r} exists with a different scenario "
                f"({diff}); use another --out or remove that run directory"
            )


LOCK_NAME = ".sweep.lock"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


@contextmanager
def sweep_lock(out_dir: Path) -> Iterator[None]:
    """One sweep at a time per folder: ``out_dir/.sweep.lock`` holds the host and pid.

    A lock left by a process that no longer runs on this host is taken over; a live one (or one
    from another host, whose process cannot be checked) is refused with :class:`SweepError`.
    """
    lock = out_dir / LOCK_NAME
    me = f"{socket.gethostname()} {os.getpid()}"
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                host, pid = lock.read_text("utf-8").split()
            except (OSError, ValueError):
                host, pid = "?", "-1"
            stale = host == socket.gethostname() and not _pid_alive(int(pid))
            if not stale:
                raise SweepError(
                    f"--out {str(out_dir)!r}: another sweep is writing into it (pid {pid} on "
                    f"{host}); wait for it, or remove {LOCK_NAME} there if that process is gone"
                ) from None
            lock.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as f:
            f.write(me + "\n")
        break
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)


def execute(p: Plan, out_dir: Path, executor: Executor, progress: bool = True) -> list[Result]:
    """Run what is not complete yet; complete runs are reported as skipped, not run.

    Holds :func:`sweep_lock` on ``out_dir`` while it runs, so two sweeps cannot write into
    the same folder at once.
    """
    check_out_dir(out_dir, p.runs)
    todo = [r for r in p.runs if not (out_dir / r.name / "metrics.json").is_file()]
    skipped = [{"case": r.name, "status": "skipped (complete)"} for r in p.runs if r not in todo]
    results: list[Result] = []
    if todo:
        claim_sweep_dir(out_dir)
        with sweep_lock(out_dir):
            results = executor.map(todo, out_dir, progress)
    return by_name([*skipped, *results])


def summarise(out_dir: Path, p: Plan, results: list[Result] | None = None) -> pd.DataFrame:
    """One row per case: its grid values, status, metrics and (JAD cases) the scored outcome."""
    from jadsumo.runner import jad_metrics

    status = {r["case"]: r for r in results or []}
    rows = []
    for c in p.cases:
        run = out_dir / c.name
        row: dict[str, Any] = {"case": c.name, **dict(c.values)}
        row["jad"] = c.scenario.jad.enabled
        row["da"] = c.scenario.estimation.method == "ekf"
        row["twin"] = p.twin_of.get(c.name)
        row["v_fr_ini_mps"] = c.scenario.ctm.v_fr_mps
        row["rho_cr_nor_ini_veh_km"] = c.scenario.ctm.rho_cr_nor_veh_km
        row["rho_cr_sag_ini_veh_km"] = c.scenario.ctm.rho_cr_sag_veh_km
        r = status.get(c.name, {})
        complete = (run / "metrics.json").is_file()
        row["status"] = "complete" if complete else r.get("status", "missing")
        row["error"] = r.get("error")
        if complete:
            m = json.loads((run / "metrics.json").read_text())
            row.update({k: m.get(k) for k in SUMMARY_METRICS})
            twin = p.twin_of.get(c.name)
            if twin is not None and (out_dir / twin / "metrics.json").is_file():
                j = jad_metrics(c.scenario, run, out_dir / twin)
                row.update({k: j.get(k) for k in JAD_METRICS})
        rows.append(row)
    return pd.DataFrame(rows)


def write_atomic(path: Path, data: bytes) -> None:
    """Write a file by rename, so a reader never sees half of it."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_summary(out_dir: Path, summary: pd.DataFrame, results: list[Result]) -> None:
    """``summary.csv``, ``summary.parquet`` and ``runs.json`` (each run's status and error)."""
    import io

    write_atomic(out_dir / "summary.csv", summary.to_csv(index=False).encode())
    buf = io.BytesIO()
    summary.to_parquet(buf, index=False)
    write_atomic(out_dir / "summary.parquet", buf.getvalue())
    slim = [{k: v for k, v in r.items() if k != "traceback"} for r in results]
    write_atomic(out_dir / "runs.json", (json.dumps(slim, indent=2) + "\n").encode())
