"""Pose estimates from a weighted particle set: weighted mean with a circular mean for yaw,
covariance, and the best cluster (connected histogram bins, as nav2's pf_cluster_stats)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kernels.resample import cluster_labels
from .kernels.stats import pose_moments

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
    p = np.ascontiguousarray(p, dtype=np.float64)
    w = np.ascontiguousarray(w, dtype=np.float64)
    labels = cluster_labels(p, float(bin_xy), float(bin_theta))
    n = int(labels.max()) + 1 if len(labels) else 1
    mean, cov, total = pose_moments(p, w, labels, -1)
    whole = SetStats(mean, cov, float(total))
    if n == 1:
        return whole, SetStats(mean, cov, 1.0), 1
    cw = np.bincount(labels, weights=w, minlength=n)
    best = int(np.argmax(cw))
    b_mean, b_cov, _ = pose_moments(p, w, labels, best)
    return whole, SetStats(b_mean, b_cov, float(cw[best] / max(cw.sum(), 1e-300))), n


def best_cluster(p: np.ndarray, w: np.ndarray, bin_xy: float, bin_theta: float
                 ) -> tuple[SetStats, int]:
    """Stats of the heaviest cluster (its weight as a share of the total) and the number of
    clusters."""
    _, best, n_clusters = estimate_set(p, w, bin_xy, bin_theta)
    return best, n_clusters
