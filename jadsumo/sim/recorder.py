"""The recorder: collects per-step samples in memory and turns them into tidy tables once.

It only records: what the loops report (noise and faults included) comes from the measurement
model, :class:`jadsumo.truth.loops.LoopMeasurement`, which the clock feeds to the estimator too.

Tables follow the run-directory contract of DESIGN.md (edge units: veh/h, percent).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from jadsumo.control.abv_plan import ABV_ID
from jadsumo.numeric import FloatArray
from jadsumo.scenario.schema import Scenario
from jadsumo.truth.loops import LoopReading


class Recorder:
    """Collects what a run produces; :meth:`tables` builds the DataFrames at the end."""

    def __init__(
        self,
        scenario: Scenario,
        loop_pos_m: FloatArray,
        loop_ids: list[str],
        record_trajectories: bool = True,
    ) -> None:
        self.scenario = scenario
        self.loop_pos_m = np.asarray(loop_pos_m, dtype=float)
        self.loop_ids = list(loop_ids)
        self.record_trajectories = record_trajectories
        self._traj: list[tuple[float, list[str], FloatArray, FloatArray, FloatArray]] = []
        # (t, flow fed, occupancy fed, speed fed, flow raw, occupancy raw, fault status,
        #  SUMO's own flow, occupancy and speed)
        self._det: list[tuple[Any, ...]] = []
        self.depart_s: dict[str, float] = {}
        self.arrive_s: dict[str, float] = {}
        self.fuel_ml: dict[str, float] = {}  # VT-Micro over the whole trip, at arrival
        self.pending = 0
        # the AbVs' ids (``is_abv`` of the trajectories); the clock adds one at each trigger
        # dispatch
        self.abv_ids: list[str] = [ABV_ID] if scenario.jad.extra_vehicle else []

    @classmethod
    def from_tables(
        cls,
        scenario: Scenario,
        loop_pos_m: FloatArray,
        loop_ids: list[str],
        tables: tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame],
        t_s: float,
    ) -> Recorder:
        """The recorder of a run as it stood at the end of the step at ``t_s``, rebuilt from
        the run's own ``tables`` (:meth:`trajectory_table`, :meth:`detector_table`,
        :meth:`travel_times`, read back from Parquet, which keeps every float64 exactly): its
        samples, loop periods, departures and arrivals up to ``t_s``. The AbV ids are this
        recorder's own (``scenario``'s)."""
        traj, det, travel = tables
        rec = cls(scenario, loop_pos_m, loop_ids, record_trajectories=True)
        tr = traj[traj["t_s"].to_numpy() <= t_s]
        t = tr["t_s"].to_numpy(dtype=float)
        ids = tr["vehicle"].to_numpy(dtype=object)
        pos, v, a = (tr[c].to_numpy(dtype=float) for c in ("pos_m", "speed_mps", "accel_mps2"))
        cuts = np.flatnonzero(np.diff(t)) + 1
        for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(t)], strict=True):
            if hi > lo:
                sl = slice(int(lo), int(hi))
                rec._traj.append((float(t[lo]), ids[sl].tolist(), pos[sl], v[sl], a[sl]))
        d = det[det["t_s"].to_numpy() <= t_s]
        m = len(rec.loop_ids)
        if len(d) % m:
            raise ValueError(f"detectors: {len(d)} rows up to {t_s:g} s, not whole periods of {m}")
        cols = ("flow_veh_h", "occupancy_pct", "speed_mps", "flow_raw_veh_h",
                "occupancy_raw_pct", "fault", "flow_sumo_veh_h", "occupancy_sumo_pct",
                "speed_sumo_mps")  # fmt: skip
        per = [d[c].to_numpy().reshape(-1, m) for c in cols]
        times = d["t_s"].to_numpy(dtype=float)[::m]
        rec._det = [(float(times[i]), *(p[i] for p in per)) for i in range(len(times))]
        veh = travel["vehicle"].astype(str).tolist()
        dep, arr, fuel = (
            travel[c].to_numpy(dtype=float) for c in ("depart_s", "arrive_s", "fuel_ml")
        )
        for i in np.flatnonzero(dep <= t_s).tolist():
            rec.depart_s[veh[i]] = float(dep[i])
        for i in np.flatnonzero(arr <= t_s).tolist():  # NaN (still on the road) compares False
            rec.arrive_s[veh[i]] = float(arr[i])
            rec.fuel_ml[veh[i]] = float(fuel[i])
        return rec

    # -- collection (hot path: keep cheap) -------------------------------------------------
    def departures(self, ids: tuple[str, ...], t: float) -> None:
        for v in ids:
            self.depart_s[v] = t

    def arrivals(self, ids: tuple[str, ...], t: float, fuel_ml: dict[str, float]) -> None:
        for v in ids:
            self.arrive_s[v] = t
        self.fuel_ml.update(fuel_ml)

    def trajectories(
        self, t: float, ids: list[str], pos_m: FloatArray, v: FloatArray, a: FloatArray
    ) -> None:
        if self.record_trajectories:
            self._traj.append((t, list(ids), pos_m.copy(), v.copy(), a.copy()))

    def detectors(
        self,
        t: float,
        reading: LoopReading,
        sumo_reading: tuple[FloatArray, FloatArray, FloatArray] | None = None,
    ) -> None:
        """Store one period of loop data.

        Args:
            t: End of the period [s].
            reading: The loops' reading, as fed to the estimator and true
                (:class:`jadsumo.truth.loops.LoopMeasurement`).
            sumo_reading: SUMO's own E1 readings (count, occupancy %, speed m/s), recorded
                beside the loop data for cross-checking (NaN if not given).
        """
        r = reading
        if sumo_reading is None:
            sumo_reading = (np.full(r.flow_veh_h.size, np.nan),) * 3
        n_sumo, occ_sumo, spd_sumo = (np.array(a, dtype=float) for a in sumo_reading)
        self._det.append(
            (
                t, r.flow_veh_h, r.occupancy_pct, r.speed_mps, r.flow_raw_veh_h,
                r.occupancy_raw_pct, r.fault,
                n_sumo * 3600.0 / self.scenario.detectors.period_s, occ_sumo, spd_sumo,
            )
        )  # fmt: skip

    # -- tables --------------------------------------------------------------------------
    def trajectory_table(self) -> pd.DataFrame:
        """``t_s, vehicle, pos_m, speed_mps, accel_mps2, is_abv``."""
        if not self._traj:
            return pd.DataFrame(
                {
                    "t_s": pd.Series(dtype=float),
                    "vehicle": pd.Series(dtype=str),
                    "pos_m": pd.Series(dtype=float),
                    "speed_mps": pd.Series(dtype=float),
                    "accel_mps2": pd.Series(dtype=float),
                    "is_abv": pd.Series(dtype=bool),
                }
            )
        sizes = [len(ids) for _, ids, *_ in self._traj]
        ids = [v for _, vs, *_ in self._traj for v in vs]
        return pd.DataFrame(
            {
                "t_s": np.repeat([t for t, *_ in self._traj], sizes),
                "vehicle": ids,
                "pos_m": np.concatenate([p for _, _, p, _, _ in self._traj]),
                "speed_mps": np.concatenate([v for _, _, _, v, _ in self._traj]),
                "accel_mps2": np.concatenate([a for *_, a in self._traj]),
                "is_abv": pd.Index(ids, dtype=object).isin(self.abv_ids),
            }
        )

    def detector_table(self) -> pd.DataFrame:
        """``t_s`` (end of period), ``detector, pos_m, flow_veh_h, occupancy_pct, speed_mps``
        as fed to the estimator, the noise- and fault-free ``flow_raw_veh_h,
        occupancy_raw_pct``, the ``fault`` status, and SUMO's own E1 readings
        ``flow_sumo_veh_h, occupancy_sumo_pct, speed_sumo_mps`` (see :mod:`jadsumo.truth.loops`)."""
        m = len(self.loop_ids)
        rows = len(self._det)

        def col(k: int) -> Any:
            return np.concatenate([r[k] for r in self._det]) if rows else []

        return pd.DataFrame(
            {
                "t_s": np.repeat([r[0] for r in self._det], m),
                "detector": self.loop_ids * rows,
                "pos_m": np.tile(self.loop_pos_m, rows),
                "flow_veh_h": col(1),
                "occupancy_pct": col(2),
                "speed_mps": col(3),
                "flow_raw_veh_h": col(4),
                "occupancy_raw_pct": col(5),
                "fault": col(6).astype(str) if rows else [],
                "flow_sumo_veh_h": col(7),
                "occupancy_sumo_pct": col(8),
                "speed_sumo_mps": col(9),
            }
        )

    def travel_times(self) -> pd.DataFrame:
        """One row per inserted vehicle: ``vehicle, depart_s, arrive_s, travel_time_s,
        fuel_ml`` (VT-Micro over the trip; NaN for vehicles still on the road at the end)."""
        ids = list(self.depart_s)
        dep = np.array([self.depart_s[v] for v in ids], dtype=float)
        arr = np.array([self.arrive_s.get(v, np.nan) for v in ids], dtype=float)
        fuel = np.array([self.fuel_ml.get(v, np.nan) for v in ids], dtype=float)
        return pd.DataFrame(
            {
                "vehicle": ids,
                "depart_s": dep,
                "arrive_s": arr,
                "travel_time_s": arr - dep,
                "fuel_ml": fuel,
            }
        )
