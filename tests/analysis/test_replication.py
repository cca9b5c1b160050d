"""The statistics over seeds: mean, 95 % Student-t half-width, share, paired difference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from jadsumo.analysis.replication import (
    format_interval,
    format_share,
    mean_interval,
    paired_difference,
    share,
    t_half_width,
)


def test_half_width_by_hand() -> None:
    # [1, 2, 3]: mean 2, s = 1, t_{0.975, 2} = 4.302652729911275 (tables: 4.303)
    assert t_half_width([1.0, 2.0, 3.0]) == pytest.approx(4.302652729911275 / math.sqrt(3))
    # [0, 10]: s = 7.0711, t_{0.975, 1} = 12.7062 -> 12.7062 * 7.0711 / 1.4142 = 63.531
    assert t_half_width([0.0, 10.0]) == pytest.approx(63.5310236, rel=1e-7)
    iv = mean_interval([1.0, 2.0, 3.0])
    assert (iv.n, iv.mean) == (3, 2.0)
    assert iv.low == pytest.approx(2.0 - 2.4841377, abs=1e-6)
    assert iv.high == pytest.approx(2.0 + 2.4841377, abs=1e-6)


def test_interval_matches_scipy_on_seeded_samples() -> None:
    rng = np.random.default_rng(13)
    for n in (2, 3, 10, 30):
        x = rng.normal(0.5, 2.0, n)
        iv = mean_interval(list(x))
        lo, hi = stats.t.interval(0.95, n - 1, loc=x.mean(), scale=stats.sem(x))
        assert iv.n == n
        assert iv.low == pytest.approx(lo, rel=1e-12, abs=1e-12)
        assert iv.high == pytest.approx(hi, rel=1e-12, abs=1e-12)


def test_nan_and_none_are_left_out_and_one_seed_has_no_interval() -> None:
    iv = mean_interval([1.0, float("nan"), None, 3.0])
    assert iv.n == 2 and iv.mean == 2.0 and iv.has_interval
    one = mean_interval([0.84, float("nan")])
    assert one.n == 1 and one.mean == 0.84 and not one.has_interval
    assert math.isnan(one.half_width)
    assert format_interval(one, " s") == "+0.8 s (one seed, no interval)"
    assert format_interval(mean_interval([]), " s") == "n/a"
    assert format_interval(mean_interval([1.0, 2.0, 3.0]), " s") == "+2.0 s [-0.5, +4.5] (n = 3)"


def test_share_and_paired_difference() -> None:
    assert share([True, False, True, True]) == (3, 4)
    assert format_share(7, 10) == "holds on 7 of 10 seeds"
    assert format_share(1, 1) == "holds on 1 of 1 seed"
    # paired by seed: the interval of the differences, seed 3 (NaN in b) left out
    a = [1.0, 2.0, 5.0, 4.0]
    b = [0.5, 1.0, float("nan"), 1.0]
    d = paired_difference(a, b)
    assert d.n == 3 and d.mean == pytest.approx((0.5 + 1.0 + 3.0) / 3)
    assert d.half_width == pytest.approx(t_half_width([0.5, 1.0, 3.0]))
    with pytest.raises(ValueError):
        paired_difference([1.0], [1.0, 2.0])
