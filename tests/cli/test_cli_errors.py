"""Bad input on every command: one clear line naming the field and what is allowed, exit 2, and
nothing written (the working directory is byte-for-byte what it was)."""

from __future__ import annotations

import os
import shutil
import socket
from pathlib import Path

import pytest

from jadsumo.cli.commands import main
from jadsumo.rundir import write_marker
from tests.scenario.test_scenario import DRIVER_CHANGE_BAD


def _fixture_files(root: Path) -> None:
    """Files the bad commands point at: run directories that are fake, empty or broken."""
    fake = root / "fake"  # looks finished (never opened: every row fails before that)
    (fake / "net").mkdir(parents=True)
    (fake / "scenario.toml").write_text('name = "fake"\nduration_s = 600.0\n', encoding="utf-8")
    for name in ("trajectories.parquet", "detectors.parquet", "net/sag.net.xml"):
        (fake / name).write_bytes(b"")
    full = root / "fake-full-step"  # the same, SUMO stepping at the truth step of 0.1 s
    shutil.copytree(fake, full)
    (full / "scenario.toml").write_text(
        'name = "fake"\nduration_s = 600.0\n[driver]\nstep_s = 0.1\n[sumo]\nstep_s = 0.0\n',
        encoding="utf-8",
    )
    broken = root / "broken"
    (broken / "net").mkdir(parents=True)
    (broken / "scenario.toml").write_text("name = \n", encoding="utf-8")
    for name in ("trajectories.parquet", "detectors.parquet", "net/sag.net.xml"):
        (broken / name).write_bytes(b"")
    (root / "empty").mkdir()
    (root / "locked").mkdir()  # a sweep folder another live sweep (this process) is writing
    (root / "locked" / ".sweep.lock").write_text(f"{socket.gethostname()} {os.getpid()}\n")
    write_marker(root / "locked", "sweep")
    (root / "a_file").write_text("not a directory\n", encoding="utf-8")
    (root / "bad.toml").write_text("[driver\nT_s = 1.0\n", encoding="utf-8")
    (root / "badbase.toml").write_text('base = "nope"\n', encoding="utf-8")
    (root / "badsection.toml").write_text("driver = 3\n", encoding="utf-8")
    grids = {
        "grid_ok.toml": "[grid]\nseed = [1, 2]\n",
        "grid_unknown_field.toml": '[grid]\n"driver.T" = [1.0]\n',
        "grid_typo.toml": '[grid]\n"jad.enable" = [true]\n',
        "grid_malformed.toml": "[grid\nseed = [1]\n",
        "grid_empty_list.toml": "[grid]\nseed = []\n",
        "grid_bad_value.toml": '[grid]\n"driver.v_des_mps" = [30.0, 500.0]\n',
        "grid_bad_base.toml": 'base = "nope"\n[grid]\nseed = [1]\n',
        "grid_both.toml": "[grid]\nseed = [1]\n[[cases]]\nseed = 2\n",
        "grid_seeds_bad.toml": 'seeds = "1-"\n[grid]\n"driver.T_s" = [1.2]\n',
        "grid_seeds_bool.toml": 'seeds = [1, true]\n[grid]\n"driver.T_s" = [1.2]\n',
        "grid_seeds_seed.toml": "seeds = [1, 2]\n[grid]\nseed = [1]\n",
        "grid_seeds_many.toml": 'seeds = "1-300"\n[grid]\n"driver.T_s" = [1.2, 1.3]\n',
    }
    for name, body in grids.items():
        (root / name).write_text(body, encoding="utf-8")


