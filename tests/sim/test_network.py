"""The generated SUMO network: regenerates identically and carries the grade profile of eq. 1."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import sumolib

from jadsumo.scenario.loading import load_scenario
from jadsumo.sim.network import LaneGeometry, build_network, loop_chainages, write_sumo_net
from jadsumo.truth.road import grade

REPO = Path(__file__).resolve().parents[2]


def test_sumo_net_regenerates_identically(tmp_path: Path) -> None:
    out = tmp_path / "sumo_net"
    write_sumo_net(load_scenario("default"), out)
    committed = sorted(p.name for p in (REPO / "sumo_net").iterdir())
    assert sorted(p.name for p in out.iterdir()) == committed
    for name in committed:
        assert (out / name).read_bytes() == (REPO / "sumo_net" / name).read_bytes(), name


@pytest.fixture(scope="module")
def net_geometry(tmp_path_factory: pytest.TempPathFactory) -> tuple[LaneGeometry, np.ndarray]:
    d = tmp_path_factory.mktemp("net")
    files = build_network(load_scenario("default"), d)
    net = sumolib.net.readNet(str(files.net))
    shape = np.array(net.getLane("road_0").getShape3D())
    return files.geometry, shape


def test_net_slopes_equal_eq1(net_geometry: tuple[LaneGeometry, np.ndarray]) -> None:
    _, shape = net_geometry
    s = load_scenario("default")
    road = s.road
    x, z = shape[:, 0], shape[:, 2]
    slope = np.diff(z) / np.diff(x)
    # every point of every segment: the chord slope is within 1e-4 of G(p)
    for frac in (0.0, 0.5, 1.0):
        p = x[:-1] + frac * np.diff(x)
        assert np.max(np.abs(slope - grade(p, road))) < 1e-4
    # away from the sag the grade is exact
    assert abs(slope[0] - (-0.005)) < 1e-9
    assert abs(slope[-1] - 0.03) < 1e-9
    # the whole profile: z(10 km) = -0.005*8600 + (-0.005+0.03)/2*300 + 0.03*1100
    assert abs(z[-1] - (-43.0 + 3.75 + 33.0)) < 1e-5


def test_lane_geometry_converts_3d_length_to_chainage(
    net_geometry: tuple[LaneGeometry, np.ndarray],
) -> None:
    geom, _ = net_geometry
    # 3-D length of the lane: each segment is longer by sqrt(1 + G^2)
    outside = 8600 * np.sqrt(1 + 0.005**2) + 1100 * np.sqrt(1 + 0.03**2)
    g = np.linspace(-0.005, 0.03, 300001)  # the sag: G linear in p over 300 m
    expected = outside + 300 * np.mean(np.sqrt(1 + g**2))
    assert abs(geom.lane_length_m - expected) < 1e-4
    assert geom.to_chainage(0.0) == 0.0
    assert abs(geom.to_chainage(geom.lane_length_m) - 10000.0) < 1e-9
    x = np.linspace(0, 10000, 101)
    np.testing.assert_allclose(geom.to_chainage(geom.to_lane_pos(x)), x, atol=1e-9)
    # on the downhill a lane position is longer than the chainage by sqrt(1 + G^2)
    assert abs(geom.to_lane_pos(5000.0) - 5000.0 * np.sqrt(1 + 0.005**2)) < 1e-3


def test_loops_sit_every_spacing_including_the_ends(tmp_path: Path) -> None:
    s = load_scenario("default")
    files = build_network(s, tmp_path)
    loops = sumolib.xml.parse(str(files.loops), "inductionLoop")
    lane_pos = np.array([float(e.pos) for e in loops])
    chain = files.geometry.to_chainage(lane_pos)
    np.testing.assert_allclose(chain, loop_chainages(s), atol=1e-3)
    assert chain[0] == pytest.approx(s.detectors.end_offset_m, abs=1e-3)
    assert chain[-1] == pytest.approx(10000.0 - s.detectors.end_offset_m, abs=1e-3)
    np.testing.assert_allclose(np.diff(chain[1:-1]), 500.0, atol=1e-3)
    assert len(chain) == 21
