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
is something to absorb and an end time to steer for. The clock then makes the first vehicle
to enter the AbV (:attr:`JADController.dispatched_s`).

The law's parameters are the scenario's ``[jad]``; its desired speed is the one in force at the
control step (:func:`jadsumo.truth.drivers.driver_at`: ``driver.v_des_mps``, or a later
``driver.v_des_after_mps`` after a mid-run change such as rain).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from jadsumo.control.forecast import JAM_SPEED_MPS, equilibrium_speed, predict_states
from jadsumo.control.law import Fallback, Mode, abv_acceleration
from jadsumo.control.shadow import ShadowResult
from jadsumo.control.shadow import shadow_trajectory as walk_shadow
from jadsumo.control.shadow_bounded import bounded_shadow
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.numeric import FloatArray
from jadsumo.scenario.schema import Scenario
from jadsumo.truth.drivers import driver_at

log = logging.getLogger(__name__)


@dataclass
class Prediction:
    t_s: float
    shadow_pos_m: float
    t_ep_s: float | None


class JADController:
    """Predicts t_ep once per period and commands the AbV every control step."""

    fallback: Fallback = "idm"
    """What the AbV does on [p_jst, p_jen] while there is no prediction
    (:data:`jadsumo.control.law.Fallback`)."""

    def __init__(self, scenario: Scenario, estimation: PeriodicEstimation) -> None:
        self.scenario = scenario
        self.est = estimation
        self.jad = scenario.jad
        self.horizon_steps = math.ceil(self.jad.horizon_s / scenario.ctm.step_s)
        self.period_s = scenario.detectors.period_s
        self.started = False
        self.finished = False
        self.t_ep: float | None = None
        self._last: ShadowResult | None = None
        self.predictions: list[Prediction] = []
        self.abv_rows: list[tuple[float, float, float, float, str]] = []
        self.warnings: list[str] = []
        # when the AbV was dispatched [s] (fixed: its departure), and the predicted delay of a
        # vehicle entering at that time [s] (trigger only)
        self.dispatched_s: float | None = (
            self.jad.abv_depart_s if self.jad.dispatch == "fixed" else None
        )
        self.dispatch_delay_s: float | None = None
        self.trigger_rows: list[tuple[float, float]] = []  # (t, predicted delay) until it fires

    def on_period(
        self, t_s: float, abv_pos_m: float | None, abv_speed_mps: float | None = None
    ) -> None:
        """Predict t_ep at the end of a period (after the analysis); ``abv_pos_m`` is the AbV's
        chainage if it is on the road, else None, and ``abv_speed_mps`` its speed (the bounded
        shadow starts from it; default: its cell's speed)."""
        if self.finished:
            return
        if self.dispatched_s is None:
            self._trigger(t_s)
            return
        if self.started and (abv_pos_m is None or abv_pos_m > self.jad.p_jen_m):
            self.finished = True  # slow-in is over (fast-out or gone): no more predictions
            return
        if not self.started:
            if abv_pos_m is None or abv_pos_m < self.jad.p_jst_m:
                return
            self.started = True
            shadow = abv_pos_m  # JAD start: the only time the AbV's own position is used
            v0 = abv_speed_mps
        else:
            assert self._last is not None and self._last.carried_m is not None
            shadow, v0 = self._last.carried_m, self._last.carried_v_mps
        res = self._walk(shadow, v0, t_s, carry_s=self.period_s)
        self._last = res
        if res.t_ep_s is not None:
            self.t_ep = res.t_ep_s
        elif shadow < self.jad.p_ep_m:
            msg = (
                f"t = {t_s:g} s: the shadow (at {shadow:.0f} m) does not reach p_ep = "
                f"{self.jad.p_ep_m:g} m within the {self.jad.horizon_s:g} s "
                f"horizon; fallback: {self.fallback}"
            )
            log.warning(msg)
            self.warnings.append(msg)
            self.t_ep = None
        # else: the carried shadow has passed p_ep: keep the last t_ep
        self.predictions.append(Prediction(t_s, shadow, self.t_ep))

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
        est, grid = self.est.estimator, self.est.grid
        states = self._states()
        if self.jad.shadow == "paper":
            return walk_shadow(p0_m, t_s, states, grid, est.theta, self.jad.p_ep_m, carry_s)
        speeds = equilibrium_speed(states, est.theta, grid)
        if v0_mps is None:
            v0_mps = float(speeds[0, min(int(p0_m // grid.cell_m), grid.n_cells - 1)])
        v_fr = float(est.theta[0])
        driver = driver_at(self.scenario, t_s)
        return bounded_shadow(
            p0_m, v0_mps, t_s, speeds, grid, v_fr, self.jad.p_ep_m, driver,
            self.scenario.road, carry_s,
        )  # fmt: skip

    def _trigger(self, t_s: float) -> None:
        """Fire the trigger dispatch if a vehicle entering now is predicted to be delayed by at
        least ``jad.trigger_delay_s`` on its way to p_ep (see the module docstring)."""
        est, grid = self.est.estimator, self.est.grid
        theta = est.theta
        lo, hi = np.searchsorted(grid.edges_m, [self.jad.p_jst_m, self.jad.p_ep_m], side="right")
        v_now = equilibrium_speed(est.densities, theta, grid)[max(lo - 1, 0) : hi]
        if not (v_now < JAM_SPEED_MPS).any():  # the estimate shows no jam on the way to p_ep
            self.trigger_rows.append((t_s, math.nan))
            return
        res = self._walk(0.0, None, t_s)
        if res.t_ep_s is None:  # not through within the horizon: no end time to steer for
            self.trigger_rows.append((t_s, math.nan))
            return
        delay = res.t_ep_s - t_s - self.jad.p_ep_m / float(theta[0])
        self.trigger_rows.append((t_s, delay))
        if delay >= self.jad.trigger_delay_s:
            self.dispatched_s, self.dispatch_delay_s = t_s, delay

    def acceleration(
        self, t_s: float, pos_m: float, v_mps: float, a_des: float
    ) -> tuple[float, Mode]:
        """The AbV's acceleration [m/s²] for the next control step (eq. 17), with the desired
        speed in force at ``t_s``."""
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
        )

    def record(self, t_s: float, pos_m: float, v_mps: float, v_cmd: float, mode: str) -> None:
        self.abv_rows.append((t_s, pos_m, v_mps, v_cmd, mode))

    # -- tables ------------------------------------------------------------------------------
    def predictions_table(self) -> pd.DataFrame:
        """``t_s, shadow_pos_m, t_ep_s`` (NaN where no t_ep could be predicted)."""
        return pd.DataFrame(
            {
                "t_s": [p.t_s for p in self.predictions],
                "shadow_pos_m": [p.shadow_pos_m for p in self.predictions],
                "t_ep_s": [math.nan if p.t_ep_s is None else p.t_ep_s for p in self.predictions],
            }
        )

    def abv_table(self) -> pd.DataFrame:
        """``t_s, pos_m, speed_mps, v_cmd_mps, mode`` every control step the AbV is on the road."""
        return pd.DataFrame(
            self.abv_rows, columns=["t_s", "pos_m", "speed_mps", "v_cmd_mps", "mode"]
        )
