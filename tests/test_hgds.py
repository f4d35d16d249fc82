"""Hand guiding: the tool follows the hand, stops when it lets go, and stays in its box."""

from __future__ import annotations

import numpy as np
from click.testing import CliRunner

from ftcollect.cli import main
from ftcollect.collect.hgds import GUIDING
from ftcollect.control.admittance import ForceController
from ftcollect.control.wrench import FTWrenchSource
from ftcollect.logfile import read_log
from ftcollect.planners import ArmIK, get_class, load_ik_classes
from ftcollect.robots.model import RobotModel
from ftcollect.sim import GuidingHand, SimRobot


def test_a_constant_pull_moves_the_tool_its_way_and_it_stops_when_released():
    c = get_class(load_ik_classes(None), 1)
    model = RobotModel.load(c.scene("sphere50"))
    hand = GuidingHand()
    with SimRobot(model, start=np.asarray(c.nominal), hand=hand) as robot:
        still = []
        for _ in range(50):                               # the tare: 0.5 s hands off
            robot.step()
            still.append(robot.read_state())
        s = still[-1]
        source = FTWrenchSource.tared(model.tool, np.array([x.wrench for x in still]),
                                      np.array([model.sensor_rotation(x.position) for x in still]))
        fc = ForceController(model, source, GUIDING, robot.control_period,
                             selection=(True, True, True, False, False, False), task_rotation=np.eye(3),
                             bounds=(c.box_min, c.box_max))
        fc.reset(s.position)
        nominal = fc.ik.pose(s.position)
        pull = 6.0 * np.array([0.6, -0.8, 0.0])

        def run(n: int) -> np.ndarray:
            for _ in range(n):
                q, qd = fc.command(robot.read_state(), nominal, np.zeros(6))
                robot.send_setpoint(q, qd)
                robot.step()
            return fc.ik.pose(robot.read_state().position)[1]

        p0 = nominal[1]
        hand.set(pull)
        p1 = run(100)                                    # 1 s at ~ F / D = 6 / 250 = 24 mm/s
        hand.release()
        p2 = run(5)
        p3 = run(100)
    moved = p1 - p0
    direction = moved / np.linalg.norm(moved)
    assert 0.018 < np.linalg.norm(moved) < 0.03
    assert direction @ (pull / np.linalg.norm(pull)) > 0.99          # along the pull
    # released: the virtual mass stops in M / D = 8 ms, after a period or two of motion; then
    # only the F/T noise (0.1 N) and the tare's error move it, at ~0.1 N / D = 0.4 mm/s
    print(f"moved {np.linalg.norm(moved) * 1e3:.1f} mm, after release {np.linalg.norm(p2 - p1) * 1e3:.2f} + "
          f"{np.linalg.norm(p3 - p2) * 1e3:.2f} mm")
    assert np.linalg.norm(p2 - p1) < 0.002 and np.linalg.norm(p3 - p2) < 0.0003


def test_hgds_follows_the_hand_inside_the_class_box_and_converts(tmp_path, seed_offset):
    result = CliRunner().invoke(main, ["hgds", "--ik-class", "1", "--duration", "60s", "--seed", str(2 + seed_offset),
                                       "--out", str(tmp_path / "logs")])
    assert result.exit_code == 0, result.output
    path = next((tmp_path / "logs").glob("hgds_ik1_*.mcap"))
    log = read_log(path)
    assert log.metadata["recipe"] == "hgds"
    c = get_class(load_ik_classes(None), 1)
    ik = ArmIK(RobotModel.load(c.scene("sphere50")))
    _, tip = ik.forward_batch(log.topics["/joint_states"].values[:, :6])
    travel = np.linalg.norm(np.diff(tip, axis=0), axis=1).sum()
    assert travel > 0.5                                   # the hand led it around
    # inside the box; the command stops at its walls, the servo's lag adds < 2 mm
    assert (tip >= c.box_min - 0.002).all() and (tip <= c.box_max + 0.002).all()
    assert len(log.topics["/reference/wrench"].time) == len(tip)
    result = CliRunner().invoke(main, ["convert", str(tmp_path / "logs"), "--name", "hg", "--version", "1.0.0",
                                       "--out", str(tmp_path / "reg")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "reg" / "hg" / "1.0.0" / "data" / "hgds_ik1").is_dir()
