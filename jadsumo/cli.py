"""Command line: ``jadsumo run | plot | estimate | paper | sweep | replay | net | bench``.

Exit status: 0 success, 2 bad input (one clear line on stderr, nothing written), 1 anything else.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from jadsumo import __version__
from jadsumo.rundir import OutputRefused
from jadsumo.scenario import ScenarioError, list_presets, load_scenario

if TYPE_CHECKING:
    from jadsumo.executors import Executor
    from jadsumo.sweep import Plan

EXIT_OK, EXIT_FAIL, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


class BadInput(Exception):
    """Anything the user can fix in the command or its files (exit status 2)."""


def _add_scenario_args(p: argparse.ArgumentParser, positional: bool = True) -> None:
    if positional:
        p.add_argument(
            "scenario",
            nargs="?",
            default="default",
            help=f"a scenario TOML file or a preset ({', '.join(list_presets())}); "
            "default: %(default)s",
        )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one field (repeatable), e.g. --set driver.step_s=0.01",
    )


def _add_executor_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--jobs", type=int, default=2, help="parallel runs (default: %(default)s)")
    p.add_argument(
        "--backend",
        choices=["local", "ray"],
        default="local",
        help="local: one process per run on this machine; ray: one Ray task per run "
        "(pip install 'jadsumo[ray]') (default: %(default)s)",
    )
    p.add_argument(
        "--address",
        help="Ray: the cluster to join ('auto', HOST:PORT or ray://HOST:10001); "
        "default: start a local one with --jobs CPUs",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar or lines")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit status 2), like every other bad input here."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="jadsumo",
        description="SUMO co-simulation of jam-absorption driving with data assimilation.",
    )
    ap.add_argument("--version", action="version", version=f"jadsumo {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("run", help="one run of a scenario into a run directory")
    _add_scenario_args(p)
    p.add_argument(
        "--out",
        type=Path,
        help="the run directory: new, empty, or a jadsumo run (a complete run of the same "
        "resolved scenario is kept and reported, not rewritten) (default: runs/<name>)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace a jadsumo run of another scenario at --out "
        "(never a folder jadsumo did not write)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("plot", help="figures of a finished run, PNGs into RUN_DIR")
    p.add_argument("run_dir", type=Path)

    p = sub.add_parser("estimate", help="re-run only the estimation on a finished run")
    p.add_argument("run_dir", type=Path)
    p.add_argument("--method", choices=["ekf", "open-loop"], default="ekf")
    p.add_argument("--out", type=Path, help="default: RUN_DIR/estimate-<method>")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace a jadsumo estimate of other settings at --out "
        "(never a folder jadsumo did not write)",
    )
    _add_scenario_args(p, positional=False)

    p = sub.add_parser("paper", help="the paper's experiment set, in parallel")
    p.add_argument("--out", type=Path, default=Path("runs/paper"), help="default: %(default)s")
    _add_executor_args(p)
    p.add_argument(
        "--sensitivity",
        choices=["none", "small", "full"],
        default="small",
        help="the grid of initial v_fr, ρ_cr,nor, ρ_cr,sag: small = 3×1×3, full = 3×3×3, "
        "each without and with DA (default: %(default)s)",
    )
    p.add_argument(
        "--no-robustness",
        action="store_true",
        help="skip the robustness runs (loop noise, loop faults, rain; 17 runs)",
    )
    _add_scenario_args(p, positional=False)

    p = sub.add_parser("sweep", help="any grid of scenarios (GRID.toml), in parallel, resumable")
    p.add_argument("grid", type=Path, help="the grid file (see README: Sweeps)")
    p.add_argument("--out", type=Path, help="default: runs/<GRID file name>")
    _add_executor_args(p)

    p = sub.add_parser("replay", help="the run again, exactly, in sumo-gui")
    p.add_argument("run_dir", type=Path)
    p.add_argument("--from", dest="t_from", type=float, default=0.0, help="fast-forward to T s")
    p.add_argument("--until", dest="t_until", type=float, help="stop at T s (default: the end)")
    p.add_argument("--speed", type=float, default=1.0, help="times real time (default: 1)")
    p.add_argument("--screenshot", type=Path, help="save a PNG of the view at --until, then quit")

    p = sub.add_parser("net", help="regenerate the SUMO network (sumo_net/)")
    p.add_argument("--scenario", default="default", help="scenario file or preset")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("sumo_net"),
        help="new, empty, or a folder jadsumo net wrote that holds only its files "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace a jadsumo net folder that holds other files too "
        "(never a folder jadsumo did not write)",
    )
    _add_scenario_args(p, positional=False)

    p = sub.add_parser("bench", help="jadsumo's truth generator vs plain SUMO, side by side")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--repeat", type=int, default=3, help="repetitions (default: %(default)s)")
    p.add_argument("--duration", type=float, default=1800.0, help="simulated seconds per run")
    p.add_argument("--scenario", default="default", help="scenario file or preset")
    p.add_argument(
        "--steps",
        default="0.1,0.01",
        help="comma-separated driver.step_s values (default: %(default)s)",
    )
    p.add_argument(
        "--sweep",
        type=int,
        default=4,
        metavar="N",
        help="also time a sweep of N runs on 1 and on 2 local workers (0: skip; "
        "default: %(default)s)",
    )
    p.add_argument(
        "--sweep-duration",
        type=float,
        metavar="S",
        help="simulated seconds of each sweep run (default: the scenario's duration_s)",
    )
    _add_scenario_args(p, positional=False)
    return ap


def cmd_run(args: argparse.Namespace) -> int:
    from jadsumo.runner import kept_result, run_scenario

    scenario = load_scenario(args.scenario, args.overrides)
    out = args.out if args.out is not None else Path("runs") / scenario.name
    m = None if args.force else kept_result(out, "run", scenario)
    if m is not None:
        print(f"{out}: a complete run of the same scenario is there; kept (--force runs it again)")
    else:
        progress = not args.no_progress and sys.stderr.isatty()
        m = run_scenario(scenario, out, progress=progress, force=args.force)
    att = "n/a" if m["att_s"] is None else f"{m['att_s']:.1f} s"
    print(
        f"{out}: {m['n_vehicles']} vehicles, ATT {att}, collisions {m['collisions']}, "
        f"wall {m['wall_s']:.1f} s"
    )
    return EXIT_OK


def cmd_plot(args: argparse.Namespace) -> int:
    import pandas as pd

    from jadsumo.network import loop_chainages
    from jadsumo.plots import (
        density_comparison,
        loop_speed_heatmap,
        parameter_estimates,
        time_space_diagram,
    )
    from jadsumo.rundir import require_run_dir

    try:
        run_dir = require_run_dir(
            args.run_dir, ("scenario.toml", "trajectories.parquet", "detectors.parquet")
        )
    except FileNotFoundError as exc:
        raise BadInput(str(exc)) from None
    scenario = load_scenario(run_dir / "scenario.toml")
    traj = pd.read_parquet(run_dir / "trajectories.parquet")
    det = pd.read_parquet(run_dir / "detectors.parquet")
    pred = (
        pd.read_parquet(run_dir / "predictions.parquet")
        if (run_dir / "predictions.parquet").is_file()
        else None
    )
    twin_file = run_dir / "twin" / "trajectories.parquet"
    twin = pd.read_parquet(twin_file) if twin_file.is_file() else None
    figures = {
        "time_space.png": time_space_diagram(
            traj, scenario, loop_chainages(scenario), predictions=pred, twin_traj=twin
        ),
        "loop_speeds.png": loop_speed_heatmap(det, scenario),
    }
    if (run_dir / "estimates.parquet").is_file() and (run_dir / "parameters.parquet").is_file():
        est = pd.read_parquet(run_dir / "estimates.parquet")
        par = pd.read_parquet(run_dir / "parameters.parquet")
        metrics_file = run_dir / "metrics.json"
        truth = (
            json.loads(metrics_file.read_text()).get("fd_true") if metrics_file.is_file() else None
        )
        figures["densities.png"] = density_comparison(est, scenario)
        figures["parameters.png"] = parameter_estimates(par, scenario, truth)
    for name, fig in figures.items():
        _save(fig, run_dir / name, 150)
        print(run_dir / name)
    return EXIT_OK


def cmd_estimate(args: argparse.Namespace) -> int:
    from jadsumo.rundir import require_run_dir
    from jadsumo.runner import default_estimate_dir, estimate_run, estimate_scenario, kept_result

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
    from jadsumo.executors import make_executor, ray_available

    if args.jobs < 1:
        raise BadInput(f"--jobs {args.jobs}: must be >= 1")
    if args.backend == "ray" and not ray_available():
        raise BadInput("--backend ray: Ray is not installed; pip install 'jadsumo[ray]'")
    if args.address is not None and args.backend != "ray":
        raise BadInput(f"--address {args.address!r}: only with --backend ray")
    return make_executor(args.backend, args.jobs, args.address)


def _run_plan(args: argparse.Namespace, plan: Plan, out: Path) -> list[dict[str, Any]] | None:
    """Execute a plan; None if interrupted (complete runs are kept, the rest resumes later)."""
    from jadsumo.sweep import check_out_dir, execute

    executor = _executor(args)
    check_out_dir(out, plan.runs)
    try:
        runs = execute(plan, out, executor, progress=not args.no_progress)
    except KeyboardInterrupt:
        done = sum((out / r.name / "metrics.json").is_file() for r in plan.runs)
        print(
            f"jadsumo {args.command}: interrupted: {done} of {len(plan.runs)} runs are complete "
            f"in {out}; run the same command again to resume",
            file=sys.stderr,
        )
        return None
    for r in runs:
        print(f"{r['case']}: {r['status']}" + (f" ({r['error']})" if "error" in r else ""))
    return runs


def cmd_paper(args: argparse.Namespace) -> int:
    import pandas as pd

    from jadsumo import experiments as ex
    from jadsumo import robustness as rob
    from jadsumo.network import loop_chainages
    from jadsumo.plots import benefits_chart, sensitivity_chart, time_space_diagram
    from jadsumo.sweep import plan, summarise, write_atomic, write_summary

    _executor(args)  # bad --jobs/--backend fail before anything is resolved
    specs = ex.paper_cases() + ex.sensitivity_cases(args.sensitivity)
    robust = [] if args.no_robustness else rob.robustness_cases()
    specs += robust
    p = plan(ex.resolve(specs, tuple(args.overrides)))
    out: Path = args.out
    runs = _run_plan(args, p, out)
    if runs is None:
        return EXIT_INTERRUPTED
    summary = ex.paper_summary(summarise(out, p, runs))
    write_summary(out, summary, runs)
    for case in summary["case"]:
        run = out / case
        if not case.startswith("paper-") or not (run / "metrics.json").is_file():
            continue
        s = load_scenario(run / "scenario.toml")
        fig = time_space_diagram(
            pd.read_parquet(run / "trajectories.parquet"), s, loop_chainages(s),
            predictions=pd.read_parquet(run / "predictions.parquet"),
            twin_traj=pd.read_parquet(out / p.twin_of[case] / "trajectories.parquet"),
        )  # fmt: skip
        _save(fig, out / f"fig5_{case}.png", 120)
    named = summary[summary["case"].str.startswith("paper-")]
    _save(benefits_chart(named), out / "fig6_benefits.png", 150)
    if summary["case"].str.startswith("sens-").any():
        levels = ex.SENSITIVITY[args.sensitivity]["ctm.rho_cr_nor_veh_km"]
        on_grid = summary[summary["rho_cr_nor_ini_veh_km"].isin(levels)]
        _save(sensitivity_chart(on_grid), out / "fig_sensitivity.png", 130)
    sections = (rob.robustness_markdown(rob.robustness_summary(summary)),) if robust else ()
    text = ex.results_markdown(summary, runs, sections)
    write_atomic(out / "RESULTS.md", text.encode("utf-8"))
    print(out / "RESULTS.md")
    return EXIT_FAIL if any(r["status"] == "failed" for r in runs) else EXIT_OK


def _save(fig: Any, path: Path, dpi: int) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, dpi=dpi, format="png")
    os.replace(tmp, path)


def cmd_sweep(args: argparse.Namespace) -> int:
    from jadsumo.sweep import load_grid, plan, summarise, write_summary

    _executor(args)
    p = plan(load_grid(args.grid))
    out: Path = args.out if args.out is not None else Path("runs") / args.grid.stem
    runs = _run_plan(args, p, out)
    if runs is None:
        return EXIT_INTERRUPTED
    summary = summarise(out, p, runs)
    write_summary(out, summary, runs)
    print(out / "summary.csv")
    return EXIT_FAIL if any(r["status"] == "failed" for r in runs) else EXIT_OK


def cmd_replay(args: argparse.Namespace) -> int:
    from jadsumo.replay import ReplayError, replay
    from jadsumo.rundir import require_run_dir

    try:
        run_dir = require_run_dir(
            args.run_dir, ("scenario.toml", "trajectories.parquet", "net/sag.net.xml")
        )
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
    from jadsumo.network import write_sumo_net

    scenario = load_scenario(args.scenario, args.overrides)
    for path in write_sumo_net(scenario, args.out, force=args.force):
        print(path)
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    from jadsumo.bench import format_report, run_bench

    try:
        steps = [float(s) for s in args.steps.split(",")]
    except ValueError:
        raise BadInput(f"--steps {args.steps!r}: expected comma-separated numbers") from None
    if args.repeat < 1:
        raise BadInput(f"--repeat {args.repeat}: must be >= 1")
    if args.duration <= 0:
        raise BadInput(f"--duration {args.duration}: must be > 0")
    if args.sweep < 0:
        raise BadInput(f"--sweep {args.sweep}: must be >= 0")
    if args.sweep_duration is not None and args.sweep_duration <= 0:
        raise BadInput(f"--sweep-duration {args.sweep_duration}: must be > 0")
    base = load_scenario(args.scenario, args.overrides)
    report = run_bench(
        base, steps, args.duration, args.repeat, args.sweep, args.sweep_duration or base.duration_s
    )
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    return EXIT_OK


COMMANDS = {
    "run": cmd_run,
    "plot": cmd_plot,
    "estimate": cmd_estimate,
    "replay": cmd_replay,
    "paper": cmd_paper,
    "sweep": cmd_sweep,
    "net": cmd_net,
    "bench": cmd_bench,
}


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except (ScenarioError, BadInput, OutputRefused) as exc:
        print(f"jadsumo {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"jadsumo {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        print(f"jadsumo {args.command}: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAIL


if __name__ == "__main__":
    sys.exit(main())
