"""The estimator inside runs: contract tables, online == offline, the estimate command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jadsumo.analysis.estimation_scores import (
    CONGESTED_BELOW_MPS,
    cell_densities,
    cell_speeds,
    congested_density_rmse,
    density_coverage,
    density_rmse,
)
from jadsumo.cli.commands import main
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.experiments.run import estimate_run, run_scenario
from jadsumo.scenario.loading import load_scenario

pytestmark = pytest.mark.sumo

SHORT = ["duration_s=900", "demand.time_s=[0.0]", "demand.flow_veh_h=[1800.0]"]


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("assim") / "run"
    run_scenario(load_scenario("default", SHORT), out, progress=False)
    return out


def test_run_writes_the_estimation_contract(run: Path) -> None:
    est = pd.read_parquet(run / "estimates.parquet")
    par = pd.read_parquet(run / "parameters.parquet")
    assert list(est.columns) == [
        "t_s",
        "cell",
        "x_from_m",
        "x_to_m",
        "density_veh_km",
        "density_sd_veh_km",
        "true_density_veh_km",
        "true_speed_mps",
    ]
    assert list(par.columns) == [
        "t_s",
        "v_fr_mps",
        "v_fr_mps_sd",
        "rho_cr_nor_veh_km",
        "rho_cr_nor_veh_km_sd",
        "rho_cr_sag_veh_km",
        "rho_cr_sag_veh_km_sd",
    ]
    # one analysis per 60-s period, 100 cells of 100 m
    np.testing.assert_array_equal(par.t_s.to_numpy(), np.arange(60.0, 901.0, 60.0))
    assert len(est) == 15 * 100
    assert est.x_to_m.max() == 10000.0 and (est.x_to_m - est.x_from_m).eq(100.0).all()
    assert (est.density_veh_km >= 0).all() and (est.density_veh_km <= 142.9 + 1e-9).all()
    m = json.loads((run / "metrics.json").read_text())
    assert m["estimation_method"] == "ekf"
    # free flow: no cell is congested by speed, though many are denser than ρ_cr on 3-s counts
    assert est.true_speed_mps.min() > 18.0 and m["congested_cell_analyses"] == 0
    assert m["density_rmse_congested_veh_km"] is None
    assert (est.true_density_veh_km > 25.0).mean() > 0.05
    assert m["covariance_min_eigenvalue"] > 0 and m["covariance_max_asymmetry"] < 1e-12
    assert 0.0 < m["density_within_2sd"] <= 1.0 and m["density_within_2sd_congested"] is None
    assert m["innovation_nis"] > 0.0  # the EKF keeps it; its expectation is 1 if consistent
    # free flow at 1800 veh/h: true density ≈ 1800/27/3.6 = 18.5 veh/km once the road has filled
    late = est[(est.t_s >= 600) & (est.x_to_m <= 8000)]
    assert abs(late.true_density_veh_km.mean() - 18.5) < 1.5
    assert abs(late.density_veh_km.mean() - 18.5) < 2.0
    assert m["density_rmse_veh_km"] is not None and m["density_rmse_veh_km"] < 10.0
    assert abs(m["fd_true"]["v_fr_mps"] - 27.0) < 0.5


def test_offline_estimate_reproduces_the_online_one(run: Path, tmp_path: Path) -> None:
    out, m = estimate_run(run, "ekf", [], tmp_path / "again")
    for name in ("estimates.parquet", "parameters.parquet"):
        assert (out / name).read_bytes() == (run / name).read_bytes()
    online = json.loads((run / "metrics.json").read_text())
    assert m["density_rmse_veh_km"] == online["density_rmse_veh_km"]


def test_open_loop_keeps_the_initial_parameters(run: Path, tmp_path: Path) -> None:
    _, m = estimate_run(run, "open-loop", ["ctm.v_fr_mps=30.0"], tmp_path / "ol")
    par = pd.read_parquet(tmp_path / "ol" / "parameters.parquet")
    assert (par.v_fr_mps == 30.0).all() and (par.rho_cr_sag_veh_km == 18.0).all()
    assert m["v_fr_final_mps"] == 30.0
    # the EKF started from the same wrong v_fr moves towards what the loops show
    _, m_ekf = estimate_run(run, "ekf", ["ctm.v_fr_mps=30.0"], tmp_path / "ekf")
    assert abs(m_ekf["v_fr_final_mps"] - m["fd_true"]["v_fr_mps"]) < 1.5


def test_dropped_loop_values_are_left_out_not_zero(run: Path) -> None:
    det = pd.read_parquet(run / "detectors.parquet")
    s = load_scenario(run / "scenario.toml")
    a, b = PeriodicEstimation(s), PeriodicEstimation(s)
    a.feed(det)
    gap = det.copy()
    hole = (gap.detector == "loop_05000") & (gap.t_s == 600.0)
    gap.loc[hole, ["flow_veh_h", "occupancy_pct"]] = np.nan
    b.feed(gap)
    assert not np.array_equal(a.records[9].rho, b.records[9].rho)  # 600 s is the 10th
    zero = det.copy()
    zero.loc[hole, ["flow_veh_h", "occupancy_pct"]] = 0.0
    c = PeriodicEstimation(s)
    c.feed(zero)
    # left out: the estimate moves much less than when zeros are fed
    d_gap = np.abs(a.records[9].rho - b.records[9].rho).max()
    d_zero = np.abs(a.records[9].rho - c.records[9].rho).max()
    assert d_gap < d_zero


def test_estimate_cli(run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli"
    assert main(["estimate", str(run), "--method", "open-loop", "--out", str(out)]) == 0
    assert (out / "estimates.parquet").is_file() and (out / "metrics.json").is_file()
    assert main(["estimate", str(tmp_path / "missing")]) == 2
    assert "not a directory" in capsys.readouterr().err
    assert main(["estimate", str(run), "--set", "estimation.flow_sd_veh_h=-3"]) == 2
    assert "estimation.flow_sd_veh_h = -3.0: must be in (0, 3600]" in capsys.readouterr().err
    assert main(["plot", str(run)]) == 0
    assert (run / "densities.png").is_file() and (run / "parameters.png").is_file()


def _synthetic_trajectories() -> pd.DataFrame:
    """1-s samples over (57, 60] s on ten 100-m cells: cells 0-6 free flow at 27 m/s with 2 or
    3 vehicles (20-30 veh/km, quantisation alone), cell 7 empty, cells 8-9 a standing queue
    (12 vehicles, 0-3 m/s)."""
    rows = []
    for t in (58.0, 59.0, 60.0):
        for c in range(7):
            n = 3 if c % 2 else 2  # 30 veh/km in the odd cells: denser than ρ_cr ≈ 25 veh/km
            for j in range(n):
                rows.append((t, f"f{c}-{j}", c * 100.0 + 10.0 + 30.0 * j, 27.0))
        for c in (8, 9):
            for j in range(12):
                rows.append((t, f"q{c}-{j}", c * 100.0 + 1.0 + 8.0 * j, 0.25 * j))
    return pd.DataFrame(rows, columns=["t_s", "vehicle", "pos_m", "speed_mps"])


def test_cell_speeds_closed_form() -> None:
    traj = _synthetic_trajectories()
    v = cell_speeds(traj, np.array([60.0]), 100.0, 10, window_s=3.0)[0]
    np.testing.assert_allclose(v[:7], 27.0)
    assert np.isnan(v[7])  # no vehicle: no speed
    np.testing.assert_allclose(v[8:], np.mean(0.25 * np.arange(12)))  # 1.375 m/s
    # outside the window there is nothing
    assert np.isnan(cell_speeds(traj, np.array([120.0]), 100.0, 10, window_s=3.0)).all()


def test_congested_label_comes_from_speed_not_density() -> None:
    """The free cells with 3 vehicles read 30 veh/km, above ρ_cr: the density label calls them
    congested; the speed label (< 15 m/s) takes the queue cells only, and the congested RMSE
    is exactly the queue's error."""
    traj = _synthetic_trajectories()
    times = np.array([60.0])
    rho = cell_densities(traj, times, 100.0, 10, window_s=3.0)[0] * 1000.0
    np.testing.assert_allclose(rho, [20, 30, 20, 30, 20, 30, 20, 0, 120, 120])
    speed = cell_speeds(traj, times, 100.0, 10, window_s=3.0)[0]
    error = np.array([1.0, -2.0, 1.0, -2.0, 1.0, -2.0, 1.0, 0.0, 10.0, -10.0])
    est = pd.DataFrame(
        {"density_veh_km": rho + error, "true_density_veh_km": rho, "true_speed_mps": speed}
    )
    rmse_cong, n = congested_density_rmse(est, CONGESTED_BELOW_MPS)
    assert n == 2 and rmse_cong == pytest.approx(10.0)
    overall, by_density = density_rmse(est, congested_above_veh_km=25.0)
    assert overall == pytest.approx(np.sqrt(np.mean(error**2)))
    # the density label mixes three free cells in: sqrt((3·4 + 2·100)/5)
    assert by_density == pytest.approx(np.sqrt((3 * 4.0 + 2 * 100.0) / 5))


