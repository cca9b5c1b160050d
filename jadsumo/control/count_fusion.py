"""The vehicles ahead of the AbV from loops that miscount (``jad.count_sd_veh > 0``): the
counts combined with the estimate.

The count end time (:mod:`jadsumo.control.count_end`) takes the vehicles ahead of the AbV not
yet past loop j as ``rank − N_j(t)``: the entrance loop's count at the dispatch minus loop j's
count now, both summed from t = 0. A loop whose count of a period is off by an independent
error of sd σ (``jad.count_sd_veh``) makes that difference drift as a random walk, of variance
σ²·(k_0 + k_j), k_0 the periods the rank summed (up to the dispatch) and k_j those loop j's
count has summed (up to now): after 40 periods at σ = 2.5 veh, an sd of 22 vehicles, some
40 s of queue discharge.

The estimate holds the same number another way: on one lane nobody overtakes, so the
vehicles ahead of the AbV not yet past loop j are the vehicles on the stretch from the AbV
(its chainage is known: the controller drives it) to loop j, ``Σ_c ℓ_c ρ̂_c`` (ℓ_c the length
of cell c on the stretch), of variance ``Σ_c ℓ_c² σ_c²``. The cells' errors are taken as
independent (each cell's density sd, as the estimator reports and ``estimates.parquet``
records it, so a replay can redo it; proposed). The two are combined by the inverse of their
variances, the least-variance unbiased combination of two independent estimates
(:func:`combine`). σ = 0, the default: the counts alone, exact for loops that count without
error (the paper's loops). An estimator without a variance (the open loop) leaves the counts
alone too.

Pure numpy, SI units (m, veh, veh/m).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from jadsumo.numeric import FloatArray

__all__ = ["combine", "count_variance", "fused_cumulative", "stretch_vehicles"]


def count_variance(sd_veh: float, periods_rank: int, periods_now: int) -> float:
    """The variance [veh²] of ``rank − N_j(t)`` when every period's count of every loop is off
    by an independent error of sd ``sd_veh``: the rank summed ``periods_rank`` of them, loop
    j's count ``periods_now``."""
    if not (sd_veh >= 0.0 and periods_rank >= 0 and periods_now >= 0):
        raise ValueError(
            f"sd_veh {sd_veh!r} >= 0 and the periods {periods_rank}, {periods_now} >= 0"
        )
    return sd_veh * sd_veh * (periods_rank + periods_now)


def stretch_vehicles(
    rho_vpm: ArrayLike, rho_sd_vpm: ArrayLike, edges_m: ArrayLike, a_m: float, b_m: float
) -> tuple[float, float]:
    """The estimate's vehicles on the stretch (a, b) [veh] and their variance [veh²]:
    ``Σ ℓ_c ρ_c`` and ``Σ ℓ_c² σ_c²``, ℓ_c the length of cell c (between ``edges_m[c]`` and
    ``edges_m[c + 1]``) inside (a, b); (0, 0) for an empty stretch."""
    rho = np.asarray(rho_vpm, dtype=np.float64).reshape(-1)
    sd = np.asarray(rho_sd_vpm, dtype=np.float64).reshape(-1)
    e = np.asarray(edges_m, dtype=np.float64).reshape(-1)
    if not (e.size == rho.size + 1 == sd.size + 1):
        raise ValueError(f"{e.size} edges for {rho.size} densities and {sd.size} sds")
    ell = np.clip(np.minimum(e[1:], b_m) - np.maximum(e[:-1], a_m), 0.0, None)
    on = ell > 0.0
    return float(ell[on] @ rho[on]), float((ell[on] * ell[on]) @ (sd[on] * sd[on]))


def combine(n_count: float, var_count: float, n_est: float, var_est: float) -> float:
    """The inverse-variance combination of the counts' and the estimate's number; the counts'
    alone when their variance is 0 or the estimate's is not finite, the estimate's when its
    variance is 0 or the counts' is infinite."""
    if var_count == 0.0 or not (math.isfinite(n_est) and math.isfinite(var_est)):
        return n_count
    if var_est <= 0.0 or math.isinf(var_count):
        return n_est
    w = var_est / (var_est + var_count)  # the counts' weight
    return w * n_count + (1.0 - w) * n_est


def fused_cumulative(
    cumulative_veh: ArrayLike,
    loops_m: ArrayLike,
    rank_veh: float,
    *,
    sd_veh: float,
    periods_rank: int,
    periods_now: int,
    rho_vpm: ArrayLike,
    rho_sd_vpm: ArrayLike,
    edges_m: ArrayLike,
    abv_m: float | None,
) -> FloatArray:
    """Loop counts to hand the count end time in place of ``cumulative_veh``: for each loop
    ahead of the AbV (chainage ``loops_m[j] > abv_m``) with a complete count, the count that
    makes ``rank_veh − count`` the combined number ahead (:func:`combine`, never below 0), the
    others as they are. ``sd_veh = 0``, an AbV not on the road (``abv_m`` None) or a broken
    count (NaN) leave the counts unchanged."""
    cum = np.array(cumulative_veh, dtype=np.float64).reshape(-1)
    x = np.asarray(loops_m, dtype=np.float64).reshape(-1)
    if sd_veh == 0.0 or abv_m is None:
        return cum
    var_c = count_variance(sd_veh, periods_rank, periods_now)
    for j in np.flatnonzero(np.isfinite(cum) & (x > abv_m)):
        n_est, var_est = stretch_vehicles(rho_vpm, rho_sd_vpm, edges_m, abv_m, float(x[j]))
        n = max(combine(rank_veh - float(cum[j]), var_c, n_est, var_est), 0.0)
        cum[j] = rank_veh - n
    return cum
