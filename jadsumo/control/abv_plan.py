"""One absorbing vehicle's plan: its dispatch, its carried shadow and end time, its records.

:class:`AbVPlan` is the per-AbV state of :class:`jadsumo.control.controller.JADController`
(one plan in ``jad.mode = "single"``, one per AbV in ``"sequential"``). At the first period
after the AbV entered the road at or beyond p_jst (JAD start) its shadow is seeded with the
AbV's own position and speed; afterwards the shadow is carried from period to period along
the previous prediction (the paper: only the AbV's initial position is given). Once the AbV has
passed p_jen (or left the road) the plan is finished: fast-out, no more predictions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import pandas as pd

from jadsumo.control.shadow import ShadowResult
from jadsumo.scenario.model_sections import JAD

__all__ = ["ABV_ID", "AbVPlan", "Prediction", "Walk"]

ABV_ID = "abv"
"""The SUMO id of the extra vehicle of a fixed dispatch (``jad.dispatch = "fixed"``)."""

Walk = Callable[[float, float | None, float, float], ShadowResult]
"""``walk(p0_m, v0_mps, t_s, carry_s)``: a shadow from ``p0_m`` (speed ``v0_mps``, None: its
cell's) at ``t_s``, carried ``carry_s`` ahead (the controller's motion model or the oracle)."""


@dataclass
class Prediction:
    """One prediction of an AbV's end time (``t_ep_s`` None: none within the horizon) from
    the shadow at ``shadow_pos_m`` with speed ``shadow_speed_mps`` (None: its cell's)."""

    t_s: float
    shadow_pos_m: float
    t_ep_s: float | None
    abv: int = 1
    shadow_speed_mps: float | None = None


@dataclass
class AbVPlan:
    """The plan of the ``number``-th AbV (1-based), dispatched at ``dispatched_s``.

    ``vehicle`` is its SUMO id once the clock has chosen it; ``dispatch_delay_s`` the predicted
    delay to p_ep that fired its trigger (None for a fixed dispatch); ``rank_veh`` the
    entrance loop's count at the dispatch, the vehicles ahead of it (trigger dispatch; the end
    time of ``jad.end_time = "count"``).
    """

    number: int
    dispatched_s: float
    dispatch_delay_s: float | None = None
    rank_veh: float | None = None
    vehicle: str | None = None
    started: bool = False
    finished: bool = False
    t_ep: float | None = None
    waypoints: tuple[tuple[float, float], ...] = ()
    last: ShadowResult | None = None
    predictions: list[Prediction] = field(default_factory=list)
    rows: list[tuple[float, float, float, float, str]] = field(default_factory=list)

    def update(
        self, t_s: float, pos_m: float | None, v_mps: float | None, jad: JAD, period_s: float,
        walk: Walk,
    ) -> str | None:  # fmt: skip
        """The end of a period (after the analysis): predict t_ep from the AbV's chainage
        ``pos_m`` (None: not on the road) and speed; returns a warning when the shadow does not
        reach p_ep within the horizon (the law's fallback then applies)."""
        if self.finished:
            return None
        if self.started and (pos_m is None or pos_m > jad.p_jen_m):
            self.finished = True  # slow-in is over (fast-out or gone): no more predictions
            return None
        if not self.started:
            if pos_m is None or pos_m < jad.p_jst_m:
                return None
            self.started = True
            shadow, v0 = pos_m, v_mps  # JAD start: the only time the AbV's own state is used
        else:
            assert self.last is not None and self.last.carried_m is not None
            shadow, v0 = self.last.carried_m, self.last.carried_v_mps
        res = walk(shadow, v0, t_s, period_s)
        self.last = res
        warning = None
        if res.t_ep_s is not None:
            self.t_ep, self.waypoints = res.t_ep_s, res.waypoints
        elif shadow < jad.p_ep_m:
            warning = (
                f"t = {t_s:g} s: the shadow of AbV {self.number} (at {shadow:.0f} m) does not "
                f"reach p_ep = {jad.p_ep_m:g} m within the {jad.horizon_s:g} s horizon"
            )
            self.t_ep, self.waypoints = None, ()
        # else: the carried shadow has passed p_ep: keep the last t_ep
        self.predictions.append(Prediction(t_s, shadow, self.t_ep, self.number, v0))
        return warning

    def predictions_table(self) -> pd.DataFrame:
        """``abv, t_s, shadow_pos_m, shadow_speed_mps, t_ep_s`` (NaN where no t_ep could be
        predicted, or where the shadow took its cell's speed)."""
        return pd.DataFrame(
            {
                "abv": pd.Series([p.abv for p in self.predictions], dtype="int64"),
                "t_s": pd.Series([p.t_s for p in self.predictions], dtype="float64"),
                "shadow_pos_m": pd.Series(
                    [p.shadow_pos_m for p in self.predictions], dtype="float64"
                ),
                "shadow_speed_mps": pd.Series(
                    [
                        math.nan if p.shadow_speed_mps is None else p.shadow_speed_mps
                        for p in self.predictions
                    ],
                    dtype="float64",
                ),
                "t_ep_s": pd.Series(
                    [math.nan if p.t_ep_s is None else p.t_ep_s for p in self.predictions],
                    dtype="float64",
                ),
            }
        )

    def abv_table(self) -> pd.DataFrame:
        """``abv, vehicle, t_s, pos_m, speed_mps, v_cmd_mps, mode`` every control step the AbV
        was commanded on the road."""
        df = pd.DataFrame(self.rows, columns=["t_s", "pos_m", "speed_mps", "v_cmd_mps", "mode"])
        df.insert(0, "vehicle", pd.Series([self.vehicle] * len(df), dtype="object"))
        df.insert(0, "abv", pd.Series([self.number] * len(df), dtype="int64"))
        return df
