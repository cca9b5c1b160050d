"""Settings of the traffic-state estimators (SI units): :class:`EstimationConfig`.

Noise levels (measurement sd of flows [veh/s] and occupancies [fraction], process sd of the
densities [veh/m] per Δt_s, random walks of θ = [v_fr (m/s), ρ_cr,nor, ρ_cr,sag (veh/m)] per
ΔT_m), initial uncertainty, parameter bounds and the observation operator, plus the matrices
built from them: Q (eq. 9), P_0 and R (eq. 12), all diagonal; built from the scenario by
:meth:`EstimationConfig.from_scenario`. The defaults (the scenario's) are **proposed**
(assumptions; reference/models.md §4 gives the ranges); see :class:`EstimationConfig` for what
they rest on. The estimators themselves are in :mod:`jadsumo.estimation.ekf`,
:mod:`jadsumo.estimation.enkf` and :mod:`jadsumo.estimation.base`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from jadsumo.estimation.ctm import CTMGrid
from jadsumo.numeric import FloatArray
from jadsumo.scenario.schema import Scenario
from jadsumo.units import pct_to_fraction, veh_h_to_si, veh_km_to_si

__all__ = ["OBSERVATIONS", "EstimationConfig"]


@dataclass(frozen=True)
class EstimationConfig:
    """EKF noise levels, initial uncertainty and parameter bounds (SI units).

    The estimator's one parameter type: :meth:`from_scenario` builds it from the scenario's
    ``[estimation]`` (and ``detectors.period_s``), whose ranges and cross-field rules (bounds
    inside the CFL limit and below ρ_jam, θ_0 inside the bounds) are checked by
    :func:`jadsumo.scenario.validation.validate`; its defaults are those of
    :class:`jadsumo.scenario.model_sections.Estimation`. ``occupancy_sd_rel`` and
    ``observation`` are not scenario fields: the runs use their defaults
    here, tests and studies may replace them.

    All defaults are **proposed** (assumptions, not from the paper), inside the ranges of
    models.md §4. They were chosen on SUMO truth (ci-breakdown seeds 1-3 and the default
    scenario seed 1, proper / UE / OE initial parameters, density RMSE of the EKF against the
    open loop's; ``tests/estimation/test_da_on_sumo.py``) and checked with the twin experiment in
    ``tests/estimation/test_ekf.py`` (CTM truth). What they rest on:

    * ``observation = "period-mean"``: h is the mean of the model's loop outputs over the
      period (:mod:`jadsumo.estimation.observation`), like the 60-s loop data. Against those data
      the instantaneous h(x) of eq. 10 has a representation error of ≈ 320 veh/h rms in the
      flows and 1.2 %-points in the occupancies while the road fills (ci-breakdown seed 1, open
      loop with the proper parameters, first 10 min; period mean: 140 veh/h and 0.6 %-points);
      it drove v_fr from 27 to 24.2 m/s within 3 min and left it at 25.5 m/s (loops: 26.9).
    * Occupancy sd ``sqrt(occupancy_sd² + (occupancy_sd_rel·ô)²)``, ô the predicted occupancy:
      the 60-s loop occupancy differs from L·(Edie density of its cell) by 0.2-0.4 %-points in
      free flow and ≈ 0.15-0.3·o at 12-30 % (narrow stop-and-go waves inside one cell). This
      was tuned when the loops were SUMO's interval readings, which left out the vehicles
      still on the loop at the end of a period (2 % read for a true 57 %); ``occupancy_sd_rel``
      0.2 beat 0.1 and 0.3-0.5 (which destabilised ρ_cr). With the true time occupancy of
      :mod:`jadsumo.truth.loops`, 0.1 and 0.2 are within 3 % of each other in mean RMSE (default
      and ci-breakdown seeds 1-3); 0.2 is kept.
    * Flow sd 150 veh/h and density process sd 2 veh/km per step (the low and high ends of the
      models.md ranges): 200-300 veh/h and 0.5-1 veh/km were worse in congestion on every run
      checked; the random walks and the initial parameter sd made no difference.

    Attributes (the scenario field each comes from, and its default, in brackets):
        flow_sd_vps: Flow measurement sd [veh/s] (``flow_sd_veh_h``, 150 veh/h).
        occupancy_sd: Occupancy measurement sd, constant part [fraction]
            (``occupancy_sd_pct``, 1.0 %-points).
        density_process_sd_vpm: Density process noise sd per forecast step [veh/m]
            (``density_process_sd_veh_km``, 2 veh/km).
        v_fr_walk_sd_mps: Random-walk sd of v_fr per observation period [m/s]
            (``v_fr_walk_sd_mps``, 0.1).
        rho_cr_walk_sd_vpm: Random-walk sd of each ρ_cr per observation period [veh/m]
            (``rho_cr_walk_sd_veh_km``, 0.1 veh/km).
        density_init_sd_vpm: Initial density sd [veh/m] (``density_init_sd_veh_km``, 5 veh/km).
        v_fr_init_sd_mps: Initial v_fr sd [m/s] (``v_fr_init_sd_mps``, 1.5).
        rho_cr_init_sd_vpm: Initial ρ_cr sd [veh/m] (``rho_cr_init_sd_veh_km``, 2.5 veh/km).
        v_fr_min_mps, v_fr_max_mps: Bounds of v_fr [m/s] (15, 33.3); the upper one must satisfy
            the CFL condition v_fr·Δt_s <= Δp_s.
        rho_cr_min_vpm, rho_cr_max_vpm: Bounds of both ρ_cr [veh/m] (``rho_cr_min_veh_km``,
            ``rho_cr_max_veh_km``: 10, 40 veh/km); the upper one must be < ρ_jam.
        observation_period_s: ΔT_m [s] (``detectors.period_s``, 60); random-walk variances per
            forecast step are scaled by Δt_s/ΔT_m.
        occupancy_sd_rel: Occupancy measurement sd, part proportional to the predicted
            occupancy [-] (not a scenario field; 0.2, >= 0).
        observation: ``"period-mean"`` (default) or ``"instantaneous"`` (h(x) at the analysis
            time, eq. 10 read literally); not a scenario field.
        count_sd_veh: Sd of the vehicles-between-two-loops observation from the loops'
            cumulative counts [veh] (``count_sd_veh``, 0: not assimilated; EKF only).
        ensemble_size: Members of an ensemble filter (``ensemble_size``, 50; >= 2).
        seed: The seed of an ensemble filter's random draws (the scenario's ``seed``, 0).
    """

    flow_sd_vps: float
    occupancy_sd: float
    density_process_sd_vpm: float
    v_fr_walk_sd_mps: float
    rho_cr_walk_sd_vpm: float
    density_init_sd_vpm: float
    v_fr_init_sd_mps: float
    rho_cr_init_sd_vpm: float
    v_fr_min_mps: float
    v_fr_max_mps: float
    rho_cr_min_vpm: float
    rho_cr_max_vpm: float
    observation_period_s: float
    occupancy_sd_rel: float = 0.2
    observation: Literal["period-mean", "instantaneous"] = "period-mean"
    ensemble_size: int = 50
    seed: int = 0
    count_sd_veh: float = 0.0

    def __post_init__(self) -> None:
        # the two settings that are not scenario fields (those are validated with the scenario)
        if not (math.isfinite(self.occupancy_sd_rel) and self.occupancy_sd_rel >= 0):
            raise ValueError(
                f"estimation.occupancy_sd_rel: {self.occupancy_sd_rel!r}, must be >= 0"
            )
        if self.ensemble_size < 2:
            raise ValueError(f"estimation.ensemble_size: {self.ensemble_size!r}, must be >= 2")
        if self.observation not in OBSERVATIONS:
            raise ValueError(
                f"estimation.observation: {self.observation!r}, must be one of {list(OBSERVATIONS)}"
            )

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> EstimationConfig:
        """The estimator's settings in SI units from the scenario's ``[estimation]`` and
        ``detectors.period_s``."""
        e = scenario.estimation
        return cls(
            flow_sd_vps=veh_h_to_si(e.flow_sd_veh_h),
            occupancy_sd=pct_to_fraction(e.occupancy_sd_pct),
            density_process_sd_vpm=veh_km_to_si(e.density_process_sd_veh_km),
            v_fr_walk_sd_mps=e.v_fr_walk_sd_mps,
            rho_cr_walk_sd_vpm=veh_km_to_si(e.rho_cr_walk_sd_veh_km),
            density_init_sd_vpm=veh_km_to_si(e.density_init_sd_veh_km),
            v_fr_init_sd_mps=e.v_fr_init_sd_mps,
            rho_cr_init_sd_vpm=veh_km_to_si(e.rho_cr_init_sd_veh_km),
            v_fr_min_mps=e.v_fr_min_mps,
            v_fr_max_mps=e.v_fr_max_mps,
            rho_cr_min_vpm=veh_km_to_si(e.rho_cr_min_veh_km),
            rho_cr_max_vpm=veh_km_to_si(e.rho_cr_max_veh_km),
            observation_period_s=scenario.detectors.period_s,
            ensemble_size=e.ensemble_size,
            count_sd_veh=e.count_sd_veh,
            seed=scenario.seed,
        )

    @property
    def lower(self) -> FloatArray:
        """Lower bounds of θ = [v_fr, ρ_cr,nor, ρ_cr,sag]."""
        return np.array([self.v_fr_min_mps, self.rho_cr_min_vpm, self.rho_cr_min_vpm])

    @property
    def upper(self) -> FloatArray:
        """Upper bounds of θ."""
        return np.array([self.v_fr_max_mps, self.rho_cr_max_vpm, self.rho_cr_max_vpm])

    def process_noise_diag(self, grid: CTMGrid) -> FloatArray:
        """Diagonal of Q per forecast step (eq. 9), length n+3."""
        scale = grid.step_s / self.observation_period_s
        walk = np.array([self.v_fr_walk_sd_mps, self.rho_cr_walk_sd_vpm, self.rho_cr_walk_sd_vpm])
        return np.concatenate(
            [np.full(grid.n_cells, self.density_process_sd_vpm**2), walk**2 * scale]
        )

    def initial_covariance(self, n_cells: int) -> FloatArray:
        """Diagonal initial covariance P_0, (n+3)×(n+3)."""
        sd0 = [self.v_fr_init_sd_mps, self.rho_cr_init_sd_vpm, self.rho_cr_init_sd_vpm]
        return np.diag(np.concatenate([np.full(n_cells, self.density_init_sd_vpm), sd0]) ** 2)

    def measurement_noise_diag(
        self, n_loops: int, occupancy: ArrayLike | None = None
    ) -> FloatArray:
        """Diagonal of R for y = [flows, occupancies] (eq. 12), length 2m.

        Without ``occupancy`` only the constant parts; with the m predicted occupancies
        [fraction] the occupancy variances are ``occupancy_sd² + (occupancy_sd_rel·ô)²``
        (negative predictions count as 0).
        """
        r = np.repeat([self.flow_sd_vps**2, self.occupancy_sd**2], n_loops)
        if occupancy is not None and self.occupancy_sd_rel > 0:
            o = np.maximum(np.asarray(occupancy, dtype=float).reshape(n_loops), 0.0)
            r[n_loops:] += (self.occupancy_sd_rel * o) ** 2
        return r


OBSERVATIONS = ("period-mean", "instantaneous")
"""Observation operators of :class:`EstimationConfig` (see
:mod:`jadsumo.estimation.observation`)."""
