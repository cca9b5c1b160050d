"""Scenario loading, layering and validation (every bad input names its field)."""

from __future__ import annotations

from pathlib import Path

import pytest

from jadsumo.cli.commands import main
from jadsumo.rundir import write_toml
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario, parse_override
from jadsumo.scenario.preset_files import list_presets
from jadsumo.scenario.schema import Scenario


def test_defaults_match_design_contract() -> None:
    s = load_scenario("default")
    assert s.road.length_m == 10000.0
    assert (s.road.sag_begin_m, s.road.sag_end_m) == (8600.0, 8900.0)
    assert (s.road.grade_down, s.road.grade_up) == (-0.005, 0.03)
    assert s.detectors.spacing_m == 500.0 and s.detectors.period_s == 60.0
    assert s.ctm.cell_m == 100.0 and s.ctm.step_s == 3.0
    assert s.loop_positions_m == tuple(500.0 * k for k in range(21))
    assert "default" in list_presets()


def test_partial_file_and_base_and_overrides(tmp_path: Path) -> None:
    f = tmp_path / "mine.toml"
    f.write_text('base = "default"\nname = "mine"\nseed = 7\n[driver]\nstep_s = 0.05\n')
    s = load_scenario(
        f, ["driver.T_s=1.5", "demand.flow_veh_h=[1000, 1500]", "demand.time_s=[0, 60]"]
    )
    assert s.name == "mine" and s.seed == 7
    assert s.driver.step_s == 0.05 and s.driver.T_s == 1.5
    assert s.demand.flow_veh_h == (1000.0, 1500.0)
    assert s.driver.alpha_mps2 == Scenario().driver.alpha_mps2  # untouched default


def test_resolved_scenario_round_trips(tmp_path: Path) -> None:
    s = load_scenario("default", ["seed=5", "driver.lambda_per_s=3e-4"])
    doc = s.to_dict()
    doc["provenance"] = {"sumo_version": "x"}  # run directories add this; it is ignored
    write_toml(doc, tmp_path / "scenario.toml")
    assert load_scenario(tmp_path / "scenario.toml") == s


def test_the_default_step_is_the_papers_and_sumo_step_is_written_only_when_not_default(
    tmp_path: Path,
) -> None:
    """By default the truth integrates at the paper's Δt_vt = 0.01 s between SUMO steps of
    0.1 s (issue 12), and a scenario at that SUMO step writes no [sumo] section;
    ``sumo.step_s`` = 0 is the truth step (full-step mode) and round-trips. A scenario.toml
    written before the change (``driver.step_s = 0.1``, no [sumo]) still steps SUMO at 0.1 s,
    once per truth step."""
    s = load_scenario("default")
    assert (s.driver.step_s, s.sumo.step_s, s.sumo_step_s) == (0.01, 0.1, 0.1)
    assert "sumo" not in s.to_dict()
    full = load_scenario("default", ["driver.step_s=0.01", "sumo.step_s=0"])
    assert full.sumo_step_s == 0.01 and full.to_dict()["sumo"] == {"step_s": 0.0}
    write_toml(full.to_dict(), tmp_path / "scenario.toml")
    assert load_scenario(tmp_path / "scenario.toml") == full
    old = s.to_dict()
    old["driver"]["step_s"] = 0.1
    write_toml(old, tmp_path / "old.toml")
    assert load_scenario(tmp_path / "old.toml").sumo_step_s == 0.1


def test_parse_override_values() -> None:
    assert parse_override("seed=3") == ("seed", 3)
    assert parse_override("name=abc") == ("name", "abc")
    assert parse_override("demand.time_s = [0.0, 10.0]") == ("demand.time_s", [0.0, 10.0])
    assert parse_override("jad.enabled=false") == ("jad.enabled", False)


