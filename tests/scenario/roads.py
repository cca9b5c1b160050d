"""Road files for the tests: a profile CSV from a piecewise-linear gradient (its elevation the
exact integral), and SUMO networks built with netconvert from plain nodes with z."""

from __future__ import annotations

import itertools
import subprocess
from pathlib import Path

import numpy as np

from jadsumo.numeric import FloatArray
from jadsumo.sim.network import netconvert_binary

# two sags: a mild one (-0.5 % -> +1 %, 1 500-1 800 m), a crest back to -0.5 % (2 600-2 900 m),
# the paper's steep one (-0.5 % -> +3 %, 4 200-4 500 m); the gradient at these nodes, linear
# in between (the shape of examples/two-sags.csv)
MILD_FIRST = ((0.0, -0.005), (1500.0, -0.005), (1800.0, 0.01), (2600.0, 0.01), (2900.0, -0.005),
              (4200.0, -0.005), (4500.0, 0.03), (6000.0, 0.03))  # fmt: skip
# the same two sags swapped: the steep one first
STEEP_FIRST = ((0.0, -0.005), (1500.0, -0.005), (1800.0, 0.03), (2600.0, 0.03), (2900.0, -0.005),
               (4200.0, -0.005), (4500.0, 0.01), (6000.0, 0.01))  # fmt: skip


def profile_rows(
    nodes: tuple[tuple[float, float], ...], step_m: float = 10.0
) -> tuple[FloatArray, FloatArray]:
    """``(chainage, elevation)``: the nodes, and every ``step_m`` where the gradient changes;
    the elevation is the exact integral of the piecewise-linear gradient (trapezoids)."""
    p_nodes = [p for p, _ in nodes]
    pts = set(p_nodes)
    for (p0, g0), (p1, g1) in itertools.pairwise(nodes):
        if g0 != g1:
            pts.update(np.arange(p0, p1, step_m).tolist())
    p = np.array(sorted(pts))
    g = np.interp(p, p_nodes, [g for _, g in nodes])
    z = np.concatenate(([0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.diff(p))))
    return p, z


def write_profile(path: Path, p: FloatArray, z: FloatArray) -> Path:
    """A profile CSV (header ``chainage_m,elevation_m``), values in full precision."""
    rows = "".join(f"{pi!r},{zi!r}\n" for pi, zi in zip(p.tolist(), z.tolist(), strict=True))
    path.write_text("chainage_m,elevation_m\n" + rows, encoding="utf-8")
    return path


def write_net(folder: Path, nodes: list[tuple[str, float, float, float]],
              edges: list[tuple[str, str, str, int]]) -> Path:  # fmt: skip
    """``folder/test.net.xml`` from plain nodes ``(id, x, y, z)`` and edges ``(id, from, to,
    lanes)``, by the wheel's netconvert with its defaults (internal links, junction shapes)."""
    nod = "".join(f'  <node id="{i}" x="{x!r}" y="{y!r}" z="{z!r}"/>\n' for i, x, y, z in nodes)
    edg = "".join(f'  <edge id="{i}" from="{a}" to="{b}" numLanes="{n}" speed="30"/>\n'
                  for i, a, b, n in edges)  # fmt: skip
    (folder / "test.nod.xml").write_text(f"<nodes>\n{nod}</nodes>\n", encoding="utf-8")
    (folder / "test.edg.xml").write_text(f"<edges>\n{edg}</edges>\n", encoding="utf-8")
    net = folder / "test.net.xml"
    cmd = [netconvert_binary(), "-n", "test.nod.xml", "-e", "test.edg.xml", "-o", net.name,
           "--precision", "6", "--offset.disable-normalization", "true"]  # fmt: skip
    subprocess.run(cmd, cwd=folder, check=True, capture_output=True)
    return net
