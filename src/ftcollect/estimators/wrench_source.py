"""A trained estimator as the force controller's WrenchSource: sensorless control.

The estimator outputs what the datasets label, the external wrench on the tool in the F/T
sensor frame with the tool's weight removed, so the controller (control/admittance.py)
runs on it unchanged. It reads only the robot's joint positions and motor currents (or joint
torques, for a model trained on them); handed the robot, it refuses one whose effort is not
what the model was trained on before the first estimate.

An online estimator must see every period, not only those a force controller asks about:
its derivative filter, an LSTM's state and the momentum observer's integral all run on the
stream of states. `observe(state)` steps it on one state, in order (a state no newer than
the last one stepped on is not stepped on again), and keeps the estimate. Observed by a
tick loop (TickLoop.observers: every recorded state, a real driver's held cycles included),
the source is stepped there only, and `wrench(...)` returns the latest estimate: the state
the loop just recorded, or, for the first command after a real driver held the arm (whose
held cycles reach the loop after that command's step), the last before the hold. Not
observed, `wrench(state, ...)` steps on the state it is given.

What the controller gets is the estimate low-passed by the estimator's own derivative
filter (`Estimator.band`: a Butterworth of its cutoff and order, causal), and `latest` the
estimate as it comes (what the experiments score). A network's q̈ comes through that
filter while the currents come unfiltered, so above its cutoff the current the servo spends
accelerating the arm itself is not cancelled and reads as an external wrench: an admittance
loop closed on it then pushes against the arm's own inertia. Unfiltered, the loop closed on
an estimate of the pin insertion ran into a limit cycle near 45 Hz (the estimate swinging
±20 N with the pin in the air, the pin bouncing on the plate); filtered, it does not, as a
loop on an F/T sensor is closed on its filtered signal. The momentum observer uses no q̈
(its band is its own gain) and is passed on as it comes; `smooth=False` passes any on so.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ftcollect.datasets.signals import LowPass
from ftcollect.robot import Robot, RobotState


class OnlineEstimator(Protocol):
    """What an online wrench estimator does (Estimator; ZeroEstimator)."""

    def step(self, q: np.ndarray, current: np.ndarray) -> np.ndarray: ...

    def reset(self) -> None: ...

    def check_robot(self, robot: Robot) -> None: ...


class EstimatorWrenchSource:
    """`wrench(state, rotation)` from `Estimator.step(q, current)`, one step per state,
    low-passed in the estimator's band (module docstring; `smooth=False`: as it comes).
    `robot`: the robot whose states it is given, checked against the model's effort
    (Estimator.check_robot: EstimatorError for a robot of the other effort)."""

    def __init__(self, estimator: OnlineEstimator, robot: Robot | None = None, *, smooth: bool = True) -> None:
        if robot is not None:
            estimator.check_robot(robot)
        self.estimator = estimator
        self.latest = np.zeros(6)          # the estimate of the last state stepped on, as it came
        self.control = np.zeros(6)         # what the controller gets: `latest` low-passed in its band
        band = getattr(estimator, "band", None) if smooth else None
        self.smoothing = None if band is None else LowPass(float(getattr(estimator, "period")), 6, band)
        self._stamp = -np.inf
        self.steps = 0
        self.observed = False              # a tick loop steps it (observe); wrench() only reads

    def observe(self, state: RobotState) -> np.ndarray:
        """Step the estimator on `state` if it is newer than the last stepped on; the estimate
        (as it came: `latest`)."""
        if state.stamp > self._stamp:
            self.latest = np.asarray(self.estimator.step(state.position, state.current), dtype=float)
            self.control = self.latest if self.smoothing is None else self.smoothing.step(self.latest)
            self._stamp = state.stamp
            self.steps += 1
        return self.latest

    def wrench(self, state: RobotState, rotation: np.ndarray) -> np.ndarray:
        if not self.observed:
            self.observe(state)
        return self.control


class ZeroEstimator:
    """An estimator that knows nothing: the wrench is always zero. The control an experiment
    is run against (`--estimator zero`): a force-controlled task that passes with it does
    not test force sensing."""

    effort_quantity = "either"

    def step(self, q: np.ndarray, current: np.ndarray) -> np.ndarray:
        return np.zeros(6)

    def reset(self) -> None:
        pass

    def check_robot(self, robot: Robot) -> None:
        pass
