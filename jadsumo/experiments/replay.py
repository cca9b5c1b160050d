"""Replay a finished run in sumo-gui, exactly.

A run is deterministic (same scenario, seed and controller ⇒ the same traffic), so a replay is
the run again: the run directory's resolved ``scenario.toml`` and its own ``net/`` files, the
same estimator and JAD controller, with sumo-gui instead of headless SUMO. The PyPI libsumo has
no GUI, so sumo-gui is driven through TraCI (the same API, over a socket, the same simulation
core). What the view shows (vehicles by speed, close enough to see them, on the sag end and
then tracking the AbV; a label with the time, t_ep and the AbV's mode; the estimated densities
and the JAD prediction) is :mod:`jadsumo.experiments.replay_view`.

The replay records trajectories like a run and compares them with the recorded ones
(``max_position_error_m``), which is what its test asserts.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

from jadsumo.control.controller import JADController
from jadsumo.control.oracle import TwinOracle
from jadsumo.control.registry import make_controller
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.experiments.replay_view import GuiView, write_gui_settings
from jadsumo.experiments.run import twin_oracle
from jadsumo.rundir import read_table
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.rules import is_multiple
from jadsumo.scenario.schema import Scenario
from jadsumo.sim.clock import simulate
from jadsumo.sim.network import build_network
from jadsumo.sim.sumo import sumo_command


class ReplayError(ValueError):
    """A replay that cannot start (no display, bad times): exit status 2."""


def replay(
    run_dir: Path,
    *,
    t_from: float = 0.0,
    t_until: float | None = None,
    speed: float = 1.0,
    screenshot: Path | None = None,
) -> dict[str, Any]:
    """Re-run ``run_dir`` in sumo-gui from 0 to ``t_until``; fast-forward (no delay) until
    ``t_from``, then at ``speed`` × real time. With ``screenshot`` a PNG of the view is saved at
    ``t_until`` and sumo-gui quits. Returns the comparison with the recorded trajectories.

    Raises:
        ReplayError: no display, or times outside the run.
    """
    try:
        scenario = load_scenario(run_dir / "scenario.toml")
    except ScenarioError as exc:
        raise ReplayError(f"RUN_DIR {str(run_dir)!r}: {exc}") from None
    dt = scenario.sumo_step_s  # the replay steps SUMO: the run's SUMO step
    until = _until(scenario, t_from, t_until, speed)
    try:
        short = scenario.replace({"duration_s": until})
    except ScenarioError as exc:  # e.g. not a whole number of loop periods
        raise ReplayError(f"--until {until:g}: does not fit the scenario: {exc}") from None
    if not os.environ.get("DISPLAY"):
        raise ReplayError(
            "replay: sumo-gui needs a display and DISPLAY is not set (run under X, or e.g. "
            "`xvfb-run -a jadsumo replay ...` for a headless screenshot)"
        )
    # SUMO's input is regenerated from the (validated) scenario into a private temporary
    # folder, never read from the run's net/: a run directory someone sent you cannot choose
    # what SUMO loads or where it writes (e.g. a detector's file= attribute)
    with tempfile.TemporaryDirectory(prefix="jadsumo-replay-") as tmp:
        files = build_network(scenario, Path(tmp))
        settings = write_gui_settings(Path(tmp) / "view.xml")
        extra = ["--start", "true", "--quit-on-end", "true", "--window-size", "1280,720"]
        extra += ["--gui-settings-file", str(settings)]
        command = sumo_command(short, files.net, files.routes, files.loops, gui=True, extra=extra)
        estimation = PeriodicEstimation(short)
        jad = (
            make_controller(short, estimation, _oracle(short, run_dir))
            if short.jad.enabled
            else None
        )
        # with a screenshot nobody watches: no pacing
        delay = 0.0 if screenshot is not None else 1000.0 * dt / speed
        view = GuiView(
            short, t_from, delay, screenshot, step_s=dt,
            jad=jad if isinstance(jad, JADController) else None,  # the label's t_ep and mode
        )  # fmt: skip
        rec, stats, _ = simulate(
            short, files, command, progress=False, estimation=estimation, jad=jad, hooks=view
        )
    replayed = rec.trajectory_table()
    recorded = read_table(run_dir / "trajectories.parquet")
    recorded = recorded[recorded["t_s"] <= until + 1e-9]
    m = recorded.merge(replayed, on=["t_s", "vehicle"], suffixes=("_rec", "_rep"), how="outer")
    both = m.dropna(subset=["pos_m_rec", "pos_m_rep"])
    return {
        "until_s": until,
        "samples_recorded": len(recorded),
        "samples_replayed": len(replayed),
        "samples_matched": len(both),
        "max_position_error_m": float((both.pos_m_rec - both.pos_m_rep).abs().max()),
        "max_speed_error_mps": float((both.speed_mps_rec - both.speed_mps_rep).abs().max()),
        "collisions": stats.collisions,
        "screenshot": None if screenshot is None else str(screenshot),
        "predictions_shown": len(view.log),
        "label": view.label,
    }


def _until(scenario: Scenario, t_from: float, t_until: float | None, speed: float) -> float:
    """The replay's end: ``t_until`` (default: the run's end) on SUMO's step inside the run,
    after ``t_from``, at a positive ``speed``; or the one-line error."""
    dt = scenario.sumo_step_s
    until = scenario.duration_s if t_until is None else t_until
    if not 0.0 < until <= scenario.duration_s or not is_multiple(until, dt):
        name = "sumo.step_s" if scenario.sumo.step_s else "driver.step_s"
        raise ReplayError(
            f"--until {until:g}: must be a multiple of {name} = {dt:g} in "
            f"(0, duration_s = {scenario.duration_s:g}]"
        )
    if not 0.0 <= t_from < until:
        raise ReplayError(f"--from {t_from:g}: must be in [0, --until = {until:g})")
    if not speed > 0:
        raise ReplayError(f"--speed {speed:g}: must be > 0")
    return until


def _oracle(scenario: Scenario, run_dir: Path) -> TwinOracle | None:
    """The oracle of ``jad.prediction = "oracle"`` (or ``"oracle-end"``,
    ``"oracle-dispatch"``), from the run's own twin (else None)."""
    if not scenario.jad.uses_twin_traffic:
        return None
    if not (run_dir / "twin" / "trajectories.parquet").is_file():
        raise ReplayError(
            f"RUN_DIR {str(run_dir)!r}: jad.prediction = {scenario.jad.prediction!r} needs the "
            "run's twin "
            "(RUN_DIR/twin), which it predicts from"
        )
    return twin_oracle(scenario, run_dir / "twin")
