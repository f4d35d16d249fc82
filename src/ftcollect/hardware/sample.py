"""What a force/torque sensor client keeps: its latest sample and when it arrived."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Sample:
    wrench: np.ndarray       # (6,) Fx Fy Fz [N], Tx Ty Tz [Nm], sensor frame
    received: float          # time.monotonic() when it arrived [s]
    sequence: int            # the sensor's own sample counter where it has one, else the client's count
    status: int              # 0: healthy

    def age(self, now: float | None = None) -> float:
        return (time.monotonic() if now is None else now) - self.received
