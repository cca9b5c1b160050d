"""process_map: the results of the calls in the order of their arguments, in this process or
``jobs`` worker processes, the same either way; a worker's exception reaches the caller."""

from __future__ import annotations

import operator
import os

import pytest

from jadsumo.experiments.start_method import process_map


def test_results_keep_the_arguments_order_in_processes_as_in_this_one() -> None:
    a, b = [7.0, 1.0, 3.0, 10.0, 5.0], [2.0, 4.0, 8.0, 16.0, 32.0]
    expected = [x / y for x, y in zip(a, b, strict=True)]
    assert process_map(operator.truediv, a, b, jobs=1) == expected
    assert process_map(operator.truediv, a, b, jobs=2) == expected


def test_the_calls_run_in_other_processes_with_jobs() -> None:
    assert process_map(_pid, [], jobs=2) == []  # no call: no pool
    parent = os.getpid()
    assert set(process_map(_pid, range(4), jobs=2)) != {parent}
    assert set(process_map(_pid, range(4), jobs=1)) == {parent}


def _pid(_: int) -> int:
    return os.getpid()


def test_a_workers_exception_reaches_the_caller() -> None:
    with pytest.raises(ZeroDivisionError):
        process_map(operator.truediv, [1.0, 2.0], [1.0, 0.0], jobs=2)


def test_arguments_of_unequal_length_are_refused() -> None:
    with pytest.raises(ValueError):
        process_map(operator.truediv, [1.0, 2.0], [1.0], jobs=1)