# full-step mode at the old default step: the rules that name driver.step_s (SUMO's step is then
# the truth step); the default is the paper's 0.01 s in SUMO steps of 0.1 s
FULL = ["driver.step_s=0.1", "sumo.step_s=0"]
BAD: list[tuple[list[str], str]] = [
    (["bogus=1"], "bogus: unknown field"),
    (["driver.bogus=1"], "driver.bogus: unknown field"),
    (["nosection.x=1"], "nosection.x: unknown field"),
    (["driver.T=1.0"], "v_des_after_mps; did you mean 'driver.T_s'?"),
    (["T_s=1.0"], "jad, output; did you mean 'driver.T_s'?"),
    (["duration=60.0"], "jad, output; did you mean 'duration_s'?"),
    (["jad.enable=true"], "release_m, prediction; did you mean 'jad.enabled'?"),
    (["ctm.vfr_mps=27.0"], "rho_cr_sag_veh_km; did you mean 'ctm.v_fr_mps'?"),
    (["seed=1.5"], "seed: expected an integer"),
    (["seed=true"], "seed: expected an integer"),
    (["seed=-1"], "seed = -1: must be in [0, 2147483647]"),
    (["name='a b'"], "name = 'a b'"),
    (["duration_s=0"], "duration_s = 0.0: must be in (0, 86400]"),
    (
        ["duration_s=100.05", *FULL],
        "duration_s = 100.05: must be a positive integer multiple of driver.step_s",
    ),
    (
        ["duration_s=100.05"],
        "duration_s = 100.05: must be a positive integer multiple of sumo.step_s = 0.1",
    ),
    (
        ["duration_s=100.005"],
        "duration_s = 100.005: must be a positive integer multiple of driver.step_s = 0.01",
    ),
    (["driver.step_s=-0.1"], "driver.step_s = -0.1: must be in (0, 1]"),
    (["ctm.step_s=0"], "ctm.step_s = 0.0: must be > 0"),  # checked by detectors.period_s first
    (["ctm.step_s=-3"], "ctm.step_s = -3.0: must be > 0"),
    (["driver.step_s='fast'"], "driver.step_s: expected a number"),
    (["driver.step_s=0.07"], "must be a positive integer multiple of driver.step_s = 0.07"),
    (
        ["driver.model='krauss'"],
        "driver.model: 'krauss' is not allowed; choose one of 'idm+', 'idm'",
    ),
    (
        ["sumo.step_s=0.05", "driver.step_s=0.1"],
        "sumo.step_s = 0.05: must be 0 (= driver.step_s) or a whole multiple of driver.step_s "
        "= 0.1 and of 0.001 s (SUMO's time resolution) in (0, 1]",
    ),
    (  # a truth step that does not divide the default SUMO step of 0.1 s needs its own
        ["driver.step_s=0.03"],
        "sumo.step_s = 0.1: must be 0 (= driver.step_s) or a whole multiple of driver.step_s "
        "= 0.03",
    ),
    (["sumo.step_s=2.0"], "sumo.step_s = 2.0: must be 0 (= driver.step_s) or a whole multiple"),
    (["sumo.step_s=-0.1"], "sumo.step_s = -0.1: must be 0 (= driver.step_s) or a whole multiple"),
    (
        [
            "driver.step_s=0.01",
            "sumo.step_s=0.2",
            "jad.control_step_s=0.2",
            "output.trajectory_period_s=0.1",
        ],
        "output.trajectory_period_s = 0.1: must be a positive integer multiple of sumo.step_s = 0.2",
    ),
    (
        ["driver.step_s=0.01", "sumo.step_s=0.2", "jad.control_step_s=0.1"],
        "jad.control_step_s = 0.1: must be a positive integer multiple of sumo.step_s = 0.2",
    ),
    (
        ["driver.step_s=0.01", "sumo.step_s=0.7", "duration_s=7200.0"],
        "duration_s = 7200.0: must be a positive integer multiple of sumo.step_s = 0.7",
    ),
    (["driver.v_des_mps=45"], "driver.v_des_mps = 45.0: must be in (0, 40]"),
    (["driver.T_s=0"], "driver.T_s = 0.0: must be in (0, 10]"),
    (["driver.s0_m=-1"], "driver.s0_m = -1.0: must be in (0, 20]"),
    (["driver.lambda_per_s=-1e-4"], "driver.lambda_per_s = -0.0001: must be in [0, 1]"),
    (["road.sag_begin_m=-5"], "road.sag_begin_m = -5.0: must lie inside the road"),
    (["road.sag_end_m=12000"], "road.sag_end_m = 12000.0: must lie in (road.sag_begin_m"),
    (["road.sag_end_m=8500"], "road.sag_end_m = 8500.0"),
    (["road.grade_up=3.0"], "road.grade_up = 3.0: must be a fraction in [-0.1, 0.1]"),
    (
        ["demand.flow_veh_h=[1000.0]"],
        "demand.flow_veh_h = [1000.0]: must have as many values as demand.time_s (6)",
    ),
    (
        ["demand.time_s=[0, 600, 500, 3000, 3600, 7200]"],
        "demand.time_s[2] = 500.0: times must be strictly increasing",
    ),
    (["demand.time_s=[10, 600, 1200, 3000, 3600, 7200]"], "demand.time_s = [10.0,"),
    (
        ["demand.flow_veh_h=[1200, -1, 2000, 2000, 1100, 1100]"],
        "demand.flow_veh_h[1] = -1.0: must be in [0, 3600]",
    ),
    (["demand.flow_veh_h='lots'"], "demand.flow_veh_h: expected a list of numbers"),
    (["demand.arrivals='random'"], "demand.arrivals: 'random' is not allowed"),
    (["detectors.period_s=0"], "detectors.period_s = 0.0"),
    (["detectors.period_s=-60"], "detectors.period_s = -60.0"),
    (
        ["detectors.period_s=61"],
        "detectors.period_s = 61.0: must be a positive integer multiple of ctm.step_s = 3",
    ),
    (
        ["detectors.spacing_m=250"],
        "detectors.spacing_m = 250.0: must be a positive integer multiple of ctm.cell_m = 100",
    ),
    (["detectors.spacing_m=3000"], "detectors.spacing_m = 3000.0: must divide road.length_m"),
    (["detectors.flow_noise_sd_veh_h=-1"], "detectors.flow_noise_sd_veh_h = -1.0"),
    (["detectors.end_offset_m=2"], "detectors.end_offset_m = 2.0"),
    (["ctm.cell_m=300"], "ctm.cell_m = 300.0: cells must tile road.length_m"),
    (
        ["ctm.step_s=0.05", *FULL],
        "ctm.step_s = 0.05: must be a positive integer multiple of driver.step_s",
    ),
    (["ctm.sag_cells_from_m=8650"], "ctm.sag_cells_from_m = 8650.0: must be a cell boundary"),
    (
        ["ctm.v_fr_mps=40"],
        "ctm.v_fr_mps = 40.0: must be in [estimation.v_fr_min_mps, estimation.v_fr_max_mps]",
    ),
    (
        ["ctm.step_s=6"],
        "estimation.v_fr_max_mps = 33.3: must be <= ctm.cell_m/ctm.step_s = 16.67 m/s (CFL condition)",
    ),
    (["ctm.rho_cr_sag_veh_km=5"], "ctm.rho_cr_sag_veh_km = 5.0"),
    (
        ["estimation.method='ukf'"],
        "estimation.method = 'ukf': must be one of 'ekf', 'enkf', 'open-loop', an entry point "
        "of the group 'jadsumo.estimators' or 'package.module:Class'",
    ),
    (["estimation.flow_sd_veh_h=0"], "estimation.flow_sd_veh_h = 0.0: must be in (0, 3600]"),
    (["jad.p_ep_m=8800"], "jad.p_ep_m = 8800.0: must be in (jad.p_jen_m = 8900"),
    (["jad.p_ep_m=10500"], "jad.p_ep_m = 10500.0"),
    (["jad.a_si_min_mps2=1"], "jad.a_si_min_mps2 = 1.0: must be in [-10, 0)"),
    (["jad.enabled=1"], "jad.enabled: expected true or false"),
    (["jad.enabled=true"], "jad.enabled = True: needs jad.abv = true"),
    (["jad.horizon_s=0"], "jad.horizon_s = 0.0: must be in (0, 86400]"),
    (
        ["jad.trigger_confirm='loops'"],
        "jad.trigger_confirm: 'loops' is not allowed; choose one of 'none', 'loop'",
    ),
    (
        ["jad.trigger_confirm='loop'"],  # the default's fixed dispatch has no trigger
        "jad.trigger_confirm = 'loop': needs jad.dispatch = 'trigger'",
    ),
    (
        ["jad.abv=true", "jad.abv_depart_s=8000"],
        "jad.abv_depart_s = 8000.0: must be in [0, duration_s = 7200)",
    ),
    (
        ["output.trajectory_period_s=0.15", *FULL],
        "output.trajectory_period_s = 0.15: must be a positive integer multiple of driver.step_s",
    ),
    (
        ["output.att_window_s=[600.0, 300.0]"],
        "output.att_window_s = [600.0, 300.0]: must be [] (automatic) or [t0, t1] with 0 <= t0",
    ),
    (["output.att_window_s=[0.0, 9000.0]"], "t1 <= duration_s = 7200"),
    (["output.att_window_s=[100.0]"], "output.att_window_s = [100.0]: must be []"),
    (
        ["output.fcd_period_s=-1", *FULL],
        "output.fcd_period_s = -1.0: must be 0 (no FCD) or a whole multiple of driver.step_s "
        "= 0.1 in (0, duration_s = 7200]",
    ),
    (["output.fcd_period_s=0.25"], "output.fcd_period_s = 0.25: must be 0 (no FCD) or a whole"),
    (["output.fcd_period_s=9000"], "output.fcd_period_s = 9000.0: must be 0 (no FCD) or a whole"),
    (
        ["driver.step_s=0.01", "sumo.step_s=0.1", "output.fcd_period_s=0.05"],
        "output.fcd_period_s = 0.05: must be 0 (no FCD) or a whole multiple of sumo.step_s = 0.1",
    ),
]

