"""The observers of a simulation: :class:`SimHooks`, called by the clock
(:func:`jadsumo.sim.clock.simulate`) at the start, when the AbV enters, every SUMO step, every
loop period and at the end; the sumo-gui replay draws its view with them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from jadsumo.control.registry import Controller
    from jadsumo.estimation.periodic import PeriodicEstimation
    from jadsumo.sim.sumo import SumoSession

__all__ = ["SimHooks"]


class SimHooks(Protocol):
    """Observers of a simulation (e.g. the sumo-gui view); they must not change the traffic."""

    def on_start(self, sim: SumoSession) -> None: ...
    def on_abv(self, sim: SumoSession, vehicle: str) -> None: ...
    def on_step(self, sim: SumoSession, t_s: float) -> None: ...
    def on_period(
        self,
        sim: SumoSession,
        t_s: float,
        estimation: PeriodicEstimation | None,
        jad: Controller | None,
    ) -> None: ...
    def on_end(self, sim: SumoSession, t_s: float) -> None: ...
