"""The command line's arguments: one argparse tree for ``jadsumo run | plot | estimate | paper |
sweep | replay | net | bench | presets | show``, with one-line errors (exit status 2); every
argument has a help line and every sub-command's help ends with examples
(:mod:`jadsumo.cli.examples`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import NoReturn

from jadsumo import __version__
from jadsumo.cli.examples import epilog
from jadsumo.cli.options import add_set_option
from jadsumo.cli.paper_args import add_paper_args
from jadsumo.cli.plan_error import add_plan_error_args
from jadsumo.experiments.grid import MAX_RUNS
from jadsumo.scenario.preset_files import list_presets

EXIT_OK, EXIT_FAIL, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def _add_scenario_args(p: argparse.ArgumentParser, positional: bool = True) -> None:
    if positional:
        p.add_argument(
            "scenario",
            nargs="?",
            default="default",
            help=f"a scenario TOML file or a preset ({', '.join(list_presets())}); "
            "default: %(default)s",
        )
    add_set_option(p, "override one field (repeatable), e.g. --set driver.step_s=0.01")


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
    p.add_argument(
        "--run-timeout",
        type=float,
        metavar="S",
        help="stop a run still going after S seconds of wall time (it fails alone; the others "
        "go on); default: no limit",
    )
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="list the runs (and how many) without running or writing anything",
    )


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit status 2), like every other bad input here."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The whole argparse tree: the global options and one sub-parser per command."""
    ap = _Parser(
        prog="jadsumo",
        description="SUMO co-simulation of jam-absorption driving with data assimilation.",
    )
    ap.add_argument("--version", action="version", version=f"jadsumo {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_run(sub)
    _add_plot(sub)
    _add_estimate(sub)
    _add_estimators(sub)
    add_plan_error_args(_command(sub, "plan-error", "where a JAD run's plan error comes from"))
    _add_paper(sub)
    _add_sweep(sub)
    _add_replay(sub)
    _add_net(sub)
    _add_bench(sub)
    _add_presets(sub)
    _add_show(sub)
    return ap


def _command(sub: argparse._SubParsersAction[_Parser], name: str, help: str) -> _Parser:
    """A sub-command's parser: its one-line help, the same as its description, and its
    examples as the epilog."""
    return sub.add_parser(
        name,
        help=help,
        description=help[:1].upper() + help[1:] + ".",
        epilog=epilog(name),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def _add_run(sub: argparse._SubParsersAction[_Parser]) -> None:
    """The run sub-command: one run of a scenario into a run directory."""
    p = _command(sub, "run", "one run of a scenario into a run directory")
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


def _add_plot(sub: argparse._SubParsersAction[_Parser]) -> None:
    """The plot sub-command: a finished run's figures."""
    p = _command(sub, "plot", "figures of a finished run, PNGs into RUN_DIR")
    p.add_argument("run_dir", type=Path, help="a finished run directory (jadsumo run's --out)")


def _add_estimate(sub: argparse._SubParsersAction[_Parser]) -> None:
    """The estimate sub-command: the estimation again on a finished run."""
    p = _command(sub, "estimate", "re-run only the estimation on a finished run")
    p.add_argument("run_dir", type=Path, help="a finished run directory, whose loop data are used")
    p.add_argument(
        "--method",
        default="ekf",
        help="the estimator, as estimation.method: ekf (the EKF-CTM, with DA), enkf (the "
        "ensemble Kalman filter, with DA), open-loop (the CTM alone, without DA), an entry "
        "point of jadsumo.estimators or package.module:Class (default: %(default)s)",
    )
    p.add_argument("--out", type=Path, help="default: RUN_DIR/estimate-<method>")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace a jadsumo estimate of other settings at --out "
        "(never a folder jadsumo did not write)",
    )
    _add_scenario_args(p, positional=False)


def _add_estimators(sub: argparse._SubParsersAction[_Parser]) -> None:
    """The estimators sub-command: EKF, EnKF and open loop on the same loop data over seeds."""
    p = _command(sub, "estimators", "compare estimators on the same truth runs, over seeds")
    p.add_argument(
        "--seeds",
        metavar="LIST",
        default="101-103",
        help="the truth's seeds: a comma list, a range a-b or both (default: %(default)s)",
    )
    p.add_argument(
        "--out", type=Path, default=Path("runs/estimators"), help="(default: %(default)s)"
    )
    p.add_argument(
        "--base", default="ci-breakdown", help="the truth's scenario (default: %(default)s)"
    )
    p.add_argument(
        "--methods",
        default="ekf,enkf,open-loop",
        help="estimation.method names, comma-separated (default: %(default)s)",
    )
    p.add_argument(
        "--initial",
        default="proper,ue,oe",
        help="initial parameter sets: proper (the scenario's), ue, oe (default: %(default)s)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="seeds estimated in parallel, one process each, once the truths ran "
        "(default: %(default)s)",
    )
    _add_scenario_args(p, positional=False)  # estimation.*, ctm.* for every estimate


def _add_paper(sub: argparse._SubParsersAction[_Parser]) -> None:
    """The paper sub-command: the paper's experiment set."""
    p = _command(sub, "paper", "the paper's experiment set, in parallel")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs/paper"),
        help="the output folder (resumed if it holds this set) (default: %(default)s)",
    )
    _add_executor_args(p)
    add_paper_args(p)
    _add_scenario_args(p, positional=False)