# [driver] changes mid-run (rain): parallel lists change_at_s / T_after_s / v_des_after_mps
RAIN = ["driver.change_at_s=[1800.0]", "driver.T_after_s=[1.3]", "driver.v_des_after_mps=[25.7]"]
DRIVER_CHANGE_BAD: list[tuple[list[str], str]] = [
    (["driver.change_at_s=[1800.0]"], "driver.T_after_s = []: must have as many values as driver.change_at_s (1), has 0"),
    ([*RAIN, "driver.v_des_after_mps=[25.7, 27.0]"], "driver.v_des_after_mps = [25.7, 27.0]: must have as many values as driver.change_at_s (1), has 2"),
    ([*RAIN, "driver.change_at_s=1800.0"], "driver.change_at_s: expected a list of numbers, got 1800.0"),
    ([*RAIN, "driver.T_after_s=['wet']"], "driver.T_after_s[0]: expected a number, got 'wet'"),
    ([*RAIN, "driver.change_at_s=[0.0]"], "driver.change_at_s[0] = 0.0: must lie inside the run (0, duration_s = 7200)"),
    ([*RAIN, "driver.change_at_s=[7200.0]"], "driver.change_at_s[0] = 7200.0: must lie inside the run (0, duration_s = 7200)"),
    ([*RAIN, "driver.change_at_s=[1800.05]", *FULL], "driver.change_at_s[0] = 1800.05: must be a positive integer multiple of driver.step_s = 0.1"),
    (["driver.change_at_s=[3600.0, 1800.0]", "driver.T_after_s=[1.3, 1.2]", "driver.v_des_after_mps=[25.7, 27.0]"], "driver.change_at_s[1] = 1800.0: change times must be strictly increasing"),
    ([*RAIN, "driver.T_after_s=[0.0]"], "driver.T_after_s[0] = 0.0: must be in (0, 10]"),
    ([*RAIN, "driver.T_after_s=[12.0]"], "driver.T_after_s[0] = 12.0: must be in (0, 10]"),
    ([*RAIN, "driver.v_des_after_mps=[45.0]"], "driver.v_des_after_mps[0] = 45.0: must be in [jad.v_si_min_mps = 5, 40]"),
    ([*RAIN, "driver.v_des_after_mps=[4.0]"], "driver.v_des_after_mps[0] = 4.0: must be in [jad.v_si_min_mps = 5, 40]"),
]  # fmt: skip
BAD += DRIVER_CHANGE_BAD


