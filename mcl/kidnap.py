"""Kidnapped recordings made by splicing a recording with itself, and the kidnap metrics.

``splice(frames, truth, k, j)``: frames 0..k-1, then frames j.. as if they came next: at the
splice the robot is carried to where it was at frame j (the scans and the motion of that part
of the route), stamps shifted so the recording stays monotonic with the usual scan period,
odometry kept continuous across the splice (the odometry increments of the second part are
chained onto the odometry at frame k-1, so the odometry never sees the carry), ground truth
following the body (truth of frame j..). ``kidnap_metrics`` scores a localizer's run of such a
recording: time to ``lost``, time to recover (error under a bound, held), false ``lost``
before the kidnap.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .recording import Frame
from .types import Pose2D

__all__ = ["splice", "kidnap_metrics", "recovered_at"]


def splice(frames: list[Frame], truth: np.ndarray, k: int, j: int
           ) -> tuple[list[Frame], np.ndarray, float]:
    """(frames, truth (n, 3), t_kidnap): the kidnapped recording (see the module docstring).
    ``truth`` (len(frames), 3) holds the true base pose at each frame (NaN where unknown).
    Needs 0 < k < len(frames), 0 < j < len(frames) and odometry in every frame."""
    n = len(frames)
    if not (0 < k < n and 0 < j < n):
        raise ValueError(f"splice: need 0 < k, j < {n}, got k={k}, j={j}")
    if any(f.odom is None for f in frames[k - 1:k] + frames[j - 1:]):
        raise ValueError("splice: frames without odometry")
    truth = np.asarray(truth, dtype=np.float64)
    dt = frames[j].scan.stamp - frames[j - 1].scan.stamp
    if not dt > 0.0:
        dt = frames[k].scan.stamp - frames[k - 1].scan.stamp
    shift = frames[k - 1].scan.stamp + dt - frames[j].scan.stamp
    anchor = frames[k - 1].odom
    ref = frames[j - 1].odom
    out = list(frames[:k])
    for idx, f in enumerate(frames[j:]):
        rel = f.odom.relative_to(ref)
        odom = anchor.compose(rel)
        scan = dataclasses.replace(f.scan, stamp=f.scan.stamp + shift)
        out.append(Frame(k + idx, scan, odom))
    new_truth = np.concatenate([truth[:k], truth[j:]], axis=0)
    return out, new_truth, float(out[k].scan.stamp)


def recovered_at(stamps: np.ndarray, err: np.ndarray, t_from: float, bound: float = 0.3,
                 hold: float = 3.0) -> float | None:
    """First stamp t >= t_from from which the error stays under ``bound`` for ``hold``
    seconds of recording (NaN errors, unknown truth, neither break nor make a hold); None if
    never."""
    stamps = np.asarray(stamps, dtype=np.float64)
    err = np.asarray(err, dtype=np.float64)
    start = None
    for t, e in zip(stamps, err, strict=True):
        if t < t_from or not math.isfinite(e):
            continue
        if e < bound:
            if start is None:
                start = t
            if t - start >= hold:
                return float(start)
        else:
            start = None
    return None


def kidnap_metrics(stamps, status, err, t_kidnap: float, bound: float = 0.3,
                   hold: float = 3.0, false_err: float = 0.5) -> dict:
    """Scores of a run over a kidnapped recording: ``time_to_lost_s`` (first ``lost`` at or
    after the kidnap, None if never), ``time_to_recover_s`` (error under ``bound`` held
    ``hold`` s, None if never), ``false_lost_s`` (longest ``lost`` stretch before the kidnap
    while the error was under ``false_err``), ``lost_share_before``, ``error_after_s`` (the
    time after the kidnap the error stayed >= bound before the first recovery)."""
    st = np.asarray(stamps, dtype=np.float64)
    status = np.asarray(status, dtype=object)
    err = np.asarray(err, dtype=np.float64)
    lost = status == "lost"
    after = st >= t_kidnap
    first = np.flatnonzero(lost & after)
    t_lost = float(st[first[0]] - t_kidnap) if first.size else None
    t_rec = recovered_at(st, err, t_kidnap, bound, hold)
    before = ~after
    longest = 0.0
    start = None
    for t, lo, e in zip(st[before], lost[before], err[before], strict=True):
        if lo and (not math.isfinite(e) or e < false_err):
            start = t if start is None else start
            longest = max(longest, t - start)
        else:
            start = None
    return {"time_to_lost_s": t_lost,
            "time_to_recover_s": None if t_rec is None else t_rec - t_kidnap,
            "false_lost_s": longest,
            "lost_share_before": float(np.count_nonzero(lost & before)) / max(
                int(np.count_nonzero(before)), 1)}


def pose_error(est: Pose2D, truth: np.ndarray) -> float:
    """Translation error (m) of ``est`` against a truth row (x, y, yaw); NaN if unknown."""
    if not np.all(np.isfinite(truth[:2])):
        return math.nan
    return math.hypot(est.x - truth[0], est.y - truth[1])
