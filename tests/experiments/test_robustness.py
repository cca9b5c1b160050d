"""Traffic characteristics that change mid-run ([driver] change_at_s / T_after_s /
v_des_after_mps) and the robustness case definitions (jadsumo.experiments.robustness).

Physics on the truth kernel, stepped through the cosim's own schedule
(:func:`jadsumo.sim.clock.driver_schedule`) exactly as the clock does: free-flow vehicles converge to
the new v_des, a platoon behind a steady leader settles at the new equilibrium gap s0 + v·T, and
before the change every number equals a run without change bit for bit. Then the same on short
real SUMO runs (with the AbV, driving by IDM+), and the EKF on a rain run of ci-breakdown.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from jadsumo.experiments.paper import PAPER_BASELINE, PAPER_CASES
from jadsumo.experiments.robustness import (
    RAIN,
    robustness_cases,
    robustness_markdown,
    run_command,
    twin_of,
)
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.schema import Driver, Scenario
from jadsumo.truth.drivers import driver_schedule
from jadsumo.truth.kernel import advance_platoon, kernel_driver

FloatArray = np.ndarray[Any, np.dtype[np.float64]]
DT = 0.1  # the kernel's step in the platoon tests below, and their scenarios' driver.step_s
STEP = [f"driver.step_s={DT}"]
FLAT_LANE = np.array([0.0, 1e6])  # a flat road: no gradient term
FLAT_GRADE = np.zeros(2)
V_LEAD = 20.0  # the steady leader of the platoon test [m/s]


def _scenario(changes: list[str]) -> Scenario:
    return load_scenario("default", ["duration_s=1800", *STEP, *changes])


RAINY = ["driver.change_at_s=[300.0]", "driver.T_after_s=[1.4]", "driver.v_des_after_mps=[24.3]"]


def _platoon(
    schedule: list[tuple[int, Driver]],
    pos: FloatArray,
    v: FloatArray,
    n_steps: int,
    v_lead: float | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Step a platoon (front first) on a flat road with the kernel, switching parameters as
    :func:`jadsumo.sim.clock.simulate` does; ``v_lead`` holds the leader at that speed (as the
    clock does with a commanded AbV). Returns speeds and positions after every step."""
    pos, v = pos.copy(), v.copy()
    n = len(pos)
    gc, acc, fuel = np.zeros(n), np.empty(n), np.zeros(n)
    idx = np.empty(n + 1, dtype=np.intp)
    changes = list(schedule)
    p = changes.pop(0)[1]
    vs, ps = np.empty((n_steps, n)), np.empty((n_steps, n))
    for k in range(n_steps):
        if changes and k == changes[0][0]:
            p = changes.pop(0)[1]
        p_lead = pos[0]
        v_new = np.empty(n)
        advance_platoon(
            pos, v, gc, FLAT_LANE, FLAT_GRADE, kernel_driver(p), DT, 0, -1, np.nan, v_new, acc,
            idx, fuel,
        )  # fmt: skip
        if v_lead is not None:
            v_new[0] = v_lead
            pos[0] = p_lead + v_lead * DT
        v = v_new
        vs[k], ps[k] = v, pos
    return vs, ps


def test_schedule_switches_at_the_change_step() -> None:
    s = load_scenario(
        "default",
        [*STEP, "driver.change_at_s=[1200.0, 3600.0]", "driver.T_after_s=[1.3, 1.2]",
         "driver.v_des_after_mps=[25.7, 27.0]"],
    )  # fmt: skip
    sched = driver_schedule(s)
    assert [k for k, _ in sched] == [0, 12000, 36000]
    base = s.driver
    assert sched[0][1] == base
    assert sched[1][1] == dataclasses.replace(base, T_s=1.3, v_des_mps=25.7)
    assert sched[2][1] == base  # dry again: the parameters of the start
    dry = load_scenario("default", STEP).driver
    assert driver_schedule(load_scenario("default", STEP)) == [(0, dry)]
    # at the default truth step of 0.01 s the same times are ten times as many steps
    at_default = load_scenario(
        "default",
        ["driver.change_at_s=[1200.0]", "driver.T_after_s=[1.3]", "driver.v_des_after_mps=[25.7]"],
    )
    assert [k for k, _ in driver_schedule(at_default)] == [0, 120000]
    assert dataclasses.replace(base, change_at_s=(), T_after_s=(), v_des_after_mps=()) == dry


