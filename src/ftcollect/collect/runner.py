"""The tick loop every recipe runs: read state, compute setpoint, send, step, record.

`TickLoop(robot, monitor, log)` executes setpoints period by period under the safety
monitor and records each sample; `run(setpoints)` takes any iterable of (q, qd) so that a
recipe can feed planned trajectories (fsds), or setpoints computed from the last state
by a controller (the contact recipes), through the same loop. Without a log it only moves
the robot (an unrecorded approach).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ftcollect.logfile import LogWriter
from ftcollect.control.safety import SafetyMonitor
from ftcollect.errors import SetpointError
from ftcollect.robot import GroundTruth, Robot, RobotState


def stamp_ns(stamp: float) -> int:
    """Robot time (s) as the integer nanoseconds of a log."""
    return int(round(stamp * 1e9))


class TickLoop:
    """Run setpoints on a robot; stop on the monitor's first reason, or on a setpoint the
    robot refuses (kept in `stop`)."""

    def __init__(self, robot: Robot, monitor: SafetyMonitor | None = None,
                 log: LogWriter | None = None, reference: np.ndarray | None = None) -> None:
        self.robot = robot
        self.monitor = monitor
        self.log = log
        # the recipe's reference wrench (6,), updated in place by the recipe: each recorded
        # frame logs the reference that was in force during the period leading to it
        self.reference = reference
        self.frames = 0
        self.stop: str | None = None
        self._truth = robot.true_external_wrench if isinstance(robot, GroundTruth) else None

    @property
    def state(self) -> RobotState:
        return self.robot.read_state()

    def run(self, setpoints: Iterable[tuple[np.ndarray, np.ndarray | None]], limit: int | None = None) -> int:
        """Execute (q, qd) setpoints; record each sample when there is a log. Returns how
        many periods ran; stops early at `limit` recorded frames or on a safety stop."""
        if self.stop is not None:
            return 0
        # bound methods looked up once: this is the hot path of every recipe
        send, step, read = self.robot.send_setpoint, self.robot.step, self.robot.read_state
        check = self.monitor.check if self.monitor is not None else None
        write = self.log.write_values if self.log is not None else None
        reference = self.reference if self.log is not None else None
        truth = self._truth
        frames = self.frames
        end = -1 if limit is None else limit
        if frames == end:
            return 0
        ran = 0
        for q, qd in setpoints:
            try:
                send(q, qd)
            except SetpointError as exc:
                # the robot refuses it (beyond a joint's limits, too fast): it holds where it
                # was, and the recipe stops here as on a safety stop, its log complete
                self.stop = f"setpoint refused: {exc}"
                if self.log is not None:
                    self.log.event(stamp_ns(read().stamp), "setpoint_refused", reason=str(exc))
                break
            step()
            ran += 1
            s = read()
            if check is not None:
                reason = check(s)
                if reason is not None:
                    self.stop = reason
                    if self.log is not None:
                        self.log.event(stamp_ns(s.stamp), "safety_stop", reason=reason)
                    break
            if write is not None:
                t = int(round(s.stamp * 1e9))
                # the reference this period's command was computed with (the recipe changes
                # it only when computing the next); the log copies it
                write(t, s.position, s.current, s.wrench, q, qd if qd is not None else np.zeros_like(q),
                      truth() if truth is not None else None, reference)
                frames += 1
                if frames == end:
                    break
        self.frames = frames
        return ran
