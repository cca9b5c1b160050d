"""Sweeps: grid expansion, shared twins, local vs Ray, resume, failures, interruption."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from jadsumo.cli.commands import main
from jadsumo.experiments.executors import LocalExecutor
from jadsumo.experiments.grid import Plan, expand_grid, plan, truth_key
from jadsumo.experiments.paper import paper_cases, resolve, sensitivity_cases
from jadsumo.experiments.sweep import execute, summarise
from jadsumo.experiments.worker import Result, Run, run_one
from jadsumo.rundir import MARKER, write_marker
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.model_sections import CTM
from jadsumo.scenario.schema import Scenario

SHORT = ["duration_s=300.0", "demand.time_s=[0.0]", "demand.flow_veh_h=[1500.0]"]


def write_grid(path: Path, body: str, base: str = "default", common: list[str] = SHORT) -> Path:
    sets = ", ".join(json.dumps(s) for s in common)
    path.write_text(f'base = "{base}"\nset = [{sets}]\n{body}', encoding="utf-8")
    return path


# --------------------------------------------------------------------------- grid expansion


def test_cartesian_grid_expands_in_order_with_readable_names() -> None:
    cases = expand_grid(
        {"base": "default", "grid": {"seed": [1, 2], "driver": {"T_s": [1.0, 1.2, 1.4]}}},
        Path("."),
    )
    assert len(cases) == 6
    assert [c.name for c in cases[:3]] == ["seed-1_T_s-1.0", "seed-1_T_s-1.2", "seed-1_T_s-1.4"]
    assert [(c.scenario.seed, c.scenario.driver.T_s) for c in cases] == [
        (1, 1.0), (1, 1.2), (1, 1.4), (2, 1.0), (2, 1.2), (2, 1.4),
    ]  # fmt: skip
    assert cases[4].values == (("seed", 2), ("driver.T_s", 1.2))
    assert cases[4].scenario.name == "seed-2_T_s-1.2"


def test_dotted_keys_and_nested_tables_are_the_same_grid() -> None:
    a = expand_grid({"grid": {"ctm.v_fr_mps": [24.0, 30.0]}}, Path("."))
    b = expand_grid({"grid": {"ctm": {"v_fr_mps": [24.0, 30.0]}}}, Path("."))
    assert [c.scenario for c in a] == [c.scenario for c in b]
    assert [c.scenario.ctm.v_fr_mps for c in a] == [24.0, 30.0]


def test_explicit_cases_with_names_and_common_overrides(tmp_path: Path) -> None:
    scenario = tmp_path / "mine.toml"
    scenario.write_text('base = "default"\nseed = 5\n', encoding="utf-8")
    cases = expand_grid(
        {
            "base": "mine.toml",  # relative to the grid file
            "set": ["duration_s=600.0"],
            "cases": [{"name": "slow", "driver.v_des_mps": 25.0}, {"driver": {"T_s": 1.5}}],
        },
        tmp_path,
    )
    assert [c.name for c in cases] == ["slow", "T_s-1.5"]
    assert all(c.scenario.seed == 5 and c.scenario.duration_s == 600.0 for c in cases)
    assert cases[0].scenario.driver.v_des_mps == 25.0 and cases[1].scenario.driver.T_s == 1.5


def test_seeds_run_every_case_at_every_seed_each_with_its_own_twin(tmp_path: Path) -> None:
    for seeds in ("1-2,7", [1, 2, 7]):
        cases = expand_grid(
            {"base": "paper-proper-da", "seeds": seeds, "grid": {"ctm.v_fr_mps": [24.0, 30.0]}},
            Path("."),
        )
        assert [c.name for c in cases] == [
            "v_fr_mps-24.0-s1", "v_fr_mps-24.0-s2", "v_fr_mps-24.0-s7",
            "v_fr_mps-30.0-s1", "v_fr_mps-30.0-s2", "v_fr_mps-30.0-s7",
        ]  # fmt: skip
        assert [c.scenario.seed for c in cases] == [1, 2, 7, 1, 2, 7]
        assert {c.base_case for c in cases} == {"v_fr_mps-24.0", "v_fr_mps-30.0"}
    p = plan(cases)
    # one twin per seed (the truth differs by seed), shared by both v_fr values
    twins = {c.scenario.seed: p.twin_of[c.name] for c in cases}
    assert len(set(twins.values())) == 3 and len(p.runs) == 6 + 3
    for c in cases:
        assert p.twin_of[c.name] == twins[c.scenario.seed]
    runs = {r.name: r.scenario for r in p.runs}
    assert [runs[twins[s]].seed for s in (1, 2, 7)] == [1, 2, 7]
    summary = summarise(tmp_path, p)  # nothing ran: the columns are there all the same
    assert list(summary.columns[:3]) == ["case", "base_case", "seed"]
    assert list(summary["seed"]) == [1, 2, 7, 1, 2, 7]
    assert list(summary["base_case"])[:3] == ["v_fr_mps-24.0"] * 3
    # a sweep without seeds: names as before, the seed column from each case's scenario
    plain = expand_grid({"base": "default", "grid": {"seed": [4, 5]}}, Path("."))
    s = summarise(tmp_path, plan(plain))
    assert list(s["case"]) == list(s["base_case"]) == ["seed-4", "seed-5"]
    assert list(s["seed"]) == [4, 5]


def runs_of(p: Plan) -> dict[str, Scenario]:
    return {r.name: r.scenario for r in p.runs}


def test_paper_seeds_give_one_twin_per_seed_and_default_to_reporting_seeds() -> None:
    from jadsumo.experiments.report import paper_plan

    p = paper_plan("none", False, (), (3, 8))
    assert {c.name: p.twin_of.get(c.name) for c in p.cases if c.base_case == "paper-ue-da"} == {
        "paper-ue-da-s3": "paper-nojad-s3",
        "paper-ue-da-s8": "paper-nojad-s8",
    }
    assert len(p.runs) == len(p.cases) == 14 * 2 + 1  # each seed's paper-nojad is its twin
    assert runs_of(p)["paper-uniform"].demand.arrivals == "uniform"
    runs = {r.name: r.scenario for r in p.runs}
    assert runs["paper-oe-noda-s8"].seed == runs["paper-nojad-s8"].seed == 8
    default = paper_plan("small", True, ())
    seeds = {c.scenario.seed for c in default.cases}
    assert seeds == set(range(101, 111)) and not seeds & set(range(1, 7))  # no tuning seed
    sens = {c.scenario.seed for c in default.cases if not c.name.startswith("paper-")}
    assert sens == {101, 102, 103}
    assert len(default.runs) == 14 * 10 + (14 + 17 + 2 * 13) * 3 + 1  # + paper-uniform, once


def test_paper_variants_choose_which_option_cases_run() -> None:
    from jadsumo.experiments.paper import parse_variants
    from jadsumo.experiments.report import paper_plan

    assert parse_variants("all") == ("count", "clw") and parse_variants("none") == ()
    assert parse_variants("clw, count") == ("count", "clw")  # the table's order
    bases = {c.base_case for c in paper_plan("none", False, (), (3,), variants=("clw",)).cases}
    assert {b for b in bases if b and b.endswith("-clw")} == {
        "paper-proper-da-clw", "paper-ue-da-clw", "paper-oe-da-clw"
    }  # fmt: skip
    assert not any(b and b.endswith("-count") for b in bases)
    p = paper_plan("none", False, (), (3,), variants=())
    assert len(p.runs) == 8 + 1  # the baseline, six cases, the oracle and paper-uniform
    clw = runs_of(paper_plan("none", False, (), (3,)))["paper-oe-da-clw-s3"]
    assert (clw.jad.end_time, clw.jad.trigger_confirm, clw.jad.waypoints) == (
        "count", "loop", "loops"
    )  # fmt: skip
    assert clw.ctm == load_scenario("paper-oe-da").ctm  # OE's initial parameters


BAD_GRIDS = [
    ('[grid]\n"ctm.v_fr" = [1.0]\n', "ctm.v_fr: unknown field; allowed in [ctm]"),
    ('[grid]\n"nosuch.key" = [1.0]\n', "nosuch.key: unknown field; sections are"),
    ("[grid]\nseed = []\n", "grid.seed = []: must be a non-empty list of values"),
    ("[grid]\nseed = 3\n", "grid.seed = 3: must be a non-empty list of values"),
    (
        '[grid]\n"driver.T_s" = [1.0, -1.0]\n',
        "case 'T_s--1.0': driver.T_s = -1.0: must be in (0, 10]",
    ),
    (
        "[grid]\nseed = [1]\n[[cases]]\nseed = 2\n",
        "give exactly one of [grid] (cartesian) or [[cases]]",
    ),
    ("jobs = 3\n[grid]\nseed = [1]\n", "jobs: unknown key; allowed: base, set, grid, cases, name"),
    (
        '[[cases]]\nname = "a"\nseed = 1\n[[cases]]\nname = "a"\nseed = 2\n',
        "case name 'a' appears more than once",
    ),
    ('[[cases]]\nname = "../up"\nseed = 1\n', "cases[0].name = '../up': must be a non-empty name"),
    (
        '[[cases]]\nname = "twin-x"\n"jad.enabled" = 3\n',
        "jad.enabled: expected true or false, got 3",
    ),
    ("[grid\nseed = [1]\n", "malformed TOML"),
    ("", "give exactly one of [grid] (cartesian) or [[cases]]"),
]


@pytest.mark.parametrize(("body", "message"), BAD_GRIDS)
def test_bad_grid_is_one_clear_line_exit_2_nothing_written(
    body: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    grid = write_grid(tmp_path / "g.toml", body)
    out = tmp_path / "out"
    assert main(["sweep", str(grid), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert err.count("\n") == 1 and err.startswith("jadsumo sweep: error: ")
    assert not out.exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["sweep", "missing.toml"], "GRID 'missing.toml': no such file"),
        (["sweep", "G", "--jobs", "0"], "--jobs 0: must be >= 1"),
        (["sweep", "G", "--address", "auto"], "--address 'auto': only with --backend ray"),
        (["sweep", "G", "--backend", "spark"], "argument --backend: invalid choice: 'spark'"),
        (["paper", "--sensitivity", "huge"], "argument --sensitivity: invalid choice: 'huge'"),
        (["paper", "--set", "ctm.v_fr_mps=99.0"], "case 'paper-nojad-s101': ctm.v_fr_mps = 99.0"),
        (["paper", "--jobs", "-1"], "--jobs -1: must be >= 1"),
        (["paper", "--variants", "clw,nope"], "--variants 'clw,nope': allowed: a comma list of"),
        (["paper", "--variants", "clw,clw"], "count, clw (each once), all or none"),
        (["paper", "--variants", ""], "--variants '': allowed"),
    ],
)
def test_bad_sweep_and_paper_options(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    grid = write_grid(tmp_path / "g.toml", "[grid]\nseed = [1]\n")
    argv = [str(grid) if a == "G" else a for a in argv]
    out = tmp_path / "out"
    try:
        code = main([*argv, "--out", str(out)])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert err.count("\n") == 1
    assert not out.exists()


# --------------------------------------------------------------------------- twins


def test_truth_key_ignores_what_cannot_change_the_truth() -> None:
    base = load_scenario("paper-proper-da")
    same = [
        "ctm.v_fr_mps=24.0",
        "estimation.method='open-loop'",
        "detectors.flow_noise_sd_veh_h=300.0",
        "detectors.fault='dropout'; detectors.fault_loops_m=[8500.0]; detectors.fault_until_s=3000.0",
        "jad.v_si_min_mps=8.0",
        "jad.enabled=false",
        "name='other'",
    ]
    for o in same:
        assert truth_key(load_scenario("paper-proper-da", o.split("; "))) == truth_key(base), o
    # the paper's AbV is chosen by the trigger among the vehicles of the stream: a departure
    # time is not part of its truth, the extra vehicle of a fixed dispatch is
    assert truth_key(load_scenario("paper-proper-da", ["jad.abv_depart_s=2000.0"])) == truth_key(
        base
    )
    for o in ["seed=2", "driver.T_s=1.3", "jad.dispatch='fixed'", "duration_s=7000.0"]:
        assert truth_key(load_scenario("paper-proper-da", [o])) != truth_key(base), o


def test_paper_plan_scores_every_jad_case_against_the_one_baseline() -> None:
    p = plan(resolve(paper_cases() + sensitivity_cases("small")))
    assert len(p.cases) == 14 + 14  # the 3×1×3 grid minus the proper and UE points, ×2
    assert len(p.runs) == len(p.cases)  # no extra twin: paper-nojad is the twin
    assert set(p.twin_of.values()) == {"paper-nojad"}
    assert len(p.twin_of) == 12 + 14  # all but the oracle, which reads its own twin
    runs = {r.name: r.scenario for r in p.runs}
    assert all(not runs[c].jad.twin for c in p.twin_of)  # no other JAD run runs its own twin
    assert runs["paper-oracle"].jad.twin and "paper-oracle" not in p.twin_of
    assert runs["sens-v24-nor23-sag21-da"].ctm.rho_cr_sag_veh_km == 21.0


@pytest.mark.sumo
def test_truth_neutral_settings_give_identical_trajectories(tmp_path: Path) -> None:
    """What truth_key ignores really does not change SUMO's traffic (why twins can be shared)."""
    a = load_scenario("default", SHORT)
    b = load_scenario(
        "default",
        [*SHORT, "ctm.v_fr_mps=24.0", "estimation.method='open-loop'",
         "detectors.flow_noise_sd_veh_h=400.0", "detectors.occupancy_noise_sd_pct=3.0"],
    )  # fmt: skip
    assert truth_key(a) == truth_key(b)
    for name, s in (("a", a), ("b", b)):
        assert run_one(Run(name, s), str(tmp_path))["status"] == "done"
    ta = pd.read_parquet(tmp_path / "a" / "trajectories.parquet")
    tb = pd.read_parquet(tmp_path / "b" / "trajectories.parquet")
    assert len(ta) > 1000
    pd.testing.assert_frame_equal(ta, tb)
    da = pd.read_parquet(tmp_path / "a" / "detectors.parquet")
    db = pd.read_parquet(tmp_path / "b" / "detectors.parquet")
    assert not da["flow_veh_h"].equals(db["flow_veh_h"])  # the noise did differ