def test_free_flow_converges_to_the_new_desired_speed() -> None:
    """A free vehicle at 27 m/s; from t = 60 s v_des = 24.3 m/s. Measured: 2.7 m/s off at the
    change, 4.5e-3 after 30 s, 8.8e-6 after 60 s, 3.4e-11 after 120 s (IDM+ free term,
    relaxation time v_des/(δ α) ≈ 4.9 s)."""
    s = _scenario(["driver.change_at_s=[60.0]", "driver.T_after_s=[1.4]",
                   "driver.v_des_after_mps=[24.3]"])  # fmt: skip
    vs, _ = _platoon(driver_schedule(s), np.array([0.0]), np.array([27.0]), 2400)
    at = lambda t: vs[round(t / DT) - 1, 0]  # noqa: E731  speed at time t
    assert at(60.0) == 27.0  # untouched until the change
    assert abs(at(90.0) - 24.3) < 1e-2
    assert abs(at(120.0) - 24.3) < 1e-4
    assert abs(at(180.0) - 24.3) < 1e-9
    assert np.all(np.diff(vs[600:, 0]) <= 0.0)  # monotone, no overshoot
    assert vs[-1, 0] >= 24.3 - 1e-12


def test_platoon_equilibrium_gap_follows_the_new_headway() -> None:
    """Ten followers behind a leader held at 20 m/s start at the IDM+ equilibrium gap
    s0 + v·T = 3 + 20·1.2 = 27 m; from t = 300 s T = 1.4 s, so the gap must become
    3 + 20·1.4 = 31 m. Measured: 27 m exactly (0.0 deviation) before the change; after 100 s
    within 4e-6 m of 31 m, after 300 s within 1e-10 m, all at 20 m/s."""
    s = _scenario(RAINY)
    n = 11
    gap_dry = s.driver.s0_m + V_LEAD * s.driver.T_s
    pos = 5000.0 - np.arange(n) * (gap_dry + s.driver.length_m)
    vs, ps = _platoon(driver_schedule(s), pos, np.full(n, V_LEAD), 9000, v_lead=V_LEAD)
    gaps = ps[:, :-1] - s.driver.length_m - ps[:, 1:]
    k_c = 3000
    assert np.all(gaps[:k_c] == gap_dry) and np.all(vs[:k_c] == V_LEAD)
    gap_rain = s.driver.s0_m + V_LEAD * s.driver.T_after_s[0]
    assert gap_rain == pytest.approx(31.0)
    assert np.abs(gaps[k_c + 1000] - gap_rain).max() < 1e-4
    assert np.abs(gaps[-1] - gap_rain).max() < 1e-8
    assert np.abs(vs[-1] - V_LEAD).max() < 1e-9


def test_before_the_change_nothing_differs_bit_for_bit() -> None:
    """A platoon of ten, free and car-following mixed, with and without a change at 300 s."""
    rain = _scenario(RAINY)
    dry = _scenario([])
    rng = np.random.default_rng(3)
    pos = np.cumsum(-rng.uniform(20.0, 80.0, 10)) + 6000.0
    v0 = rng.uniform(15.0, 27.0, 10)
    a_v, a_p = _platoon(driver_schedule(rain), pos, v0, 4000)
    b_v, b_p = _platoon(driver_schedule(dry), pos, v0, 4000)
    k_c = 3000
    assert np.array_equal(a_v[:k_c].view(np.uint64), b_v[:k_c].view(np.uint64))
    assert np.array_equal(a_p[:k_c].view(np.uint64), b_p[:k_c].view(np.uint64))
    assert not np.array_equal(a_v[k_c], b_v[k_c])  # and from the change step on they differ


# --------------------------------------------------------------------------- the cases


def _truth(s: Scenario) -> tuple[Any, ...]:
    """What decides the traffic (the estimator and the controller do not, until the AbV)."""
    return (s.seed, s.duration_s, s.road, s.demand, s.driver, s.jad.abv, s.jad.abv_depart_s)


