"""The wall beside a mirror as one scan measures it (method step 5, the endpoint update): a
mirror hangs in a wall, and where the scan sees that wall beside it, the line fitted to those
returns is where the mirror's line is in this scan; its angle against the track's line is the
predicted pose's yaw error, which moves a crossing at range t along the line by about
t * dyaw / cos(incidence) (0.2 m at 4 m for 3 deg: the prediction the stage runs on is a
few degrees off while the robot turns). Used by mirror_pre.growth.

* :func:`wall_line`: the wall fitted to the returns of a track's zone beams;
* :func:`seg_on_wall`: a segment moved onto it;
* :func:`placed_on_wall`: a beam's crossing with it, in the map frame, the yaw error taken
  out.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .common import EPS

#: the wall beside a track as this scan measures it (wall_line): returns first taken within
#: WALL_BAND of the track's line (seen from the predicted pose, whose yaw may be off by a few
#: degrees), then within WALL_TOL of the line fitted to them; at least WALL_MIN_POINTS of
#: them spanning WALL_MIN_EXTENT along it, at most WALL_MAX_TURN from the track's direction
WALL_BAND = 0.35
WALL_TOL = 0.04
WALL_MIN_POINTS = 6
WALL_MIN_EXTENT = 0.4
WALL_MAX_TURN = math.radians(10.0)
#: ... and only where a yaw error of the prediction can put them: within WALL_BAND_NEAR +
#: WALL_BAND_PER_M * range (6 deg) of it
WALL_BAND_NEAR = 0.1
WALL_BAND_PER_M = math.tan(math.radians(6.0))


@njit(cache=True)
def _fit_band(px, py, use, line, band):
    """Total least squares line (nx, ny, c; n . p = c) through the points px, py with
    |n . p - c| <= band of ``line`` (all flagged in ``use``); (count, extent along it, nx,
    ny, c); count 0 when fewer than two."""
    n0x, n0y, c0 = line
    sx = 0.0
    sy = 0.0
    m = 0
    for a in range(px.shape[0]):
        if use[a] and abs(n0x * px[a] + n0y * py[a] - c0) <= band:
            sx += px[a]
            sy += py[a]
            m += 1
    if m < 2:
        return 0, 0.0, n0x, n0y, c0
    mx = sx / m
    my = sy / m
    sxx = 0.0
    sxy = 0.0
    syy = 0.0
    for a in range(px.shape[0]):
        if use[a] and abs(n0x * px[a] + n0y * py[a] - c0) <= band:
            ex = px[a] - mx
            ey = py[a] - my
            sxx += ex * ex
            sxy += ex * ey
            syy += ey * ey
    # the direction of largest spread; the normal is perpendicular to it
    th = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    dx = math.cos(th)
    dy = math.sin(th)
    nx = -dy
    ny = dx
    if nx * n0x + ny * n0y < 0.0:
        nx = -nx
        ny = -ny
    lo = 1e300
    hi = -1e300
    for a in range(px.shape[0]):
        if use[a] and abs(n0x * px[a] + n0y * py[a] - c0) <= band:
            t = dx * px[a] + dy * py[a]
            lo = min(lo, t)
            hi = max(hi, t)
    return m, hi - lo, nx, ny, nx * mx + ny * my


@njit(cache=True)
def wall_line(scan, seg: np.ndarray, zones, span):
    """The wall beside mirror segment ``seg`` (robot frame) as this scan measures it: the
    returns of the zone entries zones.*[span[0]:span[1]] (the beams crossing the segment's
    line beyond its ends) that lie on a straight line near the segment's (within WALL_BAND
    and the band a yaw error allows, then WALL_TOL of their fit, twice). Returns (ok, nx,
    ny, c): the line n . p = c in the robot frame, ok when WALL_MIN_POINTS of them span
    WALL_MIN_EXTENT and it turns at most WALL_MAX_TURN from ``seg``."""
    a0, a1 = span
    r = scan.ranges
    valid = scan.valid
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    ex = seg[2] - seg[0]
    ey = seg[3] - seg[1]
    ln = math.sqrt(ex * ex + ey * ey)
    m = a1 - a0
    if ln < EPS or m < WALL_MIN_POINTS:
        return False, 0.0, 0.0, 0.0
    nx = -ey / ln
    ny = ex / ln
    line = (nx, ny, nx * seg[0] + ny * seg[1])
    px = np.empty(m)
    py = np.empty(m)
    use = np.zeros(m, dtype=np.bool_)
    for q in range(m):
        k = zones.beam[a0 + q]
        if valid[k]:
            px[q] = lx + r[k] * u[k, 0]
            py[q] = ly + r[k] * u[k, 1]
            use[q] = True
        else:
            px[q] = 0.0
            py[q] = 0.0
    # only the returns within the band of the track's line a yaw error of the prediction
    # allows (WALL_BAND_NEAR + WALL_BAND_PER_M * range, at most WALL_BAND): a parallel wall
    # a step nearer beyond the mirror's end, dense near the robot, would pull the fit off
    # it (at grazing incidence a line 0.1 m off moves a crossing 0.3 m along it)
    for q in range(m):
        if use[q]:
            d = math.sqrt((px[q] - lx) ** 2 + (py[q] - ly) ** 2)
            band = min(WALL_BAND, WALL_BAND_NEAR + WALL_BAND_PER_M * d)
            if abs(nx * px[q] + ny * py[q] - line[2]) > band:
                use[q] = False
    cnt, ext, fx, fy, fc = _fit_band(px, py, use, line, WALL_BAND)
    for _ in range(2):
        if cnt < WALL_MIN_POINTS:
            return False, 0.0, 0.0, 0.0
        cnt, ext, fx, fy, fc = _fit_band(px, py, use, (fx, fy, fc), WALL_TOL)
    if cnt < WALL_MIN_POINTS or ext < WALL_MIN_EXTENT:
        return False, 0.0, 0.0, 0.0
    if fx * nx + fy * ny < math.cos(WALL_MAX_TURN):
        return False, 0.0, 0.0, 0.0
    return True, fx, fy, fc


@njit(cache=True)
def seg_on_wall(seg: np.ndarray, wall) -> np.ndarray:
    """Segment ``seg`` (x1, y1, x2, y2) moved onto the line ``wall`` = (nx, ny, c): its
    middle projected onto it, the same length along it, p1 on p1's side."""
    nx, ny, c = wall
    mx = 0.5 * (seg[0] + seg[2])
    my = 0.5 * (seg[1] + seg[3])
    off = nx * mx + ny * my - c
    mx -= off * nx
    my -= off * ny
    dx = -ny
    dy = nx
    ex = seg[2] - seg[0]
    ey = seg[3] - seg[1]
    if dx * ex + dy * ey < 0.0:
        dx = -dx
        dy = -dy
    h = 0.5 * math.sqrt(ex * ex + ey * ey)
    out = np.empty(4)
    out[0] = mx - h * dx
    out[1] = my - h * dy
    out[2] = mx + h * dx
    out[3] = my + h * dy
    return out


