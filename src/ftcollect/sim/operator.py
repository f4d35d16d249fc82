"""The simulator's Operator: simulated hands on a SimRobot."""

from __future__ import annotations

from ftcollect.sim.hands import ManualContactGenerator
from ftcollect.sim.sim_robot import SimRobot


class SimOperator:
    """Answers the recipe's requests with ManualContactGenerator pushes on the tool."""

    def __init__(self, robot: SimRobot, *, max_force: float = 30.0) -> None:
        self.robot = robot
        self.max_force = max_force

    def push_randomly(self, seed: int) -> None:
        tool = self.robot.model.tool
        self.robot.hand = ManualContactGenerator(seed, start=self.robot.time, max_force=self.max_force,
                                                 contact_radius=tool.radius or 0.025)

    def hands_off(self) -> None:
        self.robot.hand = None