def test_robustness_cases_are_valid_and_paired_with_the_right_twin() -> None:
    cases = robustness_cases()
    names = [c.name for c in cases]
    assert len(set(names)) == len(names)
    assert not set(names) & {PAPER_BASELINE, *PAPER_CASES}
    dry = load_scenario(PAPER_BASELINE)
    by_name = {c.name: load_scenario(c.source, c.overrides) for c in cases}
    groups = {"noise": 0, "fault": 0, "rain": 0}
    for c in cases:
        s = by_name[c.name]
        if c.name.endswith("-nojad"):
            assert not s.jad.enabled and s.jad.abv and twin_of(c.name) == c.name
            continue
        assert s.jad.enabled and not s.jad.twin
        if c.name.endswith("-noda"):  # the contrast: rain without DA
            assert c.source == "paper-proper-noda" and s.driver.change_at_s
        else:
            assert c.source in ("paper-proper-da", "paper-oe-da")
            assert s.estimation.method == "ekf"
        twin = twin_of(c.name)
        assert _truth(s) == _truth(dry if twin == PAPER_BASELINE else by_name[twin])
        if s.driver.change_at_s:
            groups["rain"] += 1
            assert twin != PAPER_BASELINE and _truth(s) != _truth(dry)
        elif s.detectors.fault != "none":
            groups["fault"] += 1
        else:
            groups["noise"] += 1
    assert groups == {"noise": 5, "fault": 4, "rain": 6}
    # noise ×1 is the noise the EKF assumes
    s = by_name["rob-noise-x1"]
    assert s.detectors.flow_noise_sd_veh_h == s.estimation.flow_sd_veh_h
    assert s.detectors.occupancy_noise_sd_pct == s.estimation.occupancy_sd_pct
    # rain: the truth's IDM+ capacity v/(s0 + vT + L) falls by the HCM 2010 means (7.24 %,
    # 14.13 %) to within 0.7 points
    d = dry.driver
    cap = lambda v, T: v / (d.s0_m + v * T + d.length_m)  # noqa: E731
    for intensity, hcm in (("moderate", 0.0724), ("heavy", 0.1413)):
        T, v = RAIN[intensity]
        assert abs(1.0 - cap(v, T) / cap(d.v_des_mps, d.T_s) - hcm) < 0.007


def test_each_variant_repeats_the_da_cases_with_its_options_and_the_same_twin() -> None:
    """``robustness_cases(variants)``: every DA case again with a variant's overrides (the
    count end time is exact only for loops that count without error, so its robustness is
    its own), right after the preset's case; the baselines and the no-DA contrast are not
    repeated, and the default is the presets' cases only."""
    base = robustness_cases()
    both = robustness_cases(("count", "clw"))
    names = [c.name for c in both]
    da = [c for c in base if c.source.endswith("-da")]
    assert len(da) == 13 and len(both) == len(base) + 2 * len(da)
    assert [c.name for c in robustness_cases(("clw",))] == [
        n for n in names if not n.endswith("-count")
    ]
    for c in da:
        k = names.index(c.name)
        assert names[k + 1 : k + 3] == [f"{c.name}-count", f"{c.name}-clw"]
        s = load_scenario(c.source, c.overrides)
        v = load_scenario(both[k + 2].source, both[k + 2].overrides)
        assert (v.jad.end_time, v.jad.trigger_confirm, v.jad.waypoints) == (
            "count",
            "loop",
            "loops",
        )
        assert (s.jad.end_time, s.jad.trigger_confirm, s.jad.waypoints) == ("shadow", "none", "end")
        assert dataclasses.replace(v, jad=s.jad) == s  # the same noise, fault or rain
        assert twin_of(f"{c.name}-clw") == twin_of(c.name)
    assert not any(n.endswith(("-noda-clw", "-nojad-clw")) for n in names)


def test_run_command_reproduces_the_case() -> None:
    case = next(c for c in robustness_cases() if c.name == "rob-rain-moderate")
    argv = run_command(case, Path("out"))
    assert argv[:5] == ["jadsumo", "run", "paper-proper-da", "--out", "out/rob-rain-moderate"]
    sets = argv[6::2]
    assert argv[5::2] == ["--set"] * len(sets)
    s = load_scenario(argv[2], sets)
    assert s.name == "rob-rain-moderate" and s.driver.v_des_after_mps == (25.7,)


