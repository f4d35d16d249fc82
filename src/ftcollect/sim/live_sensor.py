"""LiveSensor: the simulated F/T sensor in real time, for `ftcollect serve-sim`: the VS060
holds still at home while the simulated operator pushes on its tool at random (sim/hands.py),
stepped one control period per period of wall-clock time in a thread; `wrench()` is the
sensor's latest raw reading (N, Nm, sensor frame), gravity and bias included, as the real
sensor reports it.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from ftcollect.robots import RobotModel, SceneConfig
from ftcollect.sim.hands import ManualContactGenerator
from ftcollect.sim.realism import DEFAULT, Realism
from ftcollect.sim.sim_robot import SimRobot


class LiveSensor:
    def __init__(self, *, seed: int = 0, control_period: float = 0.002, hands: str = "push",
                 realism: Realism | str = DEFAULT, variant: int = 0) -> None:
        self.period = control_period
        self.model = model = RobotModel.load(SceneConfig(tool="sphere50"))
        self.joint_names = model.joint_names
        hand = ManualContactGenerator(seed, contact_radius=model.tool.radius) if hands != "none" else None
        self._robot = SimRobot(model, control_period=control_period, seed=seed, hand=hand, realism=realism,
                               variant=variant)
        self._robot.__enter__()
        self._q = model.home()
        self._wrench = np.asarray(self._robot.read_state().wrench, dtype=float).copy()
        self._truth = np.zeros(6)
        self._current = self._robot.read_state().current.copy()
        self.steps = 0
        self.late = 0                       # periods the thread could not keep up with
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="live-sensor", daemon=True)

    def __enter__(self) -> LiveSensor:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def wrench(self) -> np.ndarray:
        return self._wrench

    def live_state(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For a live viewer (serve-sim --live): robot time (s), positions, currents, the raw
        reading, the true external wrench and the command (the held pose)."""
        return (self.steps * self.period, self._q.copy(), self._current, self._wrench, self._truth, self._q.copy())

    def _run(self) -> None:
        due = time.monotonic()
        while not self._stop.is_set():
            self._robot.send_setpoint(self._q)
            self._robot.step()
            state = self._robot.read_state()
            if state.wrench is not None:
                self._wrench = np.array(state.wrench, dtype=float)     # a new array: readers never see half of one
            self._current = state.current.copy()
            self._truth = self._robot.true_external_wrench().copy()
            self.steps += 1
            due += self.period
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            elif wait < -self.period:
                self.late += 1
                due = time.monotonic()                      # real time goes on; the simulation does not catch up

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._robot.__exit__(None, None, None)
