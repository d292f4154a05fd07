"""The random stream the hot-path kernels draw from: xoshiro256** (Blackman & Vigna, "Scrambled
linear pseudorandom number generators", ACM TOMS 2021) on a (4,) uint64 state array that its
owner (one localizer) keeps, uniforms in [0, 1) from the top 53 bits of each output, standard
normals by Box-Muller (fdlibm's log polynomial on the bits, polynomial sin/cos of kernels.trig:
the transform loop vectorises; no libm call).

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


# fdlibm's __ieee754_log: log(1 + f) = f - hfsq + s (hfsq + R(s^2)), s = f / (2 + f)
_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_SQRT2 = 1.4142135623730951


@njit(cache=True, inline="always")
def _log_bits(b: np.uint64) -> float:
    """log x of the positive normal double x whose bits are b (fdlibm's reduction to
    [sqrt(2)/2, sqrt(2)) and polynomial, branch-free so a loop around it vectorises)."""
    k = np.int64(b >> np.uint64(52)) - 1023
    m = _bits_mantissa(b)  # x's mantissa in [1, 2)
    big = m > _SQRT2
    m = 0.5 * m if big else m
    dk = np.float64(k + 1 if big else k)
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    hfsq = 0.5 * f * f
    return dk * _LN2_HI - ((hfsq - (s * (hfsq + t1 + t2) + dk * _LN2_LO)) - f)


@njit(cache=True, inline="always")
def _bits_mantissa(b: np.uint64) -> float:
    """The mantissa of the double with bits b, as a double in [1, 2): 1 + fraction / 2^52
    (exact: the fraction has 52 bits)."""
    return 1.0 + np.float64(np.int64(b & np.uint64(0x000FFFFFFFFFFFFF))) * 2.220446049250313e-16


@njit(cache=True, fastmath={"nnan", "ninf", "afn"})
def _sqrt(x: float) -> float:
    """sqrt of a finite x >= 0 as the instruction (numba calls libm's sqrt, which a loop
    cannot vectorise around; these flags let LLVM use the intrinsic once inlined)."""
    return math.sqrt(x)


@njit(cache=True, error_model="numpy")  # no ZeroDivisionError branch: the loop vectorises
def fill_normal(state: np.ndarray, out: np.ndarray) -> None:
    """out (1-D) <- standard normal draws, a pair per two steps (Box-Muller: radius
    sqrt(-2 log u1) with u1 in (0, 1], angle 2 pi u2 - pi; an odd last draw uses the
    cosine and discards the sine); advances ``state`` by 2 ceil(out.size / 2) steps.

    Two passes: the generator (sequential, a few integer operations per draw) fills u1 and
    u2; the transform (polynomial log and sin/cos) then vectorises."""
    m = out.shape[0]
    pairs = (m + 1) // 2
    u1 = np.empty(pairs)
    phi = np.empty(pairs)
    s0, s1, s2, s3 = state[0], state[1], state[2], state[3]
    for k in range(pairs):
        r, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        u1[k] = 1.0 - _unit(r)
        r, s0, s1, s2, s3 = _next(s0, s1, s2, s3)
        phi[k] = _unit(r) * _TWO_PI - math.pi
    state[0], state[1], state[2], state[3] = s0, s1, s2, s3
    bits = u1.view(np.uint64)
    full = m // 2
    for k in range(full):
        rad = _sqrt(-2.0 * _log_bits(bits[k]))
        sn, cs = sincos(phi[k])
        out[2 * k] = rad * cs
        out[2 * k + 1] = rad * sn
    if pairs > full:  # odd m
        k = full
        rad = _sqrt(-2.0 * _log_bits(bits[k]))
        out[2 * k] = rad * sincos(phi[k])[1]


@njit(cache=True)
def uniform(state: np.ndarray) -> float:
    """One uniform draw in [0, 1)."""
    r, state[0], state[1], state[2], state[3] = _next(state[0], state[1], state[2], state[3])
    return _unit(r)
