"""The safety monitor stops on each limit and says which."""

from __future__ import annotations

import numpy as np

from ftcollect.control.safety import SafetyLimits, SafetyMonitor
from ftcollect.robot import RobotState


def _monitor(**kw) -> SafetyMonitor:
    limits = np.array([[-1.0, 1.0]] * 6)
    return SafetyMonitor(limits, np.full(6, 1.0), 0.01, SafetyLimits(**kw),
                         tip_position=lambda q: q[:3], box=(np.full(3, -0.5), np.full(3, 0.5)))


def _state(q, wrench=None) -> RobotState:
    return RobotState(stamp=0.0, position=np.asarray(q, dtype=float), current=np.zeros(6), wrench=wrench)


def test_walking_into_a_joint_limit_is_caught_on_the_sample_that_crosses_it():
    m = _monitor(workspace_margin=10.0)
    q = np.zeros(6)
    for k in range(300):                              # 0.005 rad per sample toward joint 4's limit
        q = q.copy()
        q[3] += 0.005
        reason = m.check(_state(q))
        if reason:
            break
    assert q[3] > 1.0 and q[3] - 0.005 <= 1.0 + 1e-6
    assert reason == f"joint4 at {q[3]:.4f} rad is beyond its position limits"


def test_velocity_force_and_workspace_breaches():
    m = _monitor()
    assert m.check(_state(np.zeros(6))) is None
    assert "joint2 moved faster" in m.check(_state([0, 0.02, 0, 0, 0, 0]))
    m = _monitor()
    assert "F/T magnitude 200.0 N" in m.check(_state(np.zeros(6), np.array([0, 200.0, 0, 0, 0, 0])))
    m = _monitor(workspace_margin=0.1, workspace_every=1)
    q = np.zeros(6)
    for _ in range(100):
        q = q + np.array([0.009, 0, 0, 0, 0, 0])
        reason = m.check(_state(q))
        if reason:
            break
    assert "left the class workspace" in reason and q[0] > 0.6
