"""Command line: ``jadsumo run | plot | estimate | paper | sweep | replay | net | bench``
(and ``presets | show``, :mod:`jadsumo.cli.scenarios`).

Each ``cmd_*`` turns parsed arguments into one call of the layer below and prints its summary;
the arguments themselves are :mod:`jadsumo.cli.parser`.

Exit status: 0 success, 2 bad input (one clear line on stderr, nothing written), 1 anything else.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from jadsumo.cli.parser import EXIT_BAD_INPUT, EXIT_FAIL, EXIT_INTERRUPTED, EXIT_OK, build_parser
from jadsumo.cli.scenarios import cmd_presets, cmd_show
from jadsumo.cli.summary import recorded_wall_s, run_summary
from jadsumo.interrupts import Terminated, stop_on_signals
from jadsumo.rundir import OutputRefused, RunDataError
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.schema import Scenario

EXIT_TERMINATED = 143  # 128 + SIGTERM, as shells report it

if TYPE_CHECKING:
    from jadsumo.experiments.executors import Executor
    from jadsumo.experiments.grid import Plan


class BadInput(Exception):
    """Anything the user can fix in the command or its files (exit status 2)."""


def cmd_run(args: argparse.Namespace) -> int:
    from jadsumo.experiments.run import kept_result, run_scenario

    scenario = load_scenario(args.scenario, args.overrides)
    out = args.out if args.out is not None else Path("runs") / scenario.name
    m = None if args.force else kept_result(out, "run", scenario)
    if m is not None:
        print(f"{out}: a complete run of the same scenario is there; kept (--force runs it again)")
        wall_s = recorded_wall_s(out, m)
    else:
        progress = not args.no_progress and sys.stderr.isatty()
        t0 = time.perf_counter()
        m = run_scenario(scenario, out, progress=progress, force=args.force)
        wall_s = time.perf_counter() - t0
    print(run_summary(out, m, wall_s, scenario.jad.enabled))
    return EXIT_OK


def cmd_plot(args: argparse.Namespace) -> int:
    from jadsumo.experiments.report import run_figures
    from jadsumo.rundir import require_run_dir, save_figure

    try:
        run_dir = require_run_dir(
            args.run_dir, ("scenario.toml", "trajectories.parquet", "detectors.parquet")
        )
    except FileNotFoundError as exc:
        raise BadInput(str(exc)) from None
    for name, fig in run_figures(run_dir).items():
        save_figure(fig, run_dir / name, 150)
        print(run_dir / name)
    return EXIT_OK


def cmd_estimate(args: argparse.Namespace) -> int:
    from jadsumo.experiments.run import (
        default_estimate_dir,
        estimate_run,
        estimate_scenario,
        kept_result,
    )
    from jadsumo.rundir import require_run_dir

    try:
        run_dir = require_run_dir(
            args.run_dir, ("scenario.toml", "trajectories.parquet", "detectors.parquet")
        )
    except FileNotFoundError as exc:
        raise BadInput(str(exc)) from None
    out = default_estimate_dir(run_dir, args.method) if args.out is None else args.out
    scenario = estimate_scenario(run_dir, args.method, args.overrides)
    m = None if args.force else kept_result(out, "estimate", scenario)
    if m is not None:
        print(f"{out}: an estimate with the same settings is there; kept (--force runs it again)")
    else:
        out, m = estimate_run(run_dir, args.method, args.overrides, out, force=args.force)
    rmse = m["density_rmse_veh_km"]
    print(
        f"{out}: {args.method}, density RMSE "
        f"{'n/a' if rmse is None else f'{rmse:.2f} veh/km'}, final v_fr {m['v_fr_final_mps']} m/s"
    )
    return EXIT_OK


def _executor(args: argparse.Namespace) -> Executor:
    from jadsumo.experiments.executors import make_executor, ray_available

    if args.jobs < 1:
        raise BadInput(f"--jobs {args.jobs}: must be >= 1")
    if args.backend == "ray" and not ray_available():
        raise BadInput("--backend ray: Ray is not installed; pip install 'jadsumo[ray]'")
    if args.address is not None and args.backend != "ray":
        raise BadInput(f"--address {args.address!r}: only with --backend ray")
    timeout = args.run_timeout
    if timeout is not None and not (timeout > 0 and math.isfinite(timeout)):
        raise BadInput(f"--run-timeout {timeout}: must be a finite number of seconds > 0")
    return make_executor(args.backend, args.jobs, args.address, run_timeout_s=timeout)


def _dry_run(plan: Plan, out: Path) -> int:
    """List a plan's runs, marking the complete ones; writes nothing."""
    from jadsumo.experiments.sweep import check_out_dir

    check_out_dir(out, plan.runs)  # the same refusals as a real run, read-only
    done = 0
    for run in plan.runs:
        complete = (out / run.name / "metrics.json").is_file()
        done += complete
        print(f"{run.name}{'  (complete)' if complete else ''}")
    twins = len(plan.runs) - len(plan.cases)
    print(
        f"{len(plan.runs)} runs ({len(plan.cases)} cases, {twins} shared no-JAD twins) into "
        f"{out}: {done} complete, {len(plan.runs) - done} to run"
    )
    return EXIT_OK


