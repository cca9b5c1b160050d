"""``jadsumo bench --prefix N``: what starting a JAD run from its twin saves, side by side.

On one JAD case at one seed (default ``paper-proper-da``, seed 101) each repetition runs, in
turn: (a) the no-JAD twin as a plain run, (b) the same twin writing its checkpoints at every
loop period, (c) the JAD run from 0 and (d) the JAD run from (b)'s checkpoints
(:mod:`jadsumo.experiments.prefix`). It reports the median wall times, ``ratio_start`` =
(d)/(c), what a JAD run costs when it starts from its twin, and ``ratio_checkpoints`` =
(b)/(a), what writing the checkpoints costs the twin, with the time the run started at.
"""

from __future__ import annotations

import statistics
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

from jadsumo.experiments.prefix import TwinStart
from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.schema import Scenario

__all__ = ["bench_prefix", "format_prefix"]


def _timed(scenario: Scenario, out: Path, **kwargs: Any) -> float:
    t0 = time.perf_counter()
    run_scenario(scenario, out, progress=False, **kwargs)
    return time.perf_counter() - t0


def bench_prefix(
    repeat: int,
    case: str = "paper-proper-da",
    seed: int = 101,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The four runs of the module docstring ``repeat`` times on the preset ``case`` (a JAD
    case with a trigger dispatch) at ``seed`` with ``overrides``; medians and ratios of the
    same repetition."""
    jad = Scenario.preset(case, {"seed": seed, **(overrides or {})})
    if not (jad.jad.enabled and jad.jad.dispatch == "trigger"):
        raise ValueError("bench_prefix: needs a JAD scenario with jad.dispatch = 'trigger'")
    twin = jad.replace({"jad.enabled": False})
    solo = jad.replace({"jad.twin": False})
    rows: list[dict[str, float]] = []
    start_s = float("nan")
    for _ in range(repeat):
        with tempfile.TemporaryDirectory(prefix="jadsumo-bench-prefix-") as tmp:
            d = Path(tmp)
            row = {
                "twin": _timed(twin, d / "a"),
                "twin_checkpoints": _timed(twin, d / "b", checkpoints=d / "ckpt"),
                "jad_from_0": _timed(solo, d / "c"),
                "jad_from_twin": _timed(solo, d / "d", start=TwinStart(d / "b", d / "ckpt")),
            }
            doc = tomllib.loads((d / "d" / "scenario.toml").read_text("utf-8"))
            start_s = float(doc["provenance"]["started_from"]["t_s"])
        rows.append(row)
    med = {k: round(statistics.median(r[k] for r in rows), 2) for k in rows[0]}
    return {
        "scenario": jad.name,
        "seed": jad.seed,
        "repeat": repeat,
        "duration_s": jad.duration_s,
        "started_at_s": start_s,
        "wall_s": med,
        "ratio_start": round(
            statistics.median(r["jad_from_twin"] / r["jad_from_0"] for r in rows), 3
        ),
        "ratio_checkpoints": round(
            statistics.median(r["twin_checkpoints"] / r["twin"] for r in rows), 3
        ),
    }


def format_prefix(p: dict[str, Any]) -> str:
    w = p["wall_s"]
    return (
        f"  a JAD run from its twin ({p['scenario']}, seed {p['seed']}, {p['duration_s']:g} s, "
        f"started at {p['started_at_s']:g} s, {p['repeat']} repetitions): from 0 "
        f"{w['jad_from_0']:.1f} s, from the twin {w['jad_from_twin']:.1f} s, ratio_start "
        f"{p['ratio_start']:.3f}; the twin {w['twin']:.1f} s, with checkpoints "
        f"{w['twin_checkpoints']:.1f} s, ratio_checkpoints {p['ratio_checkpoints']:.3f}"
    )