def test_robustness_markdown() -> None:
    summary = pd.DataFrame(
        [
            {"case": "rob-noise-x4", "what": "proper, loop noise ×4", "da": True,
             "outcome": "proper", "arrival_error_s": -0.04, "t_ep_true_s": 2486.7,
             "t_ep_final_s": 2476.9, "abv_min_speed_mps": 14.06, "delta_att_s": -0.87,
             "delta_afc_ml": 3.09, "density_rmse_veh_km": 10.12},
            {"case": "rob-rain-heavy-oe", "what": "OE, heavy rain", "da": True,
             "outcome": "under", "arrival_error_s": None, "t_ep_true_s": None,
             "t_ep_final_s": 2500.0, "abv_min_speed_mps": 2.26, "delta_att_s": -0.5,
             "delta_afc_ml": float("nan"), "density_rmse_veh_km": 9.0},
            {"case": "rob-rain-heavy-noda", "what": "proper, no DA", "da": False,
             "outcome": "over", "arrival_error_s": 40.0, "t_ep_true_s": 2600.0,
             "t_ep_final_s": 2650.0, "abv_min_speed_mps": 12.0, "delta_att_s": -10.0,
             "delta_afc_ml": -5.0, "density_rmse_veh_km": 12.0},
        ]
    )  # fmt: skip
    md = robustness_markdown(summary)
    assert md.startswith("## Robustness")
    assert (
        "| rob-noise-x4 | proper, loop noise ×4 | yes | -0.0 s | -9.8 s | 14.1 m/s | -0.9 s | +3.1 ml | 10.1 veh/km |"
        in md
    )
    assert (
        "| rob-rain-heavy-oe | OE, heavy rain | **no** (under) | n/a | n/a | 2.3 m/s | -0.5 s | n/a | 9.0 veh/km |"
        in md
    )
    assert "| rob-rain-heavy-noda | proper, no DA | **no** (over) | +40.0 s | +50.0 s |" in md
    assert "ends proper in 1 of 2 cases" in md  # the cases with DA
    assert "With `-clw`" not in md
    clw = summary.iloc[:1].assign(case="rob-noise-x4-clw", outcome="over", variant="clw")
    md = robustness_markdown(pd.concat([summary.assign(variant=""), clw], ignore_index=True))
    assert "ends proper in 1 of 2 cases" in md  # the presets' alone
    assert "With `-clw` (the count end time, the trigger confirmed by a loop" in md
    assert md.rstrip().endswith(": 0 of 1.")
    assert "(no complete runs)" in robustness_markdown(summary.iloc[:0])


# --------------------------------------------------------------------------- real SUMO runs

SHORT = ["duration_s=900", "demand.time_s=[0.0]", "demand.flow_veh_h=[1200.0]", "jad.abv=true",
         "jad.abv_depart_s=400.0"]  # fmt: skip


