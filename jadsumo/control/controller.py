"""The JAD controller: the thin stateful wrapper around :mod:`jadsumo.control.law` used by the
clock.

Every observation period, right after the estimator's analysis, :meth:`JADController.on_period`
runs the CTM forward from the current estimate (future inflow: persistence of the period's
entrance flow) and walks the AbV's shadow through it to predict t_ep (paper eqs. 13-16). The
shadow is seeded with the AbV's position at the first prediction after it entered the road (JAD
start); afterwards its position is carried from period to period along the previous prediction
(the paper: only the AbV's initial position is given). Every control step Δt_c,
:meth:`JADController.acceleration` applies eqs. 17-21. Until the first prediction the AbV drives by
IDM+ (mode "free"); if the shadow does not reach p_ep within the horizon the JAD law's fallback
applies (:attr:`JADController.fallback`) and the run's log says so.

Dispatch (``jad.dispatch``): ``fixed``, the AbV is the extra vehicle departing at
``jad.abv_depart_s``; ``trigger``, the estimate chooses when. After every analysis until it
fires, a shadow is launched at the entrance (p = 0) through the states predicted from the
estimate; the trigger fires when the estimate shows a jam between p_jst and p_ep (a cell whose
equilibrium speed is below :data:`~jadsumo.control.forecast.JAM_SPEED_MPS`), and that shadow
reaches p_ep within the horizon delayed by at least ``jad.trigger_delay_s`` against free flow
at the estimated v_fr, ``t_ep − t − p_ep/v_fr >= trigger_delay_s``: a vehicle entering now
meets the jam on its way to p_ep, and the jam is predicted to clear within the horizon, so there
is something to absorb and an end time to steer for. With ``jad.trigger_confirm = "loop"`` it
fires only if, besides, the latest period's loop data show a jam at a loop on the same stretch
(a loop on the upstream boundary of one of those cells, each measuring the cell downstream):
its speed q·L_eff/o below the same 15 m/s (:mod:`jadsumo.control.confirm`); ``"none"`` (the
default) asks the estimate alone. The clock then makes the first vehicle to enter the AbV
(:attr:`JADController.dispatched_s`).

Sequential JAD (``jad.mode = "sequential"``): once the current AbV has finished its slow-in
(passed p_jen) and passed ``jad.release_m`` (or left the road), the trigger is checked again
after every analysis, and each time it fires the next vehicle to enter becomes the next AbV,
up to ``jad.max_abvs``; each AbV has its own plan (:class:`~jadsumo.control.abv_plan.AbVPlan`:
its carried shadow and t_ep from the latest estimate). With ``release_m >= p_jen`` at most one
AbV is on the slow-in section at a time; the earlier ones drive by IDM+ (fast-out).

The oracle (``jad.prediction = "oracle"``, :class:`~jadsumo.control.oracle.TwinOracle`): the
trigger's delay and every t_ep come from the twin's true traffic instead of the estimate (a
loop confirmation, if asked for, still reads the run's own loops). ``"oracle-end"`` takes only
the t_ep from the twin (the estimate's trigger), ``"oracle-dispatch"`` only the trigger (the
estimate's t_ep): the two split what the estimate costs between when and where it sends the AbV.

The law's parameters are the scenario's ``[jad]``; its desired speed is the one in force at the
control step (:func:`jadsumo.truth.drivers.driver_at`: ``driver.v_des_mps``, or a later
``driver.v_des_after_mps`` after a mid-run change such as rain).
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
import pandas as pd

from jadsumo.control.abv_plan import ABV_ID, AbVPlan, Prediction, Walk
from jadsumo.control.confirm import loops_show_jam
from jadsumo.control.count_end import (
    count_warnings,
    counted_end_time,
    counted_waypoints,
    fused_counts,
)
from jadsumo.control.forecast import JAM_SPEED_MPS, equilibrium_speed, predict_states
from jadsumo.control.law import Fallback, Mode, abv_acceleration
from jadsumo.control.oracle import TwinOracle
from jadsumo.control.shadow import ShadowResult
from jadsumo.control.shadow_bounded import shadow_through
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.numeric import FloatArray
from jadsumo.scenario.schema import Scenario
from jadsumo.truth.drivers import driver_at

log = logging.getLogger(__name__)


class JADController:
    """Dispatches the AbVs, predicts each one's t_ep once per period and commands the AbV on
    the slow-in section every control step (:class:`~jadsumo.control.abv_plan.AbVPlan` holds
    each AbV's plan)."""

    fallback: Fallback = "idm"
    """What the AbV does on [p_jst, p_jen] while there is no prediction
    (:data:`jadsumo.control.law.Fallback`)."""

    def __init__(
        self, scenario: Scenario, estimation: PeriodicEstimation, oracle: TwinOracle | None = None
    ) -> None:
        self.scenario = scenario
        self.est = estimation
        self.jad = scenario.jad
        self.oracle = oracle
        if self.jad.uses_twin_traffic and oracle is None:
            raise ValueError(
                f"jad.prediction = {self.jad.prediction!r} needs the twin's traffic (oracle=...)"
            )
        self.horizon_steps = math.ceil(self.jad.horizon_s / scenario.ctm.step_s)
        self.period_s = scenario.detectors.period_s
        self.plans: list[AbVPlan] = []
        if self.jad.dispatch == "fixed":  # the extra vehicle: dispatched at its departure
            self.plans.append(AbVPlan(1, self.jad.abv_depart_s, vehicle=ABV_ID))
        self.warnings: list[str] = count_warnings(scenario)
        self.trigger_rows: list[tuple[float, float]] = []  # (t, predicted delay) of each check

    # -- the current AbV (the last dispatched) ---------------------------------------------
    @property
    def plan(self) -> AbVPlan | None:
        """The last AbV's plan (the one on or bound for the slow-in section), or None."""
        return self.plans[-1] if self.plans else None

    @property
    def dispatched_s(self) -> float | None:
        """When the first AbV was dispatched [s] (fixed: its departure), or None."""
        return self.plans[0].dispatched_s if self.plans else None

    @property
    def dispatch_delay_s(self) -> float | None:
        """The predicted delay to p_ep that fired the first AbV's trigger [s], or None."""
        return self.plans[0].dispatch_delay_s if self.plans else None

    @property
    def awaiting_vehicle(self) -> bool:
        """Whether a dispatch fired and the clock is to make the next vehicle the AbV."""
        return self.plan is not None and self.plan.vehicle is None

    @property
    def started(self) -> bool:
        return self.plan is not None and self.plan.started

    @property
    def t_ep(self) -> float | None:
        """The current AbV's end time [s] (None: no prediction yet, or none in the horizon)."""
        return None if self.plan is None else self.plan.t_ep

    @property
    def predictions(self) -> list[Prediction]:
        return [p for plan in self.plans for p in plan.predictions]

    @property
    def abv_rows(self) -> list[tuple[float, float, float, float, str]]:
        """The current AbV's control records (``t_s, pos_m, speed_mps, v_cmd_mps, mode``)."""
        return [] if self.plan is None else self.plan.rows

    def assign(self, vehicle: str) -> None:
        """The clock made ``vehicle`` (the first to enter after the dispatch) the AbV."""
        assert self.plan is not None and self.plan.vehicle is None
        self.plan.vehicle = vehicle

    def on_period(
        self, t_s: float, abv_pos_m: float | None, abv_speed_mps: float | None = None
    ) -> None:
        """The end of a period (after the analysis): dispatch, or predict the current AbV's
        t_ep; ``abv_pos_m`` is its chainage if it is on the road, else None, and
        ``abv_speed_mps`` its speed (the bounded shadow starts from it; default: its cell's)."""
        plan = self.plan
        if plan is None or (plan.finished and self._released(abv_pos_m)):
            if len(self.plans) < self.jad.n_abvs_max:
                self._trigger(t_s)
            return
        if plan.vehicle is None:
            return  # dispatched: waiting for the next vehicle to enter
        oracle = self.jad.oracle_end
        walk = self._oracle_walk(plan.vehicle) if oracle else self._count_walk(plan, abv_pos_m)
        warning = plan.update(t_s, abv_pos_m, abv_speed_mps, self.jad, self.period_s, walk)
        if warning is not None:
            msg = f"{warning}; fallback: {self.fallback}"
            log.warning(msg)
            self.warnings.append(msg)

    def _released(self, abv_pos_m: float | None) -> bool:
        """Whether the finished current AbV has passed ``jad.release_m`` (or left the road)."""
        return abv_pos_m is None or abv_pos_m >= self.jad.release_point_m

    def _states(self) -> FloatArray:
        """The CTM run ahead over the horizon from the current estimate."""
        est = self.est.estimator
        return predict_states(
            est.densities, est.theta, self.est.grid, self.est.last_inflow_vps, self.horizon_steps
        )

    def _walk(
        self, p0_m: float, v0_mps: float | None, t_s: float, carry_s: float | None = None
    ) -> ShadowResult:
        """The shadow from ``p0_m`` now through the states predicted from the estimate, by the
        motion model of ``jad.shadow``; a bounded shadow without a speed starts at its cell's."""
        est = self.est.estimator
        return shadow_through(
            self._states(), est.theta, self.scenario, self.est.grid, p0_m, v0_mps, t_s, carry_s
        )

    def _count_walk(self, plan: AbVPlan, abv_pos_m: float | None) -> Walk:
        """:meth:`_walk`, its t_ep from the loops' counts with ``jad.end_time = "count"``
        (:mod:`jadsumo.control.count_end`; the shadow's where they give none), the counts
        combined with the estimate from the AbV at ``abv_pos_m`` on if ``jad.count_sd_veh``."""
        if self.jad.end_time != "count" or plan.rank_veh is None:
            return self._walk
        rank, jad = plan.rank_veh, self.jad

        def walk(p0_m: float, v0_mps: float | None, t_s: float, carry_s: float) -> ShadowResult:
            states, theta = self._states(), self.est.estimator.theta
            res = shadow_through(
                states, theta, self.scenario, self.est.grid, p0_m, v0_mps, t_s, carry_s
            )
            cum = fused_counts(self.est, rank, plan.dispatched_s, t_s, abv_pos_m, jad.count_sd_veh)
            t_ep = counted_end_time(self.est, states, t_s, p0_m, jad.p_ep_m, rank, cum)
            if t_ep is None:
                return res
            ways = (
                counted_waypoints(self.est, states, t_s, jad.p_ep_m, rank, cum)
                if jad.waypoints == "loops"
                else ()
            )
            return dataclasses.replace(res, t_ep_s=t_ep, waypoints=ways)

        return walk

    def _oracle_walk(self, vehicle: str) -> Walk:
        """The oracle's shadow: the twin's trajectory of ``vehicle`` (:class:`TwinOracle`)."""
        oracle = self.oracle
        assert oracle is not None

        def walk(p0_m: float, v0_mps: float | None, t_s: float, carry_s: float) -> ShadowResult:
            return oracle.shadow(vehicle, t_s, carry_s)

        return walk

    def _trigger(self, t_s: float) -> None:
        """Dispatch the next AbV if a vehicle entering now is predicted to be delayed by at
        least ``jad.trigger_delay_s`` on its way to p_ep (see the module docstring)."""
        delay = self._oracle_delay(t_s) if self.jad.oracle_dispatch else self._estimate_delay(t_s)
        self.trigger_rows.append((t_s, math.nan if delay is None else delay))
        if delay is not None and delay >= self.jad.trigger_delay_s and self._loops_confirm():
            rank = float(self.est.cumulative_veh[0])  # the vehicles ahead of the next to enter
            self.plans.append(AbVPlan(len(self.plans) + 1, t_s, delay, rank_veh=rank))

    def _jam_cells(self) -> slice:
        """The cells the trigger looks for a jam in: from the one holding p_jst to the one
        starting at p_ep."""
        edges = self.est.grid.edges_m
        lo, hi = np.searchsorted(edges, [self.jad.p_jst_m, self.jad.p_ep_m], side="right")
        return slice(max(int(lo) - 1, 0), int(hi))

    def _loops_confirm(self) -> bool:
        """Whether the loops confirm the jam (``jad.trigger_confirm``; always with "none"):
        the latest period's speed q·L_eff/o at a loop measuring one of the trigger's cells is
        below the jam speed (:func:`jadsumo.control.confirm.loops_show_jam`)."""
        if self.jad.trigger_confirm == "none":
            return True
        est = self.est
        if est.last_flow_vps is None or est.last_occupancy is None:
            return False  # no loop data yet
        cells = est.layout.occupancy_cell(est.grid.n_cells)
        jam = self._jam_cells()
        on = (cells >= jam.start) & (cells < jam.stop)
        return loops_show_jam(est.last_flow_vps[on], est.last_occupancy[on], est.layout.l_eff_m)

    def _estimate_delay(self, t_s: float) -> float | None:
        """The estimate's delay of a vehicle entering now: None if the estimate shows no jam
        between p_jst and p_ep, or the shadow from the entrance does not reach p_ep."""
        est, grid = self.est.estimator, self.est.grid
        theta = est.theta
        v_now = equilibrium_speed(est.densities, theta, grid)[self._jam_cells()]
        if not (v_now < JAM_SPEED_MPS).any():  # the estimate shows no jam on the way to p_ep
            return None
        res = self._walk(0.0, None, t_s)
        if res.t_ep_s is None:  # not through within the horizon: no end time to steer for
            return None
        return res.t_ep_s - t_s - self.jad.p_ep_m / float(theta[0])

    def _oracle_delay(self, t_s: float) -> float | None:
        """The twin's delay of the next vehicle to enter, against the desired speed."""
        assert self.oracle is not None
        return self.oracle.delay_s(t_s, driver_at(self.scenario, t_s).v_des_mps)

    def acceleration(
        self, t_s: float, pos_m: float, v_mps: float, a_des: float
    ) -> tuple[float, Mode]:
        """The current AbV's acceleration [m/s²] for the next control step (eq. 17), with the
        desired speed in force at ``t_s``."""
        v_des = driver_at(self.scenario, t_s).v_des_mps
        return abv_acceleration(
            pos_m,
            v_mps,
            t_s,
            self.t_ep,
            a_des,
            self.jad,
            v_des,
            active=self.started,
            fallback=self.fallback,
            waypoints=() if self.plan is None else self.plan.waypoints,
        )

    def record(self, t_s: float, pos_m: float, v_mps: float, v_cmd: float, mode: str) -> None:
        """One control step of the current AbV."""
        if self.plan is not None:
            self.plan.rows.append((t_s, pos_m, v_mps, v_cmd, mode))

    # -- tables ------------------------------------------------------------------------------
    def predictions_table(self) -> pd.DataFrame:
        """``abv, t_s, shadow_pos_m, shadow_speed_mps, t_ep_s`` of every AbV (NaN where no t_ep
        was predicted)."""
        return _concat([p.predictions_table() for p in self.plans], AbVPlan(0, 0.0))

    def abv_table(self) -> pd.DataFrame:
        """``abv, vehicle, t_s, pos_m, speed_mps, v_cmd_mps, mode`` every control step an AbV
        was commanded on the road."""
        tables = [p.abv_table() for p in self.plans]
        return _concat(tables, AbVPlan(0, 0.0), abv=True)

    def dispatch_table(self) -> pd.DataFrame:
        """``abv, vehicle, dispatch_s, dispatch_delay_s, rank_veh`` of every AbV dispatched
        (``rank_veh``: the entrance loop's count at a trigger dispatch, NaN for a fixed one)."""
        return pd.DataFrame(
            {
                "abv": pd.Series([p.number for p in self.plans], dtype="int64"),
                "vehicle": pd.Series([p.vehicle for p in self.plans], dtype="object"),
                "dispatch_s": pd.Series([p.dispatched_s for p in self.plans], dtype="float64"),
                "dispatch_delay_s": pd.Series(
                    [_nan(p.dispatch_delay_s) for p in self.plans], dtype="float64"
                ),
                "rank_veh": pd.Series([_nan(p.rank_veh) for p in self.plans], dtype="float64"),
            }
        )


def _nan(x: float | None) -> float:
    return math.nan if x is None else x


def _concat(tables: list[pd.DataFrame], empty: AbVPlan, abv: bool = False) -> pd.DataFrame:
    """The plans' tables one after another (an empty plan's table, with its columns and
    types, when there is none)."""
    if not tables:
        return empty.abv_table() if abv else empty.predictions_table()
    return pd.concat(tables, ignore_index=True)
