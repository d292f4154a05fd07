"""The model-free particle filter core (mcl.filter.ParticleSet): log-domain weights, ESS,
O(N) resampling with KLD-sized sets, selective resampling, resample_interval and the
Augmented-MCL recovery averages."""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np
import pytest

from mcl.config import ParticleFilterConfig
from mcl.filter import ParticleSet
from mcl.kernels.random import new_state
from mcl.kernels.resample import ResampleParams, kld_limit, resample_poses


def make_set(n=1000, seed=0, spread=0.05, **cfg) -> ParticleSet:
    cfg.setdefault("max_particles", max(n, 10))
    cfg.setdefault("min_particles", min(100, n))
    ps = ParticleSet(ParticleFilterConfig(**cfg), np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 100)
    ps.reset(np.column_stack([rng.normal(5.0, spread, n), rng.normal(3.0, spread, n),
                              rng.normal(0.0, spread, n)]))
    return ps


def no_random(k):  # a draw_random that must not be called
    raise AssertionError("no random particles expected")


# ------------------------------------------------------------------------------- weights


def test_reset_gives_uniform_weights_and_full_ess():
    ps = make_set(500)
    assert len(ps) == 500
    np.testing.assert_allclose(ps.weights, 1.0 / 500)
    assert ps.ess() == pytest.approx(500.0)


def test_reweight_multiplies_in_the_log_domain_without_underflow():
    ps = make_set(4)
    ll = np.array([-1000.0, -1001.0, -1002.0, -2000.0])  # exp() underflows in float64
    log_w_avg = ps.reweight(ll)
    e = np.exp(ll - ll.max())
    np.testing.assert_allclose(ps.weights, e / e.sum(), rtol=1e-12)
    assert ps.weights.sum() == pytest.approx(1.0)
    # w_avg = sum_i w_i p_i with the prior weights 1/4
    assert log_w_avg == pytest.approx(-1000.0 + math.log(e.sum() / 4.0))
    assert ps.ess() == pytest.approx(1.0 / np.sum((e / e.sum()) ** 2))


def test_reweight_with_nan_or_all_impossible_keeps_prior_weights():
    ps = make_set(4)
    before = ps.weights.copy()
    assert ps.reweight(np.full(4, -np.inf)) == -math.inf
    np.testing.assert_array_equal(ps.weights, before)
    assert ps.updates_since_resample == 0
    ps.reweight(np.array([0.0, np.nan, 0.0, -np.inf]))
    np.testing.assert_allclose(ps.weights, [0.5, 0.0, 0.5, 0.0])
    assert np.all(np.isfinite(ps.weights))


# ------------------------------------------------------------------------------- resampling


@pytest.mark.parametrize("resampler", ["systematic", "multinomial"])
def test_resampling_is_proportional_to_the_weights_for_large_sets(resampler):
    """nav2's linear-search resampler loses accuracy above ~50k particles; ours is O(N) and
    exact: with 100k particles, the copies of each particle follow its weight."""
    n = 100_000
    ps = make_set(n, min_particles=n, max_particles=n, resampler=resampler)
    rng = np.random.default_rng(1)
    w = rng.random(n) ** 4
    ps.weights = w / w.sum()
    ps.poses[:, 0] = np.arange(n)  # tag each particle by its index
    ps.updates_since_resample = 1
    assert ps.resample(no_random) == 0
    assert len(ps) == n
    counts = np.bincount(ps.poses[:, 0].astype(np.int64), minlength=n)
    expected = n * w / w.sum()
    if resampler == "systematic":  # low variance: each count is floor or ceil of expected
        assert np.all(np.abs(counts - expected) < 1.0 + 1e-9)
    else:
        # group into 100 blocks of 1000 particles: multinomial counts within 5 sigma
        cb, eb = counts.reshape(100, -1).sum(1), expected.reshape(100, -1).sum(1)
        assert np.all(np.abs(cb - eb) < 5.0 * np.sqrt(eb) + 1.0)
    np.testing.assert_allclose(ps.weights, 1.0 / n)


def test_resample_keeps_only_heavy_particles():
    ps = make_set(100, min_particles=100, max_particles=100)
    ps.poses[:, 0] = np.arange(100)
    ll = np.full(100, -50.0)
    ll[[7, 42]] = 0.0
    ps.reweight(ll)
    ps.resample(no_random)
    assert set(np.unique(ps.poses[:, 0]).astype(int)) == {7, 42}


def test_kld_z_is_the_quantile_of_the_confidence_not_pf_z_itself():
    ps = make_set(10, pf_z=0.99)
    assert ps.kld_z == pytest.approx(NormalDist().inv_cdf(0.99))
    assert ps.kld_z == pytest.approx(2.326, abs=1e-3)


def test_kld_limit_matches_fox_2003():
    k, err, z = 50, 0.05, 2.326
    a = 2.0 / (9.0 * (k - 1))
    expected = (k - 1) / (2.0 * err) * (1.0 - a + math.sqrt(a) * z) ** 3
    assert kld_limit(k, err, z) == pytest.approx(expected)
    assert kld_limit(1, err, z) == 0.0
    assert kld_limit(200, err, z) > kld_limit(100, err, z) > kld_limit(50, err, z)


