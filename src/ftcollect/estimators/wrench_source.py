"""A trained estimator as the force controller's WrenchSource: sensorless force control.

The estimator outputs what the datasets label, the external wrench on the tool in the F/T
sensor frame with the tool's weight removed, so the controller (control/admittance.py)
runs on it unchanged. It reads only the robot's joint positions and motor currents.
"""

from __future__ import annotations

import numpy as np

from ftcollect.estimators.estimator import Estimator
from ftcollect.robot import RobotState


class EstimatorWrenchSource:
    """`wrench(state, rotation)` from `Estimator.step(q, current)`; call once per period."""

    def __init__(self, estimator: Estimator) -> None:
        self.estimator = estimator

    def wrench(self, state: RobotState, rotation: np.ndarray) -> np.ndarray:
        return np.asarray(self.estimator.step(state.position, state.current), dtype=float)
