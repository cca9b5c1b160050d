"""The loops' confirmation of the trigger's jam (``jad.trigger_confirm = "loop"``).

The trigger dispatch (:mod:`jadsumo.control.controller`) fires on a jam the estimate shows.
An estimate started from a low sag capacity (the OE case's ρ_cr,sag) shows one before the
traffic has one, and the AbV then meets none (outcome ``no-jam``). With ``"loop"`` the trigger
fires only if, besides, the latest period's loop data show a jam at a loop on the same stretch:
measurements only, the flow and time occupancy the estimator is fed, no ground truth.

A loop's speed is the flow over the density its occupancy gives, the same map of occupancy to
density as the observation model (:mod:`jadsumo.estimation.observation`: o = L_eff·ρ, L_eff
the vehicle length, detector length 0)::

    v = q / k,   k = o / L_eff,   so   v = q·L_eff / o

With the loops' true time occupancy (a vehicle's body over the loop point) and one vehicle
length this is the space-mean (harmonic mean) speed of the vehicles that crossed it in the
period. The loop shows a jam when v is below
:data:`~jadsumo.control.forecast.JAM_SPEED_MPS` (15 m/s), the threshold of the estimate's rule,
the loop speeds of the estimation scores and the outcome's ``no-jam``. No vehicle over the loop
(o = 0) or a missing value (NaN: a dropout) shows none; a loop covered without a vehicle
crossing it (q = 0, o > 0: standing traffic) reads 0 m/s, a jam.

Pure numpy, SI units.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from jadsumo.control.forecast import JAM_SPEED_MPS
from jadsumo.numeric import FloatArray

__all__ = ["loop_speeds", "loops_show_jam"]


def loop_speeds(flow_vps: ArrayLike, occupancy: ArrayLike, l_eff_m: float) -> FloatArray:
    """Each loop's speed ``v = q·L_eff/o`` [m/s] from its period's flow and occupancy.

    Args:
        flow_vps: Flow q per loop [veh/s] (NaN: missing).
        occupancy: Time occupancy o per loop, a fraction in [0, 1] (NaN: missing).
        l_eff_m: The effective length L_eff [m] of o = L_eff·ρ (the vehicle length).

    Returns:
        v [m/s] per loop; NaN where a value is missing or no vehicle covered the loop (o <= 0).

    Raises:
        ValueError: shapes that differ, a flow below 0 or an occupancy outside [0, 1] (NaN
            aside), or ``l_eff_m`` not finite and > 0.
    """
    q = np.asarray(flow_vps, dtype=np.float64)
    o = np.asarray(occupancy, dtype=np.float64)
    if q.shape != o.shape:
        raise ValueError(f"flow_vps, occupancy: shapes {q.shape} and {o.shape} differ")
    if not (np.isfinite(l_eff_m) and l_eff_m > 0.0):
        raise ValueError(f"l_eff_m: {l_eff_m!r} m, must be finite and > 0")
    if (q < 0.0).any() or ((o < 0.0) | (o > 1.0)).any():  # NaN compares False: missing
        raise ValueError(
            f"flow_vps >= 0 and occupancy in [0, 1] (a fraction): got flow {q.tolist()}, "
            f"occupancy {o.tolist()}"
        )
    ok = np.isfinite(q) & np.isfinite(o) & (o > 0.0)
    v = np.full(q.shape, np.nan)
    np.divide(q * l_eff_m, o, out=v, where=ok)
    return v


def loops_show_jam(flow_vps: ArrayLike, occupancy: ArrayLike, l_eff_m: float) -> bool:
    """Whether some loop's speed (:func:`loop_speeds`) is below ``JAM_SPEED_MPS``."""
    v = loop_speeds(flow_vps, occupancy, l_eff_m)
    return bool((v[np.isfinite(v)] < JAM_SPEED_MPS).any())
