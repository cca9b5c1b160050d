"""A road from a file: the alignment read from ``road.profile_file`` (CSV rows of chainage and
elevation) or from the route ``road.route_edges`` through ``road.net_file`` (a SUMO network
with 3-D shapes), its checks, and the sags and crests found on it.

**The alignment** is the road's centre line from the entrance to the exit: per point its
chainage p (horizontal distance along the road, from 0, strictly increasing), its plan
position x, y and its elevation z [m]. A profile file's road runs straight along x (x = p,
y = 0). A route's points are its lanes' 3-D shapes in order, each junction crossed along the
internal lane of the connection (``sumolib.net.readNet(..., withInternal=True)``), and p is
the horizontal length along them. The road is the first ``road.length_m`` metres of it.

**The gradient** between two points is the slope of the straight piece joining them,
G = Δz/Δp: piecewise constant, as SUMO's own shape is (the table the truth model evaluates is
:mod:`jadsumo.truth.profile`'s).

**Bends** are the points where the gradient changes by more than :data:`GRADE_EPS`.
Consecutive bends at most :data:`BEND_JOIN_M` apart are one vertical curve (a curve sampled
point by point, or a junction that netconvert keeps level between two grades); a curve whose
net change of gradient is at least :data:`MIN_BEND` is a **sag** (the gradient rises) or a
**crest** (it falls), from its first bend to its last; smaller ones are neither. Survey noise
(a heightmap's) joins everything into one curve: smooth such a profile first. These functions
run once per validation of a scenario; the files are read once per file version (cached on
path, size and mtime).
"""

from __future__ import annotations

import csv
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from jadsumo.numeric import FloatArray
from jadsumo.scenario.rules import fail

if TYPE_CHECKING:
    from jadsumo.scenario.schema import Road

__all__ = [
    "BEND_JOIN_M",
    "GRADE_EPS",
    "MAX_GRADE",
    "MIN_BEND",
    "Alignment",
    "bends",
    "file_alignment",
    "file_field",
]

GRADE_EPS = 1e-6
"""A change of gradient at a point smaller than this is round-off, not a bend [-]."""
BEND_JOIN_M = 50.0
"""Bends closer than this [m] belong to one vertical curve."""
MIN_BEND = 0.005
"""The least total change of gradient of a sag or a crest: 0.5 percentage points [-]."""
MAX_GRADE = 0.1
"""The steepest piece of a road from a file: ±10 %, the range of ``road.grade_up`` [-]."""
HEADER = ("chainage_m", "elevation_m")


@dataclass(frozen=True, eq=False)
class Alignment:
    """The road's centre line: chainage, plan position and elevation per point [m]
    (read-only arrays; ``source`` names the file in messages)."""

    chainage_m: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    z_m: FloatArray
    source: str

    @property
    def length_m(self) -> float:
        """The chainage of the last point [m]."""
        return float(self.chainage_m[-1])

    @property
    def grades(self) -> FloatArray:
        """The gradient of each straight piece between two points, Δz/Δp [-]."""
        out: FloatArray = np.diff(self.z_m) / np.diff(self.chainage_m)
        return out

    def truncated(self, length_m: float) -> Alignment:
        """The first ``length_m`` metres (a point at ``length_m`` interpolated on its piece)."""
        p = self.chainage_m
        keep = p < length_m - 1e-9
        x, y, z = (
            np.append(a[keep], np.interp(length_m, p, a)) for a in (self.x_m, self.y_m, self.z_m)
        )
        return _alignment(np.append(p[keep], length_m), x, y, z, self.source)


def _alignment(p: Any, x: Any, y: Any, z: Any, source: str) -> Alignment:
    """An alignment of read-only float arrays."""
    arrays = [np.array(a, dtype=np.float64) for a in (p, x, y, z)]
    for a in arrays:
        a.setflags(write=False)
    return Alignment(arrays[0], arrays[1], arrays[2], arrays[3], source)


def file_field(road: Road) -> tuple[str, str]:
    """The field that names the road's file and its value: ``road.profile_file`` or
    ``road.net_file``."""
    if road.profile_file:
        return "road.profile_file", road.profile_file
    return "road.net_file", road.net_file


def file_alignment(road: Road) -> Alignment:
    """The alignment of a road from a file, its first ``road.length_m`` metres.

    Raises:
        ScenarioError: the file is missing or unreadable, a row, an edge or the route is
            wrong, a piece is steeper than ±10 %, or the file's road is shorter than
            ``road.length_m``; the message names the field.
    """
    name, value = file_field(road)
    path = Path(value).expanduser()
    try:
        st = path.resolve().stat()
    except OSError:
        what = "a CSV of chainage_m,elevation_m" if road.profile_file else "a SUMO network"
        fail(name, value, f"no such file: must name {what} (relative to the scenario's folder)")
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    full = _read_profile(*key) if road.profile_file else _read_route(*key, road.route_edges)
    if not road.length_m <= full.length_m + 1e-6:
        fail(
            "road.length_m",
            road.length_m,
            f"must be at most the length of the road in {name} ({full.length_m:.1f} m)",
        )
    return full.truncated(road.length_m)


