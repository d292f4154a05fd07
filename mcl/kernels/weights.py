"""The measurement update of the particle weights in one kernel: prior times likelihood in the
log domain, normalised, with the effective sample size (NumPy reference in
tests/kernels/test_weights_kernels.py)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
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
    log_w0 = math.log(max(w0, 1e-300))
    top = -math.inf
    for i in range(n):
        ll = log_lik[i]
        lw_prior = log_w0 if equal else math.log(max(weights[i], 1e-300))
        lw = lw_prior + ll if abs(ll) < math.inf else -math.inf
        out[i] = lw
        top = max(top, lw)
    if not top > -math.inf:
        return -math.inf, 0.0, 0.0
    s = 0.0
    for i in range(n):
        e = math.exp(out[i] - top)
        out[i] = e
        s += e
    sq = 0.0
    for i in range(n):
        v = out[i] / s
        out[i] = v
        sq += v * v
    return top, s, 1.0 / sq
