"""Ctrl-C and SIGTERM stop a run under control, never in the middle of a period.

Inside `handle_signals()` SIGINT and SIGTERM only record the request (`requested()`); the
tick loop looks at it once a period (`check()`) and raises `Interrupted` at the period's
boundary. The episode then ends as it would on a safety stop: the robot holds its last
setpoint, the log gets RECIPE_end with stop "interrupted" and is closed whole and renamed,
and an episode that has recorded no frame yet leaves no file. An episode not yet begun is
not begun. Worker processes install the same handler, so a signal sent to the process
group (Ctrl-C in a terminal) or only to the parent (which passes it on: `forward`) stops
every open episode the same way. A second signal to the run's own process stops it at once
(`os._exit`, after killing the workers): the open logs then stay NAME.mcap.active with
every full chunk, as after a SIGKILL — except on a real arm (`refuse_abort`), whose
controlled stop is never cut short.

A signal arriving while the handler is not installed has Python's default effect.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from types import FrameType

from ftcollect.errors import Interrupted

SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_STATUS = {"SIGINT": 130, "SIGTERM": 143}       # 128 + the signal's number, as a shell reports it

_requested: str | None = None                         # the name of the first signal received
_escalate = False                                     # a second signal aborts (the run's own process)
_on_abort: list[Callable[[], None]] = []              # what an abort does first (kill the workers)
_no_abort: str | None = None                          # why a second signal must not abort (a real arm)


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
        if _escalate:
            sys.stderr.write(f"\n{_requested}: stopping at the next control period (again: stop at once)\n")
            sys.stderr.flush()
        return
    if not _escalate:
        return                  # a worker: the parent passes signals on more than once
    if _no_abort is not None:   # a real arm: its controlled stop runs to the end
        sys.stderr.write(f"\n{signal.Signals(signum).name} again: {_no_abort}\n")
        sys.stderr.flush()
        return
    # a second signal: the user wants out now. The open logs stay NAME.mcap.active with
    # every full chunk on disk (each is flushed when full), for recover or convert
    for abort in _on_abort:
        abort()
    sys.stderr.write(f"\n{signal.Signals(signum).name} again: stopped now; the open logs stay NAME.mcap.active "
                     "with their full chunks (`ftcollect recover` or `convert` salvages them)\n")
    sys.stderr.flush()
    os._exit(128 + signum)


def install(*, escalate: bool) -> None:
    """Record SIGINT and SIGTERM from now on; `escalate`: a second one aborts at once (the
    process that runs the run; a worker's initializer passes False). A signal this process
    was started ignoring (SIG_IGN, e.g. SIGINT of a background job) stays ignored."""
    global _escalate
    _escalate = escalate
    for s in SIGNALS:
        if signal.getsignal(s) is not signal.SIG_IGN:
            signal.signal(s, _record)


def refuse_abort(reason: str | None) -> None:
    """From now on (until handle_signals() ends) a second signal does not abort; it says
    `reason` instead (a real arm: stopping it under control must not be cut short; the
    emergency stop is the person's). None: a second signal aborts again."""
    global _no_abort
    _no_abort = reason


def on_abort(hook: Callable[[], None] | None) -> None:
    """What an abort (a second signal) does before the process exits; None: nothing."""
    _on_abort.clear()
    if hook is not None:
        _on_abort.append(hook)


@contextmanager
def handle_signals(*, escalate: bool = True) -> Iterator[None]:
    """Record SIGINT and SIGTERM while inside; the previous handlers are put back after.
    Nested use keeps the outer one's state; off the main thread (where Python cannot set
    handlers) it does nothing. `escalate`: a second signal aborts (as install's); False in
    a task of a distributed run, which its driver stops (distributed/executor.py)."""
    global _requested
    if _record in (signal.getsignal(s) for s in SIGNALS) or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    _requested = None
    install(escalate=escalate)
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _requested = None
        on_abort(None)
        refuse_abort(None)


def forward(pids: Iterable[int | None], sig: signal.Signals) -> None:
    """Pass a stop request on to worker processes (a signal may have reached this one only)."""
    for pid in pids:
        if pid is None:
            continue
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass                    # already gone
