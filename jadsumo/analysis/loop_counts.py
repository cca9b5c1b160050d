"""A JAD run's loop data as the count end time reads it (``jad.end_time = "count"``): the
cumulative counts, flows and occupancies per period and loop, and the AbV's rank. The offline
replays (:mod:`jadsumo.analysis.plan_sources`, :mod:`jadsumo.analysis.waypoints`) read them
as the controller's :class:`~jadsumo.estimation.periodic.PeriodicEstimation` did."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from jadsumo.estimation.ctm import CTMGrid
from jadsumo.estimation.observation import LoopLayout
from jadsumo.numeric import FloatArray
from jadsumo.scenario.schema import Scenario
from jadsumo.units import pct_to_fraction, veh_h_to_si

__all__ = ["LoopCounts"]


@dataclass(frozen=True)
class LoopCounts:
    """A run's loop data as the count end time reads it: per period ``times_s``, the
    ``cumulative_veh`` counts (a NaN period stays NaN), ``flow_vps`` and ``occupancy``
    (fractions) per loop of ``layout``, and ``rank_veh``, the entrance loop's count at the
    AbV's dispatch (the vehicles ahead of it)."""

    times_s: FloatArray
    cumulative_veh: FloatArray
    flow_vps: FloatArray
    occupancy: FloatArray
    layout: LoopLayout
    rank_veh: float

    @classmethod
    def of(
        cls, sc: Scenario, grid: CTMGrid, det: pd.DataFrame, dispatches_s: Sequence[float],
        abv: int = 1,
    ) -> LoopCounts:  # fmt: skip
        """From a run's ``detectors.parquet`` ``det`` and the dispatch time of AbV ``abv``
        (1-based) among its ``dispatches_s``."""
        q_table = det.pivot(index="t_s", columns="pos_m", values="flow_veh_h")
        flow = veh_h_to_si(q_table.to_numpy(dtype=np.float64))
        occ = det.pivot(index="t_s", columns="pos_m", values="occupancy_pct")
        cumulative = np.cumsum(flow * sc.detectors.period_s, axis=0)
        times = q_table.index.to_numpy(dtype=np.float64)
        if abv > len(dispatches_s):
            raise ValueError(f"abv {abv}: no dispatch time in metrics.json (abv_dispatches_s)")
        k0 = int(np.searchsorted(times, dispatches_s[abv - 1] - 1e-9))
        layout = LoopLayout.every(grid, sc.detectors.spacing_m, sc.driver.length_m)
        occupancy = pct_to_fraction(occ.to_numpy(dtype=np.float64))
        return cls(times, cumulative, flow, occupancy, layout, float(cumulative[k0, 0]))

    def period(self, t_s: float) -> int:
        """The row of the period that ends at ``t_s`` (an analysis time)."""
        return int(np.searchsorted(self.times_s, t_s - 1e-9))
