"""mcl.kernels.trig.sincos against NumPy's sin and cos on seeded inputs."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mcl.kernels.trig import sincos


@njit(cache=True)
def _all(a):
    s = np.empty_like(a)
    c = np.empty_like(a)
    for i in range(a.shape[0]):
        s[i], c[i] = sincos(a[i])
    return s, c


def test_sincos_matches_numpy():
    rng = np.random.default_rng(17)
    for lim in (math.pi, 4 * math.pi, 1e3, 1e5):
        a = rng.uniform(-lim, lim, 50_000)
        s, c = _all(a)
        assert np.abs(s - np.sin(a)).max() <= 3e-16
        assert np.abs(c - np.cos(a)).max() <= 3e-16
    # quadrant edges and exact values
    k = np.arange(-8, 9) * (math.pi / 4)
    a = np.concatenate([k, np.nextafter(k, np.inf), np.nextafter(k, -np.inf), [0.0, 1e-300]])
    s, c = _all(a)
    np.testing.assert_allclose(s, np.sin(a), rtol=0, atol=3e-16)
    np.testing.assert_allclose(c, np.cos(a), rtol=0, atol=3e-16)
    assert s[-1] == 1e-300 and c[-1] == 1.0


def test_sincos_of_non_finite_is_nan():
    s, c = _all(np.array([np.nan, np.inf, -np.inf]))
    assert np.isnan(s).all() and np.isnan(c).all()
