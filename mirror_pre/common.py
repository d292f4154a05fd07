"""Helpers and constants shared by the numba kernels of the mirror stage (conventions in
:mod:`mirror_pre.gaps`): the tolerance EPS and TWO_PI, sorts for short arrays (sort_small,
argsort_small), the line through two points (line_through), a polynomial atan2 (atan2_approx,
within ATAN_TOL's margin of math.atan2), map-frame segments moved into the robot frame
(segs_to_robot_into), robot-frame points moved to the map frame (points_to_map), the
layout of a scan's score array (section_starts) and whether a line lies on a track segment
(on_track_line). Depends on numpy, numba and math only: the
other kernel modules import from here, never the reverse.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

EPS = 1e-9
TWO_PI = 2.0 * math.pi
NSUP_STEPS = 3  # end-support samples per direction: at 1/3, 2/3 and all of the pose shift
NSUP = 1 + 4 * NSUP_STEPS  # per gap end: the point and the shifted ones


@njit(cache=True, inline="always")
def section_starts(n_reflected: int, n_passing: int, n_candidates: int):
    """Where the sections of a scan's score array start (bundles.ScanWork.points):

        [reflected m1 | as measured, unfolded m1 | as measured m1 | zone beams passing a
         track, reflected nthru | the same as measured nthru | line support 2 NSUP cnt |
         reflected across the corrected lines m2]

    Returns (zone beams, line support, corrected lines) for m1 = n_reflected, nthru =
    n_passing, cnt = n_candidates (the first three sections start at 0, m1, 2 m1)."""
    zone = 3 * n_reflected
    support = zone + 2 * n_passing
    return zone, support, support + 2 * NSUP * n_candidates


@njit(cache=True)
def points_to_map(src: np.ndarray, n: int, pose: np.ndarray, dst: np.ndarray, at: int) -> None:
    """The first n robot-frame points of src (K, 2) in the map frame of ``pose`` (x, y, yaw),
    into dst[at:at + n] (may be src itself with at = 0)."""
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    for k in range(n):
        x = src[k, 0]
        y = src[k, 1]
        dst[at + k, 0] = pose[0] + c * x - s * y
        dst[at + k, 1] = pose[1] + s * x + c * y


@njit(cache=True)
def sort_small(a: np.ndarray) -> None:
    """Sort ``a`` in place: insertion sort for the short arrays of the stage (np.sort costs
    some 0.3 us of overhead per call there), np.sort's for long ones. The same result."""
    n = a.shape[0]
    if n > 48:
        a.sort()
        return
    for i in range(1, n):
        v = a[i]
        j = i - 1
        while j >= 0 and a[j] > v:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = v


@njit(cache=True)
def argsort_small(key: np.ndarray) -> np.ndarray:
    """A stable argsort of ``key`` (insertion sort; mergesort for long arrays)."""
    n = key.shape[0]
    if n > 48:
        return np.argsort(key, kind="mergesort")
    idx = np.empty(n, dtype=np.int64)
    for i in range(n):
        idx[i] = i
    for i in range(1, n):
        o = idx[i]
        v = key[o]
        j = i - 1
        while j >= 0 and key[idx[j]] > v:
            idx[j + 1] = idx[j]
            j -= 1
        idx[j + 1] = o
    return idx


@njit(cache=True, inline="always")
def line_through(ax: float, ay: float, bx: float, by: float):
    """Unit normal (nx, ny) and offset c of the line through a and b (n . x = c); length."""
    ex = bx - ax
    ey = by - ay
    ln = math.sqrt(ex * ex + ey * ey)
    if ln < EPS:
        return 0.0, 0.0, 0.0, 0.0
    nx = -ey / ln
    ny = ex / ln
    return nx, ny, nx * ax + ny * ay, ln


# atan(t) ~ t P(t^2) on [0, 1] (a minimax fit; |error| < 4e-8 rad, checked on a grid of 2e6
# points and against math.atan2 in the tests): the beam lookups of mirror_pre.icp use it
# with a margin
# ATAN_TOL of 25 times that and fall back to math.atan2 where the margin does not settle the
# answer
_ATAN_C = (0.9999993344130964, -0.3332985785880501, 0.19946541692414285,
           -0.13908537687820555, 0.09642009767155875, -0.055910223981833894,
           0.021861735227452272, -0.004054278870701194)
ATAN_TOL = 1e-6
HALF_PI = 0.5 * math.pi


@njit(cache=True, inline="always")
def atan2_approx(y: float, x: float) -> float:
    """math.atan2(y, x) to within 4e-8 rad for y != 0 (the sign of the result is that of y,
    as atan2's; (x, y) = (0, 0) gives 0). About a tenth of the cost of the libm call."""
    ax = abs(x)
    ay = abs(y)
    mx = max(ax, ay)
    if mx == 0.0:
        return 0.0
    t = min(ax, ay) / mx
    s = t * t
    c = _ATAN_C
    p = t * (c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * (c[5] + s * (
        c[6] + s * c[7])))))))
    if ay > ax:
        p = HALF_PI - p
    if x < 0.0:
        p = math.pi - p
    return -p if y < 0.0 else p


@njit(cache=True)
def segs_to_robot_into(segs: np.ndarray, m: int, pose: np.ndarray, margin: float,
                       out: np.ndarray) -> None:
    """segs_to_robot of the first ``m`` rows into ``out`` (may be ``segs`` itself)."""
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    for q in range(m):
        for e in range(2):
            dx = segs[q, 2 * e] - pose[0]
            dy = segs[q, 2 * e + 1] - pose[1]
            out[q, 2 * e] = c * dx + s * dy
            out[q, 2 * e + 1] = -s * dx + c * dy
        if margin > 0.0:
            ex = out[q, 2] - out[q, 0]
            ey = out[q, 3] - out[q, 1]
            ln = math.sqrt(ex * ex + ey * ey)
            if ln > 0.0:
                ex /= ln
                ey /= ln
                out[q, 0] -= margin * ex
                out[q, 1] -= margin * ey
                out[q, 2] += margin * ex
                out[q, 3] += margin * ey


@njit(cache=True, inline="always")
def on_track_line(nx, ny, c, seg, cos_gate, dist_gate) -> bool:
    """Whether the line n . x = c lies on the track segment ``seg`` (within the gate angle,
    both ends within dist_gate; reflection._similar with a tighter degenerate-length test):
    gaps.initial_lines' test of a sighting."""
    ex = seg[2] - seg[0]
    ey = seg[3] - seg[1]
    ln = math.sqrt(ex * ex + ey * ey)
    if ln < 1e-12:
        return False
    if abs(nx * (-ey / ln) + ny * (ex / ln)) < cos_gate:
        return False
    return (abs(nx * seg[0] + ny * seg[1] - c) < dist_gate
            and abs(nx * seg[2] + ny * seg[3] - c) < dist_gate)
