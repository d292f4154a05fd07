"""Tests of mcl.estimate: weighted circular statistics and the best cluster."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcl.estimate import best_cluster, weighted_stats


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def test_circular_mean_across_the_wrap():
    p = np.array([[0.0, 0.0, math.pi - 0.1], [0.0, 0.0, -math.pi + 0.1]])
    st = weighted_stats(p, np.array([1.0, 1.0]))
    assert abs(_wrap(st.mean[2] - math.pi)) < 1e-12  # not 0, the arithmetic mean
    st = weighted_stats(p, np.array([3.0, 1.0]))
    # arctan2(3 sin(pi-0.1) + sin(-pi+0.1), 3 cos(pi-0.1) + cos(-pi+0.1))
    expected = math.pi - math.atan(0.5 * math.tan(0.1))
    assert abs(_wrap(st.mean[2] - expected)) < 1e-12
    assert st.weight == 4.0
    # its yaw variance is that of +-0.1 around ~pi, not of +-3.04
    assert st.cov[2, 2] < 0.011


def test_covariance_equals_weighted_numpy_cov():
    rng = np.random.default_rng(5)
    n = 400
    xy = rng.multivariate_normal([2.0, -1.0], [[0.3, 0.1], [0.1, 0.2]], size=n)
    # yaw residuals symmetric around pi (pairs +-d with equal weight), so the circular mean
    # equals the arithmetic mean of the unwrapped angles and numpy.cov applies exactly
    d = rng.normal(0.0, 0.2, n // 2)
    yaw_unwrapped = math.pi + np.concatenate([d, -d])
    w_half = rng.random(n // 2)
    w = np.concatenate([w_half, w_half])
    p = np.column_stack([xy, _wrap(yaw_unwrapped)])
    assert np.any(p[:, 2] < 0) and np.any(p[:, 2] > 0)  # straddles the wrap
    st = weighted_stats(p, w)
    ref = np.cov(np.column_stack([xy, yaw_unwrapped]).T, aweights=w, bias=True)
    np.testing.assert_allclose(st.cov, ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(st.mean[:2], np.average(xy, axis=0, weights=w), rtol=1e-12)
    assert abs(_wrap(st.mean[2] - math.pi)) < 1e-12
    np.testing.assert_array_equal(st.cov, st.cov.T)
    # weights need not be normalised
    st2 = weighted_stats(p, 7.5 * w)
    np.testing.assert_allclose(st2.cov, st.cov, rtol=1e-12, atol=1e-15)


def test_covariance_generic_against_residual_formula():
    rng = np.random.default_rng(8)
    p = np.column_stack([rng.normal(0, 1, 300), rng.normal(5, 2, 300),
                         _wrap(rng.normal(3.0, 0.3, 300))])
    w = rng.random(300)
    st = weighted_stats(p, w)
    wn = w / w.sum()
    myaw = math.atan2(wn @ np.sin(p[:, 2]), wn @ np.cos(p[:, 2]))
    r = np.column_stack([p[:, 0] - wn @ p[:, 0], p[:, 1] - wn @ p[:, 1],
                         _wrap(p[:, 2] - myaw)])
    ref = sum(wi * np.outer(ri, ri) for wi, ri in zip(wn, r))
    np.testing.assert_allclose(st.cov, ref, rtol=1e-9, atol=1e-12)
    # x, y block against numpy.cov directly
    np.testing.assert_allclose(st.cov[:2, :2], np.cov(p[:, :2].T, aweights=w, bias=True),
                               rtol=1e-9)
    assert np.all(np.linalg.eigvalsh(st.cov) >= -1e-12)


def test_zero_weights_fall_back_to_uniform():
    p = np.array([[0.0, 0.0, 0.0], [2.0, 4.0, 0.2]])
    st = weighted_stats(p, np.zeros(2))
    np.testing.assert_allclose(st.mean, [1.0, 2.0, 0.1], atol=1e-12)


def test_best_cluster_picks_the_heaviest():
    rng = np.random.default_rng(1)
    a = np.column_stack([rng.normal(0, 0.1, 300), rng.normal(0, 0.1, 300),
                         rng.normal(0.5, 0.05, 300)])
    b = np.column_stack([rng.normal(10, 0.1, 200), rng.normal(-4, 0.1, 200),
                         _wrap(rng.normal(math.pi, 0.05, 200))])
    p = np.concatenate([a, b])
    # b has fewer particles but 70 % of the weight
    w = np.concatenate([np.full(300, 0.3 / 300), np.full(200, 0.7 / 200)])
    st, n_clusters = best_cluster(p, w, 0.5, math.radians(10))
    assert n_clusters == 2
    assert st.weight == pytest.approx(0.7, rel=1e-12)
    ref = weighted_stats(b, w[300:])
    np.testing.assert_allclose(st.mean, ref.mean, atol=1e-12)
    np.testing.assert_allclose(st.cov, ref.cov, atol=1e-15)
    assert abs(_wrap(st.mean[2] - math.pi)) < 0.02
    # the whole set's covariance is far larger than the cluster's
    assert np.trace(weighted_stats(p, w).cov[:2, :2]) > 100 * np.trace(st.cov[:2, :2])
    # flip the weights: the other cluster wins
    st, _ = best_cluster(p, w[::-1].copy(), 0.5, math.radians(10))
    assert st.weight == pytest.approx(200 * 0.7 / 200 + 100 * 0.3 / 300, rel=1e-9)
    np.testing.assert_allclose(st.mean[:2], [0.0, 0.0], atol=0.05)


def test_best_cluster_single_cluster_has_full_weight():
    rng = np.random.default_rng(2)
    p = np.column_stack([rng.normal(1, 0.05, 100), rng.normal(1, 0.05, 100),
                         rng.normal(0, 0.02, 100)])
    w = rng.random(100)
    st, n = best_cluster(p, w, 0.5, math.radians(10))
    assert n == 1 and st.weight == 1.0
    np.testing.assert_allclose(st.mean, weighted_stats(p, w).mean, atol=1e-12)
