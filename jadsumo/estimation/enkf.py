"""The ensemble Kalman filter on the sag CTM (``estimation.method = "enkf"``): the second
built-in estimator of the :class:`~jadsumo.estimation.base.Estimator` protocol.

The same problem as the EKF-CTM (:mod:`jadsumo.estimation.ekf`), solved by an ensemble instead
of a linearisation: the state x = [ρ_1 … ρ_n (veh/m), v_fr (m/s), ρ_cr,nor, ρ_cr,sag (veh/m)]
(eq. 7) with the parameters as random walks, the CTM forecast (:func:`~jadsumo.estimation.ctm.
fluxes`), the loop observation model of :mod:`jadsumo.estimation.observation` (period mean by
default), the noise model Q, P_0, R and the bounds of
:class:`~jadsumo.estimation.config.EstimationConfig`. The filter is filterpy's
:class:`filterpy.kalman.EnsembleKalmanFilter` (stochastic EnKF with perturbed observations);
this module gives it the CTM as ``fx``, the loops as ``hx``, and keeps it inside the bounds.

* **Period-mean h.** Each member carries, after its state, the running sums D of its own
  model loop outputs over the period's forecasts (the fluxes at the loops used by steps 1..N,
  L_eff·ρ of the loop cells after steps 1..N); ``hx`` is D/N. This is the ensemble version of
  the EKF's accumulated cross-covariances: the member's prediction of the period's loop data
  (with ``observation = "instantaneous"``, or no forecast since the last analysis, h(x) of the
  member). D has no process noise and is reset after each analysis.
* **Bounds.** After every forecast (the CTM step and filterpy's process noise) and every
  analysis each member is clamped to [0, ρ_jam] per cell and θ to the configured bounds, so no
  member runs the CTM with v_fr beyond the CFL limit or ρ_cr >= ρ_jam. The estimate is the
  ensemble mean (inside the bounds), its covariance the ensemble's sample covariance. Clamping
  members at 0 biases the mean of an empty cell upwards by a fraction of the density process
  sd (an inherent cost of a bounded ensemble; the EKF clamps only its mean).
* **Missing data.** Non-finite or masked loop values are left out of the analysis (filterpy's
  update is given only the usable entries), a missing entrance flow keeps the last one, as for
  the EKF (:class:`~jadsumo.estimation.base.CTMEstimatorBase`).
* **Randomness.** filterpy draws the initial ensemble and the perturbed observations from
  numpy's global legacy generator; every call into it runs with the estimator's own state
  swapped in (and the global one restored after), and the forecast's process noise is drawn
  from that same state directly. It is a Mersenne Twister
  seeded from ``SeedSequence([seed, 2])`` with ``seed`` the scenario's (the truth's streams are
  ``[seed]`` and ``[seed, 1]``): the same scenario gives the same estimates, whatever else
  uses numpy's global generator.

* **Forecast, batched.** filterpy's ``predict`` calls ``fx`` member by member in Python, draws
  the process noise through an SVD of the full Q and sums outer products for P: about 22 ms
  per step for 50 members, half a second per 60-s period. :meth:`EnKFEstimator.forecast` does
  the same three things for the whole ensemble at once (one CTM step of a members × cells
  array, :func:`~jadsumo.estimation.ctm.ensemble_fluxes`; Q is diagonal, so the noise is
  sd·N(0, 1); P from one matrix product), and leaves filterpy the analysis. Row by row it is
  the member's ``fx`` (tested).

Cost: a period (20 forecasts and an analysis) costs a few milliseconds more than the EKF's
(``jadsumo estimators`` measures it).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np
from filterpy.kalman import EnsembleKalmanFilter
from numpy.typing import ArrayLike, NDArray

from jadsumo.estimation.base import CTMEstimatorBase
from jadsumo.estimation.config import EstimationConfig
from jadsumo.estimation.ctm import CTMGrid, ensemble_fluxes
from jadsumo.estimation.observation import LoopLayout, ObservationModel
from jadsumo.numeric import FloatArray

__all__ = ["SEED_STREAM", "EnKFEstimator"]

SEED_STREAM = 2
"""The EnKF's random stream is ``SeedSequence([seed, SEED_STREAM])``."""


