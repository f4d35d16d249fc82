"""Build the simulated backend a recipe runs on: (RobotModel, SimRobot, SimOperator).

A module-level function, so that worker processes can build their own robot from a seed.
"""

from __future__ import annotations

from ftcollect.robots.model import RobotModel
from ftcollect.robots.scene import SceneConfig
from ftcollect.sim.operator import SimOperator
from ftcollect.sim.sim_robot import SimRobot


_MODELS: dict[SceneConfig, RobotModel] = {}


def sim_backend(scene: SceneConfig, seed: int, control_period: float,
                start=None) -> tuple[RobotModel, SimRobot, SimOperator]:
    """A fresh SimRobot (its own MjModel copy and MjData) on the scene's RobotModel, which is
    composed and loaded once per process and scene."""
    model = _MODELS.get(scene)
    if model is None:
        model = _MODELS[scene] = RobotModel.load(scene)
    robot = SimRobot(model, control_period=control_period, seed=seed, start=start)
    return model, robot, SimOperator(robot)
