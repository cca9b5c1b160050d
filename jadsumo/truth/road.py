"""Road geometry of the sag (paper eq. 1): gradient G(p) and elevation z(p).

Pure numpy, positions are horizontal chainage [m], gradients dimensionless fractions. The
geometry is the scenario's own :class:`~jadsumo.scenario.schema.Road` (``[road]``, validated
with the scenario).
"""

from __future__ import annotations

import numpy as np

from jadsumo.numeric import FloatArray, FloatLike, as_f64
from jadsumo.scenario.schema import Road


def grade(pos_m: FloatLike, road: Road) -> FloatArray:
    """Road gradient G(p) (paper eq. 1).

    ``G = G_d`` for ``p <= p_sb``, linear from G_d to G_u on ``(p_sb, p_se]``, ``G = G_u`` for
    ``p > p_se``. G is continuous, so the open/closed ends of the pieces do not matter.
    Positions outside ``[0, length_m]`` are extrapolated with the end gradients.

    Args:
        pos_m: Horizontal position(s) [m].
        road: The road geometry (the scenario's ``[road]``).

    Returns:
        Gradient(s) [-] (fraction), same shape as ``pos_m``.
    """
    # np.interp is eq. 1 exactly (constant extrapolation beyond the nodes, exact end values)
    # and about twice as fast as a clip-based lerp (2.7 vs 4.5 µs on 500 positions).
    g = np.interp(
        as_f64(pos_m), (road.sag_begin_m, road.sag_end_m), (road.grade_down, road.grade_up)
    )
    return np.asarray(g, dtype=np.float64)


def elevation(pos_m: FloatLike, road: Road) -> FloatArray:
    """Road elevation z(p) = ∫_0^p G(x) dx with z(0) = 0 (exact integral of paper eq. 1).

    Closed form, with k = (G_u - G_d)/(p_se - p_sb)::

        z(p) = G_d p + k/2 (clip(p, p_sb, p_se) - p_sb)^2 + (G_u - G_d) max(p - p_se, 0)

    i.e. linear before the sag, quadratic inside it, linear after it. Used to write SUMO node
    elevations.

    Args:
        pos_m: Horizontal position(s) [m].
        road: The road geometry (the scenario's ``[road]``).

    Returns:
        Elevation(s) [m] relative to the entrance, same shape as ``pos_m``.
    """
    p = as_f64(pos_m)
    u = np.minimum(np.maximum(p, road.sag_begin_m), road.sag_end_m) - road.sag_begin_m
    z = road.grade_down * p
    z += (0.5 * road.sag_curvature_per_m) * (u * u)
    z += (road.grade_up - road.grade_down) * np.maximum(p - road.sag_end_m, 0.0)
    return np.asarray(z, dtype=np.float64)