class EnKFEstimator(CTMEstimatorBase):
    """Ensemble Kalman filter CTM with joint parameter estimation (see the module doc).

    Args:
        grid: The CTM (grid and ρ_jam, known, not estimated).
        theta0: Initial [v_fr, ρ_cr,nor, ρ_cr,sag], the ensemble's mean.
        layout: Loops.
        config: Noise levels, bounds, observation operator, ``ensemble_size`` and ``seed``.
        rho0: Initial densities [veh/m]; default an empty road.
    """

    def __init__(
        self,
        grid: CTMGrid,
        theta0: ArrayLike,
        layout: LoopLayout,
        config: EstimationConfig,
        rho0: ArrayLike | None = None,
    ) -> None:
        super().__init__(grid, theta0, layout, config, rho0)
        n, m = grid.n_cells, layout.n_loops
        self._n, self._m = n, m
        self._lo = np.concatenate([np.zeros(n), config.lower])
        self._hi = np.concatenate([np.full(n, grid.rho_jam_vpm), config.upper])
        self._loops = layout.boundary_index
        self._cells = layout.occupancy_cell(n)
        self._obs = ObservationModel(grid, layout)
        self._period_mean = config.observation == "period-mean"
        self._n_acc = 0
        seq = np.random.SeedSequence([config.seed, SEED_STREAM])
        self._rs = np.random.RandomState(np.random.MT19937(seq))
        dim = n + 3 + 2 * m
        p0 = np.zeros((dim, dim))
        p0[: n + 3, : n + 3] = config.initial_covariance(n)
        x0 = np.concatenate([self._x, np.zeros(2 * m)])
        with self._own_rng():
            self.filter = EnsembleKalmanFilter(
                x0, p0, 2 * m, grid.step_s, config.ensemble_size, self._h_all, self._fx
            )
        q = np.concatenate([config.process_noise_diag(grid), np.zeros(2 * m)])
        self.filter.Q = np.diag(q)
        self._q_sd = np.sqrt(q)
        self._clamp()
        self.last_innovation: FloatArray = np.zeros(0)
        """y − ŷ (ŷ the ensemble mean prediction) of the used measurements at the last
        analysis."""

    @contextmanager
    def _own_rng(self) -> Iterator[None]:
        """numpy's global legacy generator set to this estimator's stream for the block."""
        # filterpy draws from the legacy global generator: it gets this stream for the block
        saved = np.random.get_state()  # noqa: NPY002
        np.random.set_state(self._rs.get_state())  # noqa: NPY002
        try:
            yield
        finally:
            self._rs.set_state(np.random.get_state())  # noqa: NPY002
            np.random.set_state(saved)  # noqa: NPY002

    def _fx(self, s: FloatArray, dt: float) -> FloatArray:
        """One member's CTM step (eq. 8) with the current inflow, its loop outputs added to D
        (filterpy's ``fx``; :meth:`forecast` steps all members at once the same way)."""
        self._step_members(s[np.newaxis, :])
        return s

    def _step_members(self, s: FloatArray) -> None:
        """Every row of ``s`` (members × state) one CTM step on, in place, its loop outputs
        added to D."""
        n, m = self._n, self._m
        f = ensemble_fluxes(s[:, :n], s[:, n : n + 3], self.grid, self._inflow)
        rho = s[:, :n] + self.grid.dt_dx * (f[:, :-1] - f[:, 1:])
        np.clip(rho, 0.0, self.grid.rho_jam_vpm, out=s[:, :n])
        s[:, n + 3 : n + 3 + m] += f[:, self._loops]
        s[:, n + 3 + m :] += self.layout.l_eff_m * s[:, :n][:, self._cells]

    def _h_all(self, s: FloatArray) -> FloatArray:
        """One member's predicted loop data, all 2m entries: D/N, or h(x) without forecasts."""
        n = self._n
        if self._period_mean and self._n_acc > 0:
            out: FloatArray = s[n + 3 :] / self._n_acc
            return out
        return self._obs.evaluate(s[: n + 3], self._inflow)[0]

    def _clamp(self) -> None:
        """Every member inside the bounds; the estimate is their mean."""
        f = self.filter
        k = self._n + 3
        np.clip(f.sigmas[:, :k], self._lo, self._hi, out=f.sigmas[:, :k])
        f.x = f.sigmas.mean(axis=0)
        self._x = f.x[:k].copy()

    def _reset_period(self) -> None:
        self.filter.sigmas[:, self._n + 3 :] = 0.0
        self.filter.x[self._n + 3 :] = 0.0
        self._n_acc = 0

    def forecast(self, inflow_vps: float) -> None:
        """One Δt_s forecast of every member: filterpy's ``predict`` (each member's ``fx``, then
        N(0, Q) noise, the mean) computed for the whole ensemble at once; the sample covariance
        filterpy keeps is formed only when an analysis needs it. A non-finite inflow repeats the
        last one."""
        self._inflow_or_last(inflow_vps)
        f = self.filter
        self._step_members(f.sigmas)
        f.sigmas += self._q_sd * self._rs.standard_normal(f.sigmas.shape)
        self._n_acc += 1
        self.n_forecasts += 1
        self._clamp()

    def predicted_observation(self) -> FloatArray:
        """The members' predicted loop data, shape (members, 2m)."""
        return np.array([self._h_all(s) for s in self.filter.sigmas])

    def analyse(self, y: NDArray[np.float64], mask: NDArray[np.bool_]) -> None:
        """filterpy's EnKF update with the usable loop data; skipped if nothing is usable.

        R is the EKF's, its occupancy entries grown with the ensemble-mean predicted occupancy.
        Either way the period's sums D are reset.
        """
        ya, use = self._usable(y, mask)
        if not use.any():
            self.last_innovation = np.zeros(0)
            self._reset_period()
            return
        idx = np.flatnonzero(use)
        mean = self.predicted_observation().mean(axis=0)
        r = self.config.measurement_noise_diag(self._m, mean[self._m :])[idx]
        f = self.filter
        dev = f.sigmas - f.x
        f.P = dev.T @ dev / (f.N - 1)  # the prior filterpy's update starts from
        h_all: Callable[[FloatArray], FloatArray] = self._h_all
        f.hx = lambda s: h_all(s)[idx]
        # filterpy sizes the perturbed observations by these: only the usable entries
        f.dim_z = idx.size
        f._mean_z = np.zeros(idx.size)
        with self._own_rng():
            f.update(ya[idx], np.diag(r))
        self.last_innovation = ya[idx] - mean[idx]
        self.n_analyses += 1
        self._clamp()
        self._reset_period()

    @property
    def members(self) -> FloatArray:
        """The ensemble, one member [ρ, θ] per row (a copy)."""
        return np.array(self.filter.sigmas[:, : self._n + 3])

    @property
    def density_sd(self) -> FloatArray:
        """Density sd [veh/m] per cell: the ensemble's sample sd."""
        return np.asarray(self.filter.sigmas[:, : self._n].std(axis=0, ddof=1))

    @property
    def theta_sd(self) -> FloatArray:
        """Parameter sd: the ensemble's sample sd."""
        k = self._n
        return np.asarray(self.filter.sigmas[:, k : k + 3].std(axis=0, ddof=1))

    @property
    def covariance(self) -> FloatArray:
        """The ensemble's sample covariance of [ρ, θ], (n+3)×(n+3)."""
        return np.atleast_2d(np.cov(self.filter.sigmas[:, : self._n + 3], rowvar=False))
