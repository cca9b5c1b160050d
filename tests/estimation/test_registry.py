"""The estimators by name: the built-ins, a third-party plug-in by ``package.module:Class`` and
by entry point, and the one-line errors of a bad name (exit status 2)."""

from __future__ import annotations

from importlib.metadata import EntryPoint
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from jadsumo.cli.commands import main
from jadsumo.estimation.base import OpenLoopEstimator
from jadsumo.estimation.enkf import EnKFEstimator
from jadsumo.estimation.periodic import PeriodicEstimation
from jadsumo.estimation.registry import BUILTIN_ESTIMATORS, available_estimators
from jadsumo.scenario import plugins
from jadsumo.scenario.errors import ScenarioError
from jadsumo.scenario.loading import load_scenario
from jadsumo.scenario.plugins import BUILTIN, ESTIMATORS_GROUP
from tests.plugins.direct_insertion import DirectInsertion

ROOT = Path(__file__).resolve().parents[2]
SPEC = "tests.plugins.direct_insertion:DirectInsertion"


def _method(name: str) -> PeriodicEstimation:
    return PeriodicEstimation(load_scenario("default", [f"estimation.method='{name}'"]))


def test_the_builtins_are_the_scenarios_names() -> None:
    assert list(BUILTIN_ESTIMATORS) == list(BUILTIN[ESTIMATORS_GROUP])
    assert available_estimators()[:3] == ["ekf", "enkf", "open-loop"]
    assert isinstance(_method("enkf").estimator, EnKFEstimator)
    assert isinstance(_method("open-loop").estimator, OpenLoopEstimator)


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("ekff", "estimation.method = 'ekff': must be one of 'ekf', 'enkf', 'open-loop', an "
         "entry point of the group 'jadsumo.estimators' or 'package.module:Class'; did you "
         "mean 'ekf'?"),
        ("EnKF", "did you mean 'enkf'?"),
        ("no_such_pkg.mod:Est", "estimation.method = 'no_such_pkg.mod:Est': cannot import module "
         "'no_such_pkg.mod' (No module named 'no_such_pkg')"),
        ("tests.plugins.direct_insertion:Nope", "module 'tests.plugins.direct_insertion' has no "
         "'Nope'"),
    ],
)  # fmt: skip
def test_a_bad_name_is_one_line_naming_the_field(name: str, message: str) -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("default", [f"estimation.method='{name}'"])
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_bad_name_on_the_command_line_is_exit_status_2(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["show", "default", "--set", "estimation.method='ukf'"]) == 2
    err = capsys.readouterr().err.strip()
    assert "estimation.method = 'ukf': must be one of 'ekf', 'enkf', 'open-loop'" in err
    assert len(err.splitlines()) == 1


def test_a_third_party_estimator_by_module_and_class() -> None:
    """The worked example of docs/plugins.md, run period by period like in a run."""
    est = _method(SPEC)
    assert isinstance(est.estimator, DirectInsertion)
    m = est.layout.n_loops
    occ = np.full(m, 6.0)  # % → 15 veh/km in each loop's cell
    occ[3] = np.nan  # a dead loop is left out
    est.period(60.0, np.full(m, 1200.0), occ)
    rho = est.estimator.densities
    cells = est.layout.occupancy_cell(est.grid.n_cells)
    np.testing.assert_allclose(rho[np.delete(cells, 3)], 0.06 / 4.0)  # L = driver.length_m
    assert rho[cells[3]] < 0.01
    table = est.estimates_table()
    assert table["density_sd_veh_km"].isna().all() and len(est.records) == 1


def test_the_worked_example_is_the_tested_module() -> None:
    page = (ROOT / "docs" / "plugins.md").read_text("utf-8")
    source = (ROOT / "tests" / "plugins" / "direct_insertion.py").read_text("utf-8")
    assert source.strip() in page


def _fake_entry_points(**found: str) -> Any:
    def entry_points(group: str) -> list[EntryPoint]:
        return [EntryPoint(n, v, group) for n, v in found.items() if group == ESTIMATORS_GROUP]

    return entry_points


def test_a_third_party_estimator_by_entry_point(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(plugins, "entry_points", _fake_entry_points(direct=SPEC))
    assert available_estimators() == ["ekf", "enkf", "open-loop", "direct"]
    assert isinstance(_method("direct").estimator, DirectInsertion)
    with pytest.raises(ScenarioError, match=r"'direcct': must be one of .*'direct'.*did you mean"):
        _method("direcct")


def test_a_plugin_that_does_not_load_or_is_no_estimator(monkeypatch: pytest.MonkeyPatch) -> None:
    fake = _fake_entry_points(broken="no_such_pkg:X", nothing="tests.plugins:__name__")
    monkeypatch.setattr(plugins, "entry_points", fake)
    with pytest.raises(ScenarioError, match=r"the entry point 'no_such_pkg:X' .* does not load"):
        _method("broken")
    with pytest.raises(ScenarioError, match=r"'tests.plugins' is not a class"):
        _method("nothing")
    with pytest.raises(ScenarioError, match=r"object is not an estimator \(missing forecast"):
        _method("tests.estimation.test_registry:not_an_estimator")


def not_an_estimator(*args: object) -> object:
    """Built like an estimator, but without any of the protocol's members."""
    return object()
