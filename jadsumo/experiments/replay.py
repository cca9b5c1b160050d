"""Replay a finished run in sumo-gui, exactly.

A run is deterministic (same scenario, seed and controller ⇒ the same traffic), so a replay is
the run again: the run directory's resolved ``scenario.toml`` and its own ``net/`` files, the
same estimator and JAD controller, with sumo-gui instead of headless SUMO. The PyPI libsumo has
no GUI, so sumo-gui is driven through TraCI (the same API, over a socket, the same simulation
core). The view opens on the sag and tracks the AbV; the estimator's current cell densities are
drawn as a strip of coloured cells above the road (green = free, red = jammed), and the JAD
prediction as two POIs, the carried shadow and the predicted absorbing end point (its
``t_ep_s`` is a POI parameter, and the GUI's message window logs every prediction).

The replay records trajectories like a run and compares them with the recorded ones
(``max_position_error_m``), which is what its test asserts.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jadsumo.control.controller import JADController
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.rundir import read_table
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.rules import is_multiple
from jadsumo.scenario.schema import Scenario
from jadsumo.sim.clock import simulate
from jadsumo.sim.network import build_network
from jadsumo.sim.sumo import SumoSession, sumo_command

VIEW = "View #0"
STRIP_Y = (6.0, 14.0)  # the estimate strip, metres beside the lane (the lane is at y ≈ -1.6)


class ReplayError(ValueError):
    """A replay that cannot start (no display, bad times): exit status 2."""


def _density_colour(rho_veh_km: float, rho_jam_veh_km: float) -> tuple[int, int, int, int]:
    x = float(np.clip(rho_veh_km / (0.5 * rho_jam_veh_km), 0.0, 1.0))
    return (int(255 * x), int(200 * (1 - x)), 0, 200)


@dataclass
class GuiView:
    """Draws the view; observes only (never changes the traffic)."""

    scenario: Scenario
    t_from: float
    delay_ms: float
    screenshot: Path | None
    step_s: float = 0.1
    cells: int = 0
    _wall0: float | None = None
    _t0: float = 0.0
    log: list[str] = field(default_factory=list)

    def _gui(self, sim: SumoSession) -> Any:
        return sim.api.gui

    def on_start(self, sim: SumoSession) -> None:
        gui = self._gui(sim)
        road = self.scenario.road
        gui.setOffset(VIEW, (road.sag_begin_m + road.sag_end_m) / 2, 0.0)
        gui.setZoom(VIEW, 800.0)
        cell = self.scenario.ctm.cell_m
        self.cells = round(road.length_m / cell)
        for i in range(self.cells):
            x0, x1 = i * cell, (i + 1) * cell - 5.0
            y0, y1 = STRIP_Y
            sim.api.polygon.add(
                f"cell_{i:03d}", [(x0, y0), (x1, y0), (x1, y1), (x0, y1)],
                (128, 128, 128, 120), fill=True, layer=5,
            )  # fmt: skip
        for pid, colour in (("shadow", (0, 0, 0, 255)), ("end_point", (255, 0, 255, 255))):
            sim.api.poi.add(pid, -100.0, STRIP_Y[1] + 5.0, colour, poiType=pid, layer=6)

    def on_step(self, sim: SumoSession, t_s: float) -> None:
        """Pace the replay: as fast as possible before ``t_from``, then ``speed`` × real time
        (TraCI cannot change sumo-gui's own delay, so the client sleeps)."""
        if t_s < self.t_from or self.delay_ms <= 0:
            return
        if self._wall0 is None:
            self._wall0, self._t0 = time.perf_counter(), t_s
        ahead = (t_s - self._t0) * 1000.0 / self.delay_ms * self.step_s - (
            time.perf_counter() - self._wall0
        )
        if ahead > 0:
            time.sleep(ahead)

    def on_abv(self, sim: SumoSession, vehicle: str) -> None:
        self._gui(sim).trackVehicle(VIEW, vehicle)

    def on_period(
        self,
        sim: SumoSession,
        t_s: float,
        estimation: PeriodicEstimation | None,
        jad: JADController | None,
    ) -> None:
        if estimation is not None:
            rho = estimation.estimator.densities * 1000.0
            jam = self.scenario.ctm.rho_jam_veh_km
            for i in range(min(self.cells, len(rho))):
                sim.api.polygon.setColor(f"cell_{i:03d}", _density_colour(float(rho[i]), jam))
        if jad is not None and jad.predictions and jad.predictions[-1].t_s == t_s:
            p = jad.predictions[-1]
            sim.api.poi.setPosition("shadow", p.shadow_pos_m, STRIP_Y[1] + 5.0)
            sim.api.poi.setPosition("end_point", self.scenario.jad.p_ep_m, STRIP_Y[1] + 5.0)
            t_ep = "none" if p.t_ep_s is None else f"{p.t_ep_s:.1f}"
            sim.api.poi.setParameter("end_point", "t_ep_s", t_ep)
            msg = f"t = {t_s:g} s: shadow at {p.shadow_pos_m:.0f} m, t_ep = {t_ep} s"
            self.log.append(msg)
            sim.api.simulation.writeMessage(msg)

    def on_end(self, sim: SumoSession, t_s: float) -> None:
        if self.screenshot is not None:
            self._gui(sim).screenshot(VIEW, str(self.screenshot), 1280, 720)
            sim.api.simulationStep()  # the screenshot is written when the step renders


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
    dt = scenario.driver.step_s
    until = scenario.duration_s if t_until is None else t_until
    if not 0.0 < until <= scenario.duration_s or not is_multiple(until, dt):
        raise ReplayError(
            f"--until {until:g}: must be a multiple of driver.step_s = {dt:g} in "
            f"(0, duration_s = {scenario.duration_s:g}]"
        )
    if not 0.0 <= t_from < until:
        raise ReplayError(f"--from {t_from:g}: must be in [0, --until = {until:g})")
    if not speed > 0:
        raise ReplayError(f"--speed {speed:g}: must be > 0")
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
        extra = ["--start", "true", "--quit-on-end", "true", "--window-size", "1280,720"]
        command = sumo_command(short, files.net, files.routes, files.loops, gui=True, extra=extra)
        estimation = PeriodicEstimation(short)
        jad = JADController(short, estimation) if short.jad.enabled else None
        # with a screenshot nobody watches: no pacing
        delay = 0.0 if screenshot is not None else 1000.0 * dt / speed
        view = GuiView(short, t_from, delay, screenshot, step_s=dt)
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
    }
