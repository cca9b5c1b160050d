"""The SUMO side: the command line, and a libsumo session that owns the simulation.

libsumo runs SUMO in-process, one simulation per process (two in threads crash). A
:class:`SumoSession` is a context manager: it starts SUMO on enter and always closes it on exit.
No traffic-model maths here: the session reads vehicles and loops and imposes speeds.

libsumo's exceptions do not pickle and carry little context; every call that can fail is wrapped
so that callers see a :class:`SumoError` naming what was being done.
"""

from __future__ import annotations

import os
import subprocess
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from jadsumo.numeric import FloatArray
from jadsumo.scenario.schema import Scenario

# Speed mode 32: all of SUMO's checks off (safe speed, max accel/decel, right of way); the
# external model alone decides the speed, so it must never produce a collision itself.
EXTERNAL_SPEED_MODE = 32


class SumoError(RuntimeError):
    """SUMO failed (at start or mid-run); the message says what was being done."""


def sumo_home() -> Path:
    """The SUMO installation of the ``eclipse-sumo`` wheel.

    SUMO's wheels set ``SUMO_HOME`` and ``PROJ_LIB`` in the environment when they are
    imported; jadsumo imports them only here and when a simulation starts, so importing
    jadsumo changes no environment variable.
    """
    import sumo

    return Path(sumo.SUMO_HOME)


def sumo_binary(gui: bool = False) -> str:
    """Path of ``sumo`` / ``sumo-gui`` from the eclipse-sumo wheel (no SUMO_HOME needed)."""
    return str(sumo_home() / "bin" / ("sumo-gui" if gui else "sumo"))


def sumo_command(
    scenario: Scenario,
    net: Path,
    routes: Path,
    loops: Path,
    *,
    gui: bool = False,
    extra: Sequence[str] = (),
) -> list[str]:
    """The one place the SUMO command is built (recorded in every run directory).

    Euler position update (SUMO's default): a vehicle whose speed is set to v moves v·Δt.
    No teleports (``--time-to-teleport -1``): a jam must not dissolve by teleporting vehicles.
    Collisions are only counted (``warn``) and only real overlaps count (min-gap factor 0).
    SUMO's warnings stay on (a run sends them to its ``sumo/sumo.log``) and its XML inputs are
    validated against their schemas (SUMO's default, ``--xml-validation local``).
    """
    return [
        sumo_binary(gui),
        "--net-file",
        str(net),
        "--route-files",
        str(routes),
        "--additional-files",
        str(loops),
        "--step-length",
        f"{scenario.sumo_step_s:g}",
        "--begin",
        "0",
        "--end",
        f"{scenario.duration_s:g}",
        "--seed",
        str(scenario.seed),
        "--time-to-teleport",
        "-1",
        "--collision.action",
        "warn",
        "--collision.mingap-factor",
        "0",
        "--default.speeddev",
        "0",
        "--no-step-log",
        "true",
        "--duration-log.disable",
        "true",
        *extra,
    ]


def _wrap(what: str, exc: BaseException) -> SumoError:
    return SumoError(f"SUMO failed while {what}: {type(exc).__name__}: {exc}")


