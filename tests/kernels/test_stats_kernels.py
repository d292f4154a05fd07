"""mcl.kernels.stats (weighted pose statistics of a set or a cluster) and the estimate built on
it (mcl.estimate.estimate_set) against NumPy references on seeded inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcl.estimate import estimate_set
from mcl.kernels.resample import cluster_labels
from mcl.kernels.stats import pose_moments, weighted_pose_stats


def ref_stats(p, w):
    total = w.sum()
    if not total > 0:
        w, total = np.ones(len(p)), float(len(p))
    wn = w / total
    mean = np.array([wn @ p[:, 0], wn @ p[:, 1],
                     math.atan2(wn @ np.sin(p[:, 2]), wn @ np.cos(p[:, 2]))])
    r = p - mean
    r[:, 2] = (r[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return mean, (r * wn[:, None]).T @ r, total


def _set(rng, n, k):
    centres = rng.uniform(-5, 5, size=(k, 3))
    p = np.concatenate([c + rng.normal(0, [0.3, 0.3, 0.4], size=(n // k, 3)) for c in centres])
    p[:, 2] = (p[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return p


@pytest.mark.parametrize("seed", range(4))
def test_weighted_pose_stats_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    p = _set(rng, [5, 300, 2000, 20_000][seed], 1 + seed)
    p[:, 2] += rng.choice([0.0, 2 * math.pi, -4 * math.pi], size=len(p))  # unwrapped yaw
    w = rng.random(len(p))
    mean, cov, total = weighted_pose_stats(p, w)
    r_mean, r_cov, r_total = ref_stats(p, w)
    assert total == pytest.approx(r_total, rel=1e-12)
    np.testing.assert_allclose(mean, r_mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cov, r_cov, rtol=1e-9, atol=1e-13)
    # zero weights: every pose counts once
    mean, cov, total = weighted_pose_stats(p, np.zeros(len(p)))
    r_mean, r_cov, _ = ref_stats(p, np.zeros(len(p)))
    assert total == len(p)
    np.testing.assert_allclose(mean, r_mean, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_estimate_set_matches_numpy(seed):
    rng = np.random.default_rng(10 + seed)
    p = _set(rng, 3000, [1, 2, 3, 5][seed])
    w = rng.random(len(p)) ** 3
    bxy, bth = 0.5, math.radians(10)
    whole, best_st, n = estimate_set(p, w, bxy, bth)
    mean, cov, b_mean, b_cov, share = (whole.mean, whole.cov, best_st.mean, best_st.cov,
                                       best_st.weight)
    r_mean, r_cov, r_total = ref_stats(p, w)
    assert whole.weight == pytest.approx(r_total, rel=1e-12)
    np.testing.assert_allclose(mean, r_mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cov, r_cov, rtol=1e-9, atol=1e-13)
    labels = cluster_labels(p, bxy, bth)
    assert n == labels.max() + 1
    cw = np.bincount(labels, weights=w)
    best = int(np.argmax(cw))
    sel = labels == best
    rb_mean, rb_cov, _ = ref_stats(p[sel], w[sel])
    np.testing.assert_allclose(b_mean, rb_mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b_cov, rb_cov, rtol=1e-9, atol=1e-13)
    assert share == pytest.approx(1.0 if n == 1 else cw[best] / cw.sum(), rel=1e-12)


def test_pose_moments_of_one_cluster():
    rng = np.random.default_rng(5)
    p = _set(rng, 900, 3)
    w = rng.random(len(p))
    labels = np.repeat(np.arange(3), 300)
    for c in range(3):
        mean, cov, total = pose_moments(p, w, labels, c)
        r_mean, r_cov, r_total = ref_stats(p[labels == c], w[labels == c])
        assert total == pytest.approx(r_total, rel=1e-12)
        np.testing.assert_allclose(mean, r_mean, rtol=0, atol=1e-12)
        np.testing.assert_allclose(cov, r_cov, rtol=1e-9, atol=1e-13)
