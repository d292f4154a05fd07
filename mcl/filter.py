"""The particle set and the model-free parts of MCL: weights in the log domain, effective
sample size, O(N) resampling with KLD-sized sets, and Augmented-MCL recovery (Probabilistic
Robotics Table 8.3). Like nav2's pf core it knows no motion or sensor model."""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

from .config import ParticleFilterConfig
from .kernels.random import new_state
from .kernels.resample import ResampleParams, resample_poses
from .kernels.weights import reweigh

_NO_BINS = np.empty(0, dtype=np.int64)


class ParticleSet:
    """Particles (N, 3) [x, y, yaw] in the map frame with normalised weights (N,)."""

    def __init__(self, cfg: ParticleFilterConfig, rng: np.random.Generator,
                 stream: np.ndarray | None = None) -> None:
        self.cfg = cfg
        self.rng = rng
        # the resampler's random stream (kernels.random; the localizer shares its own with
        # the motion step); by default seeded from rng
        self.stream = (stream if stream is not None
                       else new_state(int(rng.integers(0, 2**63 - 1))))
        self.poses = np.zeros((0, 3))
        self.weights = np.zeros(0)
        # Augmented MCL: short- and long-term averages of the measurement likelihood, in logs.
        self.log_w_slow: float | None = None
        self.log_w_fast: float | None = None
        # KLD bound quantile: pf_z is a confidence (nav2 uses the number itself as z).
        self.kld_z = NormalDist().inv_cdf(cfg.pf_z)
        self._resampler = ResampleParams(cfg.resampler == "systematic", cfg.min_particles,
                                         cfg.max_particles, float(cfg.kld_bin_xy),
                                         float(cfg.kld_bin_theta), float(cfg.pf_err),
                                         float(self.kld_z))
        self.updates_since_resample = 0
        self.last_beta = 1.0
        self._ess: tuple[np.ndarray, float] | None = None  # (the weights it is of, ESS)

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    def reset(self, poses: np.ndarray) -> None:
        self.poses = np.ascontiguousarray(poses, dtype=np.float64)
        self.weights = np.full(len(self.poses), 1.0 / len(self.poses))
        self.log_w_slow = None
        self.log_w_fast = None
        self.updates_since_resample = 0

    def ess(self) -> float:
        """Effective sample size 1 / sum w^2 (kept from the reweight kernel while the weights
        are the array it made)."""
        if self._ess is not None and self._ess[0] is self.weights:
            return self._ess[1]
        return float(1.0 / np.sum(self.weights * self.weights))

    def reweight(self, log_lik: np.ndarray) -> float:
        """Multiply weights by exp(beta * log_lik); return log of the mean likelihood
        sum_i w_i p_i (the Augmented-MCL w_avg, always with beta = 1) for the recovery
        averages.

        beta is 1 unless the update would leave fewer than ``min_ess_ratio * N`` effective
        particles; then it is lowered by bisection until the effective sample size reaches that
        floor (adaptive tempering, as in SMC samplers: a diffuse prior, e.g. just after global
        initialisation, is not collapsed by one scan onto whichever particle happens to lie
        nearest; later scans sharpen the posterior). ``self.last_beta`` keeps the value.
        """
        n = len(self.weights)
        w = np.empty(n)
        top, s, ess = reweigh(self.weights, np.ascontiguousarray(log_lik, dtype=np.float64), w)
        if not math.isfinite(top):  # every particle impossible: keep the prior weights
            self.last_beta = 0.0
            return -math.inf
        log_w_avg = top + math.log(s)
        beta = 1.0
        floor = self.cfg.min_ess_ratio * n
        if floor > 0.0 and ess < floor:
            log_lik = np.where(np.isfinite(log_lik), log_lik, -np.inf)
            log_prior = np.log(np.maximum(self.weights, 1e-300))
            beta, w = self._temper(log_prior, log_lik, floor)
            w = w / float(w.sum())
            ess = float(1.0 / np.sum(w * w))
        self.last_beta = beta
        self.weights = w
        self._ess = (w, float(ess))
        self._track_recovery(log_w_avg)
        self.updates_since_resample += 1
        return log_w_avg

    @staticmethod
    def _temper(log_prior: np.ndarray, log_lik: np.ndarray, floor: float
                ) -> tuple[float, np.ndarray]:
        """Largest beta in (0, 1) (to 1/64 relative) whose weights keep ESS >= floor."""
        finite = np.isfinite(log_lik)
        ll = np.where(finite, log_lik, np.min(log_lik[finite]) if finite.any() else 0.0)
        lo, hi = 0.0, 1.0
        w_lo = np.exp(log_prior - np.max(log_prior))
        for _ in range(12):
            mid = 0.5 * (lo + hi)
            lw = log_prior + mid * ll
            w = np.exp(lw - np.max(lw))
            if (w.sum() ** 2) / float(np.dot(w, w)) >= floor:
                lo, w_lo = mid, w
            else:
                hi = mid
        return lo, w_lo

    def _track_recovery(self, log_w_avg: float) -> None:
        a_slow, a_fast = self.cfg.recovery_alpha_slow, self.cfg.recovery_alpha_fast
        if a_slow <= 0.0 or a_fast <= 0.0:
            return
        if self.log_w_slow is None:
            self.log_w_slow = self.log_w_fast = log_w_avg
            return
        # w <- w + alpha (w_avg - w), evaluated with logs to avoid underflow.
        self.log_w_slow = np.logaddexp(math.log1p(-a_slow) + self.log_w_slow,
                                       math.log(a_slow) + log_w_avg)
        self.log_w_fast = np.logaddexp(math.log1p(-a_fast) + self.log_w_fast,
                                       math.log(a_fast) + log_w_avg)

    def random_share(self) -> float:
        """Share of particles to draw at random: max(0, 1 - w_fast / w_slow)."""
        if self.log_w_slow is None or self.log_w_fast is None:
            return 0.0
        return max(0.0, 1.0 - math.exp(min(0.0, self.log_w_fast - self.log_w_slow)))

    def should_resample(self) -> bool:
        if self.updates_since_resample < self.cfg.resample_interval:
            return False
        if self.cfg.selective_resampling:
            return self.ess() < self.cfg.resample_ess_ratio * len(self)
        return True

    def resample(self, draw_random, extra_share: float = 0.0,
                 bins: np.ndarray | None = None) -> int:
        """Draw a new set sized by KLD-sampling; a share of it, the larger of
        ``random_share()`` and ``extra_share`` (recovery asked for by the health monitor),
        comes from ``draw_random(k) -> (k, 3)`` poses; with ``extra_share`` > 0 the set has
        max_particles. ``bins``: the KLD histogram bin of each particle of the set as it is
        now (mcl.estimate.estimate_and_bins; None: computed here). Returns the number of
        random particles."""
        # indices (systematic or multinomial) in a random order, the first n of them by
        # KLD-sampling (or all n_max when a recovery wants the whole set to search with)
        new = resample_poses(self.poses, self.weights, _NO_BINS if bins is None else bins,
                             self._resampler, extra_share > 0.0, self.stream)
        n = len(new)
        n_rand = 0
        share = max(self.random_share(), float(extra_share))
        if share > 0.0:
            n_rand = int(self.rng.binomial(n, share))
            if n_rand > 0:
                new[:n_rand] = draw_random(n_rand)
            # No reset of w_slow / w_fast here (Probabilistic Robotics Table 8.3). nav2 zeroes
            # both after an injection, which stops recovery just when a kidnapped robot needs
            # it: the averages restart at the already poor likelihood.
        self.poses = np.ascontiguousarray(new)
        self.weights = np.full(n, 1.0 / n)
        self.updates_since_resample = 0
        return n_rand
