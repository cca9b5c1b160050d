"""Statistics over replications (seeds): the mean with a 95 % Student-t interval, the share of
seeds on which a claim holds, and a paired difference by seed. Pure functions of numbers; no
tables, no files.

The interval is ``mean ± t.ppf(0.975, n − 1) · s / √n`` with ``s`` the sample standard deviation
(``ddof = 1``) over the finite values; NaN values (a failed run, a metric the run does not have)
are left out and ``n`` counts only the others. With ``n = 1`` there is no interval: the
half-width is NaN and :func:`format_interval` says "one seed, no interval".
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

CONFIDENCE = 0.95


@dataclass(frozen=True)
class Interval:
    """The mean of ``n`` finite values and its 95 % half-width (NaN when ``n`` < 2)."""

    n: int
    mean: float
    half_width: float

    @property
    def low(self) -> float:
        return self.mean - self.half_width

    @property
    def high(self) -> float:
        return self.mean + self.half_width

    @property
    def has_interval(self) -> bool:
        return self.n >= 2 and math.isfinite(self.half_width)


def finite(values: Iterable[float | None]) -> list[float]:
    """The values that are numbers and finite (None and NaN left out)."""
    out = []
    for v in values:
        if v is None:
            continue
        x = float(v)
        if math.isfinite(x):
            out.append(x)
    return out


def t_half_width(values: Sequence[float]) -> float:
    """``t.ppf(0.975, n − 1) · s / √n`` of finite values (NaN for fewer than two)."""
    from scipy.stats import t

    n = len(values)
    if n < 2:
        return math.nan
    mean = sum(values) / n
    s = math.sqrt(sum((x - mean) ** 2 for x in values) / (n - 1))
    return float(t.ppf(0.5 + CONFIDENCE / 2, n - 1)) * s / math.sqrt(n)


def mean_interval(values: Iterable[float | None]) -> Interval:
    """The mean and 95 % Student-t interval over the finite values (n = 0: mean NaN)."""
    xs = finite(values)
    if not xs:
        return Interval(0, math.nan, math.nan)
    return Interval(len(xs), sum(xs) / len(xs), t_half_width(xs))


def paired_difference(a: Sequence[float | None], b: Sequence[float | None]) -> Interval:
    """The interval of the per-seed difference ``a[i] − b[i]`` over the seeds where both are
    finite (``a`` and ``b`` in the same seed order)."""
    if len(a) != len(b):
        raise ValueError(f"paired values: {len(a)} against {len(b)}")
    diffs = [x - y for x, y in zip(finite_or_nan(a), finite_or_nan(b), strict=True)]
    return mean_interval(diffs)


def finite_or_nan(values: Iterable[float | None]) -> list[float]:
    """Each value as a float, None and non-numbers as NaN (keeps the positions)."""
    out = []
    for v in values:
        try:
            out.append(math.nan if v is None else float(v))
        except (TypeError, ValueError):
            out.append(math.nan)
    return out


def share(flags: Iterable[bool]) -> tuple[int, int]:
    """On how many of the seeds a claim holds: (holds, seeds)."""
    fs = [bool(f) for f in flags]
    return sum(fs), len(fs)


def format_interval(iv: Interval, unit: str = "", digits: int = 1) -> str:
    """``+0.8 s [−0.3, +1.9] (n = 10)``; ``+0.8 s (one seed, no interval)``; ``n/a``."""
    if iv.n == 0:
        return "n/a"
    m = f"{iv.mean:+.{digits}f}{unit}"
    if not iv.has_interval:
        return f"{m} (one seed, no interval)" if iv.n == 1 else m
    return f"{m} [{iv.low:+.{digits}f}, {iv.high:+.{digits}f}] (n = {iv.n})"


def format_share(k: int, n: int) -> str:
    """``holds on 7 of 10 seeds``."""
    return f"holds on {k} of {n} seed{'' if n == 1 else 's'}"


__all__ = [
    "CONFIDENCE",
    "Interval",
    "finite",
    "finite_or_nan",
    "format_interval",
    "format_share",
    "mean_interval",
    "paired_difference",
    "share",
    "t_half_width",
]
