"""One recorded stream onto another clock, without aliasing.

A stream sampled faster than the output clock carries frequencies above the output's
Nyquist frequency (an ATI sensor streams up to 7 kHz: motor, gearbox, fan and table
vibration), which point-wise interpolation folds into the band a model learns from (a
120 Hz vibration at 100 Hz output lands at 20 Hz). So every stream that is downsampled is
first put on a uniform grid at its own rate (its median interval: linear interpolation over
the jitter), low-passed by a linear-phase FIR (Kaiser window, scipy.signal.firwin) whose
stopband starts at the output's Nyquist frequency, and only then interpolated onto the
output clock. The FIR's delay, (taps - 1) / 2 samples, is compensated exactly (the filtered
sample is put where the window is centred), so the filter is zero-phase: the output keeps
the stream's timing. The edges are padded by odd reflection about the first and last
sample, which keeps a trend and its slope through the edge.

A stream at or below the output rate is interpolated as it is (upsampling aliases nothing;
it only says no more than the stream did, which the converter warns about).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import signal

PASSBAND = 0.8            # of the output's Nyquist frequency: flat up to here (ripple < 0.1 %)
STOPBAND_DB = 60.0        # attenuation from the output's Nyquist frequency up


@dataclass(frozen=True)
class AntiAlias:
    """The low-pass a downsampled stream went through, as the manifest records it."""

    native_hz: float          # the stream's own rate (median interval)
    output_hz: float
    passband_hz: float        # flat (within 0.1 %) up to here
    stopband_hz: float        # attenuated by stopband_db from here (the output's Nyquist frequency)
    stopband_db: float
    taps: int
    delay_s: float            # the FIR's group delay, compensated: the output is zero-phase

    def as_dict(self) -> dict:
        return {"filter": "linear-phase FIR, Kaiser window (scipy.signal.firwin), delay compensated (zero phase)",
                **asdict(self)}


def native_rate(t: np.ndarray) -> float:
    """Hz: one over the stream's median sample interval (0 for fewer than two samples)."""
    if len(t) < 2:
        return 0.0
    dt = float(np.median(np.diff(t)))
    return 1.0 / dt if dt > 0 else 0.0


def design(native_hz: float, output_hz: float) -> tuple[np.ndarray, AntiAlias]:
    """The FIR taps (odd count, symmetric) for a stream at native_hz going to output_hz."""
    nyquist_out = 0.5 * output_hz
    passband = PASSBAND * nyquist_out
    width = (nyquist_out - passband) / (0.5 * native_hz)            # of the native Nyquist frequency
    taps, beta = signal.kaiserord(STOPBAND_DB, width)
    taps |= 1                                                        # odd: a whole-sample delay
    # the cut-off midway through the transition band, in units of the native Nyquist frequency
    h = signal.firwin(taps, 0.5 * (passband + nyquist_out), window=("kaiser", beta), fs=native_hz)
    return h, AntiAlias(native_hz, output_hz, passband, nyquist_out, STOPBAND_DB, int(taps),
                        (taps - 1) / 2 / native_hz)


def lowpass(t: np.ndarray, v: np.ndarray, output_hz: float) -> tuple[np.ndarray, np.ndarray, AntiAlias | None]:
    """(stamps, values, the filter or None): a stream of one gap-free span (stamps (k,),
    values (k, m)) ready to be interpolated at output_hz without aliasing. Unchanged when
    the stream is no faster than output_hz."""
    native = native_rate(t)
    if native <= output_hz * (1 + 1e-6) or len(t) < 3:
        return t, v, None
    h, info = design(native, output_hz)
    dt = 1.0 / native
    grid = t[0] + np.arange(int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1) * dt
    on_grid = np.column_stack([np.interp(grid, t, v[:, k]) for k in range(v.shape[1])])
    half = (len(h) - 1) // 2
    pad = min(half, len(grid) - 1)
    # odd reflection about the end samples: 2 x[0] - x[pad..1], keeping the trend through the edge
    head = 2 * on_grid[:1] - on_grid[pad:0:-1]
    tail = 2 * on_grid[-1:] - on_grid[-2:-pad - 2:-1]
    padded = np.concatenate([np.repeat(head[:1], half - pad, axis=0), head, on_grid, tail,
                             np.repeat(tail[-1:], half - pad, axis=0)])
    filtered = signal.oaconvolve(padded, h[:, None], mode="valid", axes=0)   # centred: the delay compensated
    return grid, filtered, info
