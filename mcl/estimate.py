"""Pose estimates from a weighted particle set: weighted mean with a circular mean for yaw,
covariance, and the best cluster (connected histogram bins, as nav2's pf_cluster_stats)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kernels.stats import pose_moments, set_estimate

_ALL = np.empty(0, dtype=np.int64)


@dataclass(frozen=True)
class SetStats:
    mean: np.ndarray  # (3,)
    cov: np.ndarray  # (3, 3)
    weight: float


def weighted_stats(p: np.ndarray, w: np.ndarray) -> SetStats:
    """Weighted mean (circular for yaw) and covariance with wrapped yaw residuals.
    w need not be normalised."""
    mean, cov, total = pose_moments(np.ascontiguousarray(p, dtype=np.float64),
                                    np.ascontiguousarray(w, dtype=np.float64), _ALL, -1)
    return SetStats(mean, cov, float(total))


def estimate_set(p: np.ndarray, w: np.ndarray, bin_xy: float, bin_theta: float
                 ) -> tuple[SetStats, SetStats, int]:
    """(whole set's stats, heaviest cluster's stats with its weight as a share of the total,
    number of clusters): what the localizer reports per update. Clusters: connected occupied
    (x, y, yaw) histogram bins (``cluster_labels``); the best is the heaviest (the first of
    equal ones); one cluster is the whole set, share 1."""
    return estimate_and_bins(p, w, bin_xy, bin_theta)[:3]


def estimate_and_bins(p: np.ndarray, w: np.ndarray, bin_xy: float, bin_theta: float
                      ) -> tuple[SetStats, SetStats, int, np.ndarray]:
    """:func:`estimate_set` and the histogram bin of each particle (N,) (what
    ``ParticleSet.resample`` counts KLD bins by, when the set has not moved since)."""
    mean, cov, total, b_mean, b_cov, share, n, bins = set_estimate(
        np.ascontiguousarray(p, dtype=np.float64), np.ascontiguousarray(w, dtype=np.float64),
        float(bin_xy), float(bin_theta))
    return (SetStats(mean, cov, float(total)), SetStats(b_mean, b_cov, float(share)), int(n),
            bins)


def best_cluster(p: np.ndarray, w: np.ndarray, bin_xy: float, bin_theta: float
                 ) -> tuple[SetStats, int]:
    """Stats of the heaviest cluster (its weight as a share of the total) and the number of
    clusters."""
    _, best, n_clusters = estimate_set(p, w, bin_xy, bin_theta)
    return best, n_clusters
