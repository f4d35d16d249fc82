"""Joint velocities and accelerations from measured positions, offline and online alike.

A real controller reports positions only; q̇ and q̈ are derived as in the paper: finite
differences, each smoothed by a 3rd-order Butterworth low-pass. `Differentiator` is the one
implementation: `batch()` for a whole recording (convert) and `step()` for one sample at a
time (the runtime estimator) give the same numbers (a test holds them equal), so training
data and deployment agree. Causal by default (what runs online: backward differences, each
half a frame late, and the filter's delay); zero-phase by choice for offline analysis
(central differences, the filter run forward and backward: no delay at all).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.signal import butter, sosfilt, sosfilt_zi, sosfiltfilt

from ftcollect.errors import SignalError


@dataclass(frozen=True)
class DerivativeFilter:
    cutoff: float = 10.0        # Hz, of the Butterworth low-pass
    order: int = 3
    causal: bool = True         # False: zero-phase (forward-backward), offline only

    def as_dict(self) -> dict:
        return asdict(self)


class Differentiator:
    """q (n, dof) rad sampled every dt s -> (q̇, q̈); see the module docstring."""

    def __init__(self, dt: float, dof: int, config: DerivativeFilter = DerivativeFilter()) -> None:
        if not 0.0 < config.cutoff < 0.5 / dt:
            raise SignalError(f"cutoff {config.cutoff} Hz must be between 0 and the Nyquist frequency "
                              f"{0.5 / dt:g} Hz of the {dt * 1e3:g} ms frames; pass a lower --cutoff")
        self.dt = dt
        self.config = config
        self._sos = butter(config.order, config.cutoff, btype="low", fs=1.0 / dt, output="sos")
        self._sections = [tuple(float(c) for c in row) for row in self._sos]
        self._zi_unit = sosfilt_zi(self._sos)              # steady state for a unit input
        self.reset(dof)

    def reset(self, dof: int) -> None:
        self._dof = dof
        self._prev_q: np.ndarray | None = None
        self._prev_v = np.zeros(dof)
        # the filters start at rest (zero velocity, zero acceleration)
        self._zv = np.zeros((self._sos.shape[0], 2, dof))
        self._za = np.zeros((self._sos.shape[0], 2, dof))

    def batch(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q̇, q̈), each (n, dof), from positions (n, dof) starting at rest."""
        q = np.asarray(q, dtype=float)
        v_raw = np.vstack([np.zeros((1, q.shape[1])), np.diff(q, axis=0)]) / self.dt
        if self.config.causal:
            v = sosfilt(self._sos, v_raw, axis=0, zi=np.zeros((self._sos.shape[0], 2, q.shape[1])))[0]
            a_raw = np.vstack([v[:1] * 0.0, np.diff(v, axis=0)]) / self.dt
            a = sosfilt(self._sos, a_raw, axis=0, zi=np.zeros((self._sos.shape[0], 2, q.shape[1])))[0]
            return v, a
        # zero-phase: central differences (a backward one describes the moment half a frame
        # before its sample, which forward-backward filtering does not remove), then the
        # low-pass forward and backward
        if len(q) < 2:
            return np.zeros_like(q), np.zeros_like(q)
        v = sosfiltfilt(self._sos, np.gradient(q, self.dt, axis=0), axis=0)
        a = sosfiltfilt(self._sos, np.gradient(v, self.dt, axis=0), axis=0)
        return v, a

    def step(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One new sample (dof,) -> (q̇, q̈) for it; causal only."""
        if not self.config.causal:
            raise SignalError("a zero-phase filter needs the whole recording; use batch()")
        q = np.asarray(q, dtype=float)
        v_raw = np.zeros(self._dof) if self._prev_q is None else (q - self._prev_q) / self.dt
        self._prev_q = q
        v = self._section_step(v_raw, self._zv)
        a_raw = (v - self._prev_v) / self.dt
        self._prev_v = v
        return v, self._section_step(a_raw, self._za)

    def _section_step(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        return _cascade_step(self._sections, x, z)


def _cascade_step(sections: list[tuple[float, ...]], x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """One sample through a cascade of second-order sections, transposed direct form II, as
    sosfilt computes it (z is sosfilt's zi layout, updated in place); per sample, cheaper
    than a sosfilt call."""
    for s, (b0, b1, b2, _, a1, a2) in enumerate(sections):
        y = b0 * x + z[s, 0]
        z[s, 0] = b1 * x - a1 * y + z[s, 1]
        z[s, 1] = b2 * x - a2 * y
        x = y
    return x


class LowPass:
    """The derivative filter's Butterworth low-pass (DerivativeFilter's cutoff and order),
    causal, one sample of `dim` values at a time, starting at rest: what the sensorless
    force loop smooths an estimate with (estimators/wrench_source.py)."""

    def __init__(self, dt: float, dim: int, config: DerivativeFilter = DerivativeFilter()) -> None:
        if not 0.0 < config.cutoff < 0.5 / dt:
            raise SignalError(f"cutoff {config.cutoff} Hz must be between 0 and the Nyquist frequency "
                              f"{0.5 / dt:g} Hz of the {dt * 1e3:g} ms frames")
        sos = butter(config.order, config.cutoff, btype="low", fs=1.0 / dt, output="sos")
        self.config = config
        self._sections = [tuple(float(c) for c in row) for row in sos]
        self._z = np.zeros((len(self._sections), 2, dim))

    def step(self, x: np.ndarray) -> np.ndarray:
        return _cascade_step(self._sections, np.asarray(x, dtype=float), self._z)
