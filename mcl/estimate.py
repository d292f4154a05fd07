"""Pose estimates from a weighted particle set: weighted mean with a circular mean for yaw,
covariance, and the best cluster (connected histogram bins, as nav2's pf_cluster_stats)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kernels.resample import cluster_labels
from .kernels.stats import weighted_pose_stats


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


def best_cluster(p: np.ndarray, w: np.ndarray, bin_xy: float, bin_theta: float,
                 whole: SetStats | None = None) -> tuple[SetStats, int]:
    """Stats of the heaviest cluster (its weight as a share of the total) and the number of
    clusters. ``whole``: the whole set's stats if already computed (returned for one
    cluster)."""
    labels = cluster_labels(p, bin_xy, bin_theta)
    n_clusters = int(labels.max()) + 1
    if n_clusters == 1:
        st = whole if whole is not None else weighted_stats(p, w)
        return SetStats(st.mean, st.cov, 1.0), 1
    cw = np.bincount(labels, weights=w, minlength=n_clusters)
    best = int(np.argmax(cw))
    sel = labels == best
    st = weighted_stats(p[sel], w[sel])
    return SetStats(st.mean, st.cov, float(cw[best] / max(cw.sum(), 1e-300))), n_clusters
