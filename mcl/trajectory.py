"""Timestamped planar trajectories, interpolation and stamp association.

A :class:`Trajectory` is a sequence of poses ``[x, y, yaw]`` (metres, radians, REP 103; yaw is
wrapped to [-pi, pi) on construction) of the robot base in one fixed frame (normally ``map``), at
strictly increasing stamps in seconds. This module imports only the standard library, numpy and
the mcl core (types, errors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import TrajectoryError

__all__ = ["Trajectory", "associate", "wrap_angles"]

_TWO_PI = 2.0 * math.pi


def wrap_angles(a: np.ndarray) -> np.ndarray:
    """Vectorized :func:`mcl.types.wrap_angle`: wrap radians to [-pi, pi)."""
    return (np.asarray(a, dtype=np.float64) + math.pi) % _TWO_PI - math.pi


def _prefix(source: str) -> str:
    return f"{source}: " if source else ""


@dataclass(frozen=True, eq=False, repr=False)
class Trajectory:
    """Poses ``poses[k] = [x, y, yaw]`` at ``stamps[k]`` seconds.

    ``stamps``: (n,) float64, finite, strictly increasing. ``poses``: (n, 3) float64, finite;
    yaw is wrapped to [-pi, pi). Both are stored as read-only copies. ``source`` optionally
    names where the trajectory came from (a file path) and prefixes error messages.
    An empty trajectory (n = 0) is allowed.
    """

    stamps: np.ndarray
    poses: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        pre = _prefix(self.source)
        try:
            stamps = np.array(self.stamps, dtype=np.float64)
            poses = np.array(self.poses, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise TrajectoryError(f"{pre}trajectory stamps/poses must be numeric: {e}") from None
        if stamps.ndim != 1:
            raise TrajectoryError(
                f"{pre}trajectory stamps must be a 1-D array, got shape {stamps.shape}"
            )
        n = stamps.shape[0]
        if n == 0 and poses.size == 0:
            poses = poses.reshape(0, 3)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise TrajectoryError(
                f"{pre}trajectory poses must have shape (n, 3) [x, y, yaw], got {poses.shape}"
            )
        if poses.shape[0] != n:
            raise TrajectoryError(
                f"{pre}trajectory has {n} stamps but {poses.shape[0]} poses"
            )
        bad = ~np.isfinite(stamps)
        if bad.any():
            k = int(np.argmax(bad))
            raise TrajectoryError(f"{pre}trajectory stamp {k} is not finite ({stamps[k]})")
        bad = ~np.isfinite(poses).all(axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise TrajectoryError(
                f"{pre}trajectory pose {k} (t={stamps[k]:.9f}) is not finite ({poses[k]})"
            )
        if n > 1:
            bad = np.diff(stamps) <= 0.0
            if bad.any():
                k = int(np.argmax(bad)) + 1
                raise TrajectoryError(
                    f"{pre}trajectory stamps must be strictly increasing: stamp {k} "
                    f"({stamps[k]:.9f}) <= stamp {k - 1} ({stamps[k - 1]:.9f})"
                )
        poses[:, 2] = wrap_angles(poses[:, 2])
        stamps.setflags(write=False)
        poses.setflags(write=False)
        object.__setattr__(self, "stamps", stamps)
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "source", str(self.source))

    # -- basic accessors ------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    def __repr__(self) -> str:
        n = len(self)
        span = f", t={self.stamps[0]:.3f}..{self.stamps[-1]:.3f}" if n else ""
        src = f", source={self.source!r}" if self.source else ""
        return f"Trajectory(n={n}{span}{src})"

    @property
    def xy(self) -> np.ndarray:
        """Positions (n, 2) (read-only view)."""
        return self.poses[:, :2]

    @property
    def yaw(self) -> np.ndarray:
        """Headings (n,) in [-pi, pi) (read-only view)."""
        return self.poses[:, 2]

    @property
    def span(self) -> tuple[float, float] | None:
        """(first stamp, last stamp), or None when empty."""
        if len(self) == 0:
            return None
        return float(self.stamps[0]), float(self.stamps[-1])

    def describe_span(self) -> str:
        """``"t0..t1"`` with 3 decimals, or ``"nothing (empty)"``; used in error messages."""
        s = self.span
        return "nothing (empty)" if s is None else f"{s[0]:.3f}..{s[1]:.3f}"

    def cumulative_distance(self) -> np.ndarray:
        """Path length (n,) travelled from the first pose to each pose (metres)."""
        if len(self) == 0:
            return np.zeros(0)
        steps = np.hypot(np.diff(self.poses[:, 0]), np.diff(self.poses[:, 1]))
        return np.concatenate([[0.0], np.cumsum(steps)])

    def path_length(self) -> float:
        """Total path length in metres."""
        d = self.cumulative_distance()
        return float(d[-1]) if d.size else 0.0

    # -- queries ------------------------------------------------------------------------
    def interpolate(self, t) -> np.ndarray:
        """Poses (m, 3) at the times ``t`` (m,): linear in x and y, along the shortest arc in
        yaw (result wrapped to [-pi, pi)). Times outside [first stamp, last stamp], or not
        finite, give NaN rows. A scalar ``t`` gives a (3,) array."""
        t_arr = np.asarray(t, dtype=np.float64)
        scalar = t_arr.ndim == 0
        tq = np.atleast_1d(t_arr).ravel()
        out = np.full((tq.shape[0], 3), np.nan)
        n = len(self)
        if n == 0 or tq.size == 0:
            return out[0] if scalar else out
        s = self.stamps
        inside = (tq >= s[0]) & (tq <= s[-1])  # False for NaN
        if n == 1:
            out[inside] = self.poses[0]
            return out[0] if scalar else out
        ti = tq[inside]
        i = np.clip(np.searchsorted(s, ti, side="right") - 1, 0, n - 2)
        frac = (ti - s[i]) / (s[i + 1] - s[i])
        p0, p1 = self.poses[i], self.poses[i + 1]
        res = np.empty((ti.shape[0], 3))
        res[:, :2] = p0[:, :2] + frac[:, None] * (p1[:, :2] - p0[:, :2])
        res[:, 2] = wrap_angles(p0[:, 2] + frac * wrap_angles(p1[:, 2] - p0[:, 2]))
        out[inside] = res
        return out[0] if scalar else out

    def slice_time(self, t0: float, t1: float) -> Trajectory:
        """The poses with ``t0 <= stamp <= t1`` (possibly none) as a new Trajectory."""
        t0, t1 = float(t0), float(t1)
        if math.isnan(t0) or math.isnan(t1) or t0 > t1:
            raise TrajectoryError(
                f"{_prefix(self.source)}slice_time needs t0 <= t1, got {t0} and {t1}"
            )
        lo = int(np.searchsorted(self.stamps, t0, side="left"))
        hi = int(np.searchsorted(self.stamps, t1, side="right"))
        return Trajectory(self.stamps[lo:hi], self.poses[lo:hi], self.source)


def _stamps_of(x, name: str) -> np.ndarray:
    if isinstance(x, Trajectory):
        return x.stamps
    s = np.asarray(x, dtype=np.float64)
    if s.ndim != 1:
        raise TrajectoryError(f"associate: {name} stamps must be 1-D, got shape {s.shape}")
    if s.size and not np.isfinite(s).all():
        raise TrajectoryError(f"associate: {name} stamps contain non-finite values")
    if s.size > 1 and (np.diff(s) < 0).any():
        raise TrajectoryError(f"associate: {name} stamps must be sorted")
    return s


def associate(a: Trajectory | np.ndarray, b: Trajectory | np.ndarray,
              max_dt: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Pair stamps of ``a`` and ``b`` one to one: every stamp of ``a`` with its nearest stamp of
    ``b`` when they differ by at most ``max_dt`` seconds, and of the stamps of ``a`` that chose
    the same ``b`` only the nearest (a reference pose scores one estimate: intel.clf logs
    bursts of scans stamped 1 ms apart, which would otherwise all be scored against the one
    scan the reference belongs to).

    Returns ``(ia, ib)``: int64 index arrays of equal length, both strictly increasing. On a
    tie the earlier stamp wins.
    ``a`` and ``b`` may be Trajectory objects or sorted 1-D stamp arrays.
    """
    max_dt = float(max_dt)
    if not (math.isfinite(max_dt) and max_dt >= 0.0):
        raise TrajectoryError(f"associate: max_dt must be a finite value >= 0, got {max_dt}")
    ta = _stamps_of(a, "first")
    tb = _stamps_of(b, "second")
    if ta.size == 0 or tb.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty.copy()
    nb = tb.shape[0]
    j = np.searchsorted(tb, ta, side="left")  # tb[j-1] < ta <= tb[j]
    jl = np.clip(j - 1, 0, nb - 1)
    jr = np.clip(j, 0, nb - 1)
    dl = np.abs(ta - tb[jl])
    dr = np.abs(tb[jr] - ta)
    jb = np.where(dr < dl, jr, jl)
    d = np.minimum(dl, dr)
    keep = d <= max_dt + 1e-9  # a nanosecond of slack for stamps rounded in files
    ia = np.nonzero(keep)[0].astype(np.int64)
    jb, d = jb[keep].astype(np.int64), d[keep]
    # one a per b: sort by (b, distance, a) and keep the first of each b
    order = np.lexsort((ia, d, jb))
    first = np.ones(order.size, dtype=bool)
    first[1:] = jb[order][1:] != jb[order][:-1]
    sel = np.sort(order[first])
    return ia[sel], jb[sel]
