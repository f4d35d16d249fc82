"""LiveArm: the simulated VS060 behind a protocol emulator (`ftcollect serve-sim --protocol
bcap`): the b-CAP emulator's controller clock steps it one control period per period of
wall-clock time toward the newest joint command, and reads back what the controller reports
(measured joint positions, motor currents); its wrist F/T sensor's latest raw reading is
`wrench()`, which the F/T emulators serve from the same simulation.

The simulated hands (`hands`: none, push, guide) act on their own clock: they cannot see the
prompts a client gives its operator, so a client's F/T tare taken while they push fails its
quiet check, as it would with a person who does not let go.
"""

from __future__ import annotations

import threading
from typing import Literal

import numpy as np

from ftcollect.errors import SetpointError
from ftcollect.robots import RobotModel, SceneConfig
from ftcollect.sim.hands import ManualContactGenerator
from ftcollect.sim.realism import DEFAULT, Realism
from ftcollect.sim.sim_robot import SimRobot

Hands = Literal["none", "push", "guide"]


class LiveArm:
    """The simulated arm in `scene` (default: the sphere tool, no fixtures) as the emulators'
    `EmulatedArm` (joint positions in rad, currents in A), its drives at `realism` (a
    profile or spec, sim/realism.py) and the arm `variant` of its model (sim/variant.py). `step` raises SetpointError for a command the simulated servo refuses (beyond a
    joint's limits or its velocity limit), which the emulator reports as a controller error."""

    def __init__(self, *, seed: int = 0, control_period: float = 0.008, hands: Hands = "none",
                 scene: SceneConfig | None = None, realism: Realism | str = DEFAULT, variant: int = 0) -> None:
        self.period = control_period
        self.model = model = RobotModel.load(scene if scene is not None else SceneConfig(tool="sphere50"))
        hand = None
        if hands == "push":
            hand = ManualContactGenerator(seed, contact_radius=model.tool.radius or 0.025)
        elif hands == "guide":
            hand = ManualContactGenerator(seed, min_force=3.0, max_force=15.0, hold=(0.5, 2.0),
                                          transition=(0.3, 1.0), release=0.1, contact_radius=0.0)
        self._robot = SimRobot(model, control_period=control_period, seed=seed, hand=hand, realism=realism,
                               variant=variant)
        self._robot.__enter__()
        self.joints = model.nq
        self.joint_names = model.joint_names
        self._lock = threading.Lock()
        s = self._robot.read_state()
        self._position = s.position.copy()
        self._current = s.current.copy()
        self._command = s.position.copy()
        self._wrench = np.asarray(s.wrench, dtype=float).copy() if s.wrench is not None else np.zeros(6)
        self.steps = 0

    def position(self) -> np.ndarray:
        return self._position

    def step(self, command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One control period toward `command` (rad); the measured positions and currents."""
        with self._lock:
            robot = self._robot
            self._command = np.array(command, dtype=float)
            try:
                robot.send_setpoint(np.asarray(command, dtype=float))
            except SetpointError:
                robot.send_setpoint(robot.read_state().position)    # the servo holds, then says why
                robot.step()
                raise
            robot.step()
            s = robot.read_state()
            self._position, self._current = s.position, s.current
            if s.wrench is not None:
                self._wrench = np.array(s.wrench, dtype=float)       # a new array: readers never see half
            self.steps += 1
            return s.position, s.current

    def wrench(self) -> np.ndarray:
        """The wrist sensor's latest raw reading (6,) N, Nm, sensor frame, gravity and bias in."""
        return self._wrench

    def live_state(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For a live viewer (serve-sim --live): robot time (s), positions, currents, the raw
        reading, the true external wrench and the latest command, at one instant."""
        with self._lock:
            return (self.steps * self.period, self._position.copy(), self._current.copy(), self._wrench.copy(),
                    self._robot.true_external_wrench().copy(), self._command.copy())

    def tool_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The F/T frame's pose in the base frame at q: translation (3,) m, quaternion (x, y,
        z, w), for a /tf broadcast."""
        R, p = self.model.frame_pose(q, "ft_frame")
        return p, _quaternion(R)

    def description(self) -> dict[str, object]:
        return {"type_name": "VS-060 (ftcollect simulator)", "serial": "SIM-0001",
                "version": "ftcollect serve-sim"}

    def close(self) -> None:
        with self._lock:
            self._robot.__exit__(None, None, None)


def _quaternion(R: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix (Shepperd's method: the largest of the four first)."""
    t = np.trace(R)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        return np.array([(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4])
    i = int(np.argmax(np.diag(R)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
    q = np.zeros(4)
    q[i] = s / 4
    q[j] = (R[j, i] + R[i, j]) / s
    q[k] = (R[k, i] + R[i, k]) / s
    q[3] = (R[k, j] - R[j, k]) / s
    return q
