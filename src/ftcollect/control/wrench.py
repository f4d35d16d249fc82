"""Where a force controller gets its wrench: the F/T sensor during collection, a trained
estimator later (sensorless control). Both give the same quantity, the external wrench on
the tool in the F/T sensor frame about its origin (N, Nm) with the tool's weight removed,
which is what the datasets label and the estimators are trained to output.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ftcollect.errors import ControlError

from ftcollect.robot import RobotState
from ftcollect.robots.tool import GRAVITY, ToolInfo


class WrenchSource(Protocol):
    def wrench(self, state: RobotState, rotation: np.ndarray) -> np.ndarray:
        """(6,) external wrench on the tool, sensor frame, from this period's state;
        `rotation` is the sensor's orientation in the base frame (3, 3)."""


class FTWrenchSource:
    """The wrist F/T sensor: the raw reading minus the tool's weight and the sensor bias."""

    def __init__(self, tool: ToolInfo, bias: np.ndarray | None = None) -> None:
        self.tool = tool
        self.bias = np.zeros(6) if bias is None else np.asarray(bias, dtype=float)
        # the weight's wrench is linear in gravity in sensor axes: W (6, 3) @ (g @ R);
        # per period that is two small products (ToolInfo.compensate is the batch form)
        self._weight = tool.weight_wrench(np.eye(3)).T
        self._gravity = GRAVITY

    @classmethod
    def tared(cls, tool: ToolInfo, readings: np.ndarray, rotations: np.ndarray) -> FTWrenchSource:
        """Bias from raw readings (N, 6) taken still, hands off, at sensor orientations (N, 3, 3)."""
        return cls(tool, tool.estimate_bias(readings, rotations))

    def wrench(self, state: RobotState, rotation: np.ndarray) -> np.ndarray:
        if state.wrench is None:
            raise ControlError("this robot reports no F/T reading: mount the sensor, or control "
                             "from an estimator (ftcollect.estimators.EstimatorWrenchSource)")
        return state.wrench - self._weight @ (self._gravity @ rotation) - self.bias
