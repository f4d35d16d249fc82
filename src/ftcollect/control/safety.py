"""Safety monitor: stop a recipe cleanly on a limit breach, and say which."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ftcollect.kernels import LimitClearance, max_abs, wrench_within
from ftcollect.robot import RobotState


@dataclass(frozen=True)
class SafetyLimits:
    max_force: float = 150.0          # N, |F| of the raw F/T reading
    max_torque: float = 15.0          # Nm
    velocity_factor: float = 1.05     # measured joint speed vs the robot's velocity limits
    workspace_margin: float = 0.15    # m the tool tip may leave the class box by
    workspace_every: int = 20         # check the workspace every k samples (FK is the cost)


class SafetyMonitor:
    """`check(state)` returns None while everything is within limits, else the reason."""

    def __init__(self, position_limits: np.ndarray, velocity_limits: np.ndarray, period: float,
                 limits: SafetyLimits = SafetyLimits(), *, tip_position=None,
                 box: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.limits = limits
        self._limits = np.asarray(position_limits, dtype=float)
        self._vmax = velocity_limits * limits.velocity_factor * period   # rad per period
        self._tip = tip_position
        self._box = box
        self._prev: np.ndarray | None = None
        self._count = 0
        self._vmin = float(self._vmax.min())
        self._f2 = limits.max_force ** 2
        self._t2 = limits.max_torque ** 2
        self._limit_clearance = LimitClearance(position_limits)

    def check(self, state: RobotState) -> str | None:
        q = state.position
        # position limits: measured in full only when the steps since have used up the
        # clearance the last measurement found
        step = max_abs(q - self._prev) if self._prev is not None else 0.0
        if self._limit_clearance.spend(step) and not self._limit_clearance.measure(q) >= -1e-6:
            return self._beyond_limits(q)
        if step > self._vmin:
            over = np.abs(q - self._prev) > self._vmax
            if over.any():
                j = int(np.argmax(over))
                return f"joint{j + 1} moved faster than its velocity limit"
        self._prev = q
        w = state.wrench
        if w is not None:
            ok, ff, tt = wrench_within(w, self._f2, self._t2)      # a NaN reading stops too
            if not ok:
                return (f"F/T magnitude {math.sqrt(ff):.1f} N / {math.sqrt(tt):.2f} Nm over "
                        f"{self.limits.max_force} N / {self.limits.max_torque} Nm")
        self._count += 1
        if self._tip is not None and self._box is not None and self._count % self.limits.workspace_every == 0:
            p = self._tip(q)
            m = self.limits.workspace_margin
            if np.any(p < self._box[0] - m) or np.any(p > self._box[1] + m):
                return f"tool tip {np.round(p, 3).tolist()} m left the class workspace by more than {m} m"
        return None

    def _beyond_limits(self, q: np.ndarray) -> str:
        lo, hi = self._limits[:, 0], self._limits[:, 1]
        margin = np.minimum(q - lo, hi - q)
        j = int(np.argmin(np.where(np.isnan(margin), -np.inf, margin)))
        return f"joint{j + 1} at {q[j]:.4f} rad is beyond its position limits"

