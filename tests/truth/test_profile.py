"""The road's profile: the gradient table of a file's road against the closed form, the sags
and the CTM's sag cells it gives, the kernel on its table, a SUMO net with z against the same
profile, and the parametric road unchanged."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jadsumo.estimation.ctm import CTMGrid
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.schema import Road, Scenario
from jadsumo.truth.profile import (
    alignment,
    grade_at,
    grade_table,
    main_sag,
    sag_sections,
    sags,
    shape_chainage,
)
from jadsumo.truth.road import elevation, grade
from tests.scenario.roads import MILD_FIRST, profile_rows, write_net, write_profile
from tests.truth.test_kernel import assert_bitwise, kernel_grade

ROOT = Path(__file__).resolve().parents[2]


def closed_form(p: np.ndarray, nodes: tuple[tuple[float, float], ...]) -> np.ndarray:
    """The gradient the profile was integrated from, at ``p``."""
    return np.interp(p, [a for a, _ in nodes], [g for _, g in nodes])


@pytest.fixture(scope="module")
def two_sags(tmp_path_factory: pytest.TempPathFactory) -> Road:
    p, z = profile_rows(MILD_FIRST)
    csv = write_profile(tmp_path_factory.mktemp("profile") / "two.csv", p, z)
    return Road(length_m=6000.0, profile_file=str(csv))


def test_the_gradient_of_each_piece_is_the_closed_form_at_its_middle(two_sags: Road) -> None:
    """z is the exact integral of a piecewise-linear G, so Δz/Δp on a piece is G at its
    middle; inside a piece the table gives that, everywhere (no blend across a point)."""
    a = alignment(two_sags)
    mid = 0.5 * (a.chainage_m[1:] + a.chainage_m[:-1])
    np.testing.assert_allclose(a.grades, closed_form(mid, MILD_FIRST), rtol=0, atol=1e-12)
    xp, fp = grade_table(two_sags)
    for w in (1e-6, 0.25, 0.5, 0.75, 1 - 1e-6):
        inside = (1 - w) * a.chainage_m[:-1] + w * a.chainage_m[1:]
        np.testing.assert_array_equal(np.interp(inside, xp, fp), a.grades)
        assert [grade_at(x, two_sags) for x in inside] == a.grades.tolist()
    # away from the vertical curves the gradient is the tangents' exactly
    for x, g in ((700.0, -0.005), (2200.0, 0.01), (3500.0, -0.005), (5500.0, 0.03)):
        assert float(np.interp(x, xp, fp)) == pytest.approx(g, abs=1e-12)


def test_two_sags_a_crest_and_the_sag_cells_after_each_sag(two_sags: Road) -> None:
    assert sags(two_sags) == [(1500.0, 1800.0), (4200.0, 4500.0)]
    assert main_sag(two_sags) == (4200.0, 4500.0)  # +3.5 points against +1.5
    # after each sag: to the crest's begin, and to the exit
    assert sag_sections(two_sags) == [(1800.0, 2600.0), (4500.0, 6000.0)]
    s = Scenario().replace(
        {"road.length_m": 6000.0, "road.profile_file": two_sags.profile_file,
         "jad.p_jen_m": 4500.0, "jad.p_ep_m": 4800.0}
    )  # fmt: skip
    grid = CTMGrid.from_scenario(s)
    assert np.flatnonzero(grid.is_sag).tolist() == [*range(18, 26), *range(45, 60)]


def test_the_default_road_keeps_its_table_and_its_sag_cells() -> None:
    road = Road()
    xp, fp = grade_table(road)
    np.testing.assert_array_equal(xp, shape_chainage(road))
    np.testing.assert_array_equal(fp, grade(xp, road))
    np.testing.assert_array_equal(alignment(road).z_m, elevation(xp, road))
    assert sags(road) == [(8600.0, 8900.0)] and sag_sections(road) == [(8900.0, 10000.0)]
    assert main_sag(road) == (8600.0, 8900.0)
    grid = CTMGrid.from_scenario(load_scenario("default"))
    assert np.flatnonzero(grid.is_sag).tolist() == list(range(89, 100))
    for x in (0.0, 8600.0, 8750.0, 8900.0, 9500.0):  # the bounded shadow's closed form
        assert grade_at(x, road) == float(grade(x, road))


def test_the_kernel_evaluates_a_profile_table_as_np_interp(two_sags: Road) -> None:
    """Bit for bit, with every interior point twice (numpy's tie rule), from any order."""
    xp, fp = grade_table(two_sags)
    xp = xp / 1.0000123  # lane positions are not round numbers
    rng = np.random.default_rng(15)
    x = np.concatenate((xp, rng.uniform(-100.0, 6100.0, 3000), [np.nan, -np.inf, np.inf]))
    for order in (np.sort(x)[::-1].copy(), np.sort(x), rng.permutation(x)):
        assert_bitwise(kernel_grade(order, xp, fp), np.interp(order, xp, fp))


@pytest.mark.sumo
def test_a_net_with_z_on_its_nodes_gives_the_profile_of_its_points(tmp_path: Path) -> None:
    """netconvert from plain nodes with z, three single-lane edges in a row: the route's
    gradient table is the profile CSV's of the same points, and so are its sags."""
    pts = [(0.0, 0.0), (1000.0, -5.0), (1300.0, -4.25), (2000.0, 16.75)]
    nodes = [(f"n{i}", p, 0.0, z) for i, (p, z) in enumerate(pts)]
    edges = [(f"e{i}", f"n{i - 1}", f"n{i}", 1) for i in range(1, len(pts))]
    net = write_net(tmp_path, nodes, edges)
    p, z = (np.array(c) for c in zip(*pts, strict=True))
    csv = write_profile(tmp_path / "same.csv", p, z)
    by_net = Road(length_m=2000.0, net_file=str(net), route_edges=("e1", "e2", "e3"))
    by_csv = Road(length_m=2000.0, profile_file=str(csv))
    x = np.linspace(0.0, 2000.0, 4001)
    np.testing.assert_allclose(np.interp(x, *grade_table(by_net)),
                               np.interp(x, *grade_table(by_csv)), rtol=0, atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(alignment(by_net).z_m, z, atol=1e-6)
    assert sags(by_net) == sags(by_csv) == [(1000.0, 1000.0), (1300.0, 1300.0)]


def test_the_example_is_the_two_sag_profile() -> None:
    s = load_scenario(ROOT / "examples" / "two-sags.toml")
    a = alignment(s.road)
    p, z = profile_rows(MILD_FIRST)
    np.testing.assert_array_equal(a.chainage_m, p)
    np.testing.assert_allclose(a.z_m, z, rtol=0, atol=5e-5)  # 4 decimals in the file
    assert sags(s.road) == [(1500.0, 1800.0), (4200.0, 4500.0)]
