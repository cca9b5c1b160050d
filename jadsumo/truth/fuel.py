"""VT-Micro fuel-consumption model (Ahn, Rakha, Trani and Van Aerde 2002).

Source: K. Ahn, H. Rakha, A. Trani and M. Van Aerde, "Estimating vehicle fuel consumption and
emissions based on instantaneous speed and acceleration levels", Journal of Transportation
Engineering 128(2), 182-190, 2002; coefficient matrices as in /work/shared/reference/models.md
§6 (copied verbatim below)::

    ln F = Σ_{i=0..3} Σ_{j=0..3} K_ij · vⁱ · aʲ,   K = L for a >= 0,  K = M for a < 0,

with v in km/h, a in km/h/s and the fuel rate F in litres per second. Check values (models.md
§6): F(0, 0) = 4.37e-4 L/s (1.58 L/h idle), F(50 km/h, 0) = 1.16e-3 L/s,
F(97.2 km/h, 0) = 2.20e-3 L/s, F(60 km/h, +3.6 km/h/s) = 4.90e-3 L/s.

Stated assumptions:

* Calibration envelope. The regression was fitted to speeds up to about 130 km/h and
  accelerations between about -5 and +10 km/h/s (≈ -1.39 to +2.78 m/s²); outside it the cubic
  polynomial in the exponent extrapolates wildly. Inputs are therefore clipped, after the
  conversion to km/h and km/h/s, to v ∈ [0, 130] km/h and a ∈ [-5, 10] km/h/s. A hard brake
  of -3 m/s² is thus charged the fuel of -1.39 m/s²; a negative speed that of standstill.
* The matrix is chosen by the sign of the (clipped) acceleration: L for a >= 0 (including
  -0.0), M for a < 0. The model is slightly discontinuous at a = 0 (L and M differ in the
  speed-only row, e.g. 0.02799 vs 0.02804 per km/h); the paper has the same jump.
* NaN inputs give NaN.

Evaluation. The exponent is evaluated in Horner form, first in a for each power of v, then in
v: ``p_i = K_i0 + a (K_i1 + a (K_i2 + a K_i3))``, ``ln F = p_0 + v (p_1 + v (p_2 + v p_3))``
(15 multiplications, 15 additions, one ``exp``). :func:`vt_micro_rate` (numpy, vectorised) and
:func:`vt_micro_rate_scalar` (numba, one vehicle, used inside
:func:`jadsumo.truth.kernel.advance_platoon`) perform these operations in the same order; the numba
version may fuse each multiply-add into one FMA (``fastmath={"contract"}``, on this function
only: ~10 % of its cost) and uses the C library's ``exp``, so the two differ by a few units in
the last place: < 1e-14 relative (tested).

Numba cache: the cached machine code of every compiled function (the kernel that calls
:func:`vt_micro_rate_scalar` included) is stamped with the contents of this file and of the
other compiled sources (:data:`jadsumo.numeric.COMPILED_SOURCES`): after an edit here the
next process recompiles them, it never runs the old coefficients.
"""

from __future__ import annotations

import math
from typing import cast, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jadsumo.numeric import njit
from jadsumo.units import ML_PER_L, MS_TO_KMH

__all__ = [
    "A_MAX_KMHPS",
    "A_MIN_KMHPS",
    "L_COEF",
    "M_COEF",
    "V_MAX_KMH",
    "fuel_ml",
    "vt_micro_ln_rate_scalar",
    "vt_micro_rate",
    "vt_micro_rate_scalar",
]


V_MAX_KMH = 130.0  # calibration envelope, see the module docstring
A_MIN_KMHPS = -5.0
A_MAX_KMHPS = 10.0

# L (a >= 0): rows i = power of v [km/h], columns j = power of a [km/h/s]
L_COEF: NDArray[np.float64] = np.array(
    [
        [-7.73452, 0.22946, -0.00561, 0.00009773],
        [0.02799, 0.0068, -0.00077221, 0.00000838],
        [-0.0002228, -0.00004402, 7.90e-07, 8.17e-07],
        [1.09e-06, 4.80e-08, 3.27e-08, -7.79e-09],
    ]
)
# M (a < 0)
M_COEF: NDArray[np.float64] = np.array(
    [
        [-7.73452, -0.01799, -0.00427, 0.00018829],
        [0.02804, 0.00772, 0.00083744, -0.00003387],
        [-0.00021988, -0.00005219, -7.44e-06, 2.77e-07],
        [1.08e-06, 2.47e-07, 4.87e-08, 3.79e-10],
    ]
)
L_COEF.flags.writeable = False
M_COEF.flags.writeable = False

# the same numbers as flat tuples (row-major) for the numba version: compile-time constants
_L: tuple[float, ...] = tuple(float(c) for c in L_COEF.ravel())
_M: tuple[float, ...] = tuple(float(c) for c in M_COEF.ravel())


