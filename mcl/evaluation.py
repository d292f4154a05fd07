"""Accuracy metrics of an estimated trajectory against a reference (ground truth).

Definitions (all poses in the same fixed ``map`` frame, REP 103 units):

Association
    Each estimate pose is paired with the reference pose nearest in time when the stamps differ
    by at most ``max_dt`` seconds (:func:`mcl.trajectory.associate`); no interpolation. Every
    metric below is computed over these ``matched`` pairs, in time order.

Per-pose errors
    ``trans_err_m = |est.xy - ref.xy|`` and ``yaw_err_rad = wrap(est.yaw - ref.yaw)`` (signed,
    wrapped to [-pi, pi), so headings either side of +-pi differ by the short way round).

ATE (absolute trajectory error)
    ``ate_m``: RMS of ``trans_err_m``; ``ate_deg``: RMS of ``yaw_err_rad`` in degrees;
    ``ate_max_m``/``ate_median_m``: max and median of ``trans_err_m``. *No alignment* is
    applied (unlike Sturm et al. 2012, which first fits a rigid transform): a localizer reports
    poses in the map frame already, so a constant offset is a real error and must count.

RPE (relative pose error, Kuemmerle et al. 2009, "On measuring the accuracy of SLAM algorithms")
    For every matched pose i, j is the first later matched pose whose reference path length from
    i (measured along the full reference trajectory) is at least ``rpe_delta_m`` (1 m); the
    segment length is ``L = s_j - s_i``. With relative motions ``d_ref = ref_i^-1 * ref_j`` and
    ``d_est = est_i^-1 * est_j``, the segment's errors are ``|d_ref.t - d_est.t| / L`` (m/m) and
    ``|wrap(d_ref.yaw - d_est.yaw)| / L`` (deg/m). ``rpe_m_per_m``/``rpe_deg_per_m`` are the
    means over all segments (KITTI-style normalisation per metre travelled); null when the
    reference never covers ``rpe_delta_m``. RPE ignores a constant offset of the whole
    estimate and measures local (odometry-like) consistency; ATE measures global accuracy.

Failures
    ``fail_share``: share of matched poses with ``trans_err_m > fail_m`` or
    ``|yaw_err| > fail_deg``.

Convergence
    A matched pose is *good* when ``trans_err_m < converge_m`` and ``|yaw_err| < converge_rad``.
    The estimate has converged at the first good pose that starts a run of consecutive good
    matched poses lasting at least ``converge_hold_s`` (last minus first stamp of the run).
    ``time_to_converge_s`` is that pose's stamp minus the first matched stamp (null if never);
    ``ate_after_converge_m``/``_deg`` are the ATE over the poses from then on.

This module imports only the standard library, numpy and the mcl core.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import TrajectoryError
from .trajectory import Trajectory, associate, wrap_angles

__all__ = ["evaluate", "pose_errors", "match"]


def _label(name: str, traj: Trajectory) -> str:
    return f"{name} ({traj.source})" if traj.source else name


def match(estimate: Trajectory, reference: Trajectory, max_dt: float = 0.02
          ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`associate` the estimate with the reference; raise TrajectoryError naming both
    time spans when no pair is found."""
    if not isinstance(estimate, Trajectory) or not isinstance(reference, Trajectory):
        raise TrajectoryError("estimate and reference must be mcl.trajectory.Trajectory objects")
    ie, ir = associate(estimate, reference, max_dt)
    if ie.size == 0:
        es, rs = estimate.span, reference.span
        if es is not None and rs is not None and (es[1] < rs[0] or rs[1] < es[0]):
            why = "they do not overlap in time"
        elif es is None or rs is None:
            why = "one of them is empty"
        else:
            why = f"no stamps are within max_dt={max_dt:g} s of each other"
        raise TrajectoryError(
            f"no estimate pose matches a reference pose ({why}): "
            f"{_label('estimate', estimate)} covers {estimate.describe_span()} "
            f"({len(estimate)} poses), {_label('reference', reference)} "
            f"{reference.describe_span()} ({len(reference)} poses)"
        )
    return ie, ir


def pose_errors(estimate: Trajectory, reference: Trajectory, max_dt: float = 0.02
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per matched pose: ``(stamps, trans_err_m, yaw_err_rad)``.

    ``stamps`` are the estimate's stamps of the matched pairs; ``trans_err_m`` the planar
    distance to the reference; ``yaw_err_rad`` the signed heading error est - ref wrapped to
    [-pi, pi). Raises TrajectoryError when nothing matches.
    """
    ie, ir = match(estimate, reference, max_dt)
    return _errors(estimate, reference, ie, ir)


def _errors(est: Trajectory, ref: Trajectory, ie: np.ndarray, ir: np.ndarray):
    pe, pr = est.poses[ie], ref.poses[ir]
    trans = np.hypot(pe[:, 0] - pr[:, 0], pe[:, 1] - pr[:, 1])
    yaw = wrap_angles(pe[:, 2] - pr[:, 2])
    return est.stamps[ie].copy(), trans, yaw


def _rms(a: np.ndarray) -> float:
    return float(math.sqrt(float(np.mean(np.square(a))))) if a.size else float("nan")


def _relative(p: np.ndarray, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation (k, 2) and yaw (k,) of ``p_i^-1 * p_j``."""
    c, s = np.cos(p[i, 2]), np.sin(p[i, 2])
    dx, dy = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1]
    t = np.stack([c * dx + s * dy, -s * dx + c * dy], axis=1)
    return t, wrap_angles(p[j, 2] - p[i, 2])


