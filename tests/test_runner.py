"""The tick loop: records every period, and stops cleanly on the monitor's first reason."""

from __future__ import annotations

import numpy as np
from mcap.reader import make_reader

from ftcollect.logfile import LogWriter
from ftcollect.collect.tick_loop import TickLoop
from ftcollect.control.safety import SafetyLimits, SafetyMonitor
from ftcollect.sim import GuidingHand, SimRobot


def test_loop_records_and_stops_on_a_push_over_the_force_limit(sphere, tmp_path):
    hand = GuidingHand()
    robot = SimRobot(sphere, hand=hand)
    monitor = SafetyMonitor(sphere.position_limits, sphere.params.velocity_limit, robot.control_period,
                            SafetyLimits(max_force=20.0))
    path = tmp_path / "stop.mcap"
    with robot, LogWriter(path, {}, sphere.joint_names, with_truth=True) as log:
        q = robot.read_state().position
        hold = [(q, np.zeros(6))] * 300
        loop = TickLoop(robot, monitor, log)
        assert loop.run(hold[:100]) == 100 and loop.frames == 100 and loop.stop is None
        hand.set([0.0, 0.0, -40.0])                       # 40 N down: over the 20 N limit
        loop.run(hold[100:])
        assert loop.stop is not None and "F/T magnitude" in loop.stop
        assert 100 <= loop.frames < 110                   # stopped within the servo's response
        assert loop.run(hold) == 0                        # a stopped loop stays stopped
        unrecorded = TickLoop(robot)
        assert unrecorded.run(hold[:10]) == 10 and unrecorded.frames == 0
    with open(path, "rb") as f:
        reader = make_reader(f)
        events = [m.data for _, _, m in reader.iter_messages(topics=["/events"])]
        counts = reader.get_summary().statistics.channel_message_counts
    assert len(events) == 1 and b"safety_stop" in events[0]
    assert max(counts.values()) == loop.frames


def test_a_refused_setpoint_stops_the_loop_with_its_reason_and_a_complete_log(sphere, tmp_path):
    robot = SimRobot(sphere)
    path = tmp_path / "refused.mcap"
    with robot, LogWriter(path, {}, sphere.joint_names, with_truth=True) as log:
        q = robot.read_state().position
        jump = q.copy()
        jump[1] += 0.2                                    # 20 rad/s for one 10 ms period
        loop = TickLoop(robot, None, log)
        ran = loop.run([(q, np.zeros(6))] * 50 + [(jump, None)] + [(q, np.zeros(6))] * 50)
        assert ran == 50 and loop.frames == 50
        assert loop.stop is not None and loop.stop.startswith("setpoint refused: setpoint step for joint2")
        assert np.abs(robot.read_state().position - q).max() < 1e-4      # held where it was
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        events = [m.data for _, _, m in reader.iter_messages(topics=["/events"])]
    assert len(events) == 1 and b"setpoint_refused" in events[0] and b"velocity limit" in events[0]
