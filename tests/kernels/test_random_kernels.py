"""mcl.kernels.random (xoshiro256** state, uniforms, Box-Muller normals) against a Python
transcription of the generator and NumPy for the transforms, on seeded states."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcl.kernels.random import fill_normal, fill_uniform, new_state, uniform

M64 = (1 << 64) - 1


def ref_next(s):
    """xoshiro256** (Blackman & Vigna's reference C code) on Python ints; s: list of 4."""
    def rotl(x, k):
        return ((x << k) | (x >> (64 - k))) & M64

    r = (rotl((s[1] * 5) & M64, 7) * 9) & M64
    t = (s[1] << 17) & M64
    s[2] ^= s[0]
    s[3] ^= s[1]
    s[1] ^= s[2]
    s[0] ^= s[3]
    s[2] ^= t
    s[3] = rotl(s[3], 45)
    return r


def ref_uniforms(state, n):
    s = [int(x) for x in state]
    return np.array([(ref_next(s) >> 11) * 2.0 ** -53 for _ in range(n)]), s


def test_uniforms_are_the_reference_generator():
    st = new_state(42)
    want, s_end = ref_uniforms(st, 1001)
    got = np.empty(1001)
    fill_uniform(st, got)
    np.testing.assert_array_equal(got, want)
    assert [int(x) for x in st] == s_end
    one = uniform(st)
    assert one == ref_uniforms(np.array(s_end, dtype=np.uint64), 1)[0][0]


@pytest.mark.parametrize("n", [1000, 999])
def test_normals_are_box_muller_of_the_reference_uniforms(n):
    st = new_state(7)
    u, s_end = ref_uniforms(st, 2 * ((n + 1) // 2))
    u1, u2 = 1.0 - u[0::2], u[1::2] * 2 * math.pi - math.pi
    rad = np.sqrt(-2.0 * np.log(u1))
    want = np.column_stack([rad * np.cos(u2), rad * np.sin(u2)]).ravel()[:n]
    got = np.empty(n)
    fill_normal(st, got)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    assert [int(x) for x in st] == s_end


def test_streams_are_seeded_distinct_and_standard():
    a, b = np.empty(200_000), np.empty(200_000)
    fill_normal(new_state(1), a)
    fill_normal(new_state(1), b)
    np.testing.assert_array_equal(a, b)
    fill_normal(new_state(2), b)
    assert not np.array_equal(a, b)
    assert abs(a.mean()) < 0.01 and abs(a.std() - 1.0) < 0.01
    assert abs(np.mean(a ** 4) - 3.0) < 0.05  # the tails of a normal
    # against the normal CDF at a few points
    for x, p in ((-1.0, 0.158655), (0.0, 0.5), (1.5, 0.933193)):
        assert abs(np.mean(a < x) - p) < 0.004
    u = np.empty(100_000)
    fill_uniform(new_state(3), u)
    assert u.min() >= 0.0 and u.max() < 1.0
    assert np.histogram(u, bins=10, range=(0, 1))[0].min() > 9_500


def test_log_of_the_bits_is_numpy_log():
    from numba import njit

    from mcl.kernels.random import _log_bits

    @njit
    def logs(x):
        b = x.view(np.uint64)
        out = np.empty(x.shape[0])
        for k in range(x.shape[0]):
            out[k] = _log_bits(b[k])
        return out

    rng = np.random.default_rng(3)
    x = np.concatenate([rng.random(100_000), 1.0 - rng.random(1000) * 1e-12,
                        [2.0 ** -53, 0.5, 1.0, np.sqrt(0.5), np.nextafter(np.sqrt(2) / 2, 1)]])
    x = x[x > 0]
    np.testing.assert_allclose(logs(x), np.log(x), rtol=4e-16, atol=1e-300)