def test_density_coverage_counts_the_truth_inside_the_estimators_own_2_sd() -> None:
    """Closed form on six cell analyses, and a seeded Gaussian check: an estimator whose sd is
    its error's has the truth within ±2 sd 95.4 % of the time; one that claims half of it,
    68.3 % (within ±1 true sd)."""
    est = pd.DataFrame(
        {
            "density_veh_km": [21.0, 25.0, 30.0, 90.0, 100.0, 50.0],
            "true_density_veh_km": [20.0, 20.0, 20.0, 100.0, 100.0, 50.0],
            "density_sd_veh_km": [1.0, 2.0, 10.0, 4.0, 0.0, np.nan],
            "true_speed_mps": [27.0, 27.0, 27.0, 3.0, 3.0, 3.0],
        }
    )
    overall, congested = density_coverage(est, CONGESTED_BELOW_MPS)
    # with an sd: rows 0-3; inside: |1| <= 2, |5| > 4, |10| <= 20, |10| > 8
    assert overall == pytest.approx(2 / 4) and congested == pytest.approx(0 / 1)
    rng = np.random.default_rng(7)
    true = rng.uniform(10.0, 120.0, 200_000)
    err = rng.normal(0.0, 3.0, true.size)
    for claimed, want in ((3.0, 0.9545), (1.5, 0.6827)):
        g = pd.DataFrame({"density_veh_km": true + err, "true_density_veh_km": true,
                          "density_sd_veh_km": claimed, "true_speed_mps": 5.0})  # fmt: skip
        got, cong = density_coverage(g, CONGESTED_BELOW_MPS)
        assert got == cong == pytest.approx(want, abs=0.004)
    nan = est.assign(density_sd_veh_km=np.nan)  # the open loop
    assert all(np.isnan(x) for x in density_coverage(nan, CONGESTED_BELOW_MPS))