def test_kld_sizes_a_compact_set_at_min_and_a_spread_set_at_max():
    compact = make_set(2000, min_particles=300, max_particles=2000, spread=0.01)
    compact.updates_since_resample = 1
    compact.resample(no_random)
    assert len(compact) == 300
    rng = np.random.default_rng(5)
    spread = make_set(2000, min_particles=300, max_particles=2000)
    spread.reset(np.column_stack([rng.uniform(0, 30, 2000), rng.uniform(0, 20, 2000),
                                  rng.uniform(-math.pi, math.pi, 2000)]))
    spread.updates_since_resample = 1
    spread.resample(no_random)
    assert len(spread) == 2000


def test_kld_count_stops_at_the_bound():
    rng = np.random.default_rng(2)
    # 40 well separated bins, 100 particles each
    centres = rng.permutation(np.repeat(np.arange(40), 100))
    p = np.column_stack([centres * 2.0 + 0.1, np.full(4000, 0.1), np.zeros(4000)])
    w = np.full(4000, 1.0 / 4000)
    none = np.empty(0, dtype=np.int64)
    params = ResampleParams(True, 10, 4000, 0.5, math.radians(10), 0.05, 2.326)
    n = len(resample_poses(p, w, none, params, False, new_state(0)))
    bound = kld_limit(40, 0.05, 2.326)
    assert math.ceil(bound) <= n <= 4000
    assert n < 4000  # the bound for 40 bins is well below the candidates
    params = params._replace(n_min=3000)
    assert len(resample_poses(p, w, none, params, False, new_state(0))) >= 3000


# ------------------------------------------------------------------------------- schedules


def test_should_resample_every_update_by_default():
    ps = make_set(100)
    assert not ps.should_resample()  # nothing weighed yet
    ps.reweight(np.zeros(100))
    assert ps.should_resample()


def test_resample_interval_counts_sensor_updates():
    ps = make_set(100, resample_interval=3)
    seen = []
    for _ in range(7):
        ps.reweight(np.random.default_rng(len(seen)).normal(0, 0.1, len(ps)))
        r = ps.should_resample()
        seen.append(r)
        if r:
            ps.resample(no_random)
    assert seen == [False, False, True, False, False, True, False]


def test_selective_resampling_follows_the_ess_ratio():
    ps = make_set(1000, min_particles=1000, selective_resampling=True,
                  resample_ess_ratio=0.5)
    ps.reweight(np.random.default_rng(0).normal(0.0, 0.1, 1000))  # mild: ESS ~ 990
    assert ps.ess() > 500 and not ps.should_resample()
    ps.reweight(np.random.default_rng(1).normal(0.0, 3.0, 1000))  # peaky: ESS << 500
    assert ps.ess() < 500 and ps.should_resample()


# ------------------------------------------------------------------------------- recovery


def test_recovery_averages_follow_augmented_mcl():
    ps = make_set(10, recovery_alpha_slow=0.001, recovery_alpha_fast=0.1)
    ps._track_recovery(math.log(1e-3))
    assert ps.random_share() == 0.0
    w_slow = w_fast = 1e-3
    for w in (1e-3, 1e-5, 1e-5, 1e-6):
        ps._track_recovery(math.log(w))
        w_slow += 0.001 * (w - w_slow)
        w_fast += 0.1 * (w - w_fast)
        assert math.exp(ps.log_w_slow) == pytest.approx(w_slow, rel=1e-9)
        assert math.exp(ps.log_w_fast) == pytest.approx(w_fast, rel=1e-9)
    assert ps.random_share() == pytest.approx(1.0 - w_fast / w_slow, rel=1e-9)


def test_recovery_off_by_default_never_injects():
    ps = make_set(200)
    for k in range(20):
        ps.reweight(np.full(len(ps), -10.0 * k))  # likelihood collapsing
    assert ps.random_share() == 0.0
    assert ps.resample(no_random) == 0


def test_recovery_injects_random_particles_when_the_likelihood_drops():
    ps = make_set(500, min_particles=500, max_particles=500, recovery_alpha_slow=0.001,
                  recovery_alpha_fast=0.1)
    for _ in range(20):
        ps.reweight(np.zeros(500))
        ps.resample(no_random)
    drawn = []

    def draw(k):
        drawn.append(k)
        return np.tile([100.0, 100.0, 0.0], (k, 1))

    for _ in range(10):
        ps.reweight(np.full(500, -5.0))  # every particle now explains the scan badly
    share = ps.random_share()
    assert share > 0.3
    n_rand = ps.resample(draw)
    assert n_rand == drawn[0] > 0
    assert n_rand == pytest.approx(share * 500, abs=5 * math.sqrt(500 * share * (1 - share)))
    assert int(np.sum(ps.poses[:, 0] == 100.0)) == n_rand


def test_config_rejects_slow_faster_than_fast():
    from mcl.errors import ConfigError

    with pytest.raises(ConfigError, match="alpha_slow"):
        ParticleFilterConfig(recovery_alpha_slow=0.2, recovery_alpha_fast=0.1)
