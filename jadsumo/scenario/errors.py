"""The one error type of a bad scenario, and the "did you mean" hint of its unknown-field
messages."""

from __future__ import annotations

import difflib
from collections.abc import Sequence

__all__ = ["ScenarioError", "did_you_mean"]


class ScenarioError(ValueError):
    """A bad scenario: the message names the field, its value and what is allowed."""


def did_you_mean(key: str, known: Sequence[str]) -> str:
    """``"; did you mean 'driver.T_s'?"`` for the name in ``known`` (dotted field names,
    sections, top-level fields) closest to ``key``, or ``""`` if none is close.

    A key in a known section is matched against that section's fields first; then the whole
    key against every name (a misspelt section); then its last part against every field's (a
    field under no section or the wrong one: ``T_s``, ``ctm.T_s``)."""
    head, _, tail = key.rpartition(".")
    same = {k.rpartition(".")[2]: k for k in known if head and k.rpartition(".")[0] == head}
    match = [same[m] for m in difflib.get_close_matches(tail, list(same), n=1)]
    match = match or difflib.get_close_matches(key, known, n=1, cutoff=0.75)
    if not match:
        tails = {k.rpartition(".")[2]: k for k in reversed(known)}
        match = [tails[m] for m in difflib.get_close_matches(tail, list(tails), n=1, cutoff=0.8)]
    return f"; did you mean {match[0]!r}?" if match else ""
