"""Stop requests that cannot be lost: SIGTERM and Ctrl-C while a command runs.

Python runs a signal handler between two bytecodes of the main thread and raises what it raises
there. Inside a callback from C (numba's compiler notifies its cache through a ctypes callback
while it compiles, which a fresh install does in the first seconds of a run), an exception is
printed as "Exception ignored …" and dropped: the run went on and ended with exit status 0
although it had been told to stop. So :func:`stop_on_signals` installs a handler that remembers
the request before it raises, and the loops that take time (the co-simulation clock's steps, the
re-estimation's periods) call :func:`raise_if_stop_requested`, which raises it again if it was
dropped. The command line then cleans up as for any stop (the run directory stays absent) and
exits 143 (SIGTERM) or 130 (Ctrl-C).

From Python nothing is installed: a program keeps its own handlers, and
:func:`raise_if_stop_requested` does nothing.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["Terminated", "raise_if_stop_requested", "request_stop", "stop_on_signals"]


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C: half-written directories are removed, workers stopped."""


_requested: list[int] = []  # the signal numbers received and not yet raised where they count


def _stop(signum: int) -> KeyboardInterrupt:
    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def request_stop(signum: int, frame: FrameType | None) -> None:
    """The signal handler: remember the request, then raise it (:class:`Terminated` for
    SIGTERM, :class:`KeyboardInterrupt` for SIGINT)."""
    _requested.append(signum)
    raise _stop(signum)


def raise_if_stop_requested() -> None:
    """Raise a stop request that a C callback swallowed (once; a no-op if there is none)."""
    if _requested:
        signum = _requested[0]
        _requested.clear()
        raise _stop(signum)


@contextmanager
def stop_on_signals() -> Iterator[None]:
    """Handle SIGTERM and SIGINT with :func:`request_stop` inside the block; restore the
    previous handlers and forget unraised requests after it. SIGINT is taken over only from
    Python's default handler (a user's own, or SIG_IGN in a worker, is kept)."""
    previous = {signal.SIGTERM: signal.signal(signal.SIGTERM, request_stop)}
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        previous[signal.SIGINT] = signal.signal(signal.SIGINT, request_stop)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        _requested.clear()
