"""The measurement update of the particle weights in one kernel: prior times likelihood in the
log domain, normalised, with the effective sample size (NumPy reference in
tests/kernels/test_weights_kernels.py)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# fdlibm's __ieee754_exp: exp(r) = 1 + 2r / (2 - c), c = r - r^2 (P1 + r^2 (P2 + ...))
_INV_LN2 = 1.44269504088896338700e00
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_P1 = 1.66666666666666019037e-01
_P2 = -2.77777777770155933842e-03
_P3 = 6.61375632143793436117e-05
_P4 = -1.65339022054652515390e-06
_P5 = 4.13813679705723846039e-08
_X_MIN = -708.0  # below: 0 (2^k would not be a normal double; such a weight is 0 anyway)


@njit(cache=True, error_model="numpy")  # no ZeroDivisionError branch: the loops vectorise
def exp_shifted(x: np.ndarray, shift: float) -> float:
    """x <- exp(x - shift) in place, for x - shift <= 0 (0 below -708 and for -inf); returns
    the sum. fdlibm's reduction and polynomial (within 1 ulp of libm), 2^k from its bits:
    two vectorised passes instead of one libm call per element (in place: with a second
    array that may be the same, LLVM's overlap check sends the loop to its scalar copy)."""
    out = x
    n = x.shape[0]
    scale = np.empty(n, dtype=np.int64)
    for i in range(n):
        d = x[i] - shift
        keep = d >= _X_MIN
        d = max(d, _X_MIN)
        k = np.floor(d * _INV_LN2 + 0.5)
        hi = d - k * _LN2_HI
        lo = k * _LN2_LO
        r = hi - lo
        t = r * r
        c = r - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
        y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
        out[i] = y if keep else 0.0
        scale[i] = (np.int64(k) + 1023) << 52
    two_k = scale.view(np.float64)
    s = 0.0
    for i in range(n):
        e = out[i] * two_k[i]
        out[i] = e
        s += e
    return s


@njit(cache=True, error_model="numpy")
def reweigh(weights: np.ndarray, log_lik: np.ndarray, out: np.ndarray
            ) -> tuple[float, float, float]:
    """out = normalised weights * exp(log_lik), i.e. exp(log max(w, 1e-300) + ll - top) / s.

    Non-finite log_lik entries count as impossible (-inf). Returns (top, s, ess): top the
    largest log w + ll, s the sum of exp(. - top) before normalising (so log sum_i w_i p_i =
    top + log s), ess = 1 / sum(out^2). When no particle is possible top is -inf, ``out``
    is left unspecified and s = ess = 0."""
    n = weights.shape[0]
    # equal prior weights (after every resampling): one log for all, and the loop vectorises
    w0 = weights[0] if n > 0 else 1.0
    equal = True
    for i in range(n):
        equal &= weights[i] == w0
    if equal:
        log_w0 = math.log(max(w0, 1e-300))
        for i in range(n):
            ll = log_lik[i]
            out[i] = log_w0 + ll if abs(ll) < math.inf else -math.inf
    else:
        for i in range(n):
            ll = log_lik[i]
            out[i] = (math.log(max(weights[i], 1e-300)) + ll if abs(ll) < math.inf
                      else -math.inf)
    top = -math.inf
    for i in range(n):
        top = max(top, out[i])
    if not top > -math.inf:
        return -math.inf, 0.0, 0.0
    s = exp_shifted(out, top)
    sq = 0.0
    inv = 1.0 / s
    for i in range(n):
        v = out[i] * inv
        out[i] = v
        sq += v * v
    return top, s, 1.0 / sq