@pytest.fixture(scope="module")
def rain_and_dry(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    from jadsumo.experiments.run import run_scenario

    base = tmp_path_factory.mktemp("change")
    for name, extra in (("rain", RAINY), ("dry", [])):
        run_scenario(load_scenario("default", [*SHORT, *extra]), base / name, progress=False)
    return base / "rain", base / "dry"


def _gaps(traj: pd.DataFrame) -> pd.DataFrame:
    """Trajectories with the bumper-to-bumper gap to the leader at the same sample."""
    df = traj.sort_values(["t_s", "pos_m"], ascending=[True, False], kind="stable").copy()
    lead = df.groupby("t_s")["pos_m"].shift(1)
    df["gap_m"] = (lead - 4.0 - df["pos_m"]).fillna(np.inf)
    return df


@pytest.mark.sumo
def test_change_in_a_sumo_run(rain_and_dry: tuple[Path, Path]) -> None:
    """The default road at 1 200 veh/h; from 300 s T = 1.4 s, v_des = 24.3 m/s; the AbV (by
    IDM+) enters at 400 s. Before the change every table equals the dry run's; after it the
    free vehicles and the AbV drive at the new v_des. Measured: 3 182 free samples (gap > 150
    m, 2.5-8 km, t > 420 s), |v - 24.3| median 8e-14, max 1.3e-9 m/s; the AbV at most 1.2e-9
    above it; in the dry run the same samples sit at 27 m/s (median error 0.0)."""
    rain, dry = rain_and_dry
    s = load_scenario(rain / "scenario.toml")  # the change is recorded in the run
    assert (s.driver.change_at_s, s.driver.T_after_s, s.driver.v_des_after_mps) == (
        (300.0,), (1.4,), (24.3,),
    )  # fmt: skip
    for table in ("trajectories", "detectors", "estimates", "parameters"):
        a, b = (pd.read_parquet(d / f"{table}.parquet") for d in (rain, dry))
        before = lambda df: df[df.t_s <= 300.0].reset_index(drop=True)  # noqa: E731
        pd.testing.assert_frame_equal(before(a), before(b), check_exact=True)
        assert (
            not a[a.t_s > 300.0]
            .reset_index(drop=True)
            .equals(b[b.t_s > 300.0].reset_index(drop=True))
        )
    traj = _gaps(pd.read_parquet(rain / "trajectories.parquet"))
    # vehicles inserted after the change depart at the vType's (dry) speed and relax to the new
    # v_des with time constant v_des/(δ α) ≈ 4.9 s: 5e-4 m/s off still at 1 km, none at 2.5 km
    late = traj[(traj.t_s > 420.0) & traj.pos_m.between(2500.0, 8000.0)]
    free = late[late.gap_m > 150.0]
    assert len(free) > 2000
    err = (free.speed_mps - 24.3).abs()
    assert err.max() < 1e-6
    assert late.speed_mps.max() < 24.3 + 1e-6  # nobody keeps the dry v_des
    abv = traj[traj.is_abv & traj.pos_m.between(2500.0, 8000.0)]
    assert len(abv) > 100 and abv.speed_mps.max() < 24.3 + 1e-6
    assert abs(abv.speed_mps.iloc[-1] - 24.3) < 1e-3
    dry_free = _gaps(pd.read_parquet(dry / "trajectories.parquet"))
    dry_free = dry_free[(dry_free.t_s > 420.0) & (dry_free.gap_m > 150.0)
                        & dry_free.pos_m.between(1000.0, 8000.0)]  # fmt: skip
    assert (dry_free.speed_mps - 27.0).abs().median() < 1e-6


@pytest.mark.sumo
def test_change_shows_in_the_time_space_diagram(rain_and_dry: tuple[Path, Path]) -> None:
    from jadsumo.analysis.plots import time_space_diagram

    rain = rain_and_dry[0]
    s = load_scenario(rain / "scenario.toml")
    fig = time_space_diagram(pd.read_parquet(rain / "trajectories.parquet"), s)
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert "T 1.2→1.4 s, v_des 27→24.3 m/s " in texts


@pytest.mark.sumo
def test_ekf_follows_rain_on_ci_breakdown(tmp_path: Path) -> None:
    """ci-breakdown (seed 1) with moderate rain from 600 s (T 1.2 → 1.3 s, v_des 27 → 25.7 m/s):
    the run completes, the jam still forms at the sag, the EKF's covariance stays valid and its
    v_fr leaves the dry value for the new free speed. Measured: v_fr 26.87 m/s at the change,
    26.16 at 1 140 s, 25.55 at the end (0.15 m/s from 25.7; 1.17 at the change); covariance
    minimum eigenvalue 5.7e-8, asymmetry 0.0; upstream loops 25.7 m/s after the change."""
    from jadsumo.experiments.run import run_scenario

    s = load_scenario(
        "ci-breakdown",
        ["driver.change_at_s=[600.0]", "driver.T_after_s=[1.3]", "driver.v_des_after_mps=[25.7]"],
    )
    m = run_scenario(s, tmp_path / "rain", progress=False)
    assert m["collisions"] == 0 and m["max_sync_error_m"] == 0.0
    assert m["covariance_min_eigenvalue"] > 0.0 and m["covariance_max_asymmetry"] < 1e-12
    det = pd.read_parquet(tmp_path / "rain" / "detectors.parquet")
    sag = det[det.pos_m.isin([8500.0, 9000.0])]
    assert (sag.speed_mps < 10.0).any()  # the jam still forms at the sag
    up = det[det.pos_m.between(1000.0, 4000.0) & det.t_s.between(900.0, 1000.0)]
    assert (up.speed_mps - 25.7).abs().max() < 0.05  # the loops see the new free speed
    par = pd.read_parquet(tmp_path / "rain" / "parameters.parquet").set_index("t_s")
    v_change, v_end = par.v_fr_mps[600.0], par.v_fr_mps.iloc[-1]
    assert v_change > 26.5  # still the dry estimate at the change
    assert par.v_fr_mps[1140.0] < v_change - 0.4  # moving during the free flow after it
    assert abs(v_end - 25.7) < 0.5 and abs(v_end - 25.7) < 0.3 * abs(v_change - 25.7)
    assert np.isfinite(
        pd.read_parquet(tmp_path / "rain" / "estimates.parquet").density_veh_km
    ).all()