def _run_plan(args: argparse.Namespace, plan: Plan, out: Path) -> list[dict[str, Any]] | None:
    """Execute a plan; None if interrupted (complete runs are kept, the rest resumes later)."""
    from jadsumo.experiments.sweep import check_out_dir, execute

    executor = _executor(args)
    check_out_dir(out, plan.runs)
    try:
        runs = execute(plan, out, executor, progress=not args.no_progress)
    except KeyboardInterrupt as exc:
        done = sum((out / r.name / "metrics.json").is_file() for r in plan.runs)
        how = "terminated" if isinstance(exc, Terminated) else "interrupted"
        print(
            f"jadsumo {args.command}: {how}: {done} of {len(plan.runs)} runs are complete in "
            f"{out}; run the same command again to resume",
            file=sys.stderr,
        )
        if isinstance(exc, Terminated):
            raise
        return None
    for r in runs:
        print(f"{r['case']}: {r['status']}" + (f" ({r['error']})" if "error" in r else ""))
    return runs


def cmd_paper(args: argparse.Namespace) -> int:
    from jadsumo.cli.paper_args import paper_parts
    from jadsumo.experiments.grid import MAX_RUNS
    from jadsumo.experiments.paper import PAPER_SEEDS, parse_variants
    from jadsumo.experiments.report import paper_plan, write_paper_report
    from jadsumo.experiments.seeds import parse_seeds

    _executor(args)  # bad --jobs/--backend fail before anything is resolved
    parts = paper_parts(args)
    seeds = PAPER_SEEDS if args.seeds is None else parse_seeds(args.seeds, MAX_RUNS)
    sens_seeds = None
    if args.sensitivity_seeds is not None:
        sens_seeds = parse_seeds(args.sensitivity_seeds, MAX_RUNS, "--sensitivity-seeds")
    p = paper_plan(parts.sensitivity, parts.robustness, tuple(args.overrides), seeds, sens_seeds,
                   args.sequential, parse_variants(parts.variants), parts.oracle)  # fmt: skip
    out: Path = args.out
    if args.dry_run:
        return _dry_run(p, out)
    runs = _run_plan(args, p, out)
    if runs is None:
        return EXIT_INTERRUPTED
    report = write_paper_report(
        out,
        p,
        runs,
        parts.sensitivity,
        parts.robustness,
        estimators=parts.estimators,
        plan_sources=parts.plan_sources,
        jobs=args.jobs,
    )
    print(report)
    return EXIT_FAIL if any(r["status"] == "failed" for r in runs) else EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    from jadsumo.experiments.grid import load_grid, plan
    from jadsumo.experiments.sweep import summarise, write_summary

    _executor(args)
    if args.max_runs < 1:
        raise BadInput(f"--max-runs {args.max_runs}: must be >= 1")
    p = plan(load_grid(args.grid, args.max_runs))
    out: Path = args.out if args.out is not None else Path("runs") / args.grid.stem
    if args.dry_run:
        return _dry_run(p, out)
    runs = _run_plan(args, p, out)
    if runs is None:
        return EXIT_INTERRUPTED
    summary = summarise(out, p, runs, args.jobs)
    write_summary(out, summary, runs)
    print(out / "summary.csv")
    return EXIT_FAIL if any(r["status"] == "failed" for r in runs) else EXIT_OK


def cmd_replay(args: argparse.Namespace) -> int:
    from jadsumo.experiments.replay import ReplayError, replay
    from jadsumo.rundir import require_run_dir

    try:
        run_dir = require_run_dir(args.run_dir, ("scenario.toml", "trajectories.parquet"))
        if args.screenshot is not None and not args.screenshot.parent.is_dir():
            raise BadInput(f"--screenshot {str(args.screenshot)!r}: no such directory")
        r = replay(
            run_dir,
            t_from=args.t_from,
            t_until=args.t_until,
            speed=args.speed,
            screenshot=args.screenshot,
        )
    except (FileNotFoundError, ReplayError) as exc:
        raise BadInput(str(exc)) from None
    print(json.dumps(r, indent=2))
    return EXIT_OK


def cmd_net(args: argparse.Namespace) -> int:
    from jadsumo.sim.network import write_sumo_net

    scenario = load_scenario(args.scenario, args.overrides)
    for path in write_sumo_net(scenario, args.out, force=args.force):
        print(path)
    return EXIT_OK


