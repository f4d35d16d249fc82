"""Wrist F/T sensor model: the wrench the tool exerts on the sensor, as a real sensor reports it.

The ideal reading is the interaction wrench between the sensor and the tool body, in the
measurement frame at its origin: external wrench + tool weight + the tool's inertial
forces, like a real sensor. The reported value adds a bias (drawn once per connect),
white noise, rounds to the LSB and saturates at the range:

    w = clip(Q(w_ideal + b + sigma xi), -range, range)
"""

from __future__ import annotations

import numpy as np

from ftcollect.kernels import max_abs
from ftcollect.robots.params import FTSensorParams


class FTSensorModel:
    """Signal model of one sensor. `bias` is set by `reset(rng)`."""

    def __init__(self, params: FTSensorParams) -> None:
        self.params = params
        self.bias = np.zeros(6)
        self.saturated_samples = 0

    def reset(self, rng: np.random.Generator) -> None:
        """Draw a new bias, as a sensor powered up again (uniform within the bias bound)."""
        p = self.params
        self.bias = rng.uniform(-p.bias, p.bias)
        self.saturated_samples = 0
        # in LSB counts, folded once: read() runs every control period
        self._inv_lsb = 1.0 / p.lsb
        self._bias_counts = self.bias / p.lsb
        self._noise_counts = p.noise / p.lsb
        self._range_counts = p.range / p.lsb
        self._range_counts_min = float(self._range_counts.min())

    def noise_counts(self, draws: np.ndarray) -> np.ndarray:
        """Bias + noise in LSB counts from standard normal draws (..., 6)."""
        return self._bias_counts + self._noise_counts * draws

    def read(self, ideal: np.ndarray, noise_counts: np.ndarray) -> np.ndarray:
        """ideal: (6,) N, Nm; noise_counts: (6,) from `noise_counts`. Returns the reading (6,)."""
        counts = np.rint(ideal * self._inv_lsb + noise_counts)
        if max_abs(counts) > self._range_counts_min and (np.abs(counts) > self._range_counts).any():
            self.saturated_samples += 1
            np.minimum(counts, self._range_counts, out=counts)
            np.maximum(counts, -self._range_counts, out=counts)
        return counts * self.params.lsb
