"""mcl.kernels.weights.reweigh against a NumPy reference on seeded inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcl.kernels.weights import reweigh


def ref_reweigh(w, ll):
    ll = np.where(np.isfinite(ll), ll, -np.inf)
    lw = np.log(np.maximum(w, 1e-300)) + ll
    top = np.max(lw)
    e = np.exp(lw - top)
    s = e.sum()
    out = e / s
    return out, top, s, 1.0 / np.sum(out * out)


@pytest.mark.parametrize("seed", range(4))
def test_reweigh_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    n = [1, 7, 2000, 20_000][seed]
    w = rng.random(n)
    w[rng.random(n) < 0.1] = 0.0  # log of a zero weight: 1e-300
    w /= max(w.sum(), 1e-300)
    ll = rng.normal(-300.0, 40.0, n)
    bad = rng.random(n) < 0.05
    ll[bad] = rng.choice([np.nan, np.inf, -np.inf], size=int(bad.sum()))
    if not np.isfinite(ll).any():
        ll[0] = -1.0
    out = np.empty(n)
    top, s, ess = reweigh(w, ll, out)
    r_out, r_top, r_s, r_ess = ref_reweigh(w, ll)
    assert top == pytest.approx(r_top, rel=1e-15)
    assert s == pytest.approx(r_s, rel=1e-12)
    assert ess == pytest.approx(r_ess, rel=1e-12)
    np.testing.assert_allclose(out, r_out, rtol=1e-12, atol=1e-300)


def test_reweigh_with_every_particle_impossible():
    out = np.empty(3)
    top, s, ess = reweigh(np.full(3, 1 / 3), np.array([np.nan, -np.inf, np.inf]), out)
    assert top == -math.inf and s == 0.0 and ess == 0.0


@pytest.mark.parametrize("n", [1, 2000])
def test_reweigh_with_equal_prior_weights_matches_numpy(n):
    """Equal prior weights (after a resampling) take the kernel's one-log path."""
    rng = np.random.default_rng(n)
    w = np.full(n, 1.0 / n)
    ll = rng.normal(-300.0, 40.0, n)
    ll[rng.random(n) < 0.05] = -np.inf
    ll[0] = -1.0
    out = np.empty(n)
    top, s, ess = reweigh(w, ll, out)
    r_out, r_top, r_s, r_ess = ref_reweigh(w, ll)
    assert top == r_top
    assert s == pytest.approx(r_s, rel=1e-12)
    assert ess == pytest.approx(r_ess, rel=1e-12)
    np.testing.assert_allclose(out, r_out, rtol=1e-12, atol=1e-300)


def test_exp_shifted_is_numpy_exp():
    from mcl.kernels.weights import exp_shifted

    rng = np.random.default_rng(8)
    x = np.concatenate([rng.uniform(-800.0, 0.0, 50_000), rng.uniform(-1.0, 0.0, 10_000),
                        [0.0, -1e-300, -707.9, -708.0, -708.1, -np.inf]])
    out = x + 3.5
    s = exp_shifted(out, 3.5)
    want = np.where(x >= -708.0, np.exp(x), 0.0)
    np.testing.assert_allclose(out, want, rtol=1e-15, atol=0.0)  # x + 3.5 - 3.5 rounds too
    assert s == pytest.approx(want.sum(), rel=1e-13)
