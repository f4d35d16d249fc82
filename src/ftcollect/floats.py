"""Reductions over a few floats (a joint vector, a wrench) on the per-period paths.

A numpy reduction costs a fixed ~0.7 us a call whatever its size; over six values the same
in Python floats costs about half. These keep numpy's NaN semantics, which the limit checks
rely on: a NaN must fail them, never pass as a small number.
"""

from __future__ import annotations

import math

import numpy as np


def max_abs(values: np.ndarray) -> float:
    """max |v| of a small 1-D array; NaN when any value is NaN (as np.abs(values).max())."""
    v = values.tolist()
    m = max(map(abs, v))
    s = sum(v)                       # NaN when any value is (or when inf meets -inf)
    if s == s:
        return m
    return math.nan if any(x != x for x in v) else m
