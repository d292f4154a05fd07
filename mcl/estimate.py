"""Pose estimates from a weighted particle set: weighted mean with a circular mean for yaw,
covariance, and the best cluster (connected histogram bins, as nav2's pf_cluster_stats)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kernels.stats import set_estimate, weighted_pose_stats


@dataclass(frozen=True)
class SetStats:
    mean: np.ndarray  # (3,)
    cov: np.ndarray  # (3, 3)
    weight: float


def weighted_stats(p: np.ndarray, w: np.ndarray) -> SetStats:
    """Weighted mean (circular for yaw) and covariance with wrapped yaw residuals.
    w need not be normalised."""
    mean, cov, total = weighted_pose_stats(np.ascontiguousarray(p, dtype=np.float64),
                                           np.ascontiguousarray(w, dtype=np.float64))
    return SetStats(mean, cov, float(total))


def estimate_set(p: np.ndarray, w: np.ndarray, bin_xy: float, bin_theta: float
                 ) -> tuple[SetStats, SetStats, int]:
    """(whole set's stats, heaviest cluster's stats with its weight as a share of the total,
    number of clusters) in one kernel call: what the localizer reports per update."""
    mean, cov, total, b_mean, b_cov, share, n = set_estimate(
        np.ascontiguousarray(p, dtype=np.float64), np.ascontiguousarray(w, dtype=np.float64),
        float(bin_xy), float(bin_theta))
    return SetStats(mean, cov, float(total)), SetStats(b_mean, b_cov, float(share)), int(n)


def best_cluster(p: np.ndarray, w: np.ndarray, bin_xy: float, bin_theta: float
                 ) -> tuple[SetStats, int]:
    """Stats of the heaviest cluster (its weight as a share of the total) and the number of
    clusters."""
    _, best, n_clusters = estimate_set(p, w, bin_xy, bin_theta)
    return best, n_clusters
