"""A route through a SUMO network as the run's road: a route bending through 90° over three
edges with z on its nodes becomes one single-lane edge along the same plan shape; its lane's
horizontal length is the route's chainage, the loops sit at their chainages, and SUMO drives
it in step with the truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario
from jadsumo.sim.network import build_network, loop_chainages
from jadsumo.truth.profile import alignment, sags
from tests.scenario.roads import write_net

pytestmark = pytest.mark.sumo

CORNERS = [(0.0, 0.0, 0.0), (1500.0, 0.0, -7.5), (2200.0, 700.0, 15.0), (2200.0, 1500.0, 39.0)]
SCENARIO = """\
base = "ci-breakdown"
name = "bend"
duration_s = 300.0
[road]
net_file = "test.net.xml"
route_edges = ["e1", "e2", "e3"]
length_m = 2500.0
[jad]
p_jen_m = 1500.0
p_ep_m = 2000.0
"""


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("bend")
    nodes = [(f"n{i}", x, y, z) for i, (x, y, z) in enumerate(CORNERS)]
    write_net(root, nodes, [(f"e{i}", f"n{i - 1}", f"n{i}", 1) for i in range(1, 4)])
    (root / "bend.toml").write_text(SCENARIO, encoding="utf-8")
    return root / "bend.toml"


def test_the_route_becomes_one_edge_with_its_plan_shape_and_chainage(
    scenario_file: Path, tmp_path: Path
) -> None:
    s = load_scenario(scenario_file)
    a = alignment(s.road)
    # the first corner is at 1 500 m chainage, and the sag with it:
    # -0.5 % before, +2.3 % after (a level junction in between, within the curve)
    assert sags(s.road)[0][0] == 1500.0
    assert a.x_m[0] == 0.0 and a.y_m[-1] > 700.0  # the route turns: y grows along it
    geom = build_network(s, tmp_path).geometry
    assert geom.shape_x[-1] == pytest.approx(a.length_m, abs=1e-5)
    np.testing.assert_allclose(np.interp(a.chainage_m, geom.shape_x, geom.shape_x),
                               a.chainage_m, atol=1e-5)  # fmt: skip
    loops = loop_chainages(s)
    np.testing.assert_allclose(geom.to_chainage(geom.to_lane_pos(loops)), loops, atol=1e-9)


def test_sumo_drives_the_route_in_step_with_the_truth(scenario_file: Path, tmp_path: Path) -> None:
    run_scenario(load_scenario(scenario_file), tmp_path / "run", progress=False)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text("utf-8"))
    assert metrics["collisions"] == 0 and metrics["max_sync_error_m"] < 1e-6
    traj = pd.read_parquet(tmp_path / "run" / "trajectories.parquet")
    assert traj.pos_m.max() <= 2500.0 and traj.pos_m.max() > 2400.0
    # uphill after the corner, the free speed drops below the desired 27 m/s (θ·G > 0)
    up = traj[(traj.pos_m > 2000.0) & (traj.pos_m < 2450.0)]
    assert up.speed_mps.median() < 26.5