@pytest.mark.sumo
def test_jad_grid_shares_one_twin_run_once(tmp_path: Path) -> None:
    jad = ["jad.abv=true", "jad.enabled=true", "jad.abv_depart_s=900.0"]
    grid = write_grid(
        tmp_path / "g.toml",
        '[grid]\n"estimation.method" = ["ekf", "open-loop"]\n',
        base="ci-breakdown",
        common=jad,
    )
    out = tmp_path / "out"
    assert main(["sweep", str(grid), "--out", str(out), "--no-progress"]) == 0
    twins = sorted(p.name for p in out.glob("twin-*"))
    assert len(twins) == 1
    assert not (out / "method-ekf" / "twin").exists()  # scored against the shared twin
    s = pd.read_csv(out / "summary.csv")
    assert list(s["case"]) == ["method-ekf", "method-open-loop"]
    assert (s["twin"] == twins[0]).all()
    assert s["outcome"].isin(["proper", "under", "over"]).all()
    assert s["delta_att_s"].notna().all() and (s["delta_att_vehicles"] > 100).all()
    twin_m = json.loads((out / twins[0] / "metrics.json").read_text())
    assert twin_m["collisions"] == 0


# --------------------------------------------------------------------------- execution


def fail_or_die(run: Run, out_dir: str) -> Result:
    """A test worker: 'boom' raises inside the run, 'killed' dies like an OOM-killed process."""
    if run.name == "boom":
        raise RuntimeError("SUMO went away")
    if run.name == "killed":
        (Path(out_dir) / f".{run.name}.tmp-{os.getpid()}").mkdir()  # half-written, as in a run
        os.kill(os.getpid(), signal.SIGKILL)
    return run_one(run, out_dir)


