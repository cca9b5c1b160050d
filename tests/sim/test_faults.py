"""Loop faults: the run completes, the fault shows in detectors.parquet, the EKF stays valid."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jadsumo.experiments.run import run_scenario
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario

pytestmark = pytest.mark.sumo

SHORT = ["duration_s=900", "demand.time_s=[0.0]", "demand.flow_veh_h=[1800.0]"]
FAULT = ["detectors.fault_loops_m=[5000.0, 5500.0]", "detectors.fault_from_s=300.0",
         "detectors.fault_until_s=600.0"]  # fmt: skip


@pytest.mark.parametrize("kind", ["dropout", "nan", "stuck"])
def test_loop_faults_are_survived_and_recorded(kind: str, tmp_path: Path) -> None:
    s = load_scenario("default", [*SHORT, *FAULT, f"detectors.fault='{kind}'"])
    m = run_scenario(s, tmp_path / kind, progress=False)
    det = pd.read_parquet(tmp_path / kind / "detectors.parquet")
    hit = det.detector.isin(["loop_05000", "loop_05500"]) & det.t_s.between(301.0, 600.0)
    assert hit.sum() == 2 * 5
    assert (det.fault[hit] == kind).all() and (det.fault[~hit] == "ok").all()
    if kind == "stuck":  # the last good values, repeated
        for loop in ("loop_05000", "loop_05500"):
            d = det[det.detector == loop].set_index("t_s")
            assert (d.loc[360.0:600.0, "flow_veh_h"] == d.loc[300.0, "flow_veh_h"]).all()
    else:
        assert det.flow_veh_h[hit].isna().all() and det.occupancy_pct[hit].isna().all()
    # the truth itself is untouched: the raw columns are what the loops counted, and SUMO's
    # own readings are recorded beside them
    assert det.flow_raw_veh_h.notna().all() and det.occupancy_raw_pct.notna().all()
    assert det.flow_sumo_veh_h.notna().all() and det.occupancy_sumo_pct.notna().all()
    if kind != "stuck":
        assert (det.occupancy_raw_pct[hit] > 0).all()
    # the EKF kept a valid covariance and a sane estimate
    assert m["covariance_min_eigenvalue"] > 0 and m["covariance_max_asymmetry"] < 1e-12
    est = pd.read_parquet(tmp_path / kind / "estimates.parquet")
    assert np.isfinite(est.density_veh_km).all()
    assert m["density_rmse_veh_km"] < 12.0
    assert json.loads((tmp_path / kind / "metrics.json").read_text())["collisions"] == 0


def test_heavy_noise_is_survived(tmp_path: Path) -> None:
    s = load_scenario(
        "default",
        [*SHORT, "detectors.flow_noise_sd_veh_h=600.0", "detectors.occupancy_noise_sd_pct=5.0"],
    )
    m = run_scenario(s, tmp_path / "noisy", progress=False)
    det = pd.read_parquet(tmp_path / "noisy" / "detectors.parquet")
    assert (det.flow_veh_h >= 0).all() and det.occupancy_pct.between(0, 100).all()
    assert (det.flow_veh_h - det.flow_raw_veh_h).abs().mean() > 200.0  # the noise is there
    assert m["covariance_min_eigenvalue"] > 0


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["detectors.fault='dropout'", "detectors.fault_loops_m=[5100.0]",
          "detectors.fault_until_s=60.0"], "detectors.fault_loops_m[0] = 5100.0"),
        (["detectors.fault='stuck'", "detectors.fault_loops_m=[5000.0]"],
         "detectors.fault_until_s = 0.0: need 0 <= detectors.fault_from_s"),
        (["detectors.fault='dropout'", "detectors.fault_until_s=60.0"],
         "detectors.fault_loops_m = []: must name at least one loop"),
        (["detectors.fault='broken'"], "detectors.fault: 'broken' is not allowed"),
    ],
)  # fmt: skip
def test_bad_fault_settings(extra: list[str], message: str) -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("default", [*SHORT, *extra])
    assert message in str(err.value)
