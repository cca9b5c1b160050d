"""Truth car-following model: IDM+ with a road-gradient term (paper eqs. 1-6).

This module is pure numpy (no SUMO import). The co-simulation imposes the speeds computed
here on SUMO vehicles with ``setSpeed`` (speed mode 0), so the truth dynamics are exactly the
explicit Euler scheme of :func:`step_speeds`: ``v(t+dt) = max(0, v(t) + a(t) dt)`` followed by
``p(t+dt) = p(t) + v(t+dt) dt``.

Conventions (all SI units):

* positions ``p`` are horizontal chainage [m] from the entrance, increasing downstream;
* ``gap`` is the bumper-to-bumper space gap to the leader [m]; ``gap = +inf`` means "no leader"
  (the platoon leader), in which case the leader speed may be ``nan``;
* ``dv = v - v_leader`` [m/s] (positive when closing in);
* gradients are dimensionless fractions (``0.03`` = +3 %).

Every function accepts scalars or 1-D float64 arrays (broadcast together) and returns float64
arrays (0-d for all-scalar input). The driver parameters are the scenario's own
:class:`~jadsumo.scenario.schema.Driver` (``[driver]``, validated with the scenario; only the
car-following fields are read here).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from jadsumo.numeric import FloatArray, FloatLike, as_f64
from jadsumo.scenario.schema import Driver

__all__ = [
    "compensate_gradient",
    "desired_accel",
    "desired_gap",
    "gradient_accel",
    "idm_accel",
    "idm_plus_accel",
    "step_speeds",
]


# --------------------------------------------------------------------------------------------
# Car-following (paper eqs. 2-6)
# --------------------------------------------------------------------------------------------


# Implementation notes.
# * The private helpers chain in-place ufuncs on temporaries they own. A ufunc on 0-d input
#   returns a numpy scalar, which cannot be an ``out=`` target, so each temporary is created
#   through ``np.asarray`` (no copy for arrays). Every in-place step writes into a temporary
#   that already has the full broadcast shape of its operands, so inputs are never modified.
# * IDM+ is evaluated as α (1 - max{(v/v_des)^δ, (s*/s)^2}), which equals eq. 3's
#   α min{1 - (v/v_des)^δ, 1 - (s*/s)^2} bit for bit (x -> fl(1 - x) is monotone), and IDM as
#   α (1 - ((v/v_des)^δ + (s*/s)^2)). Both share one code path and save an operation.


def _speed_ratio_pow(v: FloatArray, p: Driver) -> FloatArray:
    """(v/v_des)^δ [-] (paper eq. 3).

    δ = 4 is folded into two in-place squarings: 0.9 µs instead of 2.3 µs for ``x**4`` on
    500 elements.
    """
    x = np.asarray(v * (1.0 / p.v_des_mps))
    if p.delta == 4.0:
        np.multiply(x, x, out=x)
        np.multiply(x, x, out=x)
    elif p.delta == 2.0:
        np.multiply(x, x, out=x)
    elif p.delta != 1.0:
        np.power(x, p.delta, out=x)
    return x


def _desired_gap(v: FloatArray, dv: FloatArray, p: Driver) -> FloatArray:
    """s* = s0 + max(0, v (T + Δv / (2 sqrt(αβ)))) [m] (paper eq. 4).

    ``np.fmax`` ignores NaN, so a NaN Δv (no leader) yields ``s* = s0``.
    """
    t = dv * (0.5 / np.sqrt(p.alpha_mps2 * p.beta_mps2))
    t += p.T_s
    s = np.asarray(t * v)
    np.fmax(s, 0.0, out=s)
    s += p.s0_m
    return s


def _gap_ratio_sq(v: FloatArray, gap: FloatArray, dv: FloatArray, p: Driver) -> FloatArray:
    """(s*/s)^2 [-]; 0 for ``gap = inf`` whatever Δv (also NaN); inf for ``gap = 0``
    (s* >= s0 > 0 keeps a standstill at zero gap free of 0/0 = NaN).

    Division by zero and overflow (gaps below ~1e-150 m) silently give ``inf``, i.e. an
    acceleration of ``-inf`` and a full stop.
    """
    with np.errstate(divide="ignore", over="ignore"):
        r = np.asarray(np.divide(_desired_gap(v, dv, p), gap))
        np.multiply(r, r, out=r)
    return r


def _combined_term(v: FloatArray, gap: FloatArray, dv: FloatArray, p: Driver) -> FloatArray:
    """M with a_des = α (1 - M): max (IDM+) or sum (IDM) of (v/v_des)^δ and (s*/s)^2."""
    r = _gap_ratio_sq(v, gap, dv, p)
    x = _speed_ratio_pow(v, p)
    if p.model == "idm+":
        return np.asarray(np.maximum(x, r))
    return np.asarray(np.add(x, r))


def desired_gap(v: FloatLike, dv: FloatLike, p: Driver) -> FloatArray:
    """Desired gap s*(v, Δv) (paper eq. 4).

    ``s* = s0 + max{0, v T + v Δv / (2 sqrt(α β))}``. The clamp is on the dynamic part, so
    ``s* >= s0`` and a fast-opening gap (Δv very negative) gives exactly ``s0``.

    Args:
        v: Own speed(s) [m/s].
        dv: Approach rate(s) Δv = v - v_leader [m/s]. ``nan`` (no leader) is treated as a
            zero dynamic part, i.e. ``s* = s0``; only meaningful together with ``gap = inf``.
        p: Driver parameters.

    Returns:
        Desired gap(s) [m].
    """
    return _desired_gap(as_f64(v), as_f64(dv), p)


def idm_plus_accel(v: FloatLike, gap: FloatLike, dv: FloatLike, p: Driver) -> FloatArray:
    """IDM+ desired acceleration a_des (paper eq. 3, Schakel et al. 2010).

    ``a_des = α min{1 - (v/v_des)^δ, 1 - (s*/s)^2}`` with s* from eq. 4.

    Args:
        v: Own speed(s) [m/s].
        gap: Bumper-to-bumper space gap(s) s [m]; ``inf`` = no leader (interaction term 1).
            ``gap = 0`` gives ``-inf``.
        dv: Approach rate(s) Δv = v - v_leader [m/s] (ignored where ``gap = inf``).
        p: Driver parameters (``p.model`` is not consulted).

    Returns:
        Desired acceleration(s) [m/s²].
    """
    q = p if p.model == "idm+" else replace(p, model="idm+")
    m = _combined_term(as_f64(v), as_f64(gap), as_f64(dv), q)
    np.subtract(1.0, m, out=m)
    m *= p.alpha_mps2
    return m


def idm_accel(v: FloatLike, gap: FloatLike, dv: FloatLike, p: Driver) -> FloatArray:
    """Plain IDM acceleration (Treiber et al. 2000; SUMO's MSCFModel_IDM form).

    ``a = α (1 - (v/v_des)^δ - (s*/s)^2)`` with the same s* as paper eq. 4.

    Args:
        v: Own speed(s) [m/s].
        gap: Bumper-to-bumper space gap(s) s [m]; ``inf`` = no leader. ``gap = 0`` gives
            ``-inf``.
        dv: Approach rate(s) Δv = v - v_leader [m/s] (ignored where ``gap = inf``).
        p: Driver parameters (``p.model`` is not consulted).

    Returns:
        Acceleration(s) [m/s²].
    """
    q = p if p.model == "idm" else replace(p, model="idm")
    m = _combined_term(as_f64(v), as_f64(gap), as_f64(dv), q)
    np.subtract(1.0, m, out=m)
    m *= p.alpha_mps2
    return m


def desired_accel(v: FloatLike, gap: FloatLike, dv: FloatLike, p: Driver) -> FloatArray:
    """Desired acceleration a_des (paper eq. 3), dispatching on ``p.model``.

    Args:
        v: Own speed(s) [m/s].
        gap: Bumper-to-bumper space gap(s) [m]; ``inf`` = no leader.
        dv: Approach rate(s) Δv = v - v_leader [m/s].
        p: Driver parameters; ``"idm+"`` -> :func:`idm_plus_accel`, ``"idm"`` ->
            :func:`idm_accel`.

    Returns:
        Desired acceleration(s) [m/s²].
    """
    m = _combined_term(as_f64(v), as_f64(gap), as_f64(dv), p)
    np.subtract(1.0, m, out=m)
    m *= p.alpha_mps2
    return m


def compensate_gradient(
    g: FloatLike, gc_prev: FloatLike, lambda_per_s: float, dt: float
) -> FloatArray:
    """Compensated gradient G_c(t) (paper eq. 6).

    ``G_c(t) = G_c(t-dt) + λ dt`` if ``G(p(t)) > G_c(t-dt) + λ dt``, else ``G(p(t))``. This is
    exactly ``min(G(p(t)), G_c(t-dt) + λ dt)``: increases of the gradient are compensated at
    rate λ at most, decreases at once, and ``G_c(t) <= G(p(t))`` always.

    Args:
        g: Gradient(s) G(p(t)) at the current position(s) [-].
        gc_prev: Compensated gradient(s) G_c(t - dt) [-]. Initialise with G(p(0)).
        lambda_per_s: Maximum compensation rate λ [1/s].
        dt: Time step Δt_vt [s].

    Returns:
        Compensated gradient(s) G_c(t) [-].
    """
    return np.asarray(np.minimum(as_f64(g), as_f64(gc_prev) + lambda_per_s * dt))


def gradient_accel(g: FloatLike, gc: FloatLike, theta: float) -> FloatArray:
    """Gradient acceleration term a_G (paper eq. 5).

    ``a_G = -θ (G(p) - G_c)``; with G_c from eq. 6 this is always ``<= 0``.

    Args:
        g: Gradient(s) G(p(t)) [-].
        gc: Compensated gradient(s) G_c(t) [-].
        theta: Sensitivity θ [m/s²].

    Returns:
        Acceleration term(s) [m/s²].
    """
    return np.asarray(-theta * (as_f64(g) - as_f64(gc)))


def step_speeds(
    v: FloatLike,
    gap: FloatLike,
    v_leader: FloatLike,
    g: FloatLike,
    gc_prev: FloatLike,
    p: Driver,
    dt: float,
) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """One truth step for a platoon (paper eqs. 2-6, explicit Euler as imposed in SUMO).

    ``gc_next = compensate_gradient(g, gc_prev, λ, dt)`` (eq. 6);
    ``a = desired_accel(v, gap, v - v_leader) + gradient_accel(g, gc_next, θ)`` (eqs. 2-5);
    ``v_next = max(0, v + a dt)``; the caller then advances positions by ``v_next dt``.

    Safety clip: ``v_next = min(v_next, max(0, gap/dt))`` (no-op for ``gap = inf``). With all
    vehicles moving simultaneously by ``v_next dt`` and leaders never reversing, the gap after
    the move is ``>= gap - v_next dt >= 0`` (up to floating-point rounding of the positions),
    so vehicles never overlap. In normal traffic the clip never binds; ``n_clipped`` reports
    how often it did.

    Fused into ~27 numpy operations on in-place temporaries (≈17 µs for 500 vehicles). The
    result equals composing the public functions up to rounding (a few ulp).

    Args:
        v: Speeds v(t) [m/s].
        gap: Bumper-to-bumper gaps s(t) [m]; ``inf`` for a vehicle without a leader.
        v_leader: Leader speeds v_{n-1}(t) [m/s]; may be ``nan`` where ``gap = inf``.
        g: Gradients G(p(t)) at the current positions [-].
        gc_prev: Compensated gradients G_c(t - dt) [-] (G(p(0)) at the first step).
        p: Driver parameters.
        dt: Time step [s], > 0.

    Returns:
        ``(v_next, gc_next, accel, n_clipped)``: speeds v(t+dt) [m/s], compensated gradients
        G_c(t) [-] (pass back as ``gc_prev`` next step), realised accelerations
        ``(v_next - v)/dt`` [m/s²], and the number of vehicles whose speed the safety clip
        reduced.

    Raises:
        ValueError: If ``dt <= 0``.
    """
    if not dt > 0.0:
        raise ValueError(f"dt must be > 0, got {dt}")
    v_ = as_f64(v)
    gap_ = as_f64(gap)
    g_ = as_f64(g)
    inv_dt = 1.0 / dt

    # eq. 6
    gc_next = np.asarray(np.minimum(g_, as_f64(gc_prev) + p.lambda_per_s * dt))

    # eqs. 3-4 times dt: a_des dt = α dt (1 - M)
    m = _combined_term(v_, gap_, np.subtract(v_, v_leader), p)
    np.subtract(1.0, m, out=m)
    m *= p.alpha_mps2 * dt
    # eq. 5 times dt: a_G dt = -θ dt (G - G_c)
    dg = g_ - gc_next
    dg *= p.theta_mps2 * dt
    # v + (a_des + a_G) dt (a_des = a_G = 0 leaves v bit-exact); a fresh array because the
    # shapes of m, dg and v may differ
    v_raw = np.asarray(m - dg)
    v_raw += v_

    # non-negativity and safety clip in one: max(0, min(v_raw, gap/dt)) is identical to
    # min(max(0, v_raw), max(0, gap/dt)); inf/dt = inf leaves free vehicles untouched.
    v_next = np.asarray(np.minimum(v_raw, gap_ * inv_dt))
    np.maximum(v_next, 0.0, out=v_next)
    # the clip changed a speed iff the result is below max(0, v_raw), i.e. below v_raw
    n_clipped = int(np.count_nonzero(v_next < v_raw))

    accel = np.asarray(v_next - v_)
    accel *= inv_dt
    return v_next, gc_next, accel, n_clipped
