"""The per-period reductions in Python floats keep numpy's semantics, NaN included: the limit
checks that use them must fail on a NaN wherever it sits."""

from __future__ import annotations

import math

import numpy as np

from ftcollect.floats import max_abs


def test_max_abs_is_numpys_for_finite_nan_and_infinite_values():
    rng = np.random.default_rng(0)
    cases = [rng.normal(size=n) * 10.0 ** rng.integers(-3, 4) for n in (1, 3, 6, 7) for _ in range(50)]
    for special in (math.nan, math.inf, -math.inf):
        for k in range(6):
            a = rng.normal(size=6)
            a[k] = special
            cases.append(a)
    both = rng.normal(size=6)
    both[1], both[4] = math.inf, -math.inf              # their sum is NaN, yet no value is
    cases.append(both)
    for a in cases:
        want = float(np.abs(a).max())
        got = max_abs(a)
        assert got == want or (math.isnan(got) and math.isnan(want)), (a, got, want)
    assert not max_abs(np.array([0.1, math.nan, 0.2])) <= 1.0      # how the checks use it
