"""The random stream the hot-path kernels draw from: xoshiro256** (Blackman & Vigna, "Scrambled
linear pseudorandom number generators", ACM TOMS 2021) on a (4,) uint64 state array that its
owner (one localizer) keeps, uniforms in [0, 1) from the top 53 bits of each output, standard
normals by Box-Muller (polynomial sin/cos, kernels.trig).

Why not NumPy's Generator: numba can take one, but passing it costs ~13 us per call (three
``ctypes.cast`` of its function pointers, and a slow typeof) and each draw is an indirect
call; a state array is passed like any array (< 1 us) and a draw is a few inlined integer
operations. Same seed, same stream; the stream is not NumPy's (NumPy reference of both the
generator and the normals in tests/kernels/test_random_kernels.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .trig import sincos

_U53 = 1.0 / 9007199254740992.0  # 2^-53
_TWO_PI = 2.0 * math.pi
#: SeedSequence spawn key of the kernels' stream (so it is not the words NumPy's PCG64
#: takes from the same seed)
SPAWN_KEY = (0x6B65726E,)


def new_state(seed: int) -> np.ndarray:
    """A fresh (4,) uint64 xoshiro256** state from an integer seed (>= 0), through NumPy's
    SeedSequence (never all zero)."""
    s = np.random.SeedSequence(int(seed), spawn_key=SPAWN_KEY).generate_state(4, np.uint64)
    if not s.any():
        s[0] = np.uint64(0x9E3779B97F4A7C15)
    return np.ascontiguousarray(s, dtype=np.uint64)


@njit(cache=True, inline="always")
def _rotl(x: np.uint64, k: int) -> np.uint64:
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@njit(cache=True, inline="always")
def _next(s0: np.uint64, s1: np.uint64, s2: np.uint64, s3: np.uint64):
    """One xoshiro256** step: (output, new state words)."""
    r = _rotl(s1 * np.uint64(5), 7) * np.uint64(9)
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return r, s0, s1, s2, s3


@njit(cache=True, inline="always")
def _unit(r: np.uint64) -> float:
    """[0, 1) from the top 53 bits."""
    return np.float64(r >> np.uint64(11)) * _U53


@njit(cache=True)
def fill_uniform(state: np.ndarray, out: np.ndarray) -> None:
    """out (1-D) <- uniform draws in [0, 1); advances ``state`` by out.size steps."""
    s0, s1, s2, s3 = state[0], state[1], state[2], state[3]
    for k in range(out.shape[0]):
        r, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        out[k] = _unit(r)
    state[0], state[1], state[2], state[3] = s0, s1, s2, s3


@njit(cache=True)
def fill_normal(state: np.ndarray, out: np.ndarray) -> None:
    """out (1-D) <- standard normal draws, two per two steps (Box-Muller: radius
    sqrt(-2 log u1) with u1 in (0, 1], angle 2 pi u2 - pi; an odd last draw uses the
    cosine and discards the sine); advances ``state`` by 2 ceil(out.size / 2) steps."""
    s0, s1, s2, s3 = state[0], state[1], state[2], state[3]
    m = out.shape[0]
    for k in range(0, m, 2):
        r, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        u1 = 1.0 - _unit(r)
        r, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        phi = _unit(r) * _TWO_PI - math.pi
        rad = math.sqrt(-2.0 * math.log(u1))
        sn, cs = sincos(phi)
        out[k] = rad * cs
        if k + 1 < m:
            out[k + 1] = rad * sn
    state[0], state[1], state[2], state[3] = s0, s1, s2, s3


@njit(cache=True)
def uniform(state: np.ndarray) -> float:
    """One uniform draw in [0, 1)."""
    r, state[0], state[1], state[2], state[3] = _next(state[0], state[1], state[2], state[3])
    return _unit(r)
