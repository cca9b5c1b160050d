"""The controllers by name (``jad.controller``), and the protocol the clock drives.

The built-in is ``"jad"``, :class:`~jadsumo.control.controller.JADController`; any other name is
an entry point of the group ``jadsumo.controllers`` or a ``"package.module:Class"`` string
(:func:`jadsumo.scenario.plugins.load_plugin`). A controller is built as
``factory(scenario, estimation)`` (or, with the oracle, ``factory(scenario, estimation,
oracle)``; the validated scenario and the run's
:class:`~jadsumo.estimation.periodic.PeriodicEstimation`, whose ``estimator`` has the current
estimate) and must provide :class:`Controller`; the docs' plug-ins page has an example.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import pandas as pd

from jadsumo.control.controller import JADController
from jadsumo.control.law import Mode
from jadsumo.control.oracle import TwinOracle
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.plugins import CONTROLLERS_GROUP, load_plugin
from jadsumo.scenario.schema import Scenario

__all__ = ["BUILTIN_CONTROLLERS", "PROTOCOL", "Controller", "make_controller"]


class Controller(Protocol):
    """What the clock and the run need from a controller (SI units: s, m, m/s, m/s²)."""

    @property
    def awaiting_vehicle(self) -> bool:
        """Whether an AbV was dispatched and has no vehicle yet: the clock then makes the first
        vehicle to enter the AbV and calls :meth:`assign` (``jad.dispatch = "trigger"``)."""
        ...

    warnings: list[str]
    """Messages for metrics.json's ``jad_warnings``."""

    def on_period(
        self, t_s: float, abv_pos_m: float | None, abv_speed_mps: float | None = None
    ) -> None:
        """End of every loop period, right after the estimator's analysis: the AbV's chainage
        and speed if it is on the road, else None."""
        ...

    def acceleration(
        self, t_s: float, pos_m: float, v_mps: float, a_des: float
    ) -> tuple[float, Mode]:
        """Every control step Δt_c while the AbV is on the road: its acceleration [m/s²] until
        the next one, from its chainage, speed and own IDM+ acceleration ``a_des``, and the mode
        (``"slow-in"`` or ``"hold"`` impose it; ``"free"``, ``"fast-out"`` leave it to IDM+)."""
        ...

    def assign(self, vehicle: str) -> None:
        """The clock made ``vehicle`` (its SUMO id) the AbV the last dispatch asked for."""
        ...

    def record(self, t_s: float, pos_m: float, v_mps: float, v_cmd: float, mode: str) -> None:
        """Every control step: the AbV's state and the commanded speed (NaN: none)."""
        ...

    def predictions_table(self) -> pd.DataFrame:
        """``predictions.parquet``: ``abv, t_s, shadow_pos_m, shadow_speed_mps, t_ep_s``."""
        ...

    def abv_table(self) -> pd.DataFrame:
        """``abv.parquet``: ``abv, vehicle, t_s, pos_m, speed_mps, v_cmd_mps, mode``."""
        ...

    def dispatch_table(self) -> pd.DataFrame:
        """``abv, vehicle, dispatch_s, dispatch_delay_s`` of every AbV dispatched (the vehicle
        None until it entered; the delay NaN where none applies), for metrics.json; optionally
        ``rank_veh``, the vehicles ahead of it when it entered."""
        ...


BUILTIN_CONTROLLERS: dict[str, Callable[..., Controller]] = {"jad": JADController}
"""The built-in controllers (their names are :data:`jadsumo.scenario.plugins.BUILTIN`'s)."""

PROTOCOL = (
    "awaiting_vehicle",
    "warnings",
    "on_period",
    "acceleration",
    "assign",
    "record",
    "predictions_table",
    "abv_table",
    "dispatch_table",
)
"""The members of :class:`Controller` a plug-in must have."""


def make_controller(
    scenario: Scenario, estimation: PeriodicEstimation, oracle: TwinOracle | None = None
) -> Controller:
    """The controller ``scenario.jad.controller`` names, on the run's estimation (and, for
    ``jad.prediction = "oracle"``, the twin's traffic: ``factory(scenario, estimation,
    oracle)``).

    Raises:
        ScenarioError: an unknown name, or a plug-in without the members of the protocol.
    """
    name = scenario.jad.controller
    factory: Any = BUILTIN_CONTROLLERS.get(name) or load_plugin(
        "jad.controller", name, CONTROLLERS_GROUP
    )
    if not callable(factory):
        raise ScenarioError(f"jad.controller = {name!r}: {factory!r} is not a class")
    ctrl = (
        factory(scenario, estimation) if oracle is None else factory(scenario, estimation, oracle)
    )
    missing = [m for m in PROTOCOL if not hasattr(ctrl, m)]
    if missing:
        raise ScenarioError(
            f"jad.controller = {name!r}: {type(ctrl).__name__} is not a controller "
            f"(missing {', '.join(missing)}; see the Controller protocol)"
        )
    out: Controller = ctrl
    return out
