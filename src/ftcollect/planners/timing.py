"""Time parametrization with Ruckig: joint paths -> trajectories sampled at the control period.

The community edition of Ruckig has no intermediate waypoints, so a multi-waypoint path is
timed by stopping at each waypoint: every segment runs from rest to rest with phase
synchronization, which keeps all joints on the straight joint-space segment the planner
validated for collisions (online retargeting would cut corners off the checked path).
After path simplification a plan has few waypoints, so the stops are few and short at the
low speeds of data collection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory as RuckigTrajectory

from ftcollect.errors import TimingError
from ftcollect.robots.params import RobotParams



@dataclass(frozen=True)
class JointLimits:
    """Kinematic limits per joint: velocity rad/s, acceleration rad/s^2, jerk rad/s^3."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    @classmethod
    def low_speed(cls, params: RobotParams, fraction: float = 0.1,
                  jerk_time: float = 0.1) -> JointLimits:
        """The paper's low-speed regime: `fraction` of the robot's velocity and acceleration
        limits (default 10 %: 0.26-0.63 rad/s, 1.7-3.4 rad/s^2 on the VS060), and a jerk
        that builds that acceleration in `jerk_time` seconds."""
        if not 0.0 < fraction <= 1.0 or jerk_time <= 0.0:
            raise TimingError(f"low-speed limits need 0 < fraction <= 1 and jerk_time > 0, got "
                              f"fraction={fraction}, jerk_time={jerk_time}")
        acc = fraction * params.acceleration_limit
        return cls(velocity=fraction * params.velocity_limit, acceleration=acc, jerk=acc / jerk_time)


@dataclass(frozen=True)
class JointTrajectory:
    """Samples of a timed trajectory: t (k,) s, q (k, n) rad, qd (k, n) rad/s, qdd (k, n)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0


def time_parametrize(waypoints: np.ndarray, limits: JointLimits, period: float) -> JointTrajectory:
    """Rest-to-rest Ruckig segments through `waypoints` (k, n), sampled every `period` s.

    The first sample is at t = period (the start is where the robot already is); the last
    is the final waypoint, at rest.
    """
    waypoints = np.asarray(waypoints, dtype=float)
    if waypoints.ndim != 2 or len(waypoints) < 2:
        raise TimingError(f"a path needs at least two waypoints of shape (n,), got {waypoints.shape}")
    for name in ("velocity", "acceleration", "jerk"):
        value = getattr(limits, name)
        if value.shape != (waypoints.shape[1],) or not np.all(value > 0):
            raise TimingError(f"{name} limits must be {waypoints.shape[1]} positive values, got {value}")
    n = waypoints.shape[1]
    otg = Ruckig(n)
    segments = []
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        if np.array_equal(a, b):
            continue
        inp = InputParameter(n)
        inp.current_position = a.tolist()
        inp.target_position = b.tolist()
        inp.max_velocity = limits.velocity.tolist()
        inp.max_acceleration = limits.acceleration.tolist()
        inp.max_jerk = limits.jerk.tolist()
        inp.synchronization = Synchronization.Phase
        traj = RuckigTrajectory(n)
        result = otg.calculate(inp, traj)
        if result not in (Result.Working, Result.Finished):
            raise TimingError(f"Ruckig could not time the segment {np.round(a, 4).tolist()} -> "
                              f"{np.round(b, 4).tolist()}: {result}")
        segments.append(traj)
    total = sum(s.duration for s in segments)
    count = max(1, int(np.ceil(total / period - 1e-9)))
    t = np.arange(1, count + 1) * period
    q, qd, qdd = (np.empty((count, n)) for _ in range(3))
    starts = np.cumsum([0.0] + [s.duration for s in segments])
    # each segment's samples: those after its start (the first segment from t = period)
    first = np.searchsorted(t, starts[:-1], side="right")
    last = np.searchsorted(t, starts[1:], side="right")
    last[-1] = count if segments else 0
    for seg, traj in enumerate(segments):
        rows = slice(int(first[seg]), int(last[seg]))
        _sample_segment(traj, t[rows] - starts[seg], q[rows], qd[rows], qdd[rows])
    if segments:
        q[-1], qd[-1], qdd[-1] = waypoints[-1], 0.0, 0.0     # end exactly at rest on the goal
    else:
        q[:], qd[:], qdd[:] = waypoints[-1], 0.0, 0.0
    return JointTrajectory(t=t, q=q, qd=qd, qdd=qdd)


def _sample_segment(traj: RuckigTrajectory, local: np.ndarray, q: np.ndarray, qd: np.ndarray,
                    qdd: np.ndarray) -> None:
    """Fill q, qd, qdd (k, n) at `local` times (s from the segment start).

    A phase-synchronized rest-to-rest segment has the same seven jerk phases on every joint,
    so the piecewise-cubic position is evaluated for all samples and joints in numpy; other
    segments fall back to Ruckig's at_time per sample."""
    local = np.minimum(local, traj.duration)
    profiles = traj.profiles[0]
    phases = np.array([pr.t for pr in profiles])
    braking = any(pr.brake.duration > 0 for pr in profiles)
    if not braking and np.allclose(phases, phases[0], rtol=0, atol=1e-12):
        edges = np.concatenate([[0.0], np.cumsum(phases[0])])
        k = np.clip(np.searchsorted(edges, local, side="right") - 1, 0, 6)
        dt = (local - edges[k])[:, None]
        j = np.array([pr.j for pr in profiles]).T[k]          # (samples, joints)
        a = np.array([pr.a for pr in profiles]).T[k]
        v = np.array([pr.v for pr in profiles]).T[k]
        p = np.array([pr.p for pr in profiles]).T[k]
        q[:] = p + dt * (v + dt * (a / 2 + dt * j / 6))
        qd[:] = v + dt * (a + dt * j / 2)
        qdd[:] = a + dt * j
        return
    for i, tl in enumerate(local):
        q[i], qd[i], qdd[i] = traj.at_time(float(tl))
