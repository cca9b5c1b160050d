"""Checkpoints of a co-simulation at the end of its loop periods, and a restart from one.

A JAD run with a trigger dispatch is its no-JAD twin until the trigger fires: the same
vehicles, the same truth, the same loop data (the controller only reads them). So the twin can
write, at the end of every loop period, SUMO's state (``simulation.saveState`` with
:data:`SUMO_STATE_OPTIONS`: every digit and the random number generators) and the Python side
of the run (:data:`STATE`: the platoon mirror, the loops' meter and measurement model, the
counters, the driver schedule, the AbV's state), and the JAD run can start at its trigger's
period from them instead of from 0 (:mod:`jadsumo.experiments.prefix` decides when and splices
its files). SUMO's state holds neither the speed mode nor an imposed speed: :func:`restore`
puts every vehicle under external control again with the speed it was last sent.

A restored run continues bit for bit (the acceptance test compares every table and SUMO's
tripinfo and E1 files with a run from 0). A folder is usable only once its twin has finished
(:data:`COMPLETE` written by :meth:`CheckpointWriter.finish`); a folder without it (a twin
interrupted mid-run) has no usable step, and the JAD run then runs from 0.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from jadsumo.scenario.schema import Scenario
from jadsumo.sim.recorder import Recorder

if TYPE_CHECKING:
    from jadsumo.sim.clock import CoSimulation

__all__ = [
    "COMPLETE",
    "STATE",
    "SUMO_STATE_OPTIONS",
    "CheckpointWriter",
    "Restart",
    "restart_command",
    "restore",
    "saved_steps",
]

#: the attributes of :class:`~jadsumo.sim.clock.CoSimulation` that are the Python side of a run
#: between two steps, besides the recorder (rebuilt from the twin's tables:
#: :meth:`Recorder.from_tables`), the estimator and controller (replayed on the twin's loop
#: data) and the SUMO session
STATE = ("plat", "meter", "measurement", "stats", "kdriver", "changes", "abv_on_road",
         "abv_id", "abv_a", "x_abv", "mode")  # fmt: skip
#: SUMO's options of a run that saves its state: all 17 digits of every float (the default
#: precision would round positions) and the random number generators' states
SUMO_STATE_OPTIONS = ("--save-state.precision", "17", "--save-state.rng")
#: the marker file of a finished twin's checkpoint folder
COMPLETE = "complete"


def _paths(folder: Path, k: int) -> tuple[Path, Path]:
    """SUMO's state and the pickled Python side after SUMO step ``k``."""
    return folder / f"{k:08d}.xml.gz", folder / f"{k:08d}.pkl"


class CheckpointWriter:
    """Writes a checkpoint of a run of ``scenario`` into ``folder`` at the end of every loop
    period (every ``detectors.period_s / sumo.step_s`` SUMO steps); :meth:`finish` marks the
    folder usable."""

    def __init__(self, folder: Path, scenario: Scenario) -> None:
        self.folder = folder
        self.every = round(scenario.detectors.period_s / scenario.sumo_step_s)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / COMPLETE).unlink(missing_ok=True)

    def save(self, co: CoSimulation, k: int) -> None:
        """The checkpoint after SUMO step ``k`` (t = k·Δt_SUMO, a loop period's end) and its
        tasks."""
        state, py = _paths(self.folder, k)
        co.sim.api.simulation.saveState(str(state))
        py.write_bytes(pickle.dumps({a: getattr(co, a) for a in STATE}, pickle.HIGHEST_PROTOCOL))

    def finish(self) -> None:
        (self.folder / COMPLETE).write_text("", "utf-8")


def saved_steps(folder: Path) -> list[int]:
    """The SUMO steps with a checkpoint in a finished ``folder``, in order ([] if it is not a
    finished checkpoint folder)."""
    if not (folder / COMPLETE).is_file():
        return []
    steps = sorted(int(p.name.split(".")[0]) for p in folder.glob("*.pkl"))
    return [k for k in steps if _paths(folder, k)[0].is_file()]


@dataclass(frozen=True)
class Restart:
    """Where a run starts: after SUMO step ``k`` of ``folder``, its recorder as it stood."""

    folder: Path
    k: int
    recorder: Recorder


def restart_command(command: list[str], restart: Restart, dt_sumo: float) -> list[str]:
    """``command`` (a run's SUMO command from 0) starting from the checkpoint's SUMO state
    instead: ``--load-state`` it and ``--begin`` at its time, so that SUMO schedules its own
    outputs (the E1 loops' intervals) from there as they were in the run from 0."""
    i = command.index("--begin")
    t = restart.k * dt_sumo
    state = _paths(restart.folder, restart.k)[0]
    return [*command[: i + 1], f"{t:.10g}", *command[i + 2 :], "--load-state", str(state)]


def restore(co: CoSimulation, restart: Restart) -> None:
    """Put ``co`` (just built in a SUMO session started by :func:`restart_command`) in the
    state of the checkpoint: :data:`STATE` unpickled, the recorder replaced, and every vehicle
    under external control at the speed it was last sent."""
    py = _paths(restart.folder, restart.k)[1]
    for key, value in pickle.loads(py.read_bytes()).items():
        setattr(co, key, value)
    co.rec = restart.recorder
    plat = co.plat
    if plat.ids and not co.sumo_drives:
        co.sim.take_control(plat.ids)
        sent = plat.v_sumo if co.sub > 1 else plat.v
        co.sim.set_speeds(plat.ids, np.arange(len(plat.ids)), sent)
