"""Unit conversions between the SI units used inside the code and the units at the edges.

Inside jadsumo everything is SI: metres, seconds, m/s and vehicles per metre (veh/m) or per
second (veh/s). Scenario files, tables and plots use veh/km, veh/h and percent; convert here and
nowhere else.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

T = TypeVar("T", float, NDArray[np.float64])

VEH_KM_PER_VEH_M = 1000.0
VEH_H_PER_VEH_S = 3600.0
PCT_PER_FRACTION = 100.0
VEH_KM = 1e-3
"""1 veh/km in veh/m (multiply a veh/km value by this)."""
VEH_H = 1.0 / 3600.0
"""1 veh/h in veh/s (multiply a veh/h value by this)."""
VEH_S_PER_VEH_H = 3600.0
"""veh·s in one veh·h: the edge unit of TTS and delay."""
MS_TO_KMH = 3.6
"""m/s → km/h, and m/s² → km/h/s."""
ML_PER_L = 1000.0
"""millilitres in a litre."""


def veh_km_to_si(x: T) -> T:
    """veh/km → veh/m."""
    return x / VEH_KM_PER_VEH_M


def si_to_veh_km(x: T) -> T:
    """veh/m → veh/km."""
    return x * VEH_KM_PER_VEH_M


def veh_h_to_si(x: T) -> T:
    """veh/h → veh/s."""
    return x / VEH_H_PER_VEH_S


def si_to_veh_h(x: T) -> T:
    """veh/s → veh/h."""
    return x * VEH_H_PER_VEH_S


def pct_to_fraction(x: T) -> T:
    """percent → fraction."""
    return x / PCT_PER_FRACTION


def fraction_to_pct(x: T) -> T:
    """fraction → percent."""
    return x * PCT_PER_FRACTION
