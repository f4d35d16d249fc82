"""A tap on what the logs of this process write, for a live viewer (`--live`, live/).

A `Tap` is set for the process (`install`; a recipe's worker processes inherit theirs
through collect/pool.py) and every LogWriter opened then hands it what it writes: the
episode's metadata when it opens, its frames, events and its close. The tap never slows
the log: it passes on at most one frame per `interval` seconds of wall-clock time (a
simulated arm runs many times faster than real time; a viewer wants ~30 frames a second),
copied, into a queue that never blocks (a full queue drops the frame, counted in
`dropped`); everything else the writer does is unchanged, so a log is the same bytes with a
tap or without. The queue's reader (live/server.py) is in another thread or process.

Messages on the queue, as tuples: ("open", key, metadata, joint_names, ft_frame,
reference_frame), ("scene", key, mjcf) (the episode's scene, which the viewer draws: the
recipe's Episode hands it on), ("frame", key, t_ns, position, current, wrench, command,
command_velocity, true_wrench, reference), ("values", key, topic, t_ns, values) (a stream
the log does not hold: an experiment's online estimate), ("event", key, t_ns, name,
fields), ("close", key). `key` tells the episodes of a run apart (several workers record at
once).
"""

from __future__ import annotations

import itertools
import os
import queue
import time
from typing import Any

import numpy as np

_current: Tap | None = None
_episodes = itertools.count()


class Tap:
    """Pass what logs write to `sink` (a queue.Queue or multiprocessing Queue: its
    put_nowait), at most one frame per `interval` s."""

    def __init__(self, sink: Any, interval: float = 1 / 30) -> None:
        self.sink = sink
        self.interval = interval
        self.dropped = 0
        self._due = 0.0
        self._sent = False          # the latest frame was passed on (its values go with it)
        self.key: str | None = None  # the episode this process records now (one at a time)

    def _put(self, item: tuple) -> bool:
        try:
            self.sink.put_nowait(item)
            return True
        except (queue.Full, ValueError, OSError):     # full, or the viewer is gone: the log goes on
            self.dropped += 1
            return False

    def opened(self, metadata: dict[str, Any], joint_names: tuple[str, ...], ft_frame: str,
               reference_frame: str) -> str:
        key = f"{os.getpid()}-{next(_episodes)}"
        self._put(("open", key, dict(metadata), tuple(joint_names), ft_frame, reference_frame))
        self._due = 0.0
        self.key = key
        return key

    def frame(self, key: str, t: int, position: np.ndarray, current: np.ndarray, wrench: np.ndarray | None,
              command: np.ndarray, command_velocity: np.ndarray, true_wrench: np.ndarray | None,
              reference: np.ndarray | None) -> None:
        now = time.monotonic()
        if now < self._due:
            self._sent = False
            return
        self._due = now + self.interval

        def copy(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else np.array(a, dtype=float)
        self._sent = self._put(("frame", key, t, copy(position), copy(current), copy(wrench), copy(command),
                                copy(command_velocity), copy(true_wrench), copy(reference)))

    def values(self, key: str, topic: str, t: int, values: np.ndarray) -> None:
        """A stream beside the log's (an estimate), passed on with the frame it belongs to."""
        if self._sent:
            self._put(("values", key, topic, t, np.array(values, dtype=float)))

    def scene(self, key: str, mjcf: str) -> None:
        self._put(("scene", key, mjcf))

    def event(self, key: str, t: int, name: str, fields: dict[str, Any]) -> None:
        self._put(("event", key, t, name, dict(fields)))

    def closed(self, key: str) -> None:
        self._put(("close", key))
        if self.key == key:
            self.key = None


def install(tap: Tap | None) -> None:
    """The tap of this process's logs from now on (None: none)."""
    global _current
    _current = tap


def current() -> Tap | None:
    return _current


def values(topic: str, t: int, data: np.ndarray) -> None:
    """A stream beside the open log's frames (an experiment's estimate), for the viewer only."""
    tap = _current
    if tap is not None and tap.key is not None:
        tap.values(tap.key, topic, t, data)


def scene(mjcf: str) -> None:
    """The open log's scene (its composed MJCF), for the viewer to draw."""
    tap = _current
    if tap is not None and tap.key is not None:
        tap.scene(tap.key, mjcf)