def _add_sweep(sub: argparse._SubParsersAction[_Parser]) -> None:
    """The sweep sub-command: a grid of scenarios."""
    p = _command(sub, "sweep", "any grid of scenarios (GRID.toml), in parallel, resumable")
    p.add_argument("grid", type=Path, help="the grid file (see the docs: Experiments)")
    p.add_argument(
        "--out",
        type=Path,
        help="the output folder (resumed if it holds this grid) (default: runs/<GRID file name>)",
    )
    _add_executor_args(p)
    p.add_argument(
        "--max-runs",
        type=int,
        default=MAX_RUNS,
        metavar="N",
        help="refuse a grid of more than N cases (counted before it is expanded; "
        "default: %(default)s)",
    )


def _add_replay(sub: argparse._SubParsersAction[_Parser]) -> None:
    """The replay sub-command: a run again in sumo-gui."""
    p = _command(sub, "replay", "the run again, exactly, in sumo-gui")
    p.add_argument("run_dir", type=Path, help="a finished run directory")
    p.add_argument("--from", dest="t_from", type=float, default=0.0, help="fast-forward to T s")
    p.add_argument("--until", dest="t_until", type=float, help="stop at T s (default: the end)")
    p.add_argument("--speed", type=float, default=1.0, help="times real time (default: 1)")
    p.add_argument("--screenshot", type=Path, help="save a PNG of the view at --until, then quit")


def _add_net(sub: argparse._SubParsersAction[_Parser]) -> None:
    """The net sub-command: the SUMO network."""
    p = _command(sub, "net", "regenerate the SUMO network (sumo_net/)")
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


def _add_bench(sub: argparse._SubParsersAction[_Parser]) -> None:
    """The bench sub-command: the truth generator against plain SUMO."""
    p = _command(sub, "bench", "jadsumo's truth generator vs plain SUMO, side by side")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--repeat", type=int, default=3, help="repetitions (default: %(default)s)")
    p.add_argument(
        "--duration",
        type=float,
        default=1800.0,
        help="simulated seconds per run (default: %(default)s)",
    )
    p.add_argument("--scenario", default="default", help="scenario file or preset")
    p.add_argument(
        "--prefix",
        type=int,
        default=0,
        metavar="N",
        help="also time N times a JAD run (paper-proper-da, seed 101) from 0 against one "
        "started from its twin at its trigger, and the twin with and without checkpoints "
        "(4 paper runs each, about a minute; default: 0, not timed)",
    )
    p.add_argument(
        "--steps",
        default="0.1,0.01",
        help="comma-separated driver.step_s values (default: %(default)s)",
    )
    p.add_argument(
        "--sumo-step",
        type=float,
        default=0.1,
        metavar="S",
        help="SUMO's step for truth steps it is a whole multiple of (sub-stepped; default: "
        "%(default)s)",
    )
    p.add_argument(
        "--no-full-step",
        action="store_true",
        help="sub-stepped truth steps: skip the (slow) full-step jadsumo and IDM-law runs",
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


def _add_presets(sub: argparse._SubParsersAction[_Parser]) -> None:
    """The presets sub-command: the packaged scenarios."""
    _command(sub, "presets", "list the packaged presets with their one-line description")


def _add_show(sub: argparse._SubParsersAction[_Parser]) -> None:
    """The show sub-command: a scenario resolved and validated, as TOML."""
    p = _command(sub, "show", "print a scenario resolved and validated, as TOML")
    p.add_argument(
        "scenario",
        help=f"a scenario TOML file or a preset ({', '.join(list_presets())})",
    )
    _add_scenario_args(p, positional=False)