@pytest.mark.sumo
def test_failures_and_killed_workers_are_isolated_and_resumed(tmp_path: Path) -> None:
    s = load_scenario("default", SHORT)
    runs = [Run(n, s.replace({"name": n})) for n in ("a", "boom", "killed", "z")]
    ex = LocalExecutor(jobs=2, worker=fail_or_die)
    first = {r["case"]: r for r in ex.map(runs, tmp_path, progress=False)}
    assert first["a"]["status"] == first["z"]["status"] == "done"
    assert first["boom"] == {
        "case": "boom", "status": "failed", "error": "RuntimeError: SUMO went away",
    }  # fmt: skip
    assert first["killed"]["error"] == "worker process died: killed by SIGKILL"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "z"]  # nothing half-written
    stamp = (tmp_path / "a" / "metrics.json").stat().st_mtime_ns
    again = {r["case"]: r for r in LocalExecutor(2).map(runs, tmp_path, progress=False)}
    assert again["a"]["status"] == again["z"]["status"] == "skipped (complete)"
    assert again["boom"]["status"] == again["killed"]["status"] == "done"  # retried
    assert (tmp_path / "a" / "metrics.json").stat().st_mtime_ns == stamp


@pytest.mark.sumo
def test_resume_refuses_a_folder_made_from_other_scenarios(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    grid = write_grid(tmp_path / "g.toml", "[grid]\nseed = [1]\n")
    out = tmp_path / "out"
    assert main(["sweep", str(grid), "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    write_grid(tmp_path / "g.toml", "[grid]\nseed = [1]\n", common=[*SHORT, "driver.T_s=1.3"])
    assert main(["sweep", str(grid), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "run 'seed-1' exists with a different scenario (driver.T_s: 1.2 there, 1.3 here)" in err


@pytest.mark.sumo
def test_ctrl_c_keeps_complete_runs_and_the_sweep_resumes(tmp_path: Path) -> None:
    longer = ["duration_s=900.0", "demand.time_s=[0.0]", "demand.flow_veh_h=[1500.0]"]
    grid = write_grid(tmp_path / "g.toml", "[grid]\nseed = [1, 2, 3, 4]\n", common=longer)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "jadsumo.cli", "sweep", str(grid), "--out", str(out),
           "--jobs", "1", "--no-progress"]  # fmt: skip
    # SIGINT at its default in the child: a shell that started these tests in the background
    # without job control set it to "ignore", and a child inherits that
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    deadline = time.monotonic() + 120
    while not (out / "seed-1" / "metrics.json").is_file():
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.1)
    time.sleep(0.5)  # into the second run
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    done = sorted(p.name for p in out.iterdir() if (p / "metrics.json").is_file())
    assert "seed-1" in done and len(done) < 4
    assert f"interrupted: {len(done)} of 4 runs are complete" in err
    left = [p for p in out.glob(".*") if p.name != MARKER]
    assert not left, left  # no half-written run left
    stamp = (out / "seed-1" / "metrics.json").stat().st_mtime_ns
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert "seed-1: skipped (complete)" in rerun.stdout
    assert (out / "seed-1" / "metrics.json").stat().st_mtime_ns == stamp
    assert len(pd.read_csv(out / "summary.csv")) == 4


@pytest.mark.sumo
def test_local_and_ray_give_identical_summaries_and_rerun_runs_nothing(tmp_path: Path) -> None:
    # ray_available imports Ray with its `uv run` hook off, as the executor does; a plain
    # importorskip would import it with the hook on, and its workers then die (no ray extra)
    from jadsumo.experiments.executors import RayExecutor, ray_available

    if os.environ.get("JADSUMO_REQUIRE_RAY") != "1" and not ray_available():
        pytest.skip("Ray is not installed (pip install 'jadsumo[ray]')")

    cases = expand_grid(
        {"set": SHORT, "grid": {"seed": [1, 2], "driver.T_s": [1.0, 1.3]}}, tmp_path
    )
    p = plan(cases[:3])
    summaries = {}
    for backend, ex in (("local", LocalExecutor(2)), ("ray", RayExecutor(2))):
        out = tmp_path / backend
        results = execute(p, out, ex, progress=False)
        assert [r["status"] for r in results] == ["done"] * 3, results
        summaries[backend] = summarise(out, p, results).drop(columns=["wall_s"])
        stamps = {c.name: (out / c.name / "metrics.json").stat().st_mtime_ns for c in p.cases}
        again = execute(p, out, ex, progress=False)
        assert {r["status"] for r in again} == {"skipped (complete)"}
        assert stamps == {c.name: (out / c.name / "metrics.json").stat().st_mtime_ns
                          for c in p.cases}  # fmt: skip
    pd.testing.assert_frame_equal(summaries["local"], summaries["ray"])
    for c in p.cases:
        a = (tmp_path / "local" / c.name / "trajectories.parquet").read_bytes()
        assert a == (tmp_path / "ray" / c.name / "trajectories.parquet").read_bytes()


@pytest.mark.sumo
def test_bench_times_the_prediction_and_the_same_sweep_on_one_and_two_workers(
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = ["bench", "--json", "--duration", "60", "--repeat", "1", "--steps", "0.1"]
    assert main([*argv, "--sweep", "2", "--sweep-duration", "120"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["prediction"]["prediction_ms"] > 0
    assert 0 < report["prediction"]["t_ep_s"] < report["prediction"]["horizon_s"]
    sweep = report["sweep"]
    assert sweep["runs"] == 2 and set(sweep["wall_s"]) == {"1", "2"}
    assert sweep["duration_s"] == 120.0
    assert sweep["speedup"] == pytest.approx(sweep["wall_s"]["1"] / sweep["wall_s"]["2"], rel=1e-2)
    assert sweep["efficiency"] == pytest.approx(sweep["speedup"] / 2, rel=1e-2)


def test_robustness_cases_are_scored_against_their_own_truths() -> None:
    """Noise and faults share paper-nojad; each rain intensity is scored against its rain twin."""
    from jadsumo.experiments import robustness as rob

    p = plan(resolve(paper_cases() + rob.robustness_cases()))
    assert len(p.runs) == len(p.cases)  # the rain twins are cases already: nothing extra
    for c in rob.robustness_cases():
        if c.name in p.twin_of:
            assert p.twin_of[c.name] == rob.twin_of(c.name), c.name
    assert p.twin_of["rob-rain-heavy"] == "rob-rain-heavy-nojad"
    assert p.twin_of["rob-dropout-sag"] == "paper-nojad"


PAPER_SHORT = ["duration_s=2700.0", "driver.step_s=0.1",
               "demand.time_s=[0.0, 300.0, 540.0, 1380.0, 1500.0, 2700.0]",
               "demand.flow_veh_h=[1200.0, 1200.0, 2200.0, 2200.0, 1000.0, 1000.0]"]  # fmt: skip


def check_paper_dir(out: Path, seeds: tuple[int, ...], variants: tuple[str, ...] = ()) -> None:
    """What `jadsumo paper --seeds` wrote into ``out``: every case at every seed scored against
    that seed's twin, the per-seed table and the means in RESULTS.md from the runs' own
    metrics, and the figures."""
    from jadsumo.analysis.outcome import jad_metrics
    from jadsumo.analysis.plan_sources import SOURCES
    from jadsumo.analysis.replication import format_interval, mean_interval
    from jadsumo.experiments.plan_sources_section import DA_CASES

    summary = pd.read_csv(out / "summary.csv")
    cases = [c.name for c in paper_cases(variants)[1:]]
    assert sorted(summary["case"]) == sorted(f"{c}-s{s}" for c in cases for s in seeds)
    assert sorted(set(summary["base_case"])) == sorted(cases)
    shared = summary["base_case"] != "paper-oracle"  # the oracle's twin is in its run
    own = summary[~shared]
    assert (summary[shared]["twin"] == "paper-nojad-s" + summary[shared]["seed"].astype(str)).all()
    assert (own["twin"] == own["case"] + "/twin").all()
    assert summary["outcome"].isin(["proper", "under", "over"]).all()
    assert (own["plan_error_s"].abs() < 1e-9).all()  # the true shadow
    text = (out / "RESULTS.md").read_text()
    assert "| claim of the paper | rule | holds here | numbers |" in text
    assert "With DA, UE and OE both end proper | holds on ≥ 90% of seeds |" in text
    for row in summary.itertuples():
        run = out / row.case
        assert load_scenario(run / "scenario.toml").seed == row.seed
        twin = load_scenario(out / row.twin / "scenario.toml")
        assert twin.seed == row.seed and not twin.jad.enabled
        m = json.loads((run / "metrics.json").read_text())
        line = next(ln for ln in text.splitlines() if ln.startswith(f"| {row.case} "))
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[1] == str(row.seed) and row.outcome in cells, line
        j = jad_metrics(load_scenario(run / "scenario.toml"), run, out / row.twin)
        assert j["outcome"] == row.outcome  # scored against this seed's own twin
        assert f"{j['delta_att_s']:.2f}" in cells and f"{j['plan_error_s']:.2f}" in cells, line
        assert m["collisions"] == 0
        if row.base_case != "paper-oracle":  # the twin's queue discharge, beside the case's
            fd = json.loads((out / row.twin / "metrics.json").read_text())["fd_true"]
            assert row.twin_sag_discharge_veh_h == pytest.approx(fd["sag_discharge_veh_h"])
            assert 1000.0 < row.twin_sag_discharge_veh_h < 2500.0  # the ci truth breaks down
    for case in cases:
        att = summary[summary["base_case"] == case].sort_values("seed")["delta_att_s"]
        line = next(ln for ln in text.splitlines() if ln.startswith(f"| {case} | ")
                    and "(n = " in ln)  # fmt: skip
        assert format_interval(mean_interval(list(att)), " s") in line, line
    for fig in ["fig6_benefits.png", *(f"fig5_{c}.png" for c in cases)]:
        assert (out / fig).stat().st_size > 10_000, fig
    # where each DA run's plan error comes from: the replay of its recorded inputs is its own
    sources = pd.read_csv(out / "plan_sources.csv")
    da = summary[summary["base_case"].isin(DA_CASES)]
    assert len(sources) == len(da) * len(SOURCES) and len(da) == 3 * len(seeds)
    recorded = sources[sources["source"] == "recorded"].set_index(["case", "seed"])
    for row in da.itertuples():
        got = recorded.loc[(row.base_case, row.seed), "plan_error_s"]
        assert got == pytest.approx(row.plan_error_s, abs=1e-6), row.case
    assert "## Where the plan error comes from" in text
    assert [p.name for p in out.glob(".*")] == [MARKER]  # no temporary left


@pytest.mark.sumo
def test_paper_command_end_to_end_on_a_short_truth(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`jadsumo paper --seeds 1-2` on the ci-breakdown truth (every case shortened the same
    way; without the option variants, whose cases are the same code path as the DA cases and
    have their own tests): each seed with its own twin, the summary, the figures and
    RESULTS.md are written; a re-run runs nothing."""
    out = tmp_path / "paper"
    argv = ["paper", "--out", str(out), "--seeds", "1-2", "--sensitivity", "none",
            "--no-robustness", "--no-progress", "--variants", "none", "--oracle", "--plan-sources",
            *(a for s in PAPER_SHORT for a in ("--set", s))]  # fmt: skip
    assert main(argv) == 0
    check_paper_dir(out, (1, 2), variants=())
    capsys.readouterr()
    stamp = (out / "paper-nojad-s1" / "metrics.json").stat().st_mtime_ns
    assert main(argv) == 0
    assert (
        capsys.readouterr().out.count("skipped (complete)") == 17
    )  # 8 cases × 2 seeds + paper-uniform
    assert (out / "paper-nojad-s1" / "metrics.json").stat().st_mtime_ns == stamp


class _Recorder:
    """An executor that runs nothing: it records what it was given and whether the lock held."""

    def __init__(self) -> None:
        self.seen: list[str] = []
        self.locked = False

    def map(self, runs: list[Run], out_dir: Path, progress: bool = True) -> list[Result]:
        from jadsumo.experiments.sweep import LOCK_NAME

        self.locked = (out_dir / LOCK_NAME).is_file()
        self.seen = [r.name for r in runs]
        return [{"case": r.name, "status": "done"} for r in runs]


def test_one_sweep_at_a_time_per_folder_and_stale_locks_are_taken_over(tmp_path: Path) -> None:
    import socket

    from jadsumo.experiments.grid import SweepError
    from jadsumo.experiments.sweep import LOCK_NAME

    p = plan(expand_grid({"set": SHORT, "grid": {"seed": [1, 2]}}, tmp_path))
    out = tmp_path / "out"
    out.mkdir()
    write_marker(out, "sweep")
    lock = out / LOCK_NAME
    lock.write_text(f"{socket.gethostname()} {os.getpid()}\n")  # a live sweep: this process
    ex = _Recorder()
    with pytest.raises(SweepError, match=f"another sweep is writing into it \\(pid {os.getpid()}"):
        execute(p, out, ex, progress=False)
    assert ex.seen == [] and lock.is_file()  # nothing ran, the other sweep's lock is kept
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock.write_text(f"{socket.gethostname()} {dead.pid}\n")  # left by a sweep that was killed
    results = execute(p, out, ex, progress=False)
    assert ex.seen == ["seed-1", "seed-2"] and ex.locked  # taken over, held while running
    assert [r["status"] for r in results] == ["done", "done"]
    assert not lock.exists()  # released


def test_the_twin_of_a_road_the_default_ctm_does_not_fit_keeps_its_own_ctm() -> None:
    from jadsumo.experiments.grid import _twin

    s = Scenario.preset("paper-proper-da", {"road.length_m": 6000.0, "road.sag_begin_m": 4000.0,
                        "road.sag_end_m": 4300.0, "ctm.sag_cells_from_m": 4300.0,
                        "jad.p_jen_m": 4300.0, "jad.p_ep_m": 4600.0})  # fmt: skip
    twin = _twin(s)  # the default ctm.sag_cells_from_m (8 900 m) lies beyond this road's exit
    assert not twin.jad.enabled and twin.ctm.sag_cells_from_m == 4300.0
    assert _twin(Scenario.preset("paper-proper-da")).ctm == CTM()  # a road the defaults fit


def test_the_sensitivity_chart_gets_one_row_per_grid_point_and_seed() -> None:
    """The baseline, the oracle and the option variants have the proper point's initial
    parameters; only the paper's case is that point (they overprinted it before)."""
    from jadsumo.experiments.report import sensitivity_rows

    def row(case: str, seed: int, v: float = 27.0, da: bool = True) -> dict[str, object]:
        return {"base_case": case, "seed": seed, "v_fr_ini_mps": v, "rho_cr_nor_ini_veh_km": 23.0,
                "rho_cr_sag_ini_veh_km": 18.0, "da": da}  # fmt: skip

    sens = pd.DataFrame([row("sens-v24-nor23-sag18-da", s, v=24.0) for s in (101, 102)])
    named = pd.DataFrame([
        row(c, s) for s in (101, 102, 103)
        for c in ("paper-nojad", "paper-proper-da", "paper-oracle", "paper-proper-da-count",
                  "paper-proper-da-clw")
    ] + [row("paper-proper-noda", 101, da=False)])  # fmt: skip
    got = sensitivity_rows(sens, named, (23.0,))
    assert sorted(zip(got["base_case"], got["seed"], strict=True)) == [
        ("paper-proper-da", 101), ("paper-proper-da", 102), ("paper-proper-noda", 101),
        ("sens-v24-nor23-sag18-da", 101), ("sens-v24-nor23-sag18-da", 102),
    ]  # fmt: skip
    assert sensitivity_rows(sens, named, (26.0,)).empty  # another ρ_cr,nor level
