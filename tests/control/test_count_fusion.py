"""The counts combined with the estimate (jad.count_sd_veh > 0, jadsumo.control.count_fusion):
the counts' drift variance, the estimate's vehicles on a stretch in closed form, the
inverse-variance combination (the least-variance one, and better than either source over
seeded draws), and the counts handed to the count end time."""

from __future__ import annotations

import numpy as np
import pytest

from jadsumo.control.count_fusion import (
    combine,
    count_variance,
    fused_cumulative,
    stretch_vehicles,
)
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario

EDGES = np.arange(0.0, 2001.0, 500.0)  # four 500-m cells
RHO = np.array([0.02, 0.04, 0.06, 0.08])  # veh/m
SD = np.array([0.002, 0.004, 0.006, 0.008])


def test_the_counts_variance_grows_with_every_period_counted() -> None:
    assert count_variance(2.5, 40, 46) == pytest.approx(6.25 * 86)
    assert count_variance(0.0, 40, 46) == 0.0
    with pytest.raises(ValueError):
        count_variance(-1.0, 1, 1)


def test_the_estimates_vehicles_on_a_stretch_are_the_density_integral() -> None:
    n, var = stretch_vehicles(RHO, SD, EDGES, 250.0, 1600.0)
    # 250 m of cell 0, cells 1 and 2 whole, 100 m of cell 3
    assert n == pytest.approx(250 * 0.02 + 500 * 0.04 + 500 * 0.06 + 100 * 0.08)
    assert var == pytest.approx((250 * 0.002) ** 2 + (500 * 0.004) ** 2 + (500 * 0.006) ** 2
                                + (100 * 0.008) ** 2)  # fmt: skip
    assert stretch_vehicles(RHO, SD, EDGES, 900.0, 900.0) == (0.0, 0.0)
    uniform = stretch_vehicles(np.full(4, 0.03), SD, EDGES, 0.0, 2000.0)[0]
    assert uniform == pytest.approx(60.0)


def test_the_combination_is_the_least_variance_one() -> None:
    n_c, v_c, n_e, v_e = 10.0, 4.0, 16.0, 12.0
    got = combine(n_c, v_c, n_e, v_e)
    assert got == pytest.approx(0.75 * 10.0 + 0.25 * 16.0)
    w = np.linspace(0.0, 1.0, 100_001)
    best = w[np.argmin(w * w * v_c + (1 - w) ** 2 * v_e)]
    assert got == pytest.approx(best * n_c + (1 - best) * n_e, abs=1e-3)
    assert combine(n_c, 0.0, n_e, v_e) == n_c  # exact counts
    assert combine(n_c, v_c, float("nan"), float("nan")) == n_c  # an estimator without variance
    assert combine(n_c, v_c, n_e, 0.0) == n_e
    assert combine(n_c, float("inf"), n_e, v_e) == n_e


def test_over_seeded_draws_the_combination_beats_the_counts_and_the_estimate() -> None:
    """Counts drifting as a random walk (sd 2.5 veh a period, 40 + 46 periods) and an estimate
    with an independent error: the combined number's mean squared error is below both."""
    rng = np.random.default_rng(20261225)
    true, sd, k0, k = 50.0, 2.5, 40, 46
    v_c, v_e = count_variance(sd, k0, k), 9.0**2
    draws = 20_000
    n_c = true + rng.normal(0.0, sd, (draws, k0 + k)).sum(axis=1)
    n_e = true + rng.normal(0.0, np.sqrt(v_e), draws)
    fused = np.array([combine(c, v_c, e, v_e) for c, e in zip(n_c, n_e, strict=True)])
    mse = {name: float(np.mean((x - true) ** 2)) for name, x in
           (("counts", n_c), ("estimate", n_e), ("fused", fused))}  # fmt: skip
    assert mse["fused"] < 0.95 * min(mse["counts"], mse["estimate"])
    assert mse["fused"] == pytest.approx(v_c * v_e / (v_c + v_e), rel=0.05)  # the theory's


def test_the_fused_counts_change_only_the_loops_ahead_of_the_abv() -> None:
    cum = np.array([300.0, 280.0, np.nan, 250.0, 240.0])  # loops at 0, 500, ..., 2000 m
    loops = np.arange(0.0, 2001.0, 500.0)
    args = dict(sd_veh=2.5, periods_rank=40, periods_now=46, rho_vpm=RHO, rho_sd_vpm=SD,
                edges_m=EDGES)  # fmt: skip
    same = fused_cumulative(cum, loops, 310.0, **{**args, "sd_veh": 0.0}, abv_m=700.0)  # type: ignore[arg-type]
    np.testing.assert_array_equal(same, cum)
    off_road = fused_cumulative(cum, loops, 310.0, **args, abv_m=None)  # type: ignore[arg-type]
    np.testing.assert_array_equal(off_road, cum)
    got = fused_cumulative(cum, loops, 310.0, **args, abv_m=700.0)  # type: ignore[arg-type]
    np.testing.assert_array_equal(got[:3], cum[:3])  # behind the AbV, and the broken count
    v_c = count_variance(2.5, 40, 46)
    for j in (3, 4):
        n_e, v_e = stretch_vehicles(RHO, SD, EDGES, 700.0, loops[j])
        assert 310.0 - got[j] == pytest.approx(combine(310.0 - cum[j], v_c, n_e, v_e))
    # counts saying fewer than none are ahead, an empty stretch by the estimate: never below 0
    empty = {**args, "rho_vpm": np.zeros(4)}
    low = fused_cumulative(np.full(5, 400.0), loops, 310.0, **empty, abv_m=1900.0)  # type: ignore[arg-type]
    assert low[4] == 310.0


def test_the_assumed_count_error_is_validated() -> None:
    count = ["jad.end_time='count'", "jad.dispatch='trigger'"]
    s = load_scenario("default", [*count, "jad.count_sd_veh=2.5"])
    assert s.jad.count_sd_veh == 2.5 and load_scenario("default").jad.count_sd_veh == 0.0
    for sets, needle in (
        ([*count, "jad.count_sd_veh=-1"], "must be in [0, 1000] veh"),
        ([*count, "jad.count_sd_veh=nan"], "expected a finite number"),
        (["jad.count_sd_veh=2.5"], "needs jad.end_time = 'count'"),
    ):
        with pytest.raises(ScenarioError) as err:
            load_scenario("default", sets)
        assert "jad.count_sd_veh" in str(err.value) and needle in str(err.value), sets
