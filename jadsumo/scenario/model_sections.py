"""The scenario's model sections: the estimator's CTM, the EKF, jam-absorption driving and the
recorder's output, as frozen dataclasses with their defaults (each field's doc the comment beside
it, read by the docs' scenario reference). The truth's sections and the whole
:class:`~jadsumo.scenario.schema.Scenario` are :mod:`jadsumo.scenario.schema`; the validators of
these sections :mod:`jadsumo.scenario.validation_models`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = ["CTM", "JAD", "Estimation", "Output"]


@dataclass(frozen=True)
class CTM:
    """The estimator's sag CTM; ``v_fr_mps`` and the critical densities are the initial values.

    In SI units for the CTM: :meth:`jadsumo.estimation.ctm.CTMGrid.from_scenario`.
    """

    cell_m: float = 100.0  # cell length Δp_s
    step_s: float = 3.0  # CTM step Δt_s (CFL: v_fr·Δt_s ≤ Δp_s)
    rho_jam_veh_km: float = 142.9  # jam density ρ_jam, 1/(s0 + L)
    # the uphill section, from the sag's end p_se: the queue head of this truth stands there.
    # A road from a file (road.profile_file, road.net_file) ignores it: its sag cells are
    # those after each of its sags, up to the next bend (jadsumo.truth.profile)
    sag_cells_from_m: float = 8900.0  # the cells from here to the exit have ρ_cr,sag
    v_fr_mps: float = 27.0  # initial free-flow speed v_fr
    rho_cr_nor_veh_km: float = 23.0  # initial critical density of the normal cells ρ_cr,nor
    rho_cr_sag_veh_km: float = 18.0  # initial critical density of the sag cells ρ_cr,sag


@dataclass(frozen=True)
class Estimation:
    """The estimator and its settings (noise levels are proposed defaults, see models.md §4).

    In SI units for the estimator, and what the defaults rest on:
    :class:`jadsumo.estimation.config.EstimationConfig`.
    """

    # the estimator: "ekf" (EKF-CTM, with DA), "enkf" (ensemble Kalman filter, with DA),
    # "open-loop" (the CTM alone, no DA), an entry point of jadsumo.estimators or
    # "package.module:Class" (docs: plug-ins)
    method: str = "ekf"  # the estimator, by name
    ensemble_size: int = 50  # members of the EnKF's ensemble (method = "enkf"; seeded by seed)
    flow_sd_veh_h: float = 150.0  # flow observation noise sd (R)
    occupancy_sd_pct: float = 1.0  # occupancy observation noise sd at low occupancy (R)
    density_process_sd_veh_km: float = 2.0  # density process noise sd per CTM step (Q)
    v_fr_walk_sd_mps: float = 0.1  # v_fr random-walk sd per period (Q)
    rho_cr_walk_sd_veh_km: float = 0.1  # ρ_cr random-walk sd per period (Q)
    density_init_sd_veh_km: float = 5.0  # initial density sd (P_0)
    v_fr_init_sd_mps: float = 1.5  # initial v_fr sd (P_0)
    rho_cr_init_sd_veh_km: float = 2.5  # initial ρ_cr sd (P_0)
    v_fr_min_mps: float = 15.0  # lower bound of v_fr (clamped after each analysis)
    v_fr_max_mps: float = 33.3  # upper bound of v_fr (CFL: <= ctm.cell_m/ctm.step_s)
    rho_cr_min_veh_km: float = 10.0  # lower bound of both ρ_cr (clamped likewise)
    rho_cr_max_veh_km: float = 40.0  # upper bound of both ρ_cr
    # the loops' cumulative counts as a further observation: the vehicles between two loops
    # (EKF only); its sd [veh]; 0 leaves them out (the paper's filter)
    count_sd_veh: float = 0.0  # sd of the vehicles-between-loops observation (0: off)


@dataclass(frozen=True)
class JAD:
    """Jam-absorption driving (paper eqs. 13-21).

    ``abv`` puts the absorbing vehicle on the road, driving by IDM+ unless ``enabled``;
    ``enabled`` lets the controller drive it. ``dispatch`` says which vehicle it is: ``fixed``,
    an extra vehicle departing at ``abv_depart_s``; ``trigger``, the first vehicle of the stream
    to enter after the estimate predicts a jam that delays a vehicle entering now by at least
    ``trigger_delay_s`` (and, with ``trigger_confirm = "loop"``, a loop shows the jam;
    :meth:`jadsumo.control.controller.JADController.on_period`). A JAD run
    is paired with its no-JAD twin (same scenario with ``enabled = false``) for the true
    absorbing end time. The control law (:mod:`jadsumo.control.law`) takes this section itself
    as its parameters.
    """

    enabled: bool = False  # the controller drives the AbV
    # "jad": the paper's JAD controller (jadsumo.control.controller), an entry point of
    # jadsumo.controllers or "package.module:Class" (docs: plug-ins)
    controller: str = "jad"  # the controller, by name
    abv: bool = False  # there is an absorbing vehicle (see dispatch)
    # "fixed": an extra vehicle "abv" departing at abv_depart_s; "trigger": the first vehicle
    # of the stream to enter after the estimate shows a jam that delays it by trigger_delay_s
    dispatch: Literal["fixed", "trigger"] = "fixed"  # which vehicle is the AbV
    abv_depart_s: float = 2400.0  # the AbV's departure time (fixed dispatch)
    trigger_delay_s: float = 30.0  # predicted delay to p_ep that dispatches it (trigger)
    # "none": the estimate alone; "loop": also a loop between p_jst and p_ep whose latest
    # period shows a jam, speed q·L/o below 15 m/s (jadsumo.control.confirm)
    trigger_confirm: Literal["none", "loop"] = "none"  # what else must show the jam (trigger)
    p_jst_m: float = 0.0  # JAD start: slow-in from here (eq. 17)
    p_jen_m: float = 8900.0  # JAD end: fast-out (IDM+) from here
    p_ep_m: float = 9200.0  # the absorbing end point p_ep (eq. 16)
    a_si_min_mps2: float = -1.0  # slow-in deceleration bound (eq. 20)
    a_si_max_mps2: float = 1.0  # slow-in acceleration bound (eq. 20)
    v_si_min_mps: float = 5.0  # the lowest slow-in speed (eq. 19)
    control_step_s: float = 0.1  # control step Δt_c
    horizon_s: float = 1800.0  # how far ahead the CTM is run for the shadow trajectory
    # "bounded": the shadow accelerates no faster than the AbV's free-road IDM+ on the grade
    # (jadsumo.control.shadow_bounded); "paper": eqs. 13-15, its cell's speed at once
    shadow: Literal["bounded", "paper"] = "bounded"  # the shadow's motion model
    # "shadow": t_ep when the shadow reaches p_ep (eq. 16); "count": when the CTM's flow at the
    # last loop before p_ep has passed the vehicles ahead of the AbV by the loops' counts
    # (jadsumo.control.count_end; needs dispatch = "trigger")
    end_time: Literal["shadow", "count"] = "shadow"  # how t_ep is predicted
    # "end": the AbV steers for (p_ep, t_ep) alone (eq. 21); "loops": also reaches no loop
    # between it and p_ep before the counts say its uncontrolled self would (a moving jam
    # upstream of p_ep; jadsumo.control.count_end.count_waypoints; needs end_time = "count")
    waypoints: Literal["end", "loops"] = "end"  # the points the slow-in speed steers for
    # the sd of a loop's count error in one period that the count end time assumes [veh]: > 0
    # combines the counts' vehicles ahead of the AbV with the estimate's, by the inverse of
    # their variances (jadsumo.control.count_fusion); 0: the counts alone (exact loops)
    count_sd_veh: float = 0.0  # the loops' count error per period, as assumed [veh]
    twin: bool = True  # also run the no-JAD twin (for t_ep_true, outcome, delta_att)
    # "single": one AbV; "sequential": after an AbV has passed release_m, the trigger may
    # dispatch the next, up to max_abvs (jadsumo.control.controller)
    mode: Literal["single", "sequential"] = "single"  # one AbV, or AbVs one after another
    max_abvs: int = 5  # the most AbVs a sequential run dispatches
    release_m: float = 0.0  # the chainage an AbV must pass before the next may go; 0 = p_jen_m
    # "estimate": the end time and the trigger from the estimate (the EKF, or the open loop);
    # "oracle": both from the twin's true traffic (the same vehicles uncontrolled), an upper
    # bound; "oracle-end": the estimate's trigger, the twin's end time; "oracle-dispatch": the
    # twin's trigger, the estimate's end time (the two split what estimation costs)
    prediction: Literal["estimate", "oracle", "oracle-end", "oracle-dispatch"] = "estimate"

    @property
    def uses_twin_traffic(self) -> bool:
        """Whether the controller reads the twin's true traffic (any oracle)."""
        return self.prediction != "estimate"

    @property
    def oracle_dispatch(self) -> bool:
        """Whether the trigger's delay comes from the twin's traffic."""
        return self.prediction in ("oracle", "oracle-dispatch")

    @property
    def oracle_end(self) -> bool:
        """Whether the end time (the shadow) comes from the twin's traffic."""
        return self.prediction in ("oracle", "oracle-end")

    @property
    def release_point_m(self) -> float:
        """Where the last AbV releases the next (sequential): ``release_m``, or p_jen if 0."""
        return self.release_m or self.p_jen_m

    @property
    def n_abvs_max(self) -> int:
        """The most AbVs the run dispatches: ``max_abvs`` in sequential mode, else 1."""
        return self.max_abvs if self.mode == "sequential" else 1

    @property
    def extra_vehicle(self) -> bool:
        """Whether the AbV is an extra vehicle of the route file (``fixed`` dispatch)."""
        return self.abv and self.dispatch == "fixed"


@dataclass(frozen=True)
class Output:
    """What the recorder keeps, and the window of the travel metrics."""

    trajectory_period_s: float = 1.0  # trajectories.parquet sample period
    fcd_period_s: float = 0.0  # SUMO's own FCD (RUN/sumo/fcd.parquet) period; 0 = off
    # insertion-time window [t0, t1) [s] of the vehicles ATT, AFC, TTS and delay are taken
    # over (jadsumo.analysis.travel); [] = automatic: from 0 to the last insertion that left the
    # road
    att_window_s: tuple[float, ...] = ()
