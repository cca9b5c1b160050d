"""Replications: which seeds a set of runs repeats over, and the names of the replicated runs.

Seeds are given as a comma list, a range ``a-b`` or a mix (``1-5,8``), on the command line
(``jadsumo paper --seeds``) or in a grid file (``seeds = "1-10"`` or ``seeds = [1, 2, 3]``).
They are positive integers (a scenario's seed is in [0, 2³¹ − 1]; 0 is left out so that a
list never starts at a seed someone forgot to set), without duplicates, at most ``max_seeds``
of them (counted before a range is expanded).

A replicated run is named ``<case>-s<seed>`` (``paper-proper-da-s3``): one flat directory per
run, as every sweep has, and a name :func:`jadsumo.experiments.grid.check_case_name` accepts.
"""

from __future__ import annotations

from typing import Any

from jadsumo.scenario.errors import ScenarioError

MAX_SEED = 2**31 - 1
SEEDS_FORM = "positive integers as a comma list, a range a-b or both, e.g. 1-10 or 1-5,8"


class SeedsError(ScenarioError):
    """A bad list of seeds (exit status 2, nothing written)."""


def parse_seeds(spec: Any, max_seeds: int, field: str = "--seeds") -> tuple[int, ...]:
    """The seeds ``spec`` names (a string such as ``"1-5,8"``, or a list of integers), in the
    order given; raises :class:`SeedsError` naming ``field`` and the allowed form."""
    shown = _shown(spec)
    if isinstance(spec, list):
        if not spec or not all(isinstance(s, int) and not isinstance(s, bool) for s in spec):
            raise SeedsError(f"{field} {shown}: expected {SEEDS_FORM}")
        if len(spec) > max_seeds:
            raise SeedsError(f"{field} {shown}: {len(spec)} seeds, at most {max_seeds} allowed")
        seeds = list(spec)
    elif isinstance(spec, str):
        seeds = _parse_text(spec, max_seeds, field)
    else:
        raise SeedsError(f"{field} {shown}: expected {SEEDS_FORM}")
    for s in seeds:
        if not 1 <= s <= MAX_SEED:
            raise SeedsError(f"{field} {shown}: seed {s} is not in [1, {MAX_SEED}]")
    seen: set[int] = set()
    for s in seeds:
        if s in seen:
            raise SeedsError(f"{field} {shown}: seed {s} appears more than once")
        seen.add(s)
    return tuple(seeds)


def _shown(spec: Any) -> str:
    text = repr(spec)
    return text if len(text) <= 40 else text[:37] + "..."


def _parse_text(spec: str, max_seeds: int, field: str) -> list[int]:
    shown = _shown(spec)
    parts = spec.replace(" ", "").split(",")
    bounds: list[tuple[int, int]] = []
    for part in parts:
        lo, sep, hi = part.partition("-")
        if not (_digits(lo) and (not sep or _digits(hi))):
            raise SeedsError(f"{field} {shown}: expected {SEEDS_FORM}")
        a, b = int(lo), int(hi) if sep else int(lo)
        if b < a:
            raise SeedsError(f"{field} {shown}: range {part} goes down; write {b}-{a}")
        bounds.append((a, b))
    count = sum(b - a + 1 for a, b in bounds)
    if count > max_seeds:
        raise SeedsError(f"{field} {shown}: {count} seeds, at most {max_seeds} allowed")
    return [s for a, b in bounds for s in range(a, b + 1)]


def _digits(text: str) -> bool:
    return text.isascii() and text.isdigit()


def seeded_name(case: str, seed: int) -> str:
    """The run name of ``case`` at ``seed``: ``<case>-s<seed>``."""
    return f"{case}-s{seed}"


def format_seeds(seeds: tuple[int, ...]) -> str:
    """Seeds as short text: consecutive runs as ranges (``101–110``, ``1–5, 8``)."""
    if not seeds:
        return "none"
    out: list[str] = []
    ordered = sorted(seeds)
    start = prev = ordered[0]
    for s in [*ordered[1:], None]:
        if s is not None and s == prev + 1:
            prev = s
            continue
        out.append(f"{start}" if start == prev else f"{start}–{prev}")
        if s is not None:
            start = prev = s
    return ", ".join(out)
