"""Sweep grids: a grid file expanded into validated cases, their shared no-JAD
twins, and the plan that runs them (:mod:`jadsumo.experiments.sweep` executes it).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from jadsumo.experiments.prefix import shares_prefix
from jadsumo.experiments.seeds import parse_seeds, seeded_name
from jadsumo.experiments.worker import Run
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.model_sections import CTM, JAD, Estimation
from jadsumo.scenario.schema import Detectors, Scenario

GRID_KEYS = ("base", "set", "grid", "cases", "name", "seeds")


class SweepError(ScenarioError):
    """A bad grid or output folder (exit status 2, nothing written)."""


@dataclass(frozen=True)
class SweepCase:
    """One case of a sweep: its name, resolved scenario and the grid values that made it.

    ``base_case``: the case this one replicates at another seed (its name without the
    ``-s<seed>`` suffix); None for a case that is not a replication.
    """

    name: str
    scenario: Scenario
    values: tuple[tuple[str, Any], ...] = ()
    base_case: str | None = None


@dataclass(frozen=True)
class Plan:
    """What a sweep runs: the cases plus the twins they need, and which twin scores which case."""

    cases: tuple[SweepCase, ...]
    runs: tuple[Run, ...]
    twin_of: dict[str, str]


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


MAX_RUNS = 500
"""The most cases a grid may expand to unless the caller allows more (``--max-runs``): about
an hour of 60-s runs on 2 cores, 4 hours at the paper's full length. Counted before anything is
expanded, so a grid of millions is refused at once instead of filling the memory."""

#: names a case cannot have: the files a sweep or the paper set writes beside the runs
RESERVED_NAMES = frozenset(
    {"summary.csv", "summary.parquet", "runs.json", "RESULTS.md", "fig6_benefits.png",
     "fig_sensitivity.png", "twin", "estimators"}
)  # fmt: skip
RESERVED_SUFFIXES = (".csv", ".parquet", ".json", ".md", ".png", ".lock", ".tmp")
MAX_NAME_CHARS = 120


def check_case_name(name: str) -> str | None:
    """What is wrong with ``name`` as a case (run directory) name, or None: letters, digits,
    ``.``, ``-``, ``_``, not starting with ``.``, at most :data:`MAX_NAME_CHARS` characters,
    and not a name (or suffix) of the files the sweep writes (:data:`RESERVED_NAMES`)."""
    if not _safe_name(name):
        return "must be a non-empty name of letters, digits, '.', '-', '_' (not starting with '.')"
    if len(name) > MAX_NAME_CHARS:
        return f"must be at most {MAX_NAME_CHARS} characters, has {len(name)}"
    if name in RESERVED_NAMES or name.endswith(RESERVED_SUFFIXES) or name.startswith("fig5_"):
        return "is reserved for the files a sweep writes (summary, runs.json, RESULTS.md, figures)"
    return None


def grid_size(data: dict[str, Any]) -> int:
    """How many cases a grid's ``[grid]`` (product of the list lengths) or ``[[cases]]``
    (their number) holds, without expanding it; 0 if neither is a usable table or list."""
    if isinstance(data.get("grid"), dict):
        size = 1
        for values in _flatten(data["grid"]).values():
            size *= len(values) if isinstance(values, list) else 1
        return size
    cases = data.get("cases")
    return len(cases) if isinstance(cases, list) else 0


def load_grid(path: Path, max_runs: int = MAX_RUNS) -> list[SweepCase]:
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
    return expand_grid(data, path.parent, where, max_runs)


def expand_grid(
    data: dict[str, Any], root: Path, where: str = "GRID", max_runs: int = MAX_RUNS
) -> list[SweepCase]:
    """Expand the grid's data (see the module docstring) into validated cases; a grid of more
    than ``max_runs`` cases is refused before it is expanded."""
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
    seeds = _grid_seeds(data, where, max_runs)
    size = grid_size(data) * max(len(seeds), 1)
    if size > max_runs:
        raise SweepError(
            f"{where}: the grid holds {size} cases, more than --max-runs {max_runs}; pass "
            f"--max-runs {size} to run them all, or --dry-run to list them first"
        )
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
            if name is not None:
                why = check_case_name(name) if isinstance(name, str) else "must be a string"
                if why is not None:
                    raise SweepError(f"{where}: cases[{i}].name = {name!r}: {why}")
            combos.append((name, _flatten(entry)))
    if seeds and any(k == "seed" for _, values in combos for k in values):
        raise SweepError(f"{where}: seeds: cannot be combined with seed in [grid] or [[cases]]")
    cases: list[SweepCase] = []
    for i, (name, values) in enumerate(combos):
        label = name or (case_name(values) if values else f"case-{i:03d}")
        for seed in seeds or (None,):
            run = label if seed is None else seeded_name(label, seed)
            why = check_case_name(run)
            if why is not None:
                raise SweepError(f"{where}: case {run!r}: the name {why}; give the case a name")
            sets = [*common, *(_override(k, v) for k, v in values.items())]
            sets += [] if seed is None else [f"seed={seed}"]
            try:
                scenario = load_scenario(base, [*sets, f"name='{run}'"])
            except ScenarioError as exc:
                raise SweepError(f"{where}: case {run!r}: {exc}") from None
            cases.append(
                SweepCase(run, scenario, tuple(values.items()), None if seed is None else label)
            )
    names = [c.name for c in cases]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise SweepError(f"{where}: case name {dupes[0]!r} appears more than once")
    return cases


def _grid_seeds(data: dict[str, Any], where: str, max_runs: int) -> tuple[int, ...]:
    """The grid's top-level ``seeds`` (every case at every seed), or () without it; a ``set``
    override of ``seed`` alongside is refused (the seeds would overwrite it)."""
    if "seeds" not in data:
        return ()
    seeds = parse_seeds(data["seeds"], max_runs, f"{where}: seeds =")
    if any(str(o).replace(" ", "").startswith("seed=") for o in data.get("set", [])):
        raise SweepError(f"{where}: seeds: cannot be combined with 'seed=' in set")
    return seeds


def _safe_name(name: str) -> bool:
    return bool(name) and not name.startswith(".") and all(c.isalnum() or c in ".-_" for c in name)


def truth_key(s: Scenario) -> str:
    """A digest of what the uncontrolled truth of ``s`` depends on.

    The twin of a JAD run is the same scenario with the controller off. Its traffic does not
    depend on the estimator, the CTM, the loops' noise and faults or the controller settings,
    so those are reset to their defaults before hashing (the AbV and its departure stay, the
    departure only for a fixed dispatch, whose AbV is an extra vehicle).
    """
    data = _twin(s).to_dict()
    data.pop("name")
    return hashlib.sha1(json.dumps(data, sort_keys=True).encode()).hexdigest()[:10]


def _twin(s: Scenario) -> Scenario:
    """The no-JAD twin of ``s``, with the truth-neutral sections reset (see truth_key)."""
    j = s.jad  # a trigger dispatch adds no vehicle: its departure is not part of the truth
    depart = j.abv_depart_s if j.extra_vehicle else JAD().abv_depart_s
    jad = dataclasses.replace(
        JAD(), abv=j.abv, dispatch=j.dispatch, abv_depart_s=depart, enabled=False
    )
    try:  # validated as it is built: the defaults may not fit an unusual road
        return dataclasses.replace(
            s, ctm=CTM(), estimation=Estimation(), detectors=Detectors(), jad=jad, name=s.name
        )
    except ScenarioError:
        return s.replace({"jad.enabled": False})


def plan(cases: list[SweepCase]) -> Plan:
    """The runs of a sweep: every case, plus one shared twin per distinct truth of JAD cases.

    JAD cases are run without their own twin (``jad.twin = false``) and scored against the
    shared one (except the oracle's, ``jad.prediction = "oracle"``, which predicts from its
    own twin while it runs); a no-JAD case with the AbV on the road is used as the twin of its
    truth.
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
        if s.jad.enabled and not s.jad.uses_twin_traffic:  # the oracle reads its own twin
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
    return Plan(tuple(cases), _share_prefixes([*extra.values(), *runs], twin_of), twin_of)


def _share_prefixes(runs: list[Run], twin_of: dict[str, str]) -> tuple[Run, ...]:
    """The runs with the JAD runs that can start from their twin at the trigger
    (:func:`~jadsumo.experiments.prefix.shares_prefix`) marked so, and those twins marked to
    write checkpoints."""
    by_name = {r.name: r for r in runs}
    starts = {
        r.name: twin_of[r.name]
        for r in runs
        if r.name in twin_of and shares_prefix(r.scenario, by_name[twin_of[r.name]].scenario)
    }
    writers = set(starts.values())
    return tuple(
        dataclasses.replace(r, checkpoints=r.name in writers, start_from=starts.get(r.name))
        for r in runs
    )
