"""The estimators by name: ``estimation.method`` to the class the run instantiates.

The built-ins are :data:`BUILTIN_ESTIMATORS` (``"ekf"``, ``"enkf"``, ``"open-loop"``); any other
name is an entry point of the group ``jadsumo.estimators`` or a ``"package.module:Class"``
string, resolved by :func:`jadsumo.scenario.plugins.load_plugin` (the scenario's validation
has already checked the name, :func:`jadsumo.scenario.plugins.check_plugin`).

Every estimator is built the same way, ``factory(grid, theta0, layout, config, rho0)`` (SI
units; :class:`~jadsumo.estimation.ctm.CTMGrid`, the initial θ, the
:class:`~jadsumo.estimation.observation.LoopLayout`, the
:class:`~jadsumo.estimation.config.EstimationConfig` with the scenario's seed and ensemble
size, the initial densities or None for an empty road), and must provide the
:class:`~jadsumo.estimation.base.Estimator` protocol; the docs' plug-ins page has a worked
example.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numpy.typing import ArrayLike

from jadsumo.estimation.base import Estimator, OpenLoopEstimator
from jadsumo.estimation.config import EstimationConfig
from jadsumo.estimation.ctm import CTMGrid
from jadsumo.estimation.ekf import EKFEstimator
from jadsumo.estimation.enkf import EnKFEstimator
from jadsumo.estimation.observation import LoopLayout
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.plugins import ESTIMATORS_GROUP, available, load_plugin

__all__ = [
    "BUILTIN_ESTIMATORS",
    "PROTOCOL",
    "available_estimators",
    "estimator_factory",
    "make_estimator",
]

BUILTIN_ESTIMATORS: dict[str, Callable[..., Estimator]] = {
    "ekf": EKFEstimator,
    "enkf": EnKFEstimator,
    "open-loop": OpenLoopEstimator,
}
"""The built-in estimators (their names are :data:`jadsumo.scenario.plugins.BUILTIN`'s)."""

PROTOCOL = (
    "forecast",
    "analyse",
    "time_s",
    "densities",
    "theta",
    "density_sd",
    "theta_sd",
    "covariance",
)
"""The members of :class:`~jadsumo.estimation.base.Estimator` a plug-in must have."""


def available_estimators() -> list[str]:
    """The built-in names, then the installed entry points' names."""
    return available(ESTIMATORS_GROUP)


def estimator_factory(method: str) -> Callable[..., Estimator]:
    """The class (or factory) ``method`` names.

    Raises:
        ScenarioError: an unknown name, or a plug-in that cannot be loaded or is not callable.
    """
    if method in BUILTIN_ESTIMATORS:
        return BUILTIN_ESTIMATORS[method]
    obj: Any = load_plugin("estimation.method", method, ESTIMATORS_GROUP)
    if not callable(obj):
        raise ScenarioError(f"estimation.method = {method!r}: {obj!r} is not a class")
    factory: Callable[..., Estimator] = obj
    return factory


def make_estimator(
    method: str,
    grid: CTMGrid,
    theta0: ArrayLike,
    layout: LoopLayout,
    config: EstimationConfig,
    rho0: ArrayLike | None = None,
) -> Estimator:
    """The estimator ``method`` names, built on the grid, θ_0, loops and settings.

    Raises:
        ScenarioError: an unknown name, or a plug-in without the members of the protocol.
    """
    est = estimator_factory(method)(grid, theta0, layout, config, rho0)
    missing = [name for name in PROTOCOL if not hasattr(est, name)]
    if missing:
        raise ScenarioError(
            f"estimation.method = {method!r}: {type(est).__name__} is not an estimator "
            f"(missing {', '.join(missing)}; see the Estimator protocol)"
        )
    return est
