"""What a viewer of a run needs of one processed scan, without ROS: :class:`RunFrame`.

The run files (``run.mcap`` through :mod:`mcl.io.rosbag.runfile`, ``run.rrd`` through
:mod:`mcl.io.rerun_run`) are written from these frames, so both show the same thing:

* the scan as measured, the estimate (pose, covariance, health) and the odometry pose of the
  base (for the map -> odom -> base transforms, REP 105);
* on filter updates: a subsample of the particle cloud (:func:`subsample_particles`), the
  beams the mirror stage folded, before (the return as measured) and after (where the stage
  put it), and the tracked mirrors (:class:`MirrorView`) with their 2-sigma band
  (:func:`mirror_band`).

:func:`stage_view` reads the folded beams and the tracks from a preprocessing stage (the
``mirror_pre`` stage keeps its last scan in ``stage.last`` and its tracks in
``stage.tracker``); a stage without them (the null stage) gives none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .types import Estimate, LaserMount, Pose2D, Scan

__all__ = ["RunFrame", "FoldedBeams", "MirrorView", "subsample_particles", "stage_view",
           "mirror_band", "MAX_PARTICLES"]

MAX_PARTICLES = 200  # particles written per filter update (an even stride through the set)
_NO_POINTS = np.zeros((0, 2))


@dataclass(frozen=True)
class FoldedBeams:
    """The beams the mirror stage folded in one scan, in the base frame (metres):
    ``before`` (k, 2) the returns as measured (beams without a return left out),
    ``after`` (m, 2) where the stage put them (dropped beams left out), ``origin`` the
    laser in the base frame."""

    before: np.ndarray
    after: np.ndarray
    origin: tuple[float, float]


@dataclass(frozen=True)
class MirrorView:
    """A tracked mirror in the map frame: the segment ``p1`` - ``p2``, its line
    ``x cos(alpha) + y sin(alpha) = rho`` and the 2x2 covariance of (alpha, rho)."""

    id: int
    p1: tuple[float, float]
    p2: tuple[float, float]
    alpha: float
    rho: float
    cov: np.ndarray
    confirmed: bool
    known: bool = False


@dataclass(frozen=True)
class RunFrame:
    """One processed scan for the run files (see the module docstring). ``odom`` the base in
    the odometry frame at the scan (None: not known; the map -> odom transform is then the
    estimate itself); ``particles`` (k, 3) map-frame base poses, None on frames without a
    filter update; ``folded`` / ``mirrors`` None when the stage reports none."""

    stamp: float
    est: Estimate
    scan: Scan | None = None
    odom: Pose2D | None = None
    mount: LaserMount = field(default_factory=LaserMount)
    particles: np.ndarray | None = None
    folded: FoldedBeams | None = None
    mirrors: list[MirrorView] | None = None

    @property
    def map_odom(self) -> Pose2D:
        """The map -> odom transform: the estimate composed with the inverse odometry."""
        if self.odom is None:
            return Pose2D(0.0, 0.0, 0.0)
        return self.est.pose.compose(self.odom.inverse())

    @property
    def odom_base(self) -> Pose2D:
        """The odom -> base transform (the estimate when the odometry is not known)."""
        return self.odom if self.odom is not None else self.est.pose


def subsample_particles(poses: np.ndarray, k: int = MAX_PARTICLES) -> np.ndarray:
    """At most ``k`` of the particles (n, 3): every (n / k)-th of the set (deterministic,
    draws nothing from the filter's random generator). The set is what the filter made of
    its last resampling (selective resampling keeps the weights near uniform between), so
    an even stride through it is a fair picture of the cloud."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    n = p.shape[0]
    if n <= k:
        return p.copy()
    idx = _STRIDES.get((n, k))
    if idx is None:
        if len(_STRIDES) > 64:
            _STRIDES.clear()
        idx = _STRIDES[(n, k)] = (np.arange(k) * n) // k
    return p[idx]


_STRIDES: dict[tuple[int, int], np.ndarray] = {}


def stage_view(stage, stamp: float) -> tuple[FoldedBeams | None, list[MirrorView] | None]:
    """(folded beams of the scan at ``stamp``, tracked mirrors) of a preprocessing stage:
    (None, None) for a stage that keeps neither (see the module docstring). The folded
    beams are None when the stage's last scan is not the one at ``stamp``."""
    last = getattr(stage, "last", None)
    folded = None
    if isinstance(last, dict) and last.get("stamp") == float(stamp) and "folded" in last:
        mask = np.asarray(last["folded"], dtype=bool)
        r = np.asarray(last["ranges"], dtype=np.float64)
        out = np.asarray(last["out"], dtype=np.float64)
        b = np.asarray(last["bearings"], dtype=np.float64)
        ox, oy = (float(v) for v in last.get("laser_xy", (0.0, 0.0)))
        if not mask.any():
            folded = FoldedBeams(_NO_POINTS, _NO_POINTS, (ox, oy))
        elif mask.shape == r.shape == out.shape == b.shape:
            c, s = np.cos(b[mask]), np.sin(b[mask])
            rb, ra = r[mask], out[mask]
            ok_b, ok_a = np.isfinite(rb), np.isfinite(ra)
            before = np.column_stack([ox + rb * c, oy + rb * s])[ok_b]
            after = np.column_stack([ox + ra * c, oy + ra * s])[ok_a]
            folded = FoldedBeams(before, after, (ox, oy))
    tracker = getattr(stage, "tracker", None)
    tracks = getattr(tracker, "tracks", None)
    if tracks is None:
        return folded, None
    mode = getattr(getattr(stage, "opts", None), "endpoint_mode", "bounded")
    mirrors = []
    for t in tracks:
        d = t.to_dict(mode)
        mirrors.append(MirrorView(int(d["id"]), (float(d["p1"][0]), float(d["p1"][1])),
                                  (float(d["p2"][0]), float(d["p2"][1])), float(d["alpha"]),
                                  float(d["rho"]), np.asarray(d["cov"], dtype=np.float64),
                                  bool(d["confirmed"]), bool(d.get("known", False))))
    return folded, mirrors


def mirror_band(m: MirrorView, sigmas: float = 2.0, n: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """The ``sigmas`` band of a mirror line along its segment: (left (n, 2), right (n, 2))
    map-frame points, offset along the line's normal by +- sigmas * the standard deviation
    of the line's position there. With the normal n = (cos alpha, sin alpha) and s the
    coordinate along the line from its foot point rho n, a change (d alpha, d rho) moves
    the line at s by d rho - s d alpha along n: variance
    var_rho + s^2 var_alpha - 2 s cov_alpha_rho."""
    a = m.alpha
    nx, ny = math.cos(a), math.sin(a)
    tx, ty = -ny, nx
    p1, p2 = np.asarray(m.p1, dtype=np.float64), np.asarray(m.p2, dtype=np.float64)
    t = np.linspace(0.0, 1.0, max(int(n), 2))
    pts = p1[None, :] + t[:, None] * (p2 - p1)[None, :]
    s = pts[:, 0] * tx + pts[:, 1] * ty
    c = np.asarray(m.cov, dtype=np.float64)
    var = c[1, 1] + s * s * c[0, 0] - 2.0 * s * c[0, 1]
    d = sigmas * np.sqrt(np.maximum(var, 0.0))
    off = np.column_stack([d * nx, d * ny])
    return pts + off, pts - off
