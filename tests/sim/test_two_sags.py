"""Scenario test: a road with two sags that no preset has (examples/two-sags.toml, 30 min of
the ci-breakdown demand). The jam forms where the physics puts it, at the sag where the gradient
rises most, whichever comes first: the mild sag first and the steep one second, then the same
two swapped. Judged from the loops and the trajectories of real SUMO runs."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import pandas as pd
import pytest

from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario
from tests.scenario.roads import STEEP_FIRST, profile_rows, write_profile

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[2]
SLOW_MPS = 12.0  # a loop this slow over a period: the road has broken down there
JAM_MPS = 15.0  # a vehicle this slow is in the jam (its head: the most downstream one)
SHORT = ["duration_s=1800"]


def _run(tmp: Path, overrides: list[str]) -> Path:
    scenario = load_scenario(ROOT / "examples" / "two-sags.toml", [*SHORT, *overrides])
    run_scenario(scenario, tmp, progress=False)
    return tmp


@pytest.fixture(scope="module")
def mild_first(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _run(tmp_path_factory.mktemp("two-sags") / "mild-first", [])


@pytest.fixture(scope="module")
def steep_first(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("two-sags")
    csv = write_profile(folder / "steep-first.csv", *profile_rows(STEEP_FIRST))
    overrides = [f"road.profile_file='{csv}'", "jad.p_jen_m=1800", "jad.p_ep_m=2100"]
    return _run(folder / "steep-first", overrides)


class Jam(NamedTuple):
    t_first_s: float
    first_loops_m: list[float]
    head_m: float
    min_before: pd.Series


def jam(run: Path) -> Jam:
    """Where the road first breaks down (the loops below 12 m/s in the first such period),
    its head in the 5 minutes after (median of the most downstream vehicle below 15 m/s per
    sample), and each loop's lowest speed before it."""
    det = pd.read_parquet(run / "detectors.parquet")
    det["at_m"] = det["detector"].str.removeprefix("loop_").astype(float)
    speed = det.pivot(index="t_s", columns="at_m", values="speed_mps")
    slow = speed < SLOW_MPS
    assert slow.to_numpy().any(), "the road never broke down"
    t_first = float(slow.any(axis=1).idxmax())
    traj = pd.read_parquet(run / "trajectories.parquet", columns=["t_s", "pos_m", "speed_mps"])
    window = traj[(traj.t_s > t_first - 60.0) & (traj.t_s <= t_first + 300.0)]
    heads = window[window.speed_mps < JAM_MPS].groupby("t_s")["pos_m"].max()
    return Jam(
        t_first_s=t_first,
        first_loops_m=[float(x) for x in speed.columns[slow.loc[t_first].to_numpy()]],
        head_m=float(heads.median()),
        min_before=speed[speed.index < t_first].min(),
    )


@pytest.mark.parametrize(
    ("which", "steep", "mild"),
    [("mild_first", (4200.0, 4500.0), (1500.0, 1800.0)),
     ("steep_first", (1500.0, 1800.0), (4200.0, 4500.0))],
)  # fmt: skip
def test_the_jam_forms_at_the_steeper_sag_whichever_comes_first(
    which: str,
    steep: tuple[float, float],
    mild: tuple[float, float],
    request: pytest.FixtureRequest,
) -> None:
    r = jam(request.getfixturevalue(which))
    # the first loops to break down sit at the steep sag: from 1 000 m upstream of its begin
    # (the queue grows upstream within a period) to 500 m past its end
    assert r.first_loops_m
    assert all(steep[0] - 1000.0 <= x <= steep[1] + 500.0 for x in r.first_loops_m), r
    # the queue's head stands at the steep sag's end, where the gradient stops rising
    assert abs(r.head_m - steep[1]) <= 300.0, r
    # until then the loops at and after the mild sag stayed above 20 m/s (it slowed the
    # traffic there a little, it did not break down)
    min_before = r.min_before
    at_mild = min_before[(min_before.index >= mild[0]) & (min_before.index <= mild[1] + 500.0)]
    assert len(at_mild) == 2 and bool((at_mild > 20.0).all()), at_mild.to_dict()
