"""The road's profile for the truth model: its alignment, the gradient table G(p) the compiled
kernel evaluates, the gradient at one position, its sags and the sections after them.

A road is the scenario's :class:`~jadsumo.scenario.schema.Road`, one of two kinds:

* **the parametric sag** (paper eq. 1, :mod:`jadsumo.truth.road`): the shape points are the
  ends, the sag's ends and a point every :data:`SAG_POINT_SPACING_M` inside the sag, the
  elevation is eq. 1's exact integral there, and the table holds eq. 1 at those points (G is
  piecewise linear: the table is exact between them). Its one sag is ``sag_begin_m`` –
  ``sag_end_m``.
* **a road from a file** (``profile_file`` or ``net_file`` + ``route_edges``,
  :mod:`jadsumo.scenario.road_files`): the shape points are the file's, and G is the slope of
  each straight piece between them, constant on the piece. The table holds every piece's two
  ends with its gradient, so an interior point appears twice (the end of one piece, the start
  of the next): ``np.interp`` (and the kernel's copy of it) then returns the piece's gradient
  everywhere inside it, with no blend across a point. The sags and crests are the alignment's
  :func:`~jadsumo.scenario.road_files.bends`.

**The sections after the sags** are where the CTM's sag cells lie (``CTMGrid.from_scenario``):
each runs from a sag's end (where the gradient stops rising) to the next bend (the next sag's
or crest's begin) or the exit. The parametric road's one section is ``sag_end_m`` → exit,
the 8 900 m → exit of the default road (whose ``ctm.sag_cells_from_m`` says the same).
Positions are horizontal chainage [m], gradients fractions.
"""

from __future__ import annotations

import bisect
import functools

import numpy as np

from jadsumo.numeric import FloatArray
from jadsumo.scenario.road_files import Alignment, bends, file_alignment
from jadsumo.scenario.schema import Road
from jadsumo.truth.road import elevation, grade

__all__ = [
    "SAG_POINT_SPACING_M",
    "alignment",
    "grade_at",
    "grade_table",
    "main_sag",
    "sag_sections",
    "sags",
    "shape_chainage",
]

SAG_POINT_SPACING_M = 1.0
"""The parametric sag's shape points inside the sag are this far apart [m]."""


def shape_chainage(road: Road) -> FloatArray:
    """The parametric road's shape points [m]: the ends, the sag's ends and dense in the sag."""
    sag = np.arange(road.sag_begin_m, road.sag_end_m, SAG_POINT_SPACING_M)
    pts = np.concatenate(([0.0], sag, [road.sag_end_m, road.length_m]))
    return np.unique(pts)


def alignment(road: Road) -> Alignment:
    """The road's centre line (chainage, x, y, z per shape point), from the entrance to the
    exit; the parametric road runs along x with eq. 1's elevation."""
    if road.from_file:
        return file_alignment(road)
    p = shape_chainage(road)
    z = elevation(p, road)
    return Alignment(p, p.copy(), np.zeros_like(p), z, "road")


def grade_table(road: Road) -> tuple[FloatArray, FloatArray]:
    """``(chainage_m, grade)``: the table of G(p) that ``np.interp`` evaluates exactly (sorted,
    an interior point of a file's road twice: see the module)."""
    if not road.from_file:
        p = shape_chainage(road)
        return p, grade(p, road)
    a = file_alignment(road)
    return np.repeat(a.chainage_m, 2)[1:-1], np.repeat(a.grades, 2)


@functools.lru_cache(maxsize=8)
def _pieces(road: Road) -> tuple[list[float], list[float]]:
    a = file_alignment(road)
    return a.chainage_m.tolist(), a.grades.tolist()


def grade_at(pos_m: float, road: Road) -> float:
    """G(p) at one position [-], for scalar loops (the bounded shadow); the ends' gradients
    beyond the road. The parametric road's is eq. 1 in closed form."""
    if not road.from_file:
        if pos_m <= road.sag_begin_m:
            return road.grade_down
        if pos_m >= road.sag_end_m:
            return road.grade_up
        f = (pos_m - road.sag_begin_m) / (road.sag_end_m - road.sag_begin_m)
        return road.grade_down + f * (road.grade_up - road.grade_down)
    nodes, grades = _pieces(road)
    k = bisect.bisect_right(nodes, pos_m) - 1
    return grades[min(max(k, 0), len(grades) - 1)]


def sags(road: Road) -> list[tuple[float, float]]:
    """The road's sags, ``(begin_m, end_m)`` in order: where the gradient rises."""
    if not road.from_file:
        return [(road.sag_begin_m, road.sag_end_m)]
    a = file_alignment(road)
    return [(b, e) for b, e, change in bends(a.chainage_m, a.z_m) if change > 0.0]


def main_sag(road: Road) -> tuple[float, float]:
    """``(begin_m, end_m)`` of the sag where the gradient rises most (the first of equals):
    the one the run's true FD and figures are about; the parametric road's one sag."""
    if not road.from_file:
        return road.sag_begin_m, road.sag_end_m
    a = file_alignment(road)
    found = [(c, -b, e) for b, e, c in bends(a.chainage_m, a.z_m) if c > 0.0]
    _, b, e = max(found)
    return -b, e


def sag_sections(road: Road) -> list[tuple[float, float]]:
    """``(from_m, to_m)`` after each sag: from its end to the next bend's begin or the exit."""
    if not road.from_file:
        return [(road.sag_end_m, road.length_m)]
    a = file_alignment(road)
    found = bends(a.chainage_m, a.z_m)
    out = []
    for k, (_, end, change) in enumerate(found):
        if change > 0.0:
            nxt = found[k + 1][0] if k + 1 < len(found) else road.length_m
            out.append((end, nxt))
    return out
