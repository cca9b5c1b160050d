"""Data assimilation on SUMO truth: the EKF beats the open loop from proper and wrong initial
parameters, and its parameters move to what the loops show (one ci-breakdown run, seed 1).

Margins, from measurements with the default estimation settings, the loops' true time
occupancy (:mod:`jadsumo.truth.loops`) and the congested cells labelled by their true speed
(< 15 m/s). EKF/open-loop density RMSE ratios (overall; congested cells) for proper / UE / OE:

* ci-breakdown seed 1: 0.71 / 0.73 / 0.33; 0.80 / 0.68 / 0.91
* seed 2: 0.59 / 0.60 / 0.33; 0.57 / 0.55 / 0.75
* seed 3: 0.78 / 0.80 / 0.34; 0.84 / 0.75 / 0.97

so 0.85 overall and 0.95 in the congested cells hold on seed 1 with room (seed 3's OE case
would not pass the latter: from 24 m/s / 15 veh/km the open loop's far too long queue happens
to cover the stop-and-go cells upstream of the sag). The congested RMSEs are large for both
(EKF 32-35 veh/km, open loop 36-59): those cells are mostly narrow stop-and-go waves between
the loops (true 55-140 veh/km), which a 100-m triangular CTM smears out. Final v_fr within
0.4 m/s of the loops' free-flow speed on all three, ρ_cr,sag 21.0-21.3 veh/km against
20.2 from the loops' sag discharge (the CTM's common v_fr cannot show the ~1.5 m/s slower
uphill traffic, whose higher occupancies keep ρ_cr,sag ~1 veh/km high).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from jadsumo.experiments.run import estimate_run, run_scenario
from jadsumo.scenario.loading import load_scenario

pytestmark = pytest.mark.sumo

INITIAL = {
    "proper": [],
    "UE": ["ctm.v_fr_mps=30.0", "ctm.rho_cr_nor_veh_km=23.0", "ctm.rho_cr_sag_veh_km=18.0"],
    "OE": ["ctm.v_fr_mps=24.0", "ctm.rho_cr_nor_veh_km=26.0", "ctm.rho_cr_sag_veh_km=15.0"],
}
MAX_RATIO_OVERALL = 0.85
MAX_RATIO_CONGESTED = 0.95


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
    assert ekf["congested_cell_analyses"] == ol["congested_cell_analyses"] > 50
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


@pytest.mark.slow
def test_enkf_beats_the_open_loop(run: Path, scores: dict[tuple[str, str], Any]) -> None:
    """The EnKF (50 members, seed 1) on the same loop data from the proper parameters: a lower
    density RMSE than the open loop's, a finite covariance, v_fr near the loops'. Without
    localisation its gain is smaller than the EKF's (docs/experiments.md has the comparison
    over seeds and initial sets)."""
    m = estimate_run(run, "enkf", [], run.parent / "proper" / "enkf")[1]
    ol = scores["proper", "open-loop"]
    assert m["density_rmse_veh_km"] < ol["density_rmse_veh_km"], (m, ol)
    assert m["covariance_min_eigenvalue"] is not None
    assert abs(m["v_fr_final_mps"] - m["fd_true"]["v_fr_mps"]) < 1.5
