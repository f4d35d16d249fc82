"""The admittance controller's geometry: where it turns the tool, and how it rebases."""

from __future__ import annotations

import numpy as np
import pytest

from ftcollect.control.admittance import AdmittanceGains, ForceController
from ftcollect.control.wrench import FTWrenchSource
from ftcollect.planners import get_class, load_ik_classes
from ftcollect.robot import RobotState
from ftcollect.robots.model import RobotModel
from ftcollect.robots.tool import GRAVITY

CENTRE = 0.005      # m beyond the pin's end
GAINS = AdmittanceGains(mass=(2.0,) * 3 + (0.02,) * 3, damping=(1000.0,) * 3 + (2.0,) * 3)


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel.load(get_class(load_ik_classes(None), 1).scene("pin20", holes=False))


def _reading(model: RobotModel, q: np.ndarray, force: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """The raw F/T reading (sensor frame, weight included) for an external wrench on the
    tool given in the base frame: force through the compliance centre, plus a torque."""
    r_ft, p_ft = model.frame_pose(q, "ft_frame")
    r_tip, p_tip = model.frame_pose(q, "tool_tip")
    centre = p_tip + r_tip[:, 2] * CENTRE
    f, t = r_ft.T @ force, r_ft.T @ (torque + np.cross(centre - p_ft, force))
    weight = model.tool.weight_wrench(np.eye(3)).T @ (GRAVITY @ r_ft)
    return np.concatenate([f, t]) + weight


def _run(model: RobotModel, force: np.ndarray, torque: np.ndarray, periods: int = 30):
    q0 = np.asarray(get_class(load_ik_classes(None), 1).nominal, dtype=float)
    fc = ForceController(model, FTWrenchSource(model.tool), GAINS, 0.01, compliance_centre=CENTRE)
    nominal = fc.ik.pose(q0)
    fc.reset(q0)
    q = q0
    for k in range(periods):           # the robot follows each setpoint exactly
        state = RobotState(stamp=0.01 * k, position=q, current=np.zeros(6),
                           wrench=_reading(model, q, force, torque))
        q, _ = fc.command(state, nominal, np.zeros(6))
    return fc, q0, q


def _centre(model: RobotModel, q: np.ndarray) -> np.ndarray:
    r, p = model.frame_pose(q, "tool_tip")
    return p + r[:, 2] * CENTRE


def test_a_moment_turns_the_tool_about_the_compliance_centre(model):
    fc, q0, q = _run(model, np.zeros(3), np.array([0.3, 0.0, 0.0]))
    r0, r1 = model.frame_pose(q0, "tool_tip")[0], model.frame_pose(q, "tool_tip")[0]
    turned = np.degrees(np.arccos((np.trace(r0.T @ r1) - 1) / 2))
    assert turned > 0.5, turned                                 # it yields to the moment...
    # ...about the centre, which stays where it was, while the tip swings around it
    assert np.linalg.norm(_centre(model, q) - _centre(model, q0)) < 2e-6
    tip_moved = np.linalg.norm(model.frame_pose(q, "tool_tip")[1] - model.frame_pose(q0, "tool_tip")[1])
    assert tip_moved > 0.5 * CENTRE * np.radians(turned)


def test_a_force_through_the_compliance_centre_only_translates(model):
    fc, q0, q = _run(model, np.array([0.0, 3.0, 0.0]), np.zeros(3))
    r0, r1 = model.frame_pose(q0, "tool_tip")[0], model.frame_pose(q, "tool_tip")[0]
    assert np.degrees(np.arccos(min(1.0, (np.trace(r0.T @ r1) - 1) / 2))) < 1e-3
    moved = _centre(model, q) - _centre(model, q0)
    assert moved[1] > 1e-4 and abs(moved[0]) < 0.05 * moved[1]   # it yields: along the push


def test_rebase_continues_from_the_last_command_without_a_jump(model):
    fc, q0, q = _run(model, np.zeros(3), np.array([0.3, 0.0, 0.0]))
    r, p = fc.rebase()
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)        # a rotation again
    assert not fc.admittance.x.any()
    state = RobotState(stamp=1.0, position=q, current=np.zeros(6), wrench=_reading(model, q, np.zeros(3),
                                                                                    np.zeros(3)))
    q_next, _ = fc.command(state, (r, p), np.zeros(6))
    assert np.abs(q_next - q).max() < 2e-3        # one period of the remaining velocity, no more
