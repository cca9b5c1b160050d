"""What a run counts and times besides its tables (``metrics.json``): :class:`RunStats` and
:class:`Timings`, filled by the co-simulation clock (:mod:`jadsumo.sim.clock`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

__all__ = ["RunStats", "Timings"]


@dataclass
class Timings:
    """Wall time [s] spent in each part of the loop."""

    sumo_step: float = 0.0
    model: float = 0.0
    set_speed: float = 0.0
    bookkeeping: float = 0.0
    sample: float = 0.0  # trajectories, loops and estimation
    loops: float = 0.0  # the per-step loop measurement (jadsumo.truth.loops)
    estimation: float = 0.0  # of which the estimator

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
