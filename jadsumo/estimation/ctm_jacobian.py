"""The sag CTM's analytic Jacobian: flux sensitivities with respect to the densities and to
theta = [v_fr, rho_cr_nor, rho_cr_sag], as banded matrices (reference/models.md §3).

Pure numpy; the step itself is :mod:`jadsumo.estimation.ctm`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from jadsumo.estimation.ctm import CTMGrid, _check_inflow
from jadsumo.numeric import FloatArray


class FluxSensitivities(NamedTuple):
    """Fluxes and their derivatives along the active branch of each min (models.md §3 table).

    Attributes:
        f: Fluxes across the n+1 boundaries [veh/s].
        d_up: ∂f_j/∂ρ_j−1 [m/s] (0 at j = 0: the inflow is exogenous).
        d_dn: ∂f_j/∂ρ_j [m/s] (0 at j = n: free outflow).
        d_theta: ∂f_j/∂θ, shape (n+1, 3), θ = [v_fr, ρ_cr,nor, ρ_cr,sag].
    """

    f: FloatArray
    d_up: FloatArray
    d_dn: FloatArray
    d_theta: FloatArray


def flux_sensitivities(
    rho: FloatArray, theta: ArrayLike, grid: CTMGrid, inflow_vps: float
) -> FluxSensitivities:
    """Fluxes and their analytic derivatives w.r.t. the densities and θ.

    Every boundary j has an upstream candidate S_j−1 (j = 0: the inflow, a constant) and a
    downstream one R_j (j = n: +inf); each is differentiated along its own active branch
    (models.md §3 table) and the smaller one is taken. Two identities keep this short: every
    branch is proportional to v_fr, so ∂f/∂v_fr = f/v_fr (except a constant inflow); and
    ∂f/∂ρ_cr is v_fr on a capacity branch, v_fr·ρ_jam·(ρ_jam − ρ)/(ρ_jam − ρ_cr)² on the
    congested branch and 0 on the free branch, for the ρ_cr of the cell that limits the flux.
    Ties (exactly on a kink) take the free branch of S, the capacity branch of R and S over R;
    the CTM is not differentiable there and either one-sided derivative is valid.
    """
    _check_inflow(inflow_vps)
    th = np.asarray(theta, dtype=float)
    v = float(th[0])
    n = grid.n_cells
    rho_jam = grid.rho_jam_vpm
    rc = np.where(grid.is_sag, th[2], th[1])
    qc = v * rc
    inv_gap = 1.0 / (rho_jam - rc)
    room = rho_jam - rho
    w = qc * inv_gap
    cong = w * room
    # Candidate rows: value, d/d(source density), d/d(rho_cr of the source cell).
    up = np.empty((3, n + 1))
    dn = np.empty((3, n + 1))
    up[:, 0] = (inflow_vps, 0.0, 0.0)
    dn[:, n] = (np.inf, 0.0, 0.0)
    free = v * rho
    np.minimum(free, qc, out=up[0, 1:])
    np.multiply(free <= qc, v, out=up[1, 1:])
    np.subtract(v, up[1, 1:], out=up[2, 1:])
    r_cong = cong < qc
    np.minimum(qc, cong, out=dn[0, :n])
    np.multiply(w, r_cong, out=dn[1, :n])
    np.negative(dn[1, :n], out=dn[1, :n])
    d_rc = (v * rho_jam) * inv_gap
    d_rc *= inv_gap
    d_rc *= room
    dn[2, :n] = v
    np.copyto(dn[2, :n], d_rc, where=r_cong)
    use_up = up[0] <= dn[0]
    active = np.where(use_up, up, dn)
    f = active[0]
    d_up = active[1] * use_up
    d_theta = np.empty((n + 1, 3))
    np.divide(f, v, out=d_theta[:, 0])
    if use_up[0]:
        d_theta[0, 0] = 0.0
    sag_up, sag_dn = grid.boundary_sag
    np.multiply(active[2], np.where(use_up, sag_up, sag_dn), out=d_theta[:, 2])
    np.subtract(active[2], d_theta[:, 2], out=d_theta[:, 1])
    return FluxSensitivities(f=f, d_up=d_up, d_dn=active[1] - d_up, d_theta=d_theta)


@dataclass(frozen=True)
class JacobianBands:
    """Structured state-transition Jacobian F of x = [ρ_1..ρ_n, θ] (paper eq. 9).

    F = [[T, G], [0, I_3]] with T tridiagonal. Arrays have length n (padded with a zero where the
    band leaves the matrix): ``sub[i] = F[i, i−1]`` (``sub[0] = 0``), ``diag[i] = F[i, i]``,
    ``sup[i] = F[i, i+1]`` (``sup[-1] = 0``), ``theta[i, k] = F[i, n+k]``.
    """

    sub: FloatArray
    diag: FloatArray
    sup: FloatArray
    theta: FloatArray

    def dense(self) -> FloatArray:
        """F as a dense (n+3)×(n+3) array."""
        n = self.diag.shape[0]
        f = np.eye(n + 3)
        i = np.arange(n)
        f[i, i] = self.diag
        f[i[1:], i[:-1]] = self.sub[1:]
        f[i[:-1], i[1:]] = self.sup[:-1]
        f[:n, n:] = self.theta
        return f


def bands_from_sensitivities(sens: FluxSensitivities, grid: CTMGrid) -> JacobianBands:
    """F = I + Δt_s/Δp_s·(∂f_in − ∂f_out) for the density rows, identity for θ."""
    c = grid.dt_dx
    return JacobianBands(
        sub=c * sens.d_up[:-1],
        diag=1.0 + c * (sens.d_dn[:-1] - sens.d_up[1:]),
        sup=-c * sens.d_dn[1:],
        theta=c * (sens.d_theta[:-1] - sens.d_theta[1:]),
    )


def ctm_step_jacobian(
    rho: FloatArray, theta: ArrayLike, grid: CTMGrid, inflow_vps: float
) -> tuple[FloatArray, JacobianBands]:
    """One CTM step and its structured Jacobian at (ρ, θ), sharing the flux computation."""
    sens = flux_sensitivities(rho, theta, grid, inflow_vps)
    rho_next = rho + grid.dt_dx * (sens.f[:-1] - sens.f[1:])
    return rho_next, bands_from_sensitivities(sens, grid)


def ctm_jacobian(rho: FloatArray, theta: ArrayLike, grid: CTMGrid, inflow_vps: float) -> FloatArray:
    """Dense (n+3)×(n+3) Jacobian F = ∂[ρ(k+1), θ]/∂[ρ(k), θ] (paper eq. 9).

    Analytic: each min is differentiated along its active branch (models.md §3 table); the
    parameter rows are the identity (random walk). ``f_0`` depends on ρ_0 and θ through R_0 when
    cell 0 cannot receive the whole inflow.
    """
    return ctm_step_jacobian(rho, theta, grid, inflow_vps)[1].dense()