def _with(base: Scenario, overrides: dict[str, Any], option: str) -> Scenario:
    """``base`` with ``overrides``; a scenario they make invalid is the option's fault
    (:class:`BadInput` naming ``option`` and what the scenario requires)."""
    try:
        return base.replace(overrides)
    except ScenarioError as exc:
        raise BadInput(f"{option}: does not fit the scenario: {exc}") from None


def cmd_bench(args: argparse.Namespace) -> int:
    from jadsumo.experiments.bench import format_report, run_bench

    try:
        steps = [float(s) for s in args.steps.split(",")]
    except ValueError:
        raise BadInput(f"--steps {args.steps!r}: expected comma-separated numbers") from None
    if args.repeat < 1:
        raise BadInput(f"--repeat {args.repeat}: must be >= 1")
    if not (args.duration > 0 and math.isfinite(args.duration)):
        raise BadInput(f"--duration {args.duration}: must be a finite number > 0")
    for flag in ("sweep", "prefix"):
        if getattr(args, flag) < 0:
            raise BadInput(f"--{flag} {getattr(args, flag)}: must be >= 0")
    sweep_s = args.sweep_duration
    if sweep_s is not None and not (sweep_s > 0 and math.isfinite(sweep_s)):
        raise BadInput(f"--sweep-duration {sweep_s}: must be a finite number > 0")
    if not (args.sumo_step > 0 and math.isfinite(args.sumo_step)):
        raise BadInput(f"--sumo-step {args.sumo_step}: must be a finite number > 0")
    base = load_scenario(args.scenario, args.overrides)
    # every scenario the benchmark will build, checked before the first timing
    for step in steps:
        _with(base, {"driver.step_s": step}, f"--steps {step:g}")
        _with(
            base,
            {"driver.step_s": step, "duration_s": args.duration},
            f"--duration {args.duration:g}",
        )
        if round(args.sumo_step / step) >= 2:
            _with(
                base,
                {"driver.step_s": step, "duration_s": args.duration, "sumo.step_s": args.sumo_step},
                f"--sumo-step {args.sumo_step:g}",
            )
    if args.sweep:
        _with(base, {"duration_s": sweep_s or base.duration_s}, f"--sweep-duration {sweep_s}")
    report = run_bench(
        base, steps, args.duration, args.repeat, args.sweep, args.sweep_duration or base.duration_s,
        args.sumo_step, not args.no_full_step, args.prefix,
    )  # fmt: skip
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    return EXIT_OK


def cmd_estimators(args: argparse.Namespace) -> int:
    from jadsumo.experiments.estimators import compare_estimators
    from jadsumo.experiments.seeds import parse_seeds

    seeds = parse_seeds(args.seeds, 100)
    if args.jobs < 1:
        raise BadInput(f"--jobs {args.jobs}: must be >= 1")
    methods, initial = args.methods.split(","), args.initial.split(",")
    compare_estimators(
        seeds, args.out, base=args.base, methods=methods, initial=initial,
        overrides=args.overrides, jobs=args.jobs,
    )  # fmt: skip
    print((args.out / "estimators.md").read_text("utf-8"))
    return EXIT_OK


def cmd_plan_error(args: argparse.Namespace) -> int:
    from jadsumo.cli.plan_error import plan_error_table, wide

    table = wide(plan_error_table(args))
    print("plan error [s] (last t_ep minus the twin AbV's time at p_ep), by what is taken from "
          "the twin's true traffic:")  # fmt: skip
    if args.overrides:
        print(f"(the estimate made again from the loop data with {', '.join(args.overrides)})")
    print(table.round(1).to_string())
    if len(table) > 1:
        print(table.agg(["mean", "std"]).round(1).to_string())
    return EXIT_OK


COMMANDS = {
    "run": cmd_run,
    "plot": cmd_plot,
    "estimate": cmd_estimate,
    "estimators": cmd_estimators,
    "plan-error": cmd_plan_error,
    "replay": cmd_replay,
    "paper": cmd_paper,
    "sweep": cmd_sweep,
    "net": cmd_net,
    "bench": cmd_bench,
    "presets": cmd_presets,
    "show": cmd_show,
}


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with stop_on_signals():
            return COMMANDS[args.command](args)
    except (ScenarioError, BadInput, OutputRefused, RunDataError) as exc:
        print(f"jadsumo {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        if not isinstance(exc, Terminated) or args.command not in ("paper", "sweep"):
            print(f"jadsumo {args.command}: interrupted", file=sys.stderr)
        return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED
    except Exception as exc:
        print(f"jadsumo {args.command}: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAIL
