"""Data assimilation on SUMO truth: the EKF beats the open loop from proper and wrong initial
parameters, and its parameters move to what the loops show (one ci-breakdown run, seed 1).

Margins, from measurements with the default estimation settings. EKF/open-loop density RMSE
ratios (overall; congested cells) for proper / UE / OE:

* ci-breakdown seed 1: 0.74 / 0.75 / 0.34; 0.84 / 0.74 / 0.70
* seed 2: 0.63 / 0.64 / 0.35; 0.66 / 0.63 / 0.67
* seed 3: 0.81 / 0.82 / 0.35; 0.87 / 0.80 / 0.68

so 0.92 holds on seeds 1-3 with room. Final v_fr within 0.2 m/s of the loops' free-flow speed
on all three, ρ_cr,sag 20.9-21.4 veh/km against 20.2-20.3 from the loops' sag discharge (the
CTM's common v_fr cannot show the ~1.5 m/s slower uphill traffic, whose higher occupancies
keep ρ_cr,sag ~1 veh/km high).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from jadsumo.runner import estimate_run, run_scenario
from jadsumo.scenario import load_scenario

pytestmark = pytest.mark.sumo

INITIAL = {
    "proper": [],
    "UE": ["ctm.v_fr_mps=30.0", "ctm.rho_cr_nor_veh_km=23.0", "ctm.rho_cr_sag_veh_km=18.0"],
    "OE": ["ctm.v_fr_mps=24.0", "ctm.rho_cr_nor_veh_km=26.0", "ctm.rho_cr_sag_veh_km=15.0"],
}
MAX_RATIO_OVERALL = 0.92
MAX_RATIO_CONGESTED = 0.92


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("da") / "ci"
    run_scenario(load_scenario("ci-breakdown"), out, progress=False)
    return out


@pytest.fixture(scope="module")
def scores(run: Path) -> dict[tuple[str, str], dict[str, Any]]:
    out = {}
    for case, overrides in INITIAL.items():
        for method in ("ekf", "open-loop"):
            out[case, method] = estimate_run(run, method, overrides, run.parent / case / method)[1]
    return out


@pytest.mark.parametrize("case", list(INITIAL))
def test_ekf_beats_the_open_loop(case: str, scores: dict[tuple[str, str], Any]) -> None:
    ekf, ol = scores[case, "ekf"], scores[case, "open-loop"]
    for key, ratio in (
        ("density_rmse_veh_km", MAX_RATIO_OVERALL),
        ("density_rmse_congested_veh_km", MAX_RATIO_CONGESTED),
    ):
        assert ekf[key] < ratio * ol[key], (key, ekf[key], ol[key])


@pytest.mark.parametrize("case", list(INITIAL))
def test_ekf_parameters_and_covariance(case: str, scores: dict[tuple[str, str], Any]) -> None:
    m = scores[case, "ekf"]
    fd = m["fd_true"]
    assert fd["jam_periods"] > 0  # the sag did break down
    assert abs(m["v_fr_final_mps"] - fd["v_fr_mps"]) < 1.0
    # ρ_cr,sag: from 18 (proper, UE) or 15 (OE) veh/km towards the sag discharge / v_fr
    start = 15.0 if case == "OE" else 18.0
    error = abs(m["rho_cr_sag_final_veh_km"] - fd["rho_cr_sag_veh_km"])
    assert error < 1.5 and error < 0.6 * abs(start - fd["rho_cr_sag_veh_km"])
    assert m["covariance_min_eigenvalue"] > 0.0
    assert m["covariance_max_asymmetry"] < 1e-12
    # the open loop keeps its initial parameters
    ol = scores[case, "open-loop"]
    assert ol["covariance_min_eigenvalue"] is None
