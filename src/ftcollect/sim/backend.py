"""Build the simulated backend a recipe runs on: (RobotModel, SimRobot, SimOperator).

A module-level function, so that worker processes can build their own robot from a seed.
"""

from __future__ import annotations

from ftcollect.robots.model import RobotModel
from ftcollect.robots.scene import SceneConfig
from ftcollect.sim.operator import SimOperator
from ftcollect.sim.sim_robot import SimRobot


def sim_backend(scene: SceneConfig, seed: int, control_period: float,
                start=None) -> tuple[RobotModel, SimRobot, SimOperator]:
    model = RobotModel.load(scene)
    robot = SimRobot(model, control_period=control_period, seed=seed, start=start)
    return model, robot, SimOperator(robot)
