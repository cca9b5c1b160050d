"""What the replay draws in sumo-gui: a view a person can read.

- **Vehicles coloured by speed**, with SUMO's own "by speed" colour scheme (red when standing,
  through yellow and green, cyan at ~80 km/h, blue at ~120 km/h), set by a gui-settings file
  (``--gui-settings-file``) rather than by colouring vehicles over TraCI.
- **A view close enough to see vehicles**: about :data:`VIEW_WIDTH_M` metres across, on the sag
  end (where the jam's head sits) until the AbV enters, then tracking the AbV; without an AbV
  it moves, every loop period, to the densest cell of the estimate once that is jammed
  (:data:`JAM_SHARE` of ρ_jam), i.e. to the jam as the estimator sees it.
- **A label** next to the view's centre, redrawn every second of simulated time: the time, the
  current predicted absorbing end time t_ep and the AbV's mode (a POI whose type is the text;
  the settings file shows POI types at a fixed size on the screen).
- The estimator's cell densities as a strip of coloured cells beside the road (green = free,
  red = jammed), and the JAD prediction as two POIs, the carried shadow and the predicted end
  point (its ``t_ep_s`` is a POI parameter; the GUI's message window logs every prediction).

Everything here observes; nothing changes the traffic.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jadsumo.control.controller import JADController
from jadsumo.control.registry import Controller
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.scenario.schema import Scenario
from jadsumo.sim.sumo import SumoSession
from jadsumo.truth.profile import main_sag

VIEW = "View #0"
STRIP_Y = (6.0, 14.0)  # the estimate strip, metres beside the lane (the lane is at y ≈ -1.6)
LABEL_ID = "label"
LABEL_Y = -14.0  # the label, metres beside the lane on the other side
VIEW_WIDTH_M = 300.0  # what the view shows across: a 4-m vehicle is ~17 px long at 1280 px
#: without an AbV the view moves to the densest estimated cell once it holds this share of ρ_jam
JAM_SHARE = 0.25
#: sumo-gui's vehicle colouring "by speed" (its index among the vehicle colour schemes)
BY_SPEED = 8

GUI_SETTINGS = """\
<viewsettings>
    <scheme name="jadsumo replay">
        <vehicles vehicleMode="{by_speed}" vehicleQuality="2" minVehicleSize="1.00"
                  vehicleExaggeration="1.00"/>
        <pois poiType_show="1" poiType_size="{label_px}" poiType_color="0,0,0"
              poiType_constantSize="1" poiName_show="0"/>
    </scheme>
</viewsettings>
"""


def write_gui_settings(path: Path, label_px: int = 100) -> Path:
    """sumo-gui's view settings of the replay: vehicles by speed, POI types as readable text."""
    path.write_text(GUI_SETTINGS.format(by_speed=BY_SPEED, label_px=label_px), encoding="utf-8")
    return path


def view_zoom(scenario: Scenario, width_m: float = VIEW_WIDTH_M) -> float:
    """sumo-gui's zoom (100 = the whole road across the view) that shows ``width_m`` metres."""
    return 100.0 * scenario.road.length_m / width_m


def _density_colour(rho_veh_km: float, rho_jam_veh_km: float) -> tuple[int, int, int, int]:
    x = float(np.clip(rho_veh_km / (0.5 * rho_jam_veh_km), 0.0, 1.0))
    return (int(255 * x), int(200 * (1 - x)), 0, 200)


def label_text(t_s: float, jad: JADController | None) -> str:
    """The label: time, the current t_ep and the AbV's mode (when there is a controller)."""
    if jad is None:
        return f"t = {t_s:.0f} s"
    t_ep = "none" if jad.t_ep is None else f"{jad.t_ep:.1f} s"
    mode = jad.abv_rows[-1][4] if jad.abv_rows else "not on the road"
    return f"t = {t_s:.0f} s | t_ep = {t_ep} | AbV: {mode}"


@dataclass
class GuiView:
    """Draws the view; observes only (never changes the traffic)."""

    scenario: Scenario
    t_from: float
    delay_ms: float
    screenshot: Path | None
    step_s: float = 0.1
    jad: JADController | None = None
    cells: int = 0
    tracking: bool = False
    label: str = ""
    _wall0: float | None = None
    _t0: float = 0.0
    log: list[str] = field(default_factory=list)

    def _gui(self, sim: SumoSession) -> Any:
        return sim.api.gui

    def on_start(self, sim: SumoSession) -> None:
        gui = self._gui(sim)
        road = self.scenario.road
        self._centre = main_sag(road)[1] - 0.4 * VIEW_WIDTH_M  # the jam: its head at the right
        gui.setZoom(VIEW, view_zoom(self.scenario))
        gui.setOffset(VIEW, self._centre, 0.0)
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
        self.label = label_text(0.0, self.jad)
        sim.api.poi.add(LABEL_ID, self._centre, LABEL_Y, (0, 0, 0, 0), poiType=self.label, layer=7)

    def on_step(self, sim: SumoSession, t_s: float) -> None:
        """Redraw the label every second; pace the replay: as fast as possible before
        ``t_from``, then ``speed`` × real time (TraCI cannot change sumo-gui's own delay, so
        the client sleeps)."""
        if abs(t_s - round(t_s)) < 1e-9:
            self._update_label(sim, t_s)
        if t_s < self.t_from or self.delay_ms <= 0:
            return
        if self._wall0 is None:
            self._wall0, self._t0 = time.perf_counter(), t_s
        ahead = (t_s - self._t0) * 1000.0 / self.delay_ms * self.step_s - (
            time.perf_counter() - self._wall0
        )
        if ahead > 0:
            time.sleep(ahead)

    def _update_label(self, sim: SumoSession, t_s: float) -> None:
        self.label = label_text(t_s, self.jad)
        x = self._centre
        if self.tracking and self.jad is not None and self.jad.abv_rows:
            x = self.jad.abv_rows[-1][1]  # the AbV's chainage: the tracked view's centre
        sim.api.poi.setType(LABEL_ID, self.label)
        sim.api.poi.setPosition(LABEL_ID, x, LABEL_Y)

    def on_abv(self, sim: SumoSession, vehicle: str) -> None:
        self._gui(sim).trackVehicle(VIEW, vehicle)
        self.tracking = True

    def on_period(
        self,
        sim: SumoSession,
        t_s: float,
        estimation: PeriodicEstimation | None,
        jad: Controller | None,
    ) -> None:
        if estimation is not None:
            rho = estimation.estimator.densities * 1000.0
            jam = self.scenario.ctm.rho_jam_veh_km
            for i in range(min(self.cells, len(rho))):
                sim.api.polygon.setColor(f"cell_{i:03d}", _density_colour(float(rho[i]), jam))
            densest = int(np.argmax(rho))
            if not self.tracking and rho[densest] > JAM_SHARE * jam:  # follow the jam
                self._centre = (densest + 0.5) * self.scenario.ctm.cell_m
                self._gui(sim).setOffset(VIEW, self._centre, 0.0)
        # the shadow's POIs: the built-in controller's predictions (a plug-in has none to show)
        if isinstance(jad, JADController) and jad.predictions and jad.predictions[-1].t_s == t_s:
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