def _rpe(est: Trajectory, ref: Trajectory, ie: np.ndarray, ir: np.ndarray, delta_m: float
         ) -> tuple[float | None, float | None, int]:
    dist = ref.cumulative_distance()[ir]  # non-decreasing along the matched pairs
    m = dist.shape[0]
    if m < 2:
        return None, None, 0
    i = np.arange(m)
    j = np.searchsorted(dist, dist + delta_m, side="left")
    ok = j < m
    i, j = i[ok], j[ok]
    if i.size == 0:
        return None, None, 0
    length = dist[j] - dist[i]
    pe, pr = est.poses[ie], ref.poses[ir]
    t_ref, y_ref = _relative(pr, i, j)
    t_est, y_est = _relative(pe, i, j)
    e_t = np.hypot(*(t_ref - t_est).T) / length
    e_r = np.degrees(np.abs(wrap_angles(y_ref - y_est))) / length
    return float(np.mean(e_t)), float(np.mean(e_r)), int(i.size)


def _time_to_converge(stamps: np.ndarray, good: np.ndarray, hold_s: float) -> int | None:
    """Index of the first good sample starting a good run that lasts >= hold_s, or None."""
    if not good.any():
        return None
    g = np.concatenate([[False], good, [False]]).astype(np.int8)
    d = np.diff(g)
    starts = np.nonzero(d == 1)[0]
    ends = np.nonzero(d == -1)[0] - 1  # inclusive
    dur = stamps[ends] - stamps[starts]
    ok = dur >= hold_s - 1e-9
    if not ok.any():
        return None
    return int(starts[int(np.argmax(ok))])


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def evaluate(estimate: Trajectory, reference: Trajectory, max_dt: float = 0.02,
             fail_m: float = 0.5, fail_deg: float = 10.0, converge_m: float = 0.25,
             converge_rad: float = 0.25, converge_hold_s: float = 1.0,
             rpe_delta_m: float = 1.0) -> dict:
    """Compare ``estimate`` with ``reference``; return a JSON-ready dict of metrics.

    Keys: ``matched``, ``n_estimate``, ``n_reference``, ``matched_span_s``, ``ate_m``,
    ``ate_deg``, ``ate_max_m``, ``ate_median_m``, ``rpe_m_per_m``, ``rpe_deg_per_m``,
    ``rpe_segments``, ``fail_share``, ``time_to_converge_s``, ``converged``,
    ``ate_after_converge_m``, ``ate_after_converge_deg`` and the parameters used
    (``max_dt_s``, ``fail_m``, ``fail_deg``, ``converge_m``, ``converge_rad``,
    ``converge_hold_s``, ``rpe_delta_m``). Undefined values are None (JSON null), never NaN.
    See the module docstring for the definitions. Raises TrajectoryError when no pose
    matches (the message gives both time spans) or a parameter is invalid.
    """
    params = {"max_dt": max_dt, "fail_m": fail_m, "fail_deg": fail_deg,
              "converge_m": converge_m, "converge_rad": converge_rad,
              "converge_hold_s": converge_hold_s, "rpe_delta_m": rpe_delta_m}
    for k, v in params.items():
        v = float(v)
        if not (math.isfinite(v) and v >= 0.0) or (k == "rpe_delta_m" and v == 0.0):
            need = "> 0" if k == "rpe_delta_m" else ">= 0"
            raise TrajectoryError(f"evaluate: {k} must be finite and {need}, got {v}")
    ie, ir = match(estimate, reference, max_dt)
    stamps, trans, yaw = _errors(estimate, reference, ie, ir)
    abs_yaw = np.abs(yaw)

    fail = (trans > fail_m) | (abs_yaw > math.radians(fail_deg))
    good = (trans < converge_m) & (abs_yaw < converge_rad)
    k = _time_to_converge(stamps, good, float(converge_hold_s))
    rpe_t, rpe_r, n_seg = _rpe(estimate, reference, ie, ir, float(rpe_delta_m))

    return {
        "matched": int(stamps.size),
        "n_estimate": len(estimate),
        "n_reference": len(reference),
        "matched_span_s": float(stamps[-1] - stamps[0]),
        "ate_m": _rms(trans),
        "ate_deg": math.degrees(_rms(yaw)),
        "ate_max_m": float(np.max(trans)),
        "ate_median_m": float(np.median(trans)),
        "rpe_m_per_m": rpe_t,
        "rpe_deg_per_m": rpe_r,
        "rpe_segments": n_seg,
        "fail_share": float(np.mean(fail)),
        "time_to_converge_s": None if k is None else float(stamps[k] - stamps[0]),
        "converged": k is not None,
        "ate_after_converge_m": None if k is None else _finite_or_none(_rms(trans[k:])),
        "ate_after_converge_deg": (None if k is None
                                   else _finite_or_none(math.degrees(_rms(yaw[k:])))),
        "max_dt_s": float(max_dt),
        "fail_m": float(fail_m),
        "fail_deg": float(fail_deg),
        "converge_m": float(converge_m),
        "converge_rad": float(converge_rad),
        "converge_hold_s": float(converge_hold_s),
        "rpe_delta_m": float(rpe_delta_m),
    }
