"""Stop a run at its next safe point when a signal asks it to, instead of dying where it stands.

A signal handler that raises (Python's default for SIGINT) can fire anywhere: inside a
matplotlib callback, between XLA calls a second thread is making, halfway through a write.
The command line instead installs `stop_on_signals`, whose handler only records the request;
the run's loops call `check()` where stopping loses nothing but the unfinished step (between
learner calls, table rounds, Monte Carlo batches, figures), and `check()` raises `Interrupted`
there. Finished levels are already checkpointed, so the same command continues the run and
gives the uninterrupted numbers bit for bit.

A second signal while the first is pending ends the process at once (the user insists).

Without `stop_on_signals` nothing is ever requested: `check()` is a no-op, and importing this
module changes nothing in the process.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator

_lock = threading.Lock()
_requested: list[int] = []  # the signal numbers received, in order
_phase = ["starting"]  # what the run is doing, for the message (set by the main thread)
_on_second: list[Callable[[int], None]] = []


class Interrupted(BaseException):
    """A stop asked for by a signal, raised at a safe point.

    A BaseException, like KeyboardInterrupt, so that no `except Exception` on the way turns it
    into an ordinary failure. `signum` is the first signal received; `phase` is what the run was
    doing when it stopped.
    """

    def __init__(self, signum: int, phase: str):
        super().__init__(f"{signal_name(signum)} during {phase}")
        self.signum = signum
        self.phase = phase


def signal_name(signum: int) -> str:
    """'SIGINT' for 2, and so on."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def requested() -> int | None:
    """The first signal that asked this process to stop, or None."""
    with _lock:
        return _requested[0] if _requested else None


def request(signum: int) -> None:
    """Ask the run to stop at its next safe point (what the handler does)."""
    with _lock:
        _requested.append(int(signum))


def check() -> None:
    """Raise `Interrupted` if a stop was requested; otherwise nothing. Call only at safe points."""
    signum = requested()
    if signum is not None:
        raise Interrupted(signum, _phase[0])


def current_phase() -> str:
    """What the run is doing now, as the last `phase` said."""
    return _phase[0]


@contextlib.contextmanager
def phase(name: str) -> Iterator[None]:
    """Name what the run is doing (for the stop message); a safe point on entry and on exit."""
    previous, _phase[0] = _phase[0], name
    try:
        check()
        yield
        check()
    finally:
        _phase[0] = previous


def _handler(signum: int, frame) -> None:  # noqa: ARG001  the signal module's signature
    with _lock:
        first = not _requested
        _requested.append(signum)
    if not first:  # asked twice: stop now; finished checkpoints are complete files already
        for fn in _on_second:
            fn(signum)
        sys.stderr.write(f"multires_q: {signal_name(signum)} again: stopping now "
                         "(finished levels' checkpoints are kept)\n")
        sys.stderr.flush()
        os._exit(128 + signum)


@contextlib.contextmanager
def stop_on_signals(signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM),
                    on_second: Callable[[int], None] | None = None) -> Iterator[None]:
    """Within the block, `signals` request a stop at the next `check()` instead of acting.

    The previous handlers come back on exit, and the request is cleared, so a library caller
    can run twice in one process. Off the main thread (where Python allows no handler) the
    block runs with the process's handlers as they are.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _handler) for s in signals}
    if on_second is not None:
        _on_second.append(on_second)
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        if on_second is not None:
            _on_second.remove(on_second)
        with _lock:
            _requested.clear()
        _phase[0] = "starting"
