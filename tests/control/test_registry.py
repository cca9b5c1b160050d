"""The controllers by name: ``jad.controller`` is the built-in JAD controller by default, a
third-party one by ``package.module:Class``, and a bad name is the one-line error."""

from __future__ import annotations

import pytest

from jadsumo.control.controller import JADController
from jadsumo.control.registry import PROTOCOL, make_controller
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario
from tests.plugins.idm_controller import IDMOnly

JAD = ["jad.abv=true", "jad.enabled=true"]


def test_the_default_is_the_jad_controller_and_has_the_protocol() -> None:
    s = load_scenario("default", JAD)
    assert s.jad.controller == "jad"
    ctrl = make_controller(s, PeriodicEstimation(s))
    assert type(ctrl) is JADController
    assert all(hasattr(ctrl, name) for name in PROTOCOL)


def test_a_third_party_controller_by_module_and_class() -> None:
    s = load_scenario("default", [*JAD, "jad.controller='tests.plugins.idm_controller:IDMOnly'"])
    ctrl = make_controller(s, PeriodicEstimation(s))
    assert isinstance(ctrl, IDMOnly)
    assert ctrl.acceleration(100.0, 500.0, 20.0, 0.3) == (0.3, "free")


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("jadd", "jad.controller = 'jadd': must be one of 'jad', an entry point of the group "
         "'jadsumo.controllers' or 'package.module:Class'; did you mean 'jad'?"),
        ("tests.plugins.idm_controller:Nope", "jad.controller = 'tests.plugins.idm_controller:Nope"
         "': module 'tests.plugins.idm_controller' has no 'Nope'"),
    ],
)  # fmt: skip
def test_a_bad_controller_name_is_one_line(name: str, message: str) -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("default", [f"jad.controller='{name}'"])
    assert message in str(err.value) and "\n" not in str(err.value)
