"""Tests for jadsumo.truth.fuel: VT-Micro check values, a hand-computed deceleration, the clipping to
the calibration envelope, the rectangle rule and its convergence, numpy vs numba agreement."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from jadsumo.truth.fuel import (
    A_MAX_KMHPS,
    A_MIN_KMHPS,
    L_COEF,
    M_COEF,
    V_MAX_KMH,
    fuel_ml,
    vt_micro_ln_rate_scalar,
    vt_micro_rate,
    vt_micro_rate_scalar,
)

KMH = 1.0 / 3.6  # 1 km/h in m/s (and 1 km/h/s in m/s²)


def assert_printed(value: float, printed: float, digits: int = 3) -> None:
    """``value`` rounds to ``printed`` at ``digits`` significant digits."""
    assert f"{value:.{digits - 1}e}" == f"{printed:.{digits - 1}e}", (value, printed)


# --------------------------------------------------------------------------------------------
# Check values of models.md §6
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("v_kmh", "a_kmhps", "printed"),
    [
        (0.0, 0.0, 4.37e-4),  # idle, 1.58 L/h
        (50.0, 0.0, 1.16e-3),
        (97.2, 0.0, 2.20e-3),
        (60.0, 3.6, 4.90e-3),  # +1 m/s²
    ],
)
def test_check_values(v_kmh: float, a_kmhps: float, printed: float) -> None:
    f = vt_micro_rate(v_kmh * KMH, a_kmhps * KMH)
    assert isinstance(f, float)
    assert_printed(f, printed)
    assert_printed(vt_micro_rate_scalar(v_kmh * KMH, a_kmhps * KMH), printed)
    assert vt_micro_rate_scalar(v_kmh * KMH, a_kmhps * KMH) == pytest.approx(f, rel=1e-14)


def test_idle_in_litres_per_hour() -> None:
    # 4.3746e-4 L/s x 3600 s/h = 1.5749 L/h (models.md prints 1.58: 4.37e-4 rounded up twice)
    assert_printed(vt_micro_rate(0.0, 0.0) * 3600.0, 1.57)


def test_decelerating_case_by_hand() -> None:
    """v = 10 m/s = 36 km/h, a = -1 m/s² = -3.6 km/h/s: the M matrix, term by term.

    Powers: v^0..3 = 1, 36, 1296, 46656; a^0..3 = 1, -3.6, 12.96, -46.656.

    i = 0:  -7.73452  + (-0.01799)(-3.6)        + (-0.00427)(12.96)        + 0.00018829(-46.656)
          = -7.73452  + 0.064764                - 0.0553392                - 0.00878485824
          = -7.73388005824
    i = 1:  0.02804(36) + 0.00772(36)(-3.6)     + 0.00083744(36)(12.96)    - 0.00003387(36)(-46.656)
          = 1.00944   - 1.000512                + 0.3907160064             + 0.05688859392
          = 0.45653260032
    i = 2:  -0.00021988(1296) - 0.00005219(1296)(-3.6) - 7.44e-6(1296)(12.96) + 2.77e-7(1296)(-46.656)
          = -0.28496448 + 0.243497664           - 0.1249634304             - 0.016749130752
          = -0.183179377152
    i = 3:  1.08e-6(46656) + 2.47e-7(46656)(-3.6) + 4.87e-8(46656)(12.96)  + 3.79e-10(46656)(-46.656)
          = 0.05038848 - 0.0414865152           + 0.029447027712           - 0.000825000505344
          = 0.037523992006656
    ln F = -7.73388005824 + 0.45653260032 - 0.183179377152 + 0.037523992006656
         = -7.423002843065344
    F = exp(-7.423002843065344) = 5.97352693e-4 L/s   (2.15 L/h)
    """
    ln_f = -7.73388005824 + 0.45653260032 - 0.183179377152 + 0.037523992006656
    assert ln_f == pytest.approx(-7.423002843065344, abs=1e-14)
    assert vt_micro_ln_rate_scalar(10.0, -1.0) == pytest.approx(ln_f, abs=1e-13)
    f = vt_micro_rate(10.0, -1.0)
    assert f == pytest.approx(5.97352693e-4, rel=1e-8)
    assert f == pytest.approx(math.exp(ln_f), rel=1e-13)
    assert vt_micro_rate_scalar(10.0, -1.0) == pytest.approx(f, rel=1e-14)
    # the L matrix at the same point would give 1.33e-4 L/s: M was used
    ln_f_l = sum(L_COEF[i, j] * 36.0**i * (-3.6) ** j for i in range(4) for j in range(4))
    assert_printed(math.exp(ln_f_l), 1.33e-4)


def test_accelerating_case_by_hand() -> None:
    """v = 60 km/h, a = +3.6 km/h/s = +1 m/s² (the last check value): the L matrix, term by term.

    Powers: v^0..3 = 1, 60, 3600, 216000; a^0..3 = 1, 3.6, 12.96, 46.656.

    i = 0:  -7.73452 + 0.22946(3.6)     - 0.00561(12.96)         + 0.00009773(46.656)
          = -7.73452 + 0.826056         - 0.0727056              + 0.00455969088
          = -6.97660990912
    i = 1:  0.02799(60) + 0.0068(60)(3.6) - 0.00077221(60)(12.96) + 0.00000838(60)(46.656)
          = 1.6794      + 1.4688          - 0.600470496           + 0.0234586368
          = 2.5711881408
    i = 2:  -0.0002228(3600) - 0.00004402(3600)(3.6) + 7.90e-7(3600)(12.96) + 8.17e-7(3600)(46.656)
          = -0.80208         - 0.5704992             + 0.03685824            + 0.1372246272
          = -1.1984963328
    i = 3:  1.09e-6(216000) + 4.80e-8(216000)(3.6) + 3.27e-8(216000)(12.96) - 7.79e-9(216000)(46.656)
          = 0.23544         + 0.0373248            + 0.091539072            - 0.07850525184
          = 0.28579862016
    ln F = -6.97660990912 + 2.5711881408 - 1.1984963328 + 0.28579862016 = -5.31811948096
    F = exp(-5.31811948096) = 4.90196330e-3 L/s   (models.md: 4.90e-3)
    """
    ln_f = -6.97660990912 + 2.5711881408 - 1.1984963328 + 0.28579862016
    assert ln_f == pytest.approx(-5.31811948096, abs=1e-14)
    v, a = 60.0 * KMH, 3.6 * KMH
    assert vt_micro_ln_rate_scalar(v, a) == pytest.approx(ln_f, abs=1e-13)
    f = vt_micro_rate(v, a)
    assert f == pytest.approx(4.90196330e-3, rel=1e-8)
    assert f == pytest.approx(math.exp(ln_f), rel=1e-13)
    assert vt_micro_rate_scalar(v, a) == pytest.approx(f, rel=1e-14)
    # the M matrix at the same point would give a different rate: L was used
    ln_f_m = sum(M_COEF[i, j] * 60.0**i * 3.6**j for i in range(4) for j in range(4))
    assert math.exp(ln_f_m) != pytest.approx(f, rel=0.1)


def test_matrix_selected_by_sign() -> None:
    # a = 0 and a = -0.0: L; the smallest negative a: M (the model jumps slightly at a = 0)
    v = 20.0
    l0 = math.exp(sum(L_COEF[i, 0] * (3.6 * v) ** i for i in range(4)))
    m0 = math.exp(sum(M_COEF[i, 0] * (3.6 * v) ** i for i in range(4)))
    assert vt_micro_rate(v, 0.0) == pytest.approx(l0, rel=1e-14)
    assert vt_micro_rate(v, -0.0) == pytest.approx(l0, rel=1e-14)
    assert vt_micro_rate(v, -1e-300) == pytest.approx(m0, rel=1e-14)
    assert vt_micro_rate_scalar(v, -0.0) == pytest.approx(l0, rel=1e-14)
    assert vt_micro_rate_scalar(v, -1e-300) == pytest.approx(m0, rel=1e-14)
    assert l0 != pytest.approx(m0, rel=1e-3)


def test_matrices_verbatim() -> None:
    assert L_COEF.shape == M_COEF.shape == (4, 4)
    assert (L_COEF[0, 0], L_COEF[0, 3], L_COEF[3, 3]) == (-7.73452, 0.00009773, -7.79e-09)
    assert (M_COEF[1, 2], M_COEF[2, 2], M_COEF[3, 3]) == (0.00083744, -7.44e-06, 3.79e-10)
    assert not L_COEF.flags.writeable and not M_COEF.flags.writeable


# --------------------------------------------------------------------------------------------
# Calibration envelope
# --------------------------------------------------------------------------------------------


def test_clipping_to_the_envelope() -> None:
    assert (V_MAX_KMH, A_MIN_KMHPS, A_MAX_KMHPS) == (130.0, -5.0, 10.0)
    v_max = 130.0 * KMH
    a_max = 10.0 * KMH
    a_min = -5.0 * KMH
    cases = [
        ((200.0 * KMH, 0.0), (v_max, 0.0)),
        ((-3.0, 0.5), (0.0, 0.5)),
        ((15.0, 20.0 * KMH), (15.0, a_max)),
        ((15.0, -3.0), (15.0, a_min)),  # -3 m/s² = -10.8 km/h/s
        ((60.0, -9.0), (v_max, a_min)),
        ((60.0, 9.0), (v_max, a_max)),
    ]
    for (v, a), (v_c, a_c) in cases:
        f = vt_micro_rate(v, a)
        assert f == vt_micro_rate(v_c, a_c), (v, a)
        assert vt_micro_rate_scalar(v, a) == pytest.approx(f, rel=1e-14), (v, a)
    # the clipping matters: unclipped, the cubic would give 1.68 L/s at 54 km/h, 20 km/h/s
    ln_raw = sum(L_COEF[i, j] * 54.0**i * 20.0**j for i in range(4) for j in range(4))
    assert_printed(math.exp(ln_raw), 1.68)
    assert_printed(vt_micro_rate(15.0, 20.0 * KMH), 1.47e-2)
    # inside the envelope nothing is clipped: values differ right at the edges
    assert vt_micro_rate(v_max * (1 - 1e-6), 0.0) < vt_micro_rate(v_max, 0.0)
    assert vt_micro_rate(15.0, a_max * (1 - 1e-3)) < vt_micro_rate(15.0, a_max)


def test_nan_and_broadcasting() -> None:
    assert math.isnan(vt_micro_rate(math.nan, 0.0))
    assert math.isnan(vt_micro_rate(10.0, math.nan))
    assert math.isnan(vt_micro_rate_scalar(math.nan, 0.0))
    assert math.isnan(vt_micro_rate_scalar(10.0, math.nan))
    f = vt_micro_rate(np.array([[0.0], [10.0]]), np.array([0.0, -1.0, 1.0]))
    assert isinstance(f, np.ndarray) and f.shape == (2, 3)
    assert f[1, 1] == vt_micro_rate(10.0, -1.0)
    assert f[0, 0] == vt_micro_rate(0.0, 0.0)


def test_numba_equals_numpy_over_and_beyond_the_envelope() -> None:
    v = np.linspace(-2.0, 45.0, 301)
    a = np.concatenate((np.linspace(-4.0, 4.0, 201), [0.0, -0.0, 1e-300, -1e-300]))
    ref = vt_micro_rate(v[:, None], a[None, :])
    got = np.array([[vt_micro_rate_scalar(vi, ai) for ai in a] for vi in v])
    rel = np.abs(got - ref) / ref
    assert rel.max() < 1e-14


# --------------------------------------------------------------------------------------------
# Integration over the truth step
# --------------------------------------------------------------------------------------------


def test_fuel_ml_is_the_rectangle_rule() -> None:
    # step 0: v = 0, a = 0 -> 4.3746e-4 L/s; step 1: v = 10, a = -1 -> 5.9735e-4 L/s
    got = fuel_ml([0.0, 10.0], [0.0, -1.0], 0.1)
    want = (vt_micro_rate(0.0, 0.0) + vt_micro_rate(10.0, -1.0)) * 0.1 * 1000.0
    assert got == pytest.approx(want, rel=1e-15)
    assert got == pytest.approx(0.1034815, rel=1e-6)
    assert fuel_ml([], [], 0.1) == 0.0
    assert isinstance(got, float)


def test_fuel_ml_validation() -> None:
    with pytest.raises(ValueError, match="dt must be > 0"):
        fuel_ml([1.0], [0.0], 0.0)
    with pytest.raises(ValueError, match="1-D and of equal length"):
        fuel_ml([1.0, 2.0], [0.0], 0.1)
    with pytest.raises(ValueError, match="1-D and of equal length"):
        fuel_ml([[1.0]], [[0.0]], 0.1)


def _ramp_fuel(dt: float) -> float:
    """0 -> 27 m/s at 1 m/s²: steps k = 0..27/dt - 1 start at v = k dt, a = 1 over each."""
    n = round(27.0 / dt)
    return fuel_ml(np.arange(n) * dt, np.ones(n), dt)


def test_constant_acceleration_converges_first_order() -> None:
    """dt = 1, 0.1, 0.01: 109.965, 113.443, 113.793 ml (dt = 1e-4: 113.832).

    The rectangle rule with the speed at the start of each step under-counts an increasing
    rate by ~ (F(27 s) - F(0)) dt / 2: the differences shrink tenfold with dt.
    """
    f1, f01, f001 = (_ramp_fuel(dt) for dt in (1.0, 0.1, 0.01))
    assert (round(f1, 3), round(f01, 3), round(f001, 3)) == (109.965, 113.443, 113.793)
    d_coarse = abs(f1 - f01)
    d_fine = abs(f01 - f001)
    assert d_fine / f001 < 0.01
    assert d_coarse / d_fine > 5.0
    assert d_coarse / d_fine == pytest.approx(10.0, rel=0.05)  # first order
    assert f1 < f01 < f001 < _ramp_fuel(1e-4)  # monotone from below


@pytest.mark.parametrize("a", [1.0, -1.0])
def test_ramp_fuel_converges_to_the_integral(a: float) -> None:
    """0 -> 27 m/s at +1 m/s² (L matrix) and 27 -> 0 m/s at -1 m/s² (M matrix), dt = 1 ... 1e-3.

    Independent limit: with constant a, ∫ F(v(t), a) dt = (1/|a|) ∫_0^27 F(v, a) dv (adaptive
    quadrature): 113.832 ml accelerating, 17.093 ml braking. The rectangle rule at the start of
    each step errs by -(f(T) - f(0)) dt/2 to first order (Euler-Maclaurin, f = 1000 F in
    ml/s): from below for the rising rate of the acceleration, from above for the falling
    rate of the braking.
    """
    v_end = 27.0
    ref = quad(lambda v: vt_micro_rate(v, a), 0.0, v_end, epsabs=1e-15, limit=200)[0]
    ref *= 1000.0 / abs(a)
    v0, v1 = (0.0, v_end) if a > 0 else (v_end, 0.0)
    lead = -(vt_micro_rate(v1, a) - vt_micro_rate(v0, a)) * 1000.0 / 2.0  # error / dt
    for dt in (1.0, 0.1, 0.01, 1e-3):
        n = round(v_end / dt)
        got = fuel_ml(v0 + np.sign(a) * np.arange(n) * dt, np.full(n, a), dt)
        assert (got - ref) / dt == pytest.approx(lead, rel=0.01 if dt <= 0.1 else 0.05), dt
        assert abs(got - ref) / ref < 0.5 * dt  # 0.2 % of 113.8 ml at dt = 0.01
    assert round(ref, 3) == (113.832 if a > 0 else 17.093)