BAD = [
    # run: files, presets, fields, ranges, cross-field rules
    (["run", "bad.toml"], "bad.toml: malformed TOML"),
    (["run", "missing.toml"], "scenario: file 'missing.toml' does not exist"),
    (["run", "nope"], "preset: unknown preset 'nope'; allowed: ci-breakdown, default"),
    (["run", "badbase.toml"], "preset: unknown preset 'nope'"),
    (["run", "badsection.toml"], "[driver]: expected a table"),
    (["run", "--set", "noequals"], "--set 'noequals': expected section.key=value"),
    (["run", "--set", "nosuch.x=1"], "nosuch.x: unknown field; sections are road, demand"),
    (["run", "--set", "driver.T=1"], "driver.T: unknown field; allowed in [driver]: "),
    (
        ["run", "--set", "driver.Ts=1"],
        "lambda_per_s, step_s, model, change_at_s, T_after_s, v_des_after_mps; did you mean 'driver.T_s'?",
    ),
    (
        ["run", "--set", "drivr.T_s=1"],
        "drivr.T_s: unknown field; sections are road, demand, driver, sumo, detectors, ctm, estimation, jad, output; did you mean 'driver.T_s'?",
    ),
    (
        ["show", "default", "--set", "sed=2"],
        "sed: unknown field; top-level fields are name, seed, duration_s, sections are road, demand, driver, sumo, detectors, ctm, estimation, jad, output; did you mean 'seed'?",
    ),
    (["show", "nope"], "preset: unknown preset 'nope'; allowed: ci-breakdown, default"),
    (["show", "bad.toml"], "bad.toml: malformed TOML"),
    (["run", "--set", "driver.T_s=-1"], "driver.T_s = -1.0: must be in (0, 10]"),
    (["run", "--set", "driver.step_s=0"], "driver.step_s = 0.0: must be in (0, 1]"),
    (["run", "--set", "seed=-1"], "seed = -1: must be in [0, 2147483647]"),
    (
        ["run", "--set", "output.fcd_period_s=0.05"],
        "output.fcd_period_s = 0.05: must be 0 (no FCD) or a whole multiple of sumo.step_s = 0.1 in (0, duration_s = 7200]",
    ),
    (["run", "--set", "road.length_m=-1"], "road.length_m = -1.0: must be in (0, 100000]"),
    (
        ["run", "--set", "demand.flow_veh_h='many'"],
        "demand.flow_veh_h: expected a list of numbers, got 'many'",
    ),
    (
        ["run", "--set", "road.sag_begin_m=9500"],
        "road.sag_end_m = 8900.0: must lie in (road.sag_begin_m = 9500",
    ),
    (
        ["run", "--set", "jad.p_jst_m=9000"],
        "jad.p_jst_m = 9000.0: must be in [0, jad.p_jen_m = 8900)",
    ),
    (
        ["run", "--set", "detectors.spacing_m=333"],
        "detectors.spacing_m = 333.0: must divide road.length_m = 10000",
    ),
    (
        ["run", "--set", "detectors.period_s=60.05"],
        "detectors.period_s = 60.05: must be a positive integer multiple of sumo.step_s = 0.1",
    ),
    (["run", "--set", "ctm.cell_m=20"], "(CFL condition)"),
    (["run", "--out", "a_file"], "--out 'a_file': exists and is not a directory"),
    # plot / estimate / replay: missing, empty and broken run directories, bad options
    (["plot", "nowhere"], "RUN_DIR 'nowhere': not a directory"),
    (
        ["plot", "empty"],
        "RUN_DIR 'empty': missing scenario.toml (not a finished jadsumo run directory)",
    ),
    (["plot", "broken"], "broken/scenario.toml: malformed TOML"),
    (["estimate", "nowhere"], "RUN_DIR 'nowhere': not a directory"),
    (["estimate", "empty"], "RUN_DIR 'empty': missing scenario.toml"),
    (
        ["estimate", "fake", "--method", "ukf"],
        "estimation.method = 'ukf': must be one of 'ekf', 'enkf', 'open-loop'",
    ),
    (
        ["estimate", "fake", "--set", "estimation.flow_sd_veh_h=-5"],
        "estimation.flow_sd_veh_h = -5.0: must be in (0, 3600]",
    ),
    (["replay", "nowhere"], "RUN_DIR 'nowhere': not a directory"),
    (["replay", "broken"], "RUN_DIR 'broken': broken/scenario.toml: malformed TOML"),
    (
        ["replay", "fake", "--until", "99999"],
        "--until 99999: must be a multiple of sumo.step_s = 0.1 in (0, duration_s = 600]",
    ),
    (  # on the truth step of 0.01 s, not on SUMO's: the replay steps SUMO
        ["replay", "fake", "--until", "100.05"],
        "--until 100.05: must be a multiple of sumo.step_s = 0.1",
    ),
    (
        ["replay", "fake-full-step", "--until", "100.05"],
        "--until 100.05: must be a multiple of driver.step_s = 0.1",
    ),
    (
        ["replay", "fake", "--from", "500", "--until", "100"],
        "--from 500: must be in [0, --until = 100)",
    ),
    (["replay", "fake", "--speed", "0"], "--speed 0: must be > 0"),
    (
        ["replay", "fake", "--screenshot", "no/dir/x.png"],
        "--screenshot 'no/dir/x.png': no such directory",
    ),
    (["replay", "fake"], "sumo-gui needs a display and DISPLAY is not set"),
    # sweep: grids and options
    (["sweep", "missing.toml"], "GRID 'missing.toml': no such file"),
    (["sweep", "grid_malformed.toml"], "GRID 'grid_malformed.toml': malformed TOML"),
    (
        ["sweep", "grid_unknown_field.toml"],
        "case 'T-1.0': driver.T: unknown field; allowed in [driver]",
    ),
    (
        ["sweep", "grid_typo.toml"],
        "case 'enable-true': jad.enable: unknown field; allowed in [jad]: enabled, controller, abv, dispatch, abv_depart_s, trigger_delay_s, trigger_confirm, p_jst_m, p_jen_m, p_ep_m, a_si_min_mps2, a_si_max_mps2, v_si_min_mps, control_step_s, horizon_s, shadow, end_time, waypoints, count_sd_veh, twin, mode, max_abvs, release_m, prediction; did you mean 'jad.enabled'?",
    ),
    (["sweep", "grid_empty_list.toml"], "grid.seed = []: must be a non-empty list of values"),
    (["sweep", "grid_bad_value.toml"], "case 'v_des_mps-500.0': driver.v_des_mps = 500.0"),
    (["sweep", "grid_bad_base.toml"], "unknown preset 'nope'"),
    (["sweep", "grid_both.toml"], "give exactly one of [grid] (cartesian) or [[cases]] (a list)"),
    (["sweep", "grid_seeds_bad.toml"], "grid_seeds_bad.toml: seeds = '1-': expected positive"),
    (["sweep", "grid_seeds_bool.toml"], "seeds = [1, True]: expected positive integers as a"),
    (["sweep", "grid_seeds_seed.toml"], "seeds: cannot be combined with seed in [grid] or [[cas"),
    (["sweep", "grid_seeds_many.toml"], "the grid holds 600 cases, more than --max-runs 500"),
    (["sweep", "grid_ok.toml", "--jobs", "0"], "--jobs 0: must be >= 1"),
    (["sweep", "grid_ok.toml", "--address", "auto"], "--address 'auto': only with --backend ray"),
    (
        ["sweep", "grid_ok.toml", "--backend", "spark"],
        "argument --backend: invalid choice: 'spark'",
    ),
    (["sweep", "grid_ok.toml", "--out", "a_file"], "--out 'a_file': exists and is not a directory"),
    (
        ["sweep", "grid_ok.toml", "--out", "locked"],
        "--out 'locked': another sweep is writing into it",
    ),
    # paper, net, bench, the command itself
    (["paper", "--jobs", "0"], "--jobs 0: must be >= 1"),
    (["paper", "--set", "seed=-1"], "--set seed=...: the paper's seeds are --seeds (e.g. --se"),
    (["paper", "--set", "driver.T_s=-1"], "case 'paper-nojad-s101': driver.T_s = -1.0: must be in"),
    (["paper", "--seeds", "0"], "--seeds '0': seed 0 is not in [1, 2147483647]"),
    (["paper", "--seeds", ""], "--seeds '': expected positive integers as a comma list, a range"),
    (["paper", "--seeds", "1-x"], "--seeds '1-x': expected positive integers as a comma list"),
    (["paper", "--seeds", "1.5"], "--seeds '1.5': expected positive integers as a comma list"),
    (["paper", "--seeds", "5-1"], "--seeds '5-1': range 5-1 goes down; write 1-5"),
    (["paper", "--seeds", "1-5,3"], "--seeds '1-5,3': seed 3 appears more than once"),
    (["paper", "--seeds", "1-10000000000"], "'1-10000000000': 10000000000 seeds, at most 500"),
    (
        ["paper", "--seeds", "1-80"],
        "--seeds: the paper set would be 561 runs (7 cases × 80 seeds",
    ),
    (["paper", "--sensitivity-seeds", "a"], "--sensitivity-seeds 'a': expected positive integers"),
    (["paper", "--sensitivity", "huge"], "argument --sensitivity: invalid choice: 'huge'"),
    (["net", "--set", "road.sag_end_m=20000"], "road.sag_end_m = 20000.0"),
    (["bench", "--repeat", "0"], "--repeat 0: must be >= 1"),
    (["bench", "--duration", "0"], "--duration 0.0: must be a finite number > 0"),
    (["bench", "--steps", "a,b"], "--steps 'a,b': expected comma-separated numbers"),
    ([], "the following arguments are required: command"),
    (["frobnicate"], "argument command: invalid choice: 'frobnicate'"),
    # the mid-run driver change (rain) fields, on the command line
    *(
        (["run", *(a for o in overrides for a in ("--set", o))], message)
        for overrides, message in DRIVER_CHANGE_BAD
    ),
]


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() if p.is_file() else b"<dir>"
            for p in sorted(root.rglob("*"))}  # fmt: skip


@pytest.mark.parametrize(("argv", "message"), BAD, ids=[" ".join(a) or "<none>" for a, _ in BAD])
def test_bad_input_is_one_line_exit_2_and_nothing_written(
    argv: list[str],
    message: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    _fixture_files(tmp_path)
    assert_refused(argv, message, tmp_path, capsys)


def assert_refused(
    argv: list[str], message: str, root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``jadsumo argv`` exits 2 with one stderr line holding ``message``, and every file
    under ``root`` is byte for byte what it was."""
    before = _snapshot(root)
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert _snapshot(root) == before  # nothing written, nothing touched


def test_the_table_is_big_and_distinct() -> None:
    assert len(BAD) >= 30
    assert len({tuple(a) for a, _ in BAD}) == len(BAD)