@njit(cache=True)
def placed_on_wall(scan, k: int, wall, track_map) -> tuple:
    """Where beam k crosses the measured wall ``wall`` = (nx, ny, c) (robot frame, wall_line),
    in the map frame with the predicted pose turned so that the measured wall lies along the
    track's line (track_map = (x1, y1, x2, y2), map frame), snapped onto that line: the
    yaw error of the prediction moves a crossing at range t along the line by about
    t * dyaw / cos(incidence), which the scan's own wall takes out; what is left is the
    pose's error along the line. (NaN, NaN) when the beam does not cross the wall ahead."""
    nx, ny, c = wall
    lx = scan.laser[0]
    ly = scan.laser[1]
    pose = scan.pose
    den = nx * scan.u[k, 0] + ny * scan.u[k, 1]
    if abs(den) < EPS:
        return np.nan, np.nan
    t = (c - nx * lx - ny * ly) / den
    if t <= 0.0:
        return np.nan, np.nan
    hx = lx + t * scan.u[k, 0]
    hy = ly + t * scan.u[k, 1]
    x1, y1, x2, y2 = track_map
    ln = math.sqrt((x2 - x1) ** 2 + (y2 - y1) ** 2)
    dx = (x2 - x1) / ln
    dy = (y2 - y1) / ln
    # the wall's direction in the map frame with the predicted yaw, against the track's
    wa = math.atan2(nx, -ny) + pose[2]
    turn = math.atan2(dy, dx) - wa
    turn = (turn + 0.5 * math.pi) % math.pi - 0.5 * math.pi
    th = pose[2] + turn
    cth = math.cos(th)
    sth = math.sin(th)
    mx = pose[0] + cth * hx - sth * hy
    my = pose[1] + sth * hx + cth * hy
    s = dx * (mx - x1) + dy * (my - y1)
    return x1 + s * dx, y1 + s * dy
