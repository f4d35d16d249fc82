"""The tool on the F/T sensor: what gravity compensation of the reading needs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY = np.array([0.0, 0.0, -9.81])  # m/s^2, base frame; the MJCF uses MuJoCo's default


@dataclass(frozen=True)
class ToolInfo:
    """Mass properties of everything the sensor weighs, in the sensor frame (m, kg).

    name: the tool's description name (None when only the sensor is mounted). mass and com
    cover the tool body beyond the measurement frame. tip is the tool's working point
    (sphere centre, pin end face), radius that of the geom there.
    """

    name: str | None
    mass: float
    com: np.ndarray      # (3,) m, sensor frame
    tip: np.ndarray      # (3,) m, sensor frame
    radius: float = 0.0  # m, of the working geom around the tip (sphere 25 mm, pin 10 mm)

    def gravity_wrench(self, rotation: np.ndarray, gravity: np.ndarray = GRAVITY) -> np.ndarray:
        """(..., 6) [N, Nm] the tool's weight puts on the sensor, in the sensor frame.

        rotation: (..., 3, 3) orientation of the sensor frame in the base frame (R_base_sensor).
        """
        force = self.mass * np.einsum("...ji,j->...i", np.asarray(rotation), np.asarray(gravity))
        return np.concatenate([force, np.cross(self.com, force)], axis=-1)

    def weight_wrench(self, gravity_sensor: np.ndarray) -> np.ndarray:
        """(..., 6): gravity_wrench() from gravity already in sensor axes (..., 3) m/s^2."""
        force = self.mass * np.asarray(gravity_sensor)
        return np.concatenate([force, np.cross(self.com, force)], axis=-1)

    def compensate(self, wrench: np.ndarray, rotation: np.ndarray,
                   bias: np.ndarray | None = None) -> np.ndarray:
        """The external wrench on the tool from a raw reading: minus the tool's weight and,
        if given, the sensor bias (from `estimate_bias` on a still, hands-off segment).

        wrench: (..., 6) raw readings; rotation: (..., 3, 3) sensor orientations. Quasi-static:
        the tool's own inertial forces are not removed (small at the paper's low speeds).
        """
        out = np.asarray(wrench) - self.gravity_wrench(rotation)
        return out if bias is None else out - bias

    def estimate_bias(self, wrench: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """(6,) sensor bias from readings (N, 6) taken still with nothing touching the tool."""
        return self.compensate(wrench, rotation).reshape(-1, 6).mean(axis=0)
