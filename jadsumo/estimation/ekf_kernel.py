"""Compiled EKF forecast on the sag CTM (numba): one Δt_s of paper eqs. 8-9 in place.

:func:`ekf_forecast` advances x = [ρ_1 … ρ_n (veh/m), v_fr (m/s), ρ_cr,nor, ρ_cr,sag (veh/m)]
by the sag CTM (densities clamped to [0, ρ_jam]), propagates P ← F P F^T + Q with the analytic
Jacobian, and (period-mean h) updates the accumulators of the period's mean loop outputs:
flows [veh/s] of each step's boundary fluxes and occupancies [fraction] = L_eff·ρ after each
step (see :class:`jadsumo.estimation.ekf.EKFEstimator` for the recursion). F = [[T, G], [0, I]]
with T tridiagonal (n×n) and G (n×3), so :func:`_left_multiply` forms F·A in O(n·k) instead of
O(n²·k); one forecast costs O(n²).

Bit-for-bit equality with the numpy path (:func:`jadsumo.estimation.ctm.ctm_step`,
:func:`jadsumo.estimation.ctm_jacobian.flux_sensitivities`,
:func:`jadsumo.estimation.ctm_jacobian.bands_from_sensitivities`): the kernel repeats their
floating-point operations in the same order (``njit`` without ``fastmath``), so the state is
IEEE-identical; ``tests/estimation/test_ekf.py`` checks P against the dense reference forecast
of :class:`~jadsumo.estimation.ekf.EKFEstimator`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from jadsumo.numeric import FloatArray, njit

__all__ = ["ekf_forecast"]


@njit
def _left_multiply(
    sub: FloatArray,
    diag: FloatArray,
    sup: FloatArray,
    g: FloatArray,
    a: FloatArray,
    out: FloatArray,
) -> None:
    """``out = F a`` for F = [[T, G], [0, I]] (T tridiagonal: sub, diag, sup; G = g.T, (n, 3))."""
    n = diag.shape[0]
    k = a.shape[1]
    for i in range(n):
        s_i, d_i, u_i = sub[i], diag[i], sup[i]
        g0, g1, g2 = g[0, i], g[1, i], g[2, i]
        lo = i - 1 if i > 0 else i  # s_i = 0 at i = 0 (no cell upstream)
        hi = i + 1 if i < n - 1 else i  # u_i = 0 at i = n-1
        for col in range(k):
            out[i, col] = (
                s_i * a[lo, col]
                + d_i * a[i, col]
                + u_i * a[hi, col]
                + g0 * a[n, col]
                + g1 * a[n + 1, col]
                + g2 * a[n + 2, col]
            )
    for i in range(n, n + 3):
        for col in range(k):
            out[i, col] = a[i, col]


@njit
def ekf_forecast(
    x: FloatArray,
    p: FloatArray,
    acc_c: FloatArray,
    acc_s: FloatArray,
    acc_y: FloatArray,
    q_diag: FloatArray,
    inflow: float,
    sag: NDArray[np.bool_],
    rho_jam: float,
    dt_dx: float,
    loops: NDArray[np.int_],
    cells: NDArray[np.int_],
    l_eff: float,
    accumulate: bool,
) -> None:
    """One EKF forecast in place: x ← f(x) clamped, P ← F P F^T + Q, and (``accumulate``)
    the period-mean accumulators (see :class:`jadsumo.estimation.ekf.EKFEstimator`).

    Four stages, in the order of the dense reference ``EKFEstimator._forecast_dense``: (1) the
    fluxes f_j and their derivatives ∂f_j/∂ρ_j−1, ∂f_j/∂ρ_j, ∂f_j/∂θ at every boundary, which
    repeat :func:`jadsumo.estimation.ctm_jacobian.flux_sensitivities` operation by operation
    (same branches, ties and rounding), so the state equals ``ctm_step`` bit for bit; (2) the
    loop-flow rows of the period mean at the state before the step; (3) the bands of F
    (:func:`jadsumo.estimation.ctm_jacobian.bands_from_sensitivities`), the clamped state
    update and P ← F P F^T + Q, C ← F C; (4) the loop-occupancy rows at the state after it.

    Why one function (it is on the allow-list of ``tests/test_architecture.py``): every stage
    reads the per-boundary results of stage 1 (f, d_up, d_dn, d_th) and stages 2 and 4 need P
    before and after stage 3, so pieces would pass the same half-dozen scratch arrays around
    and mean nothing alone; kept whole, the kernel reads top to bottom against the dense
    reference and the numpy functions it must equal bit for bit.

    Args:
        x: State [ρ_1 … ρ_n (veh/m), v_fr (m/s), ρ_cr,nor, ρ_cr,sag (veh/m)], updated.
        p: Covariance P, (n+3)×(n+3), updated.
        acc_c, acc_s, acc_y: Period-mean accumulators C = Cov(x, D) ((n+3)×2m), Cov(D)
            (2m×2m) and the sum of the loop outputs (2m: flows [veh/s], occupancies
            [fraction]), updated when ``accumulate``.
        q_diag: Diagonal of Q per forecast step (n+3).
        inflow: Upstream demand [veh/s].
        sag: Per cell, True for a sag cell (n).
        rho_jam: Jam density [veh/m].
        dt_dx: Δt_s/Δp_s [s/m].
        loops: Boundary index of each loop (m).
        cells: Cell whose density each loop's occupancy measures (m).
        l_eff: Effective vehicle length of the occupancy [m].
        accumulate: Whether to update the period-mean accumulators (period-mean h).
    """
    n = sag.shape[0]
    dim = n + 3
    m = loops.shape[0]
    v = float(x[n])
    f = np.empty(n + 1)
    d_up = np.empty(n + 1)
    d_dn = np.empty(n + 1)
    d_th = np.empty((n + 1, 3))
    for j in range(n + 1):
        if j == 0:
            u0, u1, u2, u_sag = inflow, 0.0, 0.0, 0.0
        else:
            rc = float(x[n + 2] if sag[j - 1] else x[n + 1])
            free = v * float(x[j - 1])
            qc = v * rc
            u0 = free if free <= qc else qc
            u1 = v if free <= qc else 0.0
            u2 = v - u1
            u_sag = 1.0 if sag[j - 1] else 0.0
        if j == n:
            w0, w1, w2, w_sag = np.inf, 0.0, 0.0, 0.0
        else:
            rc = float(x[n + 2] if sag[j] else x[n + 1])
            qc = v * rc
            inv_gap = 1.0 / (rho_jam - rc)
            room = rho_jam - float(x[j])
            w = qc * inv_gap
            cong = w * room
            if cong < qc:
                d_rc = (v * rho_jam) * inv_gap
                d_rc *= inv_gap
                d_rc *= room
                w0, w1, w2 = cong, -w, d_rc
            else:
                w0, w1, w2 = qc, 0.0, v
            w_sag = 1.0 if sag[j] else 0.0
        if u0 <= w0:
            f[j], d_up[j], d_dn[j], a2, a_sag = u0, u1, 0.0, u2, u_sag
            d_th[j, 0] = 0.0 if j == 0 else f[j] / v
        else:
            f[j], d_up[j], d_dn[j], a2, a_sag = w0, 0.0, w1, w2, w_sag
            d_th[j, 0] = f[j] / v
        d_th[j, 2] = a2 * a_sag
        d_th[j, 1] = a2 - d_th[j, 2]

    if accumulate:  # loop flows at the state before the step: rows A, D += A δx
        ap = np.empty((m, dim))
        ac = np.empty((m, 2 * m))
        for r in range(m):
            b = loops[r]
            cu = d_up[b] if b > 0 else 0.0
            cd = d_dn[b] if b < n else 0.0
            bu = b - 1 if b > 0 else n
            bd = b if b < n else n
            t0, t1, t2 = d_th[b, 0], d_th[b, 1], d_th[b, 2]
            for col in range(dim):
                ap[r, col] = (
                    cu * p[bu, col]
                    + cd * p[bd, col]
                    + t0 * p[n, col]
                    + t1 * p[n + 1, col]
                    + t2 * p[n + 2, col]
                )
            for col in range(2 * m):
                ac[r, col] = (
                    cu * acc_c[bu, col]
                    + cd * acc_c[bd, col]
                    + t0 * acc_c[n, col]
                    + t1 * acc_c[n + 1, col]
                    + t2 * acc_c[n + 2, col]
                )
        for r in range(m):
            for col in range(2 * m):
                acc_s[r, col] += ac[r, col]
                acc_s[col, r] += ac[r, col]
        for r in range(m):
            for r2 in range(m):
                b = loops[r2]
                cu = d_up[b] if b > 0 else 0.0
                cd = d_dn[b] if b < n else 0.0
                bu = b - 1 if b > 0 else n
                bd = b if b < n else n
                acc_s[r, r2] += (
                    cu * ap[r, bu]
                    + cd * ap[r, bd]
                    + d_th[b, 0] * ap[r, n]
                    + d_th[b, 1] * ap[r, n + 1]
                    + d_th[b, 2] * ap[r, n + 2]
                )
            for col in range(dim):
                acc_c[col, r] += ap[r, col]
            acc_y[r] += f[loops[r]]

    sub = np.empty(n)
    diag = np.empty(n)
    sup = np.empty(n)
    g = np.empty((3, n))
    for i in range(n):
        sub[i] = dt_dx * d_up[i]
        diag[i] = (d_dn[i] - d_up[i + 1]) * dt_dx + 1.0
        sup[i] = d_dn[i + 1] * -dt_dx
        for k in range(3):
            g[k, i] = (d_th[i, k] - d_th[i + 1, k]) * dt_dx
        rho = x[i] + dt_dx * (f[i] - f[i + 1])
        rho = 0.0 if rho < 0.0 else rho  # np.maximum(rho, 0), then np.minimum(·, ρ_jam)
        x[i] = rho_jam if rho > rho_jam else rho
    # P ← F P F^T = F (F P)^T (P symmetric), C ← F C
    fp = np.empty((dim, dim))
    _left_multiply(sub, diag, sup, g, p, fp)
    _left_multiply(sub, diag, sup, g, np.ascontiguousarray(fp.T), p)
    for i in range(dim):
        p[i, i] += q_diag[i]
    if accumulate:
        fc = np.empty((dim, 2 * m))
        _left_multiply(sub, diag, sup, g, acc_c, fc)
        acc_c[:, :] = fc
        # loop occupancies at the state after the step: rows L·e_cell
        for r in range(m):
            c_r = cells[r]
            for col in range(2 * m):
                a = l_eff * acc_c[c_r, col]
                acc_s[m + r, col] += a
                acc_s[col, m + r] += a
        for r in range(m):
            c_r = cells[r]
            for r2 in range(m):
                acc_s[m + r, m + r2] += l_eff * l_eff * p[c_r, cells[r2]]
            for col in range(dim):
                acc_c[col, m + r] += l_eff * p[c_r, col]
            acc_y[m + r] += l_eff * x[c_r]
