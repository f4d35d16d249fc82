"""Safety monitor: stop a recipe cleanly on a limit breach, and say which."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ftcollect.floats import max_abs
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
        self._lo, self._hi = position_limits[:, 0], position_limits[:, 1]
        self._vmax = velocity_limits * limits.velocity_factor * period   # rad per period
        self._tip = tip_position
        self._box = box
        self._prev: np.ndarray | None = None
        self._count = 0
        self._vmin = float(self._vmax.min())
        self._f2 = limits.max_force ** 2
        self._t2 = limits.max_torque ** 2
        self._limit_clearance = -1.0     # rad every joint is still from its limits, at least

    def check(self, state: RobotState) -> str | None:
        q = state.position
        # position limits: the nearest limit's distance, spent by each step's largest joint
        # move, and measured again only when used up (exact: no joint can cross unnoticed)
        step = max_abs(q - self._prev) if self._prev is not None else 0.0
        self._limit_clearance -= step
        if self._limit_clearance <= 0.0:
            margin = np.minimum(q - self._lo, self._hi - q)
            self._limit_clearance = float(margin.min())
            if not self._limit_clearance >= -1e-6:
                j = int(np.argmin(margin))
                return f"joint{j + 1} at {q[j]:.4f} rad is beyond its position limits"
        if step > self._vmin:
            over = np.abs(q - self._prev) > self._vmax
            if over.any():
                j = int(np.argmax(over))
                return f"joint{j + 1} moved faster than its velocity limit"
        self._prev = q
        w = state.wrench
        if w is not None:
            f0, f1, f2, t0, t1, t2 = w.tolist()
            ff, tt = f0 * f0 + f1 * f1 + f2 * f2, t0 * t0 + t1 * t1 + t2 * t2
            if not (ff <= self._f2 and tt <= self._t2):          # a NaN reading stops too
                fn, tn = math.sqrt(ff), math.sqrt(tt)
                return (f"F/T magnitude {fn:.1f} N / {tn:.2f} Nm over {self.limits.max_force} N / "
                        f"{self.limits.max_torque} Nm")
        self._count += 1
        if self._tip is not None and self._box is not None and self._count % self.limits.workspace_every == 0:
            p = self._tip(q)
            m = self.limits.workspace_margin
            if np.any(p < self._box[0] - m) or np.any(p > self._box[1] + m):
                return f"tool tip {np.round(p, 3).tolist()} m left the class workspace by more than {m} m"
        return None
