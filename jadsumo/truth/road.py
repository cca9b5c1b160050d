"""Road geometry of the sag (paper eq. 1): gradient G(p) and elevation z(p).

Pure numpy, positions are horizontal chainage [m], gradients dimensionless fractions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jadsumo.numeric import FloatArray, FloatLike, as_f64


@dataclass(frozen=True)
class RoadGeometry:
    """Single-lane freeway section with a sag (paper eq. 1, §IV-A).

    Attributes:
        length_m: Horizontal length from the entrance (p_en = 0) to the exit p_ex [m].
        sag_begin_m: Start of the sag p_sb [m]; the grade is ``grade_down`` up to here.
        sag_end_m: End of the sag p_se [m]; the grade is ``grade_up`` beyond here.
        grade_down: Downhill gradient G_d (fraction, e.g. -0.005 = -0.5 %).
        grade_up: Uphill gradient G_u (fraction, e.g. 0.03 = +3 %).
    """

    length_m: float = 10000.0
    sag_begin_m: float = 8600.0
    sag_end_m: float = 8900.0
    grade_down: float = -0.005
    grade_up: float = 0.03

    def __post_init__(self) -> None:
        """Validate the geometry.

        Raises:
            ValueError: If the sag is empty or not inside ``[0, length_m]``.
        """
        if not 0.0 <= self.sag_begin_m < self.sag_end_m <= self.length_m:
            raise ValueError(
                "need 0 <= sag_begin_m < sag_end_m <= length_m, got "
                f"{self.sag_begin_m}, {self.sag_end_m}, {self.length_m}"
            )

    @property
    def sag_curvature_per_m(self) -> float:
        """Rate of change of the gradient inside the sag, (G_u - G_d)/(p_se - p_sb) [1/m]."""
        return (self.grade_up - self.grade_down) / (self.sag_end_m - self.sag_begin_m)


def grade(pos_m: FloatLike, road: RoadGeometry) -> FloatArray:
    """Road gradient G(p) (paper eq. 1).

    ``G = G_d`` for ``p <= p_sb``, linear from G_d to G_u on ``(p_sb, p_se]``, ``G = G_u`` for
    ``p > p_se``. G is continuous, so the open/closed ends of the pieces do not matter.
    Positions outside ``[0, length_m]`` are extrapolated with the end gradients.

    Args:
        pos_m: Horizontal position(s) [m].
        road: Road geometry.

    Returns:
        Gradient(s) [-] (fraction), same shape as ``pos_m``.
    """
    # np.interp is eq. 1 exactly (constant extrapolation beyond the nodes, exact end values)
    # and about twice as fast as a clip-based lerp (2.7 vs 4.5 µs on 500 positions).
    g = np.interp(
        as_f64(pos_m), (road.sag_begin_m, road.sag_end_m), (road.grade_down, road.grade_up)
    )
    return np.asarray(g, dtype=np.float64)


def elevation(pos_m: FloatLike, road: RoadGeometry) -> FloatArray:
    """Road elevation z(p) = ∫_0^p G(x) dx with z(0) = 0 (exact integral of paper eq. 1).

    Closed form, with k = (G_u - G_d)/(p_se - p_sb)::

        z(p) = G_d p + k/2 (clip(p, p_sb, p_se) - p_sb)^2 + (G_u - G_d) max(p - p_se, 0)

    i.e. linear before the sag, quadratic inside it, linear after it. Used to write SUMO node
    elevations.

    Args:
        pos_m: Horizontal position(s) [m].
        road: Road geometry.

    Returns:
        Elevation(s) [m] relative to the entrance, same shape as ``pos_m``.
    """
    p = as_f64(pos_m)
    u = np.minimum(np.maximum(p, road.sag_begin_m), road.sag_end_m) - road.sag_begin_m
    z = road.grade_down * p
    z += (0.5 * road.sag_curvature_per_m) * (u * u)
    z += (road.grade_up - road.grade_down) * np.maximum(p - road.sag_end_m, 0.0)
    return np.asarray(z, dtype=np.float64)
