"""A stop request is never lost: one that a C callback swallowed is raised again at the next
check, as the signal's own exception, and nothing outlives the command that installed it."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator

import pytest

from jadsumo.interrupts import Terminated, raise_if_stop_requested, stop_on_signals


def _swallowed(signum: int) -> None:
    """Deliver ``signum`` where its exception is dropped, as in numba's ctypes cache callback."""
    try:
        os.kill(os.getpid(), signum)
        for _ in range(1000):  # the handler runs here, between two bytecodes
            pass
    except KeyboardInterrupt:
        pass


@pytest.fixture
def python_sigint() -> Iterator[None]:
    """Python's own SIGINT handler, as in a terminal (a background job, CI's included, may
    start with SIGINT ignored, which :func:`stop_on_signals` keeps)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize(("signum", "raised"), [(signal.SIGTERM, Terminated),
                                                (signal.SIGINT, KeyboardInterrupt)])  # fmt: skip
def test_a_swallowed_signal_is_raised_at_the_next_check(
    signum: int, raised: type, python_sigint: None
) -> None:
    with stop_on_signals():
        _swallowed(signum)
        with pytest.raises(raised) as exc:
            raise_if_stop_requested()
        assert type(exc.value) is raised  # SIGINT is not reported as SIGTERM
        raise_if_stop_requested()  # raised once: the check is quiet again


def test_the_signal_itself_raises_where_python_can() -> None:
    with stop_on_signals(), pytest.raises(Terminated):
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):  # the handler runs between two bytecodes
            pass


def test_an_ignored_sigint_stays_ignored() -> None:
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with stop_on_signals():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):
                pass
            raise_if_stop_requested()  # nothing was requested
    finally:
        signal.signal(signal.SIGINT, previous)


def test_nothing_outlives_the_block(python_sigint: None) -> None:
    term, intr = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with stop_on_signals():
        _swallowed(signal.SIGTERM)
    raise_if_stop_requested()  # forgotten with the block
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == (term, intr)


def test_a_users_own_sigint_handler_is_kept() -> None:
    seen: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: seen.append(signum))
    try:
        with stop_on_signals():
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):
                pass
            raise_if_stop_requested()
        assert seen == [signal.SIGINT]
    finally:
        signal.signal(signal.SIGINT, previous)
