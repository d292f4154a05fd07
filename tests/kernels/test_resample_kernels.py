"""Tests of mcl.kernels.resample: low-variance and multinomial resampling, the KLD bound
(Fox 2003), KLD set sizing and histogram clustering, each against a slow reference."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest
from scipy.stats import norm

from mcl.kernels.resample import (
    cluster_labels,
    kld_limit,
    multinomial_indices,
    systematic_indices,
)

Z99 = float(norm.ppf(0.99))


# -- references ---------------------------------------------------------------------------
def ref_systematic(weights, n_out, u0):
    """Index whose cumulative-weight interval holds (u0 + j) / n_out (scaled by the total)."""
    c = np.cumsum(weights)
    u = (u0 + np.arange(n_out)) / n_out * c[-1]
    return np.minimum(np.searchsorted(c, u, side="left"), len(weights) - 1)


def ref_multinomial(weights, uniforms):
    c = np.cumsum(weights)
    return np.minimum(np.searchsorted(c, uniforms * c[-1], side="left"), len(weights) - 1)


def ref_kld_limit(k, err, z):
    """Fox, IJRR 2003, eq. (12)."""
    if k <= 1:
        return 0.0
    return (k - 1) / (2 * err) * (1 - 2 / (9 * (k - 1)) + math.sqrt(2 / (9 * (k - 1))) * z) ** 3


def _bin(p, bin_xy, bin_theta):
    n_theta = max(1, math.ceil(2 * math.pi / bin_theta - 1e-9))
    it = math.floor(((p[2] + math.pi) % (2 * math.pi)) / bin_theta) % n_theta
    return (math.floor(p[0] / bin_xy), math.floor(p[1] / bin_xy), it), n_theta


def ref_kld_count(particles, bin_xy, bin_theta, err, z, n_min, n_max):
    seen = set()
    n = min(len(particles), n_max)
    for i in range(n):
        key, _ = _bin(particles[i], bin_xy, bin_theta)
        seen.add(key)
        if i + 1 >= n_min and i + 1 >= ref_kld_limit(len(seen), err, z):
            return i + 1
    return n


def ref_clusters(particles, bin_xy, bin_theta):
    """Breadth-first search over occupied bins, 26-neighbourhood, yaw index wrapped."""
    keys = []
    n_theta = 1
    for p in particles:
        key, n_theta = _bin(p, bin_xy, bin_theta)
        keys.append(key)
    occupied = set(keys)
    label_of: dict = {}
    for start in sorted(occupied):
        if start in label_of:
            continue
        label = len(set(label_of.values()))
        label_of[start] = label
        queue = deque([start])
        while queue:
            ix, iy, it = queue.popleft()
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    for dt in (-1, 0, 1):
                        nb = (ix + dx, iy + dy, (it + dt) % n_theta)
                        if nb in occupied and nb not in label_of:
                            label_of[nb] = label
                            queue.append(nb)
    return np.array([label_of[k] for k in keys])


def _same_partition(a, b) -> bool:
    pairs = set(zip(a.tolist(), b.tolist()))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


# -- systematic ---------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(8))
def test_systematic_matches_searchsorted(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 300))
    w = rng.random(n) ** 3
    w[rng.random(n) < 0.2] = 0.0  # some zero weights
    if w.sum() == 0:
        w[0] = 1.0
    w /= w.sum()
    for n_out in (1, n, 2 * n + 1, 97):
        u0 = float(rng.random())
        idx = systematic_indices(w, n_out, u0)
        assert idx.dtype == np.int64 and idx.shape == (n_out,)
        np.testing.assert_array_equal(idx, ref_systematic(w, n_out, u0))
        assert np.all(np.diff(idx) >= 0)
        if u0 > 0:
            assert np.all(w[idx] > 0)  # zero-weight particles are never drawn


@pytest.mark.parametrize("seed", range(5))
def test_systematic_counts_within_floor_ceil(seed):
    rng = np.random.default_rng(100 + seed)
    n = 500
    w = rng.dirichlet(np.full(n, 0.3))
    for n_out in (n, 1234):
        counts = np.bincount(systematic_indices(w, n_out, float(rng.random())), minlength=n)
        expected = n_out * w
        assert counts.sum() == n_out
        assert np.all(counts >= np.floor(expected) - 1e-9)
        assert np.all(counts <= np.ceil(expected) + 1e-9)


def test_systematic_unnormalised_and_single_weight():
    w = np.array([2.0, 0.0, 6.0])  # total 8: intervals [0, 2], (2, 8]
    np.testing.assert_array_equal(systematic_indices(w, 4, 0.5), [0, 2, 2, 2])
    np.testing.assert_array_equal(systematic_indices(np.array([1.0]), 5, 0.3), np.zeros(5))


# -- multinomial --------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(5))
def test_multinomial_matches_searchsorted(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 200))
    w = rng.random(n)
    w[rng.random(n) < 0.3] = 0.0
    w[-1] += 1e-3
    m = int(rng.integers(1, 500))
    u = np.sort(rng.random(m))
    idx = multinomial_indices(w, u)
    np.testing.assert_array_equal(idx, ref_multinomial(w, u))
    assert np.all(w[idx] > 0)


def test_multinomial_frequencies():
    rng = np.random.default_rng(3)
    w = np.array([0.1, 0.6, 0.0, 0.3])
    m = 200_000
    counts = np.bincount(multinomial_indices(w, np.sort(rng.random(m))), minlength=4) / m
    np.testing.assert_allclose(counts, w, atol=4 * math.sqrt(0.25 / m))


# -- KLD bound ----------------------------------------------------------------------------
def test_kld_limit_is_fox_2003():
    for k in (0, 1, 2, 3, 10, 57, 1000, 10_000):
        for err in (0.01, 0.05, 0.2):
            for z in (Z99, 0.99, norm.ppf(0.95)):
                assert kld_limit(k, err, float(z)) == pytest.approx(ref_kld_limit(k, err, z),
                                                                    rel=1e-12)
    assert kld_limit(1, 0.05, Z99) == 0.0
    # Fox's example scale: 100 bins, err 0.05, 99 %: about 1400 samples
    assert 1300 < kld_limit(100, 0.05, Z99) < 1500


def test_nav2_z_099_gives_a_smaller_bound():
    # nav2 passes pf_z = 0.99 as the quantile itself: that is 83.9 % confidence, not 99 %.
    assert norm.cdf(0.99) == pytest.approx(0.839, abs=1e-3)
    for k in (2, 10, 100, 1000):
        assert kld_limit(k, 0.05, 0.99) < kld_limit(k, 0.05, Z99)
    assert kld_limit(100, 0.05, 0.99) < 0.85 * kld_limit(100, 0.05, Z99)


# -- KLD sample count ---------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(4))
def test_kld_count_of_resample_poses_matches_the_bin_walk(seed):
    """The KLD count inside resample_poses against the Python bin walk (ref_kld_count) over
    the same drawn order, from a compact set to thousands of bins (hash table grows)."""
    from mcl.kernels.random import new_state
    from mcl.kernels.resample import ResampleParams, resample_poses

    rng = np.random.default_rng(40 + seed)
    n = 3000
    spread = [0.05, 0.5, 2.0, 30.0][seed]
    poses = np.column_stack([rng.normal(3.0, spread, n), rng.normal(-7.0, spread, n),
                             rng.uniform(-math.pi, math.pi, n) * min(1.0, spread)])
    w = np.full(n, 1.0 / n)
    for n_min, n_max in ((1, n), (100, 2000), (500, 500)):
        for bxy, bth in ((0.5, math.radians(10)), (0.2, 0.5)):
            params = ResampleParams(True, n_min, n_max, bxy, bth, 0.05, Z99)
            got = resample_poses(poses, w, np.empty(0, dtype=np.int64), params, False,
                                 new_state(seed))
            whole = resample_poses(poses, w, np.empty(0, dtype=np.int64), params, True,
                                   new_state(seed))
            m = ref_kld_count(whole, bxy, bth, 0.05, Z99, n_min, n_max)
            np.testing.assert_array_equal(got, whole[:m])
            assert min(n_min, n) <= len(got) <= min(n_max, n)


def test_kld_count_one_bin_gives_min():
    from mcl.kernels.random import new_state
    from mcl.kernels.resample import ResampleParams, resample_poses

    p = np.tile([0.1, 0.1, 0.0], (1000, 1))
    params = ResampleParams(True, 37, 1000, 0.5, 0.2, 0.05, Z99)
    got = resample_poses(p, np.full(1000, 1e-3), np.empty(0, dtype=np.int64), params, False,
                         new_state(0))
    assert len(got) == 37


# -- clustering ---------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_cluster_labels_match_bfs(seed):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-10, 10, size=(int(rng.integers(1, 6)), 3))
    parts = [c + rng.normal(0, [0.4, 0.4, 0.3], size=(int(rng.integers(1, 200)), 3))
             for c in centres]
    p = np.concatenate(parts)
    p[:, 2] = (p[:, 2] + math.pi) % (2 * math.pi) - math.pi
    for bin_xy, bin_theta in ((0.5, math.radians(10)), (0.25, 0.3), (1.0, 2.5), (0.5, 7.0)):
        labels = cluster_labels(p, bin_xy, bin_theta)
        ref = ref_clusters(p, bin_xy, bin_theta)
        assert labels.dtype == np.int64
        assert _same_partition(labels, ref), (bin_xy, bin_theta)
        assert set(labels.tolist()) == set(range(labels.max() + 1))


def test_cluster_labels_with_more_bins_than_the_first_table():
    # 3000 particles over 40 m: ~2900 bins, the table doubles twice from FIRST_TABLE
    rng = np.random.default_rng(9)
    p = np.column_stack([rng.uniform(-20, 20, 3000), rng.uniform(-20, 20, 3000),
                         rng.uniform(-math.pi, math.pi, 3000)])
    p[:600] = p[0] + rng.normal(0, 0.2, size=(600, 3))  # and one big cluster
    got = cluster_labels(p, 0.5, math.radians(10))
    assert _same_partition(got, ref_clusters(p, 0.5, math.radians(10)))
    assert got.max() > 1000


def test_cluster_yaw_wraps_around_pi():
    p = np.array([[1.0, 1.0, math.pi - 0.01], [1.0, 1.0, -math.pi + 0.01]])
    labels = cluster_labels(p, 0.5, math.radians(10))
    assert labels[0] == labels[1]
    # while the same pair split at yaw 0 is two clusters once a bin lies between them
    q = np.array([[1.0, 1.0, -0.3], [1.0, 1.0, 0.3]])
    assert len(set(cluster_labels(q, 0.5, math.radians(10)).tolist())) == 2
    np.testing.assert_array_equal(ref_clusters(p, 0.5, math.radians(10)), [0, 0])


def test_two_separated_clusters_and_diagonal_neighbours():
    p = np.array([[0.1, 0.1, 0.0], [0.6, 0.6, 0.2], [5.0, 5.0, 0.0], [5.2, 5.1, 0.05]])
    labels = cluster_labels(p, 0.5, math.radians(10))
    assert labels[0] == labels[1]  # diagonal neighbours in x, y and yaw
    assert labels[2] == labels[3] != labels[0]


def ref_resample(poses, w, systematic, whole, n_min, n_max, bxy, bth, stream):
    """NumPy / Python: the indices by the references, then Fisher-Yates (position j swapped
    with j + floor(u_j (n_max - j))), counting histogram bins until the KLD bound (every
    n_max when ``whole``); the uniforms from ``stream`` (kernels.random, tested there)."""
    from mcl.kernels.random import fill_uniform, uniform

    u = np.empty(n_max)
    if systematic:
        idx = ref_systematic(w, n_max, uniform(stream))
    else:
        fill_uniform(stream, u)
        idx = ref_multinomial(w, np.sort(u))
    fill_uniform(stream, u)
    seen = set()
    for j in range(n_max):
        r = min(j + int(u[j] * (n_max - j)), n_max - 1)
        idx[[j, r]] = idx[[r, j]]
        if whole:
            continue
        seen.add(_bin(poses[idx[j]], bxy, bth)[0])
        if j + 1 >= n_min and j + 1 >= ref_kld_limit(len(seen), 0.05, Z99):
            return poses[idx[:j + 1]]
    return poses[idx]


@pytest.mark.parametrize("systematic", [True, False])
@pytest.mark.parametrize("whole", [False, True])
def test_resample_poses_matches_numpy_with_the_same_draws(systematic, whole):
    """The fused resampler (randomness drawn inside the kernel) against the NumPy reference
    drawing from a copy of the stream; the bins given (cluster_bins) or computed in the
    kernel; the streams end in the same state."""
    from mcl.kernels.random import new_state
    from mcl.kernels.resample import ResampleParams, cluster_bins, resample_poses

    rng = np.random.default_rng(61)
    n = 3000
    poses = np.column_stack([rng.normal(0.0, 0.15, n), rng.normal(1.0, 0.15, n),
                             rng.normal(0.0, 0.05, n)])
    w = rng.random(n) ** 4
    w /= w.sum()
    bth = math.radians(10)
    params = ResampleParams(systematic, 200, 2500, 0.25, bth, 0.05, Z99)
    st_n = new_state(9)
    want = ref_resample(poses, w, systematic, whole, 200, 2500, 0.25, bth, st_n)
    assert len(want) == 2500 if whole else 200 < len(want) < 2500
    for bins in (cluster_bins(poses, 0.25, bth)[1], np.empty(0, dtype=np.int64)):
        st_k = new_state(9)
        got = resample_poses(poses, w, bins, params, whole, st_k)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(st_k, st_n)


@pytest.mark.parametrize("spread", [1.0, 300.0])
def test_cluster_bins_are_the_histogram_bins(spread):
    """A compact set (dense cell box) and a spread one (hash table)."""
    from mcl.kernels.resample import cluster_bins

    rng = np.random.default_rng(4)
    p = _set_of(rng) * [spread, spread, 1.0]
    labels, bins = cluster_bins(p, 0.25, math.radians(10))
    np.testing.assert_array_equal(labels, cluster_labels(p, 0.25, math.radians(10)))
    keys = [_bin(q, 0.25, math.radians(10))[0] for q in p]
    first = {}
    for k in keys:
        first.setdefault(k, len(first))
    np.testing.assert_array_equal(bins, [first[k] for k in keys])


def _set_of(rng):
    return np.column_stack([rng.normal(0.0, 1.0, 2000), rng.normal(0.0, 1.0, 2000),
                            rng.uniform(-math.pi, math.pi, 2000)])