@pytest.mark.parametrize(("overrides", "message"), BAD, ids=[o[0] for o, _ in BAD])
def test_bad_input_names_the_field(overrides: list[str], message: str) -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("default", overrides)
    assert message in str(err.value)


def test_driver_changes_load_and_round_trip(tmp_path: Path) -> None:
    s = load_scenario("default", RAIN)
    assert s.driver.change_at_s == (1800.0,) and s.driver.T_after_s == (1.3,)
    assert s.driver.v_des_after_mps == (25.7,)
    assert Scenario().driver.change_at_s == ()  # the default: no change
    write_toml(s.to_dict(), tmp_path / "scenario.toml")
    assert load_scenario(tmp_path / "scenario.toml") == s


def test_bad_files(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ScenarioError, match="malformed TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match="unknown preset 'nope'; allowed: "):
        load_scenario("nope")
    loop = tmp_path / "loop.toml"
    loop.write_text('base = "nope"\n')
    with pytest.raises(ScenarioError, match="unknown preset 'nope'"):
        load_scenario(loop)
    sect = tmp_path / "sect.toml"
    sect.write_text("driver = 3\n")
    with pytest.raises(ScenarioError, match=r"\[driver\]: expected a table"):
        load_scenario(sect)


def test_plot_on_an_unfinished_run_dir_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "scenario.toml").write_text('name = "x"\n')
    assert main(["plot", str(tmp_path)]) == 2
    assert "missing trajectories.parquet" in capsys.readouterr().err
