"""Ctrl-C and SIGTERM stop a run under control, never in the middle of a period.

Inside `handle_signals()` SIGINT and SIGTERM only record the request (`requested()`); the
tick loop looks at it once a period (`check()`) and raises `Interrupted` at the period's
boundary. The episode then ends as it would on a safety stop: the robot holds its last
setpoint, the log gets RECIPE_end with stop "interrupted" and is closed whole and renamed,
and an episode that has recorded no frame yet leaves no file. An episode not yet begun is
not begun. Worker processes install the same handler, so a signal sent to the process
group (Ctrl-C in a terminal) or only to the parent (which passes it on: `forward`) stops
every open episode the same way.

A signal arriving while the handler is not installed has Python's default effect.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from types import FrameType

from ftcollect.errors import Interrupted

SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_STATUS = {"SIGINT": 130, "SIGTERM": 143}       # 128 + the signal's number, as a shell reports it

_requested: str | None = None                         # the name of the first signal received


def requested() -> str | None:
    """The signal that asked the run to stop (e.g. "SIGINT"), or None."""
    return _requested


def check() -> None:
    """Raise Interrupted when a stop was asked for (call at a safe point: between periods)."""
    if _requested is not None:
        raise Interrupted(_requested)


def _record(signum: int, frame: FrameType | None) -> None:
    global _requested
    if _requested is None:
        _requested = signal.Signals(signum).name


def install() -> None:
    """Record SIGINT and SIGTERM from now on (a worker process's initializer calls this)."""
    global _requested
    _requested = None
    for s in SIGNALS:
        signal.signal(s, _record)


@contextmanager
def handle_signals() -> Iterator[None]:
    """Record SIGINT and SIGTERM while inside; the previous handlers are put back after.
    Nested use keeps the outer one's state; off the main thread (where Python cannot set
    handlers) it does nothing."""
    global _requested
    if signal.getsignal(signal.SIGINT) is _record or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    install()
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _requested = None


def forward(pids: Iterable[int | None]) -> None:
    """Pass the recorded signal on to worker processes (it may have reached this one only)."""
    if _requested is None:
        return
    for pid in pids:
        if pid is None:
            continue
        try:
            os.kill(pid, signal.Signals[_requested])
        except ProcessLookupError:
            pass                    # already gone
