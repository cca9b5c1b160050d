"""The driver parameters in force over time: the base [driver] and its mid-run changes."""

from __future__ import annotations

import pytest

from jadsumo.scenario.loading import load_scenario
from jadsumo.truth.drivers import driver_at, driver_schedule

RAIN = [
    "driver.change_at_s=[1200.0, 4800.0]",
    "driver.T_after_s=[1.4, 1.3]",
    "driver.v_des_after_mps=[24.3, 25.0]",
]


def test_the_schedule_starts_from_the_base_and_adds_each_change() -> None:
    s = load_scenario("default", RAIN)
    sched = driver_schedule(s)
    assert [k for k, _ in sched] == [0, 120000, 480000]  # truth steps of 0.01 s
    assert sched[0][1] == s.driver
    assert [(p.T_s, p.v_des_mps) for _, p in sched] == [(1.2, 27.0), (1.4, 24.3), (1.3, 25.0)]
    assert {p.alpha_mps2 for _, p in sched} == {1.25}  # the other parameters stay


@pytest.mark.parametrize(
    ("t_s", "v_des"),
    [(0.0, 27.0), (1199.9, 27.0), (1200.0, 24.3), (4799.9, 24.3), (4800.0, 25.0), (7200.0, 25.0)],
)
def test_driver_at_follows_the_changes(t_s: float, v_des: float) -> None:
    assert driver_at(load_scenario("default", RAIN), t_s).v_des_mps == v_des


def test_without_changes_the_base_holds_all_run() -> None:
    s = load_scenario("default")
    assert driver_at(s, 0.0) == driver_at(s, 7000.0) == s.driver