@overload
def vt_micro_rate(v_mps: float, a_mps2: float) -> float: ...
@overload
def vt_micro_rate(v_mps: ArrayLike, a_mps2: ArrayLike) -> NDArray[np.float64]: ...
def vt_micro_rate(v_mps: ArrayLike, a_mps2: ArrayLike) -> float | NDArray[np.float64]:
    """VT-Micro fuel rate, vectorised.

    Args:
        v_mps: Speed [m/s]; converted to km/h and clipped to [0, 130] km/h.
        a_mps2: Acceleration [m/s²] (broadcast against ``v_mps``); converted to km/h/s and
            clipped to [-5, 10] km/h/s. Its sign (after clipping) selects L (>= 0) or M (< 0).

    Returns:
        Fuel rate F [L/s], of the broadcast shape; a float (``np.float64``) if both inputs
        are scalars.
    """
    v = np.clip(np.asarray(v_mps, dtype=np.float64) * MS_TO_KMH, 0.0, V_MAX_KMH)
    a = np.clip(np.asarray(a_mps2, dtype=np.float64) * MS_TO_KMH, A_MIN_KMHPS, A_MAX_KMHPS)
    v, a = np.broadcast_arrays(v, a)
    k = np.where((a >= 0.0)[..., None, None], L_COEF, M_COEF)  # (..., 4, 4)
    p = [
        k[..., i, 0] + a * (k[..., i, 1] + a * (k[..., i, 2] + a * k[..., i, 3])) for i in range(4)
    ]
    ln_f = p[0] + v * (p[1] + v * (p[2] + v * p[3]))
    out: NDArray[np.float64] = np.exp(ln_f)
    if out.ndim == 0:
        return cast(float, out[()])
    return out


@njit(fastmath={"contract"})
def vt_micro_ln_rate_scalar(v_mps: float, a_mps2: float) -> float:
    """ln F of the VT-Micro fuel rate of one vehicle (numba; also callable from Python).

    The exponent of :func:`vt_micro_rate_scalar`: the operations of :func:`vt_micro_rate`
    before its ``exp``, in the same order (Horner form), each multiply-add possibly fused into
    an FMA (``fastmath={"contract"}``; no other fast-math flag). Coefficients as compile-time
    constants, no array access, no function call: numba inlines it.

    Args:
        v_mps: Speed [m/s]; clipped to [0, 130] km/h after conversion.
        a_mps2: Acceleration [m/s²]; clipped to [-5, 10] km/h/s after conversion.

    Returns:
        ln(F / (1 L/s)) [-]; NaN if an input is NaN.
    """
    v = v_mps * MS_TO_KMH
    a = a_mps2 * MS_TO_KMH
    # np.clip(x, lo, hi) = min(max(x, lo), hi), NaN passing through
    if v < 0.0:
        v = 0.0
    if v > V_MAX_KMH:
        v = V_MAX_KMH
    if a < A_MIN_KMHPS:
        a = A_MIN_KMHPS
    if a > A_MAX_KMHPS:
        a = A_MAX_KMHPS
    k = _L if a >= 0.0 else _M
    p0 = k[0] + a * (k[1] + a * (k[2] + a * k[3]))
    p1 = k[4] + a * (k[5] + a * (k[6] + a * k[7]))
    p2 = k[8] + a * (k[9] + a * (k[10] + a * k[11]))
    p3 = k[12] + a * (k[13] + a * (k[14] + a * k[15]))
    return p0 + v * (p1 + v * (p2 + v * p3))


@njit
def vt_micro_rate_scalar(v_mps: float, a_mps2: float) -> float:
    """VT-Micro fuel rate of one vehicle (numba; also callable from Python).

    ``exp(vt_micro_ln_rate_scalar(v_mps, a_mps2))``, one ``exp`` (the C library's); equal to
    :func:`vt_micro_rate` to < 1e-14 relative.

    Args:
        v_mps: Speed [m/s]; clipped to [0, 130] km/h after conversion.
        a_mps2: Acceleration [m/s²]; clipped to [-5, 10] km/h/s after conversion.

    Returns:
        Fuel rate F [L/s]; NaN if an input is NaN.
    """
    return math.exp(vt_micro_ln_rate_scalar(v_mps, a_mps2))


def fuel_ml(v_series: ArrayLike, a_series: ArrayLike, dt: float) -> float:
    """Fuel of one vehicle over a trajectory on the truth step, rectangle rule [ml].

    ``Σ_k vt_micro_rate(v[k], a[k]) · dt · 1000``, where step k covers [t_k, t_k + dt]:
    ``v[k] = v(t_k)`` is the speed at the START of the step and ``a[k] = (v(t_k + dt) -
    v(t_k)) / dt`` the realised acceleration over it (the truth model's ``accel``). This is
    what :func:`jadsumo.truth.kernel.advance_platoon` accumulates. First order in dt.

    Args:
        v_series: Speeds at the start of each step [m/s], 1-D.
        a_series: Accelerations over each step [m/s²], same shape.
        dt: Step [s], > 0.

    Returns:
        Fuel [ml] (0.0 for empty series).

    Raises:
        ValueError: If ``dt <= 0`` or the series are not 1-D of equal length.
    """
    if not dt > 0.0:
        raise ValueError("dt must be > 0")
    v = np.asarray(v_series, dtype=np.float64)
    a = np.asarray(a_series, dtype=np.float64)
    if v.ndim != 1 or v.shape != a.shape:
        raise ValueError("v_series and a_series must be 1-D and of equal length")
    return float(np.sum(vt_micro_rate(v, a) * dt * ML_PER_L))
