"""The scan-to-map fit the health monitor judges a pose by (:func:`scan_fit`, one kernel call
of ~60 lookups), the result of matching a scan against the whole map (:class:`Probe`), and
poses moved along the odometry (:func:`move_poses`) or to their best neighbour (:func:`climb`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .beams import BeamSet
from .likelihood import LikelihoodField
from .types import Pose2D

__all__ = ["FitGrid", "Probe", "climb", "move_poses", "scan_agreement", "scan_fit"]


def scan_fit(field: LikelihoodField, pose: Pose2D, beams: BeamSet, band: float
             ) -> tuple[float, int]:
    """(fit, n): the share of the ``n`` valid beams of ``beams`` (no-return beams at range_max
    excluded) whose end point at base pose ``pose`` lies within ``band`` metres of mapped
    structure (off-map points, and unknown cells when unknown space is penalized, do not);
    NaN when n is 0."""
    return FitGrid(field, band)(pose, beams)


@dataclass(frozen=True)
class Probe:
    """The scan matched against the whole map: the best pose found, its fit, and the best
    few poses (K, 3) (candidates for a recovery); ``local_fit``: the best fit found near the
    estimate (NaN: not searched)."""

    pose: Pose2D
    fit: float
    poses: np.ndarray
    local_fit: float = math.nan


def move_poses(poses: np.ndarray, rel: Pose2D) -> np.ndarray:
    """``p * rel`` for each row p of poses (K, 3): each pose moved by the same body-frame
    motion."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    out = np.empty_like(poses)
    out[:, 0] = poses[:, 0] + c * rel.x - s * rel.y
    out[:, 1] = poses[:, 1] + s * rel.x + c * rel.y
    out[:, 2] = np.remainder(poses[:, 2] + rel.yaw + math.pi, 2.0 * math.pi) - math.pi
    return out


class FitGrid:
    """The likelihood field's score grid (``field.score_points``) as the fit kernel reads it:
    the score is monotone in the distance, so d <= band <=> score >= score(band)."""

    def __init__(self, field: LikelihoodField, band: float) -> None:
        g = field.score_points
        self.frame = np.array([g.origin[0], g.origin[1], g.origin[2], g.resolution])
        self.index = g.grid_index
        self.lut = g.grid_lut
        self.min_score = math.exp(-band * band / (2.0 * field.sigma_hit ** 2)) * (1.0 - 1e-9)

    def __call__(self, pose: Pose2D, beams: BeamSet) -> tuple[float, int]:
        from .kernels.health import count_fitting

        n_fit, n = count_fitting(beams.endpoints, beams.ranges, float(beams.range_max),
                                 np.array([pose.x, pose.y, pose.yaw]), self.frame, self.index,
                                 self.lut, self.min_score)
        return (float(n_fit) / n if n else math.nan), int(n)


def climb(fit, pose: np.ndarray, beams: BeamSet, steps: np.ndarray) -> tuple[np.ndarray, float]:
    """The best of pose's neighbours ``pose * step`` for each row of ``steps`` (K, 3: m, m,
    rad, in the pose's own frame) by ``fit(pose, beams)[0]`` (the first on a tie: put the
    zero step first), and that fit (-1 when none is finite)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    best, best_f = pose, -1.0
    for st in steps:
        q = np.array([pose[0] + c * st[0] - s * st[1], pose[1] + s * st[0] + c * st[1],
                      pose[2] + st[2]])
        f = fit(Pose2D.from_array(q), beams)[0]
        if math.isfinite(f) and f > best_f:
            best, best_f = q, f
    return best, best_f


def scan_agreement(prev: BeamSet, prev_odom: Pose2D, beams: BeamSet, odom: Pose2D,
                   tol: float = 0.2, tol_per_m: float = 0.03, seg_max: float = 1.5,
                   min_beams: int = 10) -> float:
    """How well ``beams`` agrees with the previous scan ``prev`` moved by the odometry between
    them (``prev_odom`` to ``odom``): the share of its valid end points within ``tol +
    tol_per_m * range`` of the previous scan's surface (its end points and the segments
    shorter than ``seg_max`` between neighbouring beams). A robot's own motion keeps
    consecutive scans agreeing (0.48-1.0 on fr079 and intel, people included, 0.93-1.0 in
    the simulated scenes) whatever the map says; a scan that jumped to another place (carried,
    a kidnap) agrees 0.0-0.45 with the last one, a look-alike place more. NaN when either has
    fewer than ``min_beams`` valid beams. ~20 us (60 x 60 beams)."""
    from .kernels.health import count_agreeing

    ok0 = np.asarray(prev.ranges < prev.range_max)
    ok = np.asarray(beams.ranges < beams.range_max)
    if int(ok.sum()) < min_beams or int(ok0.sum()) < min_beams:
        return math.nan
    rel = odom.relative_to(prev_odom)
    n_agree, n = count_agreeing(np.ascontiguousarray(prev.endpoints, dtype=np.float64), ok0,
                                np.ascontiguousarray(beams.endpoints, dtype=np.float64), ok,
                                np.array([rel.x, rel.y, rel.yaw]),
                                np.array([tol, tol_per_m, seg_max]))
    return n_agree / n if n else math.nan