class SumoSession:
    """One libsumo simulation, started on ``__enter__`` and closed on ``__exit__``.

    The hot-path methods are thin: the co-simulation calls them every step.
    """

    _active = False  # libsumo holds one simulation per process

    def __init__(self, command: Sequence[str]) -> None:
        self.command = list(command)
        self.gui = Path(self.command[0]).name.startswith("sumo-gui")
        # libsumo (in-process, fast) has no GUI in the PyPI wheel: sumo-gui runs through TraCI,
        # the same API over a socket, driving the same simulation core
        if self.gui:
            import traci as api
        else:
            import libsumo as api
        self.api: Any = api
        # the hot-path calls: libsumo's compiled functions themselves where it has them (its
        # Python methods only forward to them), TraCI's methods otherwise
        raw = getattr(api, "_libsumo", None)
        # libsumo's simulationStep is its C step plus TraCI's step listeners (jadsumo has none)
        self._step: Callable[[float], object] = getattr(raw, "simulation_step", api.simulationStep)
        self._set_speed: Callable[[str, float], None] = getattr(
            raw, "vehicle_setSpeed", api.vehicle.setSpeed
        )
        self._set_speed_mode: Callable[[str, int], None] = getattr(
            raw, "vehicle_setSpeedMode", api.vehicle.setSpeedMode
        )
        self._get_lane_pos: Callable[[str], float] = getattr(
            raw, "vehicle_getLanePosition", api.vehicle.getLanePosition
        )
        self._get_speed: Callable[[str], float] = getattr(
            raw, "vehicle_getSpeed", api.vehicle.getSpeed
        )
        self._last_time = 0.0  # SUMO's clock, kept here too so errors can name the time
        self._dt = 0.0

    def __enter__(self) -> SumoSession:
        if SumoSession._active:
            raise SumoError("a SUMO simulation is already running in this process")
        if self.gui and not os.environ.get("DISPLAY"):
            raise SumoError("sumo-gui needs a display (DISPLAY is not set)")
        try:
            if self.gui:  # sumo-gui's own console output is not ours to print
                self.api.start(self.command, stdout=subprocess.DEVNULL)
            else:
                self.api.start(self.command)
        except Exception as exc:  # libsumo raises its own, unpicklable types
            raise _wrap("starting", exc) from None
        SumoSession._active = True
        self._last_time = self.time()
        self._dt = float(self.api.simulation.getDeltaT())
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        if SumoSession._active:
            SumoSession._active = False
            try:
                self.api.close()
            except Exception:
                pass

    # -- clock ---------------------------------------------------------------------------
    def step(self) -> None:
        """Advance SUMO by one step."""
        try:
            self._step(0.0)
        except Exception as exc:
            raise _wrap(f"stepping at t = {self._last_time:.2f} s", exc) from None
        self._last_time += self._dt

    def time(self) -> float:
        return float(self.api.simulation.getTime())

    # -- vehicles ------------------------------------------------------------------------
    def departed(self) -> tuple[str, ...]:
        return tuple(self.api.simulation.getDepartedIDList())

    def arrived(self) -> tuple[str, ...]:
        return tuple(self.api.simulation.getArrivedIDList())

    def vehicle_ids(self) -> tuple[str, ...]:
        return tuple(self.api.vehicle.getIDList())

    def colliding_count(self) -> int:
        return int(self.api.simulation.getCollidingVehiclesNumber())

    def pending_count(self) -> int:
        """Vehicles loaded but not yet inserted (waiting at the entrance)."""
        return int(self.api.simulation.getMinExpectedNumber()) - int(self.api.vehicle.getIDCount())

    def lane_positions(self, ids: Sequence[str]) -> FloatArray:
        try:
            return np.fromiter(map(self._get_lane_pos, ids), dtype=float, count=len(ids))
        except Exception as exc:
            raise _wrap("reading vehicle positions", exc) from None

    def speeds(self, ids: Sequence[str]) -> FloatArray:
        try:
            return np.fromiter(map(self._get_speed, ids), dtype=float, count=len(ids))
        except Exception as exc:
            raise _wrap("reading vehicle speeds", exc) from None

    def take_control(self, ids: Sequence[str]) -> None:
        """Switch SUMO's own checks off for these vehicles (speed mode 32)."""
        try:
            deque(map(self._set_speed_mode, ids, [EXTERNAL_SPEED_MODE] * len(ids)), maxlen=0)
        except Exception as exc:
            raise _wrap("setting the speed mode", exc) from None

    def set_speeds(self, ids: Sequence[str], idx: NDArray[np.intp], v: FloatArray) -> None:
        """``setSpeed(ids[i], v[i])`` for i in ``idx`` (the vehicles whose speed changed), in
        that order; one C-level ``map`` over the calls, no Python loop."""
        try:
            deque(
                map(self._set_speed, map(ids.__getitem__, idx.tolist()), v[idx].tolist()), maxlen=0
            )
        except Exception as exc:
            raise _wrap("setting vehicle speeds", exc) from None

    def set_color(self, vid: str, rgba: tuple[int, int, int, int]) -> None:
        self.api.vehicle.setColor(vid, rgba)

    # -- loops ---------------------------------------------------------------------------
    def loop_positions(self, loop_ids: Sequence[str]) -> FloatArray:
        """Lane position [m] of each E1 loop, as SUMO placed it."""
        get = self.api.inductionloop.getPosition
        try:
            return np.array([get(d) for d in loop_ids], dtype=float)
        except Exception as exc:
            raise _wrap("reading the induction loop positions", exc) from None

    def loop_interval(self, loop_ids: Sequence[str]) -> tuple[FloatArray, FloatArray, FloatArray]:
        """SUMO's own last complete interval of each E1 loop: (count, occupancy %, speed m/s).

        Kept for cross-checking only: ``MSInductLoop`` books a vehicle (its count, occupancy and
        speed) when its back *leaves* the loop, so a vehicle still on the loop at the end of the
        interval is missing from it; under a standing queue these read ~0. The loop data a run
        uses come from :mod:`jadsumo.truth.loops`. SUMO reports -1 for the mean speed of an interval
        without vehicles; that becomes NaN.
        """
        il = self.api.inductionloop
        try:
            n = np.array([il.getLastIntervalVehicleNumber(d) for d in loop_ids], dtype=float)
            occ = np.array([il.getLastIntervalOccupancy(d) for d in loop_ids], dtype=float)
            spd = np.array([il.getLastIntervalMeanSpeed(d) for d in loop_ids], dtype=float)
        except Exception as exc:
            raise _wrap("reading the induction loops", exc) from None
        spd[spd < 0] = np.nan
        return n, occ, spd

    def version(self) -> str:
        v: Any = self.api.getVersion()
        return str(v[1]) if isinstance(v, tuple) else str(v)
