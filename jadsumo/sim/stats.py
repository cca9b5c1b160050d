"""What a run counts and times besides its tables (``metrics.json``): :class:`RunStats` and
:class:`Timings`, filled by the co-simulation clock (:mod:`jadsumo.sim.clock`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

__all__ = ["RunStats", "Timings"]


@dataclass
class Timings:
    """Wall time [s] spent in each part of the loop.

    The parts of a SUMO step are ``sumo_step`` (SUMO's own), ``model`` (the truth: its compiled
    calls and the Python around them), ``loops``, ``set_speed`` (the speeds to SUMO),
    ``bookkeeping`` (arrivals and departures) and ``sample`` (synchronisation, trajectories,
    the loop period with the estimator and the controller). ``kernel``, ``estimation`` and
    ``control`` say how much of these the compiled truth calls, the estimator and the JAD
    controller (its decision every control step, in ``model``, and its prediction after every
    analysis, in ``sample``) took.
    """

    sumo_step: float = 0.0
    model: float = 0.0
    set_speed: float = 0.0
    bookkeeping: float = 0.0
    sample: float = 0.0  # synchronisation, trajectories, loop period, estimation, prediction
    loops: float = 0.0  # the per-step loop measurement (jadsumo.truth.loops)
    kernel: float = 0.0  # of model: inside the compiled truth step calls
    estimation: float = 0.0  # of sample: the estimator
    control: float = 0.0  # of model and sample: the JAD controller

    def as_dict(self) -> dict[str, float]:
        return {k: round(v, 4) for k, v in dataclasses.asdict(self).items()}


@dataclass
class RunStats:
    """Counters the run reports in ``metrics.json``."""

    collisions: int = 0  # vehicle-steps with a negative bumper-to-bumper gap
    sumo_collisions: int = 0  # SUMO's own collision count (overlaps)
    safety_clips: int = 0  # vehicle-steps where the truth model's safety clip bound
    vehicle_steps: int = 0
    max_sync_error_m: float = 0.0  # mirror vs SUMO, checked every detector period
    max_sync_error_mps: float = 0.0
    speed_commands: int = 0
