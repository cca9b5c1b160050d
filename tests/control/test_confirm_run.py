"""The trigger confirmed by a loop (``jad.trigger_confirm = "loop"``) on a short real SUMO run
(ci-breakdown truth, seed 1): the AbV is dispatched at a period whose fed loop data show a jam
between p_jst and p_ep, never before the first such period. (At a 0.1-s truth step the
estimate alone fired at 840 s here, the loops first read below 15 m/s at 1 080 s.)"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from jadsumo.control.forecast import JAM_SPEED_MPS
from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.loading import load_scenario

pytestmark = pytest.mark.sumo

CONFIRMED = [
    "jad.abv=true",
    "jad.enabled=true",
    "jad.dispatch='trigger'",
    "jad.trigger_confirm='loop'",
]


@pytest.fixture(scope="module")
def confirmed_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("confirm") / "run"
    run_scenario(load_scenario("ci-breakdown", CONFIRMED), out, progress=False)
    return out


def jammed_periods(run: Path) -> list[float]:
    """The periods at which a loop between p_jst and p_ep read a speed q·L/o below 15 m/s,
    computed from the fed loop data of ``detectors.parquet``."""
    s = load_scenario(run / "scenario.toml")
    d = pd.read_parquet(run / "detectors.parquet")
    d = d[(d.pos_m >= s.jad.p_jst_m) & (d.pos_m <= s.jad.p_ep_m) & (d.occupancy_pct > 0)]
    v = (d.flow_veh_h / 3600.0) * s.driver.length_m / (d.occupancy_pct / 100.0)
    return sorted(set(d.t_s[v < JAM_SPEED_MPS].tolist()))


def test_the_abv_goes_when_a_loop_confirms_the_jam(confirmed_run: Path) -> None:
    m = json.loads((confirmed_run / "metrics.json").read_text())
    t_fire = m["abv_dispatch_s"]
    assert m["abv_dispatch_delay_s"] >= 30.0  # the estimate's rule held as well
    assert t_fire in jammed_periods(confirmed_run)
    # until the AbV enters, the run and its twin are one truth: the twin's first jammed period
    # is the first at which the loops could confirm
    assert t_fire >= jammed_periods(confirmed_run / "twin")[0]
    assert m["abv_min_speed_nj_mps"] < JAM_SPEED_MPS  # its twin met the jam
    assert m["collisions"] == 0 and m["n_not_inserted"] == 0