def _check_pieces(name: str, value: str, p: FloatArray, z: FloatArray, what: str) -> None:
    if len(p) < 2:
        fail(name, value, f"needs at least two {what}")
    steps = np.diff(p)
    if not np.all(steps > 0.0) or p[0] != 0.0:
        i = 0 if p[0] != 0.0 else int(np.argmax(steps <= 0.0)) + 1
        fail(name, value, f"chainage must start at 0 and increase strictly ({what} {i + 1}: "
             f"{p[i]:g} m)")  # fmt: skip
    g = np.diff(z) / steps
    if np.any(np.abs(g) > MAX_GRADE):
        i = int(np.argmax(np.abs(g) > MAX_GRADE))
        fail(name, value, f"the piece {p[i]:g}-{p[i + 1]:g} m has a gradient of "
             f"{100 * g[i]:+.2f} %; it must be in [-10 %, +10 %]")  # fmt: skip


@functools.lru_cache(maxsize=16)
def _read_profile(path: str, _mtime: int, _size: int) -> Alignment:
    name, rows = "road.profile_file", []
    try:
        with open(path, encoding="utf-8", newline="") as f:
            lines = [(i, r) for i, r in enumerate(csv.reader(f), 1) if r and r[0][:1] != "#"]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        fail(name, path, f"cannot be read: {exc}")
    if not lines or tuple(c.strip() for c in lines[0][1]) != HEADER:
        fail(name, path, "must start with the header row chainage_m,elevation_m")
    for i, row in lines[1:]:
        try:
            p, z = (float(c) for c in row)
        except ValueError:
            fail(name, path, f"line {i}: expected two numbers chainage_m,elevation_m, got "
                 f"{','.join(row)!r}")  # fmt: skip
        if not (math.isfinite(p) and math.isfinite(z)):
            fail(name, path, f"line {i}: chainage and elevation must be finite numbers")
        rows.append((p, z))
    arr = np.array(rows, dtype=np.float64).reshape(-1, 2)
    _check_pieces(name, path, arr[:, 0], arr[:, 1], "rows")
    return _alignment(arr[:, 0], arr[:, 0], np.zeros(len(arr)), arr[:, 1], path)


@functools.lru_cache(maxsize=16)
def _read_route(path: str, _mtime: int, _size: int, edges: tuple[str, ...]) -> Alignment:
    import sumolib

    if not edges:
        fail("road.route_edges", [], "must name the route's edges in road.net_file, in order")
    try:
        net = sumolib.net.readNet(path, withInternal=True)
    except Exception as exc:  # sumolib raises whatever its XML parser does
        fail("road.net_file", path, f"cannot be read as a SUMO network: {exc}")
    pts = _route_points(net, edges, Path(path).name)
    flat = np.hypot(np.diff(pts[:, 0]), np.diff(pts[:, 1]))
    keep = np.concatenate(([True], flat > 1e-6))  # the lanes' shared end points once
    pts = pts[keep]
    p = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(pts[:, 0]), np.diff(pts[:, 1])))))
    if np.ptp(pts[:, 2]) == 0.0:
        fail("road.net_file", path, f"has no elevation along road.route_edges (every z is "
             f"{pts[0, 2]:g}): build it with elevations (netconvert with z on the nodes or a "
             "heightmap, --heightmap.geotiff) or give road.profile_file")  # fmt: skip
    _check_pieces("road.net_file", path, p, pts[:, 2], "shape points")
    return _alignment(p, pts[:, 0], pts[:, 1], pts[:, 2], path)


def _route_points(net: Any, edges: tuple[str, ...], file: str) -> Any:
    """The route's 3-D points in order: each edge's lane, each junction's internal lane."""
    pts: list[tuple[float, float, float]] = []
    for i, eid in enumerate(edges):
        if not net.hasEdge(eid) or net.getEdge(eid).getFunction() == "internal":
            fail("road.route_edges", list(edges), f"edge {eid!r} is not in {file}")
        edge = net.getEdge(eid)
        if edge.getLaneNumber() != 1:
            fail("road.route_edges", list(edges), f"edge {eid!r} has {edge.getLaneNumber()} "
                 "lanes; the road is one lane: every edge must have a single lane")  # fmt: skip
        if i:
            conns = net.getEdge(edges[i - 1]).getOutgoing().get(edge, [])
            if not conns:
                fail("road.route_edges", list(edges), f"edge {eid!r} does not follow "
                     f"{edges[i - 1]!r}: no connection from {edges[i - 1]!r} to {eid!r} in "
                     f"{file} (the route must be connected, in driving order)")  # fmt: skip
            via = conns[0].getViaLaneID()
            if via:
                pts += net.getLane(via).getShape3D()
        pts += edge.getLane(0).getShape3D()
    return np.array(pts, dtype=np.float64)


def bends(chainage_m: FloatArray, z_m: FloatArray) -> list[tuple[float, float, float]]:
    """The sags and crests of an alignment: ``(begin_m, end_m, change)`` in order, ``change``
    the net change of gradient (> 0 a sag, < 0 a crest); the rules are the module's."""
    p = np.asarray(chainage_m, dtype=np.float64)
    dg = np.diff(np.diff(z_m) / np.diff(p))  # at the interior points p[1:-1]
    curves: list[list[float]] = []  # [begin, end, change]
    for k in np.flatnonzero(np.abs(dg) > GRADE_EPS):
        at, d = float(p[k + 1]), float(dg[k])
        if curves and at - curves[-1][1] <= BEND_JOIN_M:
            curves[-1][1] = at
            curves[-1][2] += d
        else:
            curves.append([at, at, d])
    return [(b, e, c) for b, e, c in curves if abs(c) >= MIN_BEND]
