"""The tick loop every recipe runs: send the setpoint, step one period, read the state,
check it, record it.

`TickLoop(robot, monitor, log, reference, frames)` executes setpoints period by period under
the safety monitor and records each sample; `run(setpoints)` takes any iterable of (q, qd)
so that a recipe can feed planned trajectories or setpoints a controller computes from the
last state through the same loop. The loop knows when the episode is done (`done`): its
frames are recorded, or it stopped (a safety stop, a refused setpoint). Without a log it
only moves the robot (an unrecorded approach). Its `observers` are called with every state
it records, in order (an experiment's online estimators: one step per recorded period). A
Ctrl-C or SIGTERM (collect/interrupt.py) raises Interrupted at the next period's boundary.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from ftcollect.collect import interrupt
from ftcollect.control.safety import SafetyMonitor
from ftcollect.errors import Interrupted, SetpointError
from ftcollect.logfile import LogWriter
from ftcollect.robot import GroundTruth, Robot, RobotState, Streaming


# frames recorded by this process's tick loops, shared with the run's parent for its progress
# display (pool.py sets it: a multiprocessing.Value("q")); None: not counted
recorded: Any = None


def stamp_ns(stamp: float) -> int:
    """Robot time (s) as the integer nanoseconds of a log."""
    return int(round(stamp * 1e9))


class TickLoop:
    """Run setpoints on a robot; stop on the monitor's first reason, or on a setpoint the
    robot refuses (kept in `stop`), or once `frames` frames are recorded."""

    def __init__(self, robot: Robot, monitor: SafetyMonitor | None = None, log: LogWriter | None = None,
                 reference: np.ndarray | None = None, frames: int | None = None) -> None:
        self.robot = robot
        self.monitor = monitor
        self.log = log
        # the recipe's reference wrench (6,), updated in place by the recipe: each recorded
        # frame logs the reference that was in force during the period leading to it
        self.reference = reference
        self.limit = frames                # frames to record; None: as many as the setpoints give
        self.frames = 0
        self.stop: str | None = None
        self._truth = robot.true_external_wrench if isinstance(robot, GroundTruth) else None
        self._pause = robot.pause if isinstance(robot, Streaming) else None
        self._held = robot.held if isinstance(robot, Streaming) else None
        # called with each recorded state after it is written (only where there is a log)
        self.observers: list[Callable[[RobotState], None]] = []

    @property
    def done(self) -> bool:
        """The episode is over: stopped, or its frames are recorded."""
        return self.stop is not None or self.frames == self.limit

    def event(self, name: str, **fields: object) -> None:
        """A phase change on /events, stamped with the latest sample."""
        if self.log is not None:
            self.log.event(stamp_ns(self.robot.read_state().stamp), name, **fields)

    def run(self, setpoints: Iterable[tuple[np.ndarray, np.ndarray | None]]) -> int:
        """Execute (q, qd) setpoints; record each sample when there is a log. Returns how
        many periods ran; stops early when the episode is done. A real robot that must be
        fed every period (robot.Streaming) is told when the run ends, so that it holds the
        arm itself while the recipe plans or waits."""
        if self.done:
            return 0
        try:
            return self._run(setpoints)
        finally:
            if self._pause is not None:
                self._pause()

    def _run(self, setpoints: Iterable[tuple[np.ndarray, np.ndarray | None]]) -> int:
        # the per-period path of every recipe: its bound methods are looked up once
        send, step, read = self.robot.send_setpoint, self.robot.step, self.robot.read_state
        check = self.monitor.check if self.monitor is not None else None
        write = self.log.write_values if self.log is not None else None
        reference = self.reference if self.log is not None else None
        truth = self._truth
        frames = self.frames
        end = -1 if self.limit is None else self.limit
        ran = 0
        held = self._held
        stop_requested = interrupt.requested
        observers = self.observers
        for q, qd in setpoints:
            if stop_requested() is not None:
                self._advance(frames)
                raise Interrupted(stop_requested() or "SIGINT")
            try:
                send(q, qd)
            except SetpointError as exc:
                # the robot refuses it (beyond a joint's limits, too fast): it holds where it
                # was, and the recipe stops here as on a safety stop, its log complete
                self.stop = f"setpoint refused: {exc}"
                self.event("setpoint_refused", reason=str(exc))
                break
            step()
            ran += 1
            if held is not None:
                # the cycles a real driver held the arm by itself while the recipe paused (it
                # planned, or waited for the operator): recorded first, in their order
                frames, over = self._record_held(held(), frames, end)
                if over:
                    break
            s = read()
            if check is not None:
                reason = check(s)
                if reason is not None:
                    self.stop = reason
                    self.event("safety_stop", reason=reason)
                    break
            if write is not None:
                # the reference this period's command was computed with (the recipe changes
                # it only when computing the next); the log copies it
                write(stamp_ns(s.stamp), s.position, s.current, s.wrench, q,
                      qd if qd is not None else np.zeros_like(q), truth() if truth is not None else None,
                      reference, None if s.wrench_stamp is None else stamp_ns(s.wrench_stamp))
                frames += 1
                for observe in observers:
                    observe(s)
                if frames == end:
                    break
        self._advance(frames)
        return ran

    def _record_held(self, samples: Sequence[tuple[RobotState, np.ndarray]], frames: int, end: int
                     ) -> tuple[int, bool]:
        """Check and record (when there is a log) a driver's held cycles; (frames, whether
        the episode ended among them)."""
        for s, q in samples:
            if self.monitor is not None:
                reason = self.monitor.check(s)
                if reason is not None:
                    self.stop = reason
                    self.event("safety_stop", reason=reason)
                    return frames, True
            if self.log is not None:
                self.log.write_values(stamp_ns(s.stamp), s.position, s.current, s.wrench, q, np.zeros_like(q), None,
                                      self.reference, None if s.wrench_stamp is None else stamp_ns(s.wrench_stamp))
                frames += 1
                for observe in self.observers:
                    observe(s)
                if frames == end:
                    return frames, True
        return frames, False

    def _advance(self, frames: int) -> None:
        if recorded is not None and frames > self.frames:
            with recorded.get_lock():
                recorded.value += frames - self.frames
        self.frames = frames
