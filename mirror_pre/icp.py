"""numba kernels of the small 2-D ICP: the beam nearest a point's bearing (_rel_angle,
bearing_index), nearest-neighbour search among the scan points (_nearest_beam; on the padded
scan: pad_scan, pad_set; the ICP searches it inline), the scan's normals (scan_normals) and
the ICP itself (icp_2d, icp_padded) of a point set against an :class:`IcpScan` with
:class:`IcpOptions`. Conventions in :mod:`mirror_pre.gaps`.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from .common import ATAN_TOL, EPS, TWO_PI, atan2_approx

#: the scan the ICP aligns to (robot frame): its points x, y (n,), their normals (n, 2)
#: ((0, 0): none), which to use (n,) bool, the padded copy for the neighbour search
#: (pad_scan; one row: none, the plain search), the sensor position and the beam geometry
#: (bearing of beam k: b0 + k inc; circular: a full turn)
IcpScan = namedtuple("IcpScan", ["x", "y", "normals", "use", "padded", "laser_x", "laser_y",
                                 "b0", "inc", "circular"])
#: neighbours searched within ``window`` beams of a point's bearing (< 0: all beams); the
#: correspondence distance shrinks from 2 max_dist to max_dist over ``iterations``
IcpOptions = namedtuple("IcpOptions", ["window", "max_dist", "iterations"])


@njit(cache=True, inline="always")
def _rel_angle(ang: float, b0: float, inc: float) -> float:
    """(ang - b0) mod 2 pi for inc > 0 ((b0 - ang) mod 2 pi otherwise), the modulo by adding
    or subtracting 2 pi: the same result as Python's % here, where the float % would cost as
    much as an atan2."""
    rel = ang - b0 if inc > 0.0 else b0 - ang
    if rel < 0.0:
        while rel < -TWO_PI:
            rel += TWO_PI
        rel += TWO_PI
    else:
        while rel >= TWO_PI:
            rel -= TWO_PI
    return rel


@njit(cache=True, inline="always")
def bearing_index(px: float, py: float, lx: float, ly: float, b0: float, inc: float) -> int:
    """The beam (by index, not wrapped) whose bearing is nearest to the point's: round of
    _rel_angle(bearing) / |inc|, bearing = math.atan2(py - ly, px - lx).

    The bearing comes from atan2_approx (within 4e-8 of atan2's) where that settles the
    answer: when its rel lies at least m = 2 ATAN_TOL (50 times that error) inside (0, 2 pi)
    and rel / |inc| at least m / |inc| inside a beam, atan2's rel lies on the same side of
    the modulo's jumps and less than m from it (the float steps add ~1e-15), so it rounds to
    the same beam. Otherwise (about one point in 10^4) math.atan2 gives it."""
    dx = px - lx
    dy = py - ly
    ainc = abs(inc)
    m = 2.0 * ATAN_TOL
    if dy != 0.0:
        rel = _rel_angle(atan2_approx(dy, dx), b0, inc)
        x = rel * (1.0 / ainc)
        k = round(x)
        if m <= rel <= TWO_PI - m and abs(x - k) * ainc <= 0.5 * ainc - m:
            return int(k)
    return int(round(_rel_angle(math.atan2(dy, dx), b0, inc) / ainc))


@njit(cache=True)
def _nearest_beam(px: float, py: float, target, window: int, max_d2: float):
    """Index of the nearest usable point of ``target`` (IcpScan) to (px, py) among the beams
    within ``window`` of the point's bearing (all beams when ``window`` < 0); -1 if none
    within max_d2."""
    sx = target.x
    sy = target.y
    use = target.use
    circular = target.circular
    n = sx.shape[0]
    best = -1
    bd = max_d2
    if window < 0:
        for k in range(n):
            if not use[k]:
                continue
            dd = (sx[k] - px) ** 2 + (sy[k] - py) ** 2
            if dd < bd:
                bd = dd
                best = k
        return best, bd
    kc = bearing_index(px, py, target.laser_x, target.laser_y, target.b0, target.inc)
    for dk in range(-window, window + 1):
        k = kc + dk
        if circular:  # (no integer modulo: it would dominate this loop)
            while k >= n:
                k -= n
            while k < 0:
                k += n
        elif k < 0 or k >= n:
            continue
        if not use[k]:
            continue
        dd = (sx[k] - px) ** 2 + (sy[k] - py) ** 2
        if dd < bd:
            bd = dd
            best = k
    return best, bd


@njit(cache=True)
def scan_normals(sx: np.ndarray, sy: np.ndarray, valid: np.ndarray, circular: bool,
                 max_step: float, out: np.ndarray) -> None:
    """Unit normals (n, 2) of the scan points from their neighbours on the same surface
    (neighbours within ``max_step``); (0, 0) where there is none."""
    n = sx.shape[0]
    m2 = max_step * max_step
    for k in range(n):
        out[k, 0] = 0.0
        out[k, 1] = 0.0
        if not valid[k]:
            continue
        km = k - 1
        kp = k + 1
        if circular:
            km %= n
            kp %= n
        ax = sx[k]
        ay = sy[k]
        bx = sx[k]
        by = sy[k]
        ok = False
        if 0 <= km < n and valid[km] and (sx[km] - sx[k]) ** 2 + (sy[km] - sy[k]) ** 2 < m2:
            ax = sx[km]
            ay = sy[km]
            ok = True
        if 0 <= kp < n and valid[kp] and (sx[kp] - sx[k]) ** 2 + (sy[kp] - sy[k]) ** 2 < m2:
            bx = sx[kp]
            by = sy[kp]
            ok = True
        if not ok:
            continue
        tx = bx - ax
        ty = by - ay
        ln = math.sqrt(tx * tx + ty * ty)
        if ln < EPS:
            continue
        out[k, 0] = -ty / ln
        out[k, 1] = tx / ln


@njit(cache=True)
def icp_2d(src: np.ndarray, target, opt):
    """ICP of ``src`` (m, 2) against the points of ``target`` (IcpScan; its padded copy is
    made here) with ``opt`` (IcpOptions): point-to-line where the scan point has a normal,
    point-to-point otherwise; nearest neighbours searched by bearing (``window`` beams either
    side; all beams when < 0); Gauss-Newton with a little damping; the correspondence
    distance shrinks from 2 max_dist to max_dist. Returns (dx, dy, dtheta, correspondences,
    rms) of the rigid motion x -> R(dtheta) x + (dx, dy) that moves src onto the scan; (0,
    0, 0, k, nan) with fewer than 3 correspondences.
    """
    n = target.x.shape[0]
    window = opt.window
    fast = window >= 0 and 2 * window + 1 <= n
    xyp = np.empty((n + 2 * (window + 2) if fast else 1, 2))
    if fast:
        pad_scan(target.x, target.y, target.use, target.circular, window, xyp)
    padded = IcpScan(target.x, target.y, target.normals, target.use, xyp, target.laser_x,
                     target.laser_y, target.b0, target.inc, target.circular)
    return icp_padded(src, padded, opt)


@njit(cache=True)
def pad_scan(sx: np.ndarray, sy: np.ndarray, use: np.ndarray, circular: bool, window: int,
             xyp: np.ndarray) -> None:
    """The scan points for icp_2d's neighbour search, padded by window + 2 beams either
    side (wrapped for a full turn): xyp (n + 2 (window + 2), 2), beam k at row k + window +
    2; unusable beams far away (1e30), so that the search is one branch-free run over 2
    window + 1 rows (same candidates, same order, same result as _nearest_beam)."""
    n = sx.shape[0]
    off = window + 2
    for j in range(xyp.shape[0]):
        k = j - off
        inside = 0 <= k < n
        if circular:
            while k < 0:
                k += n
            while k >= n:
                k -= n
            inside = True
        if inside and use[k]:
            xyp[j, 0] = sx[k]
            xyp[j, 1] = sy[k]
        else:
            xyp[j, 0] = 1e30
            xyp[j, 1] = 1e30


@njit(cache=True)
def pad_set(xyp: np.ndarray, n: int, window: int, circular: bool, k: int, x: float,
            y: float) -> None:
    """Beam k of a padded scan (pad_scan) to (x, y), in every row that holds it."""
    off = window + 2
    j = k + off
    xyp[j, 0] = x
    xyp[j, 1] = y
    if circular:
        if j + n < xyp.shape[0]:
            xyp[j + n, 0] = x
            xyp[j + n, 1] = y
        if j - n >= 0:
            xyp[j - n, 0] = x
            xyp[j - n, 1] = y


@njit(cache=True)
def icp_padded(src, target, opt):
    """icp_2d with the padded scan in ``target.padded`` (pad_scan; one row: none, the plain
    search)."""
    sx = target.x
    sy = target.y
    normals = target.normals
    xyp = target.padded
    lx = target.laser_x
    ly = target.laser_y
    b0 = target.b0
    inc = target.inc
    circular = target.circular
    window = opt.window
    max_dist = opt.max_dist
    iterations = opt.iterations
    m = src.shape[0]
    th = 0.0
    tx = 0.0
    ty = 0.0
    n_corr = 0
    rms = np.nan
    its = max(iterations, 1)
    n = sx.shape[0]
    fast = xyp.shape[0] > 1
    off = window + 2
    for it in range(its):
        md = max_dist * (2.0 - it / max(its - 1, 1))
        c = math.cos(th)
        s = math.sin(th)
        a00 = 0.0
        a01 = 0.0
        a02 = 0.0
        a11 = 0.0
        a12 = 0.0
        a22 = 0.0
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        k = 0
        sse = 0.0
        for a in range(m):
            x = c * src[a, 0] - s * src[a, 1] + tx
            y = s * src[a, 0] + c * src[a, 1] + ty
            if fast:
                # the nearest beam on the padded points of pad_scan, written out: a call
                # per point passing the array costs two atomic reference-count updates, as
                # much as the search
                md2 = md * md
                kc = bearing_index(x, y, lx, ly, b0, inc)
                j0 = kc - window + off
                if j0 < 0 or j0 + 2 * window >= xyp.shape[0]:
                    bi = -1 if not circular and (kc - window >= n or kc + window < 0) else -2
                    dd = md2
                else:
                    bi = -1
                    dd = md2
                    for j in range(j0, j0 + 2 * window + 1):
                        ju = np.uint64(j)  # (j >= 0: no negative-index wraparound)
                        dx = xyp[ju, 0] - x
                        dy = xyp[ju, 1] - y
                        d2 = dx * dx + dy * dy
                        better = d2 < dd
                        dd = d2 if better else dd
                        bi = j if better else bi
                    if bi >= 0:
                        bi -= off
                        while bi < 0:
                            bi += n
                        while bi >= n:
                            bi -= n
                if bi == -2:  # the bearing lies outside the padding: the plain search
                    bi, dd = _nearest_beam(x, y, target, window, md * md)
            else:
                bi, dd = _nearest_beam(x, y, target, window, md * md)
            if bi < 0:
                continue
            ex = x - sx[bi]
            ey = y - sy[bi]
            nx = normals[bi, 0]
            ny = normals[bi, 1]
            if nx != 0.0 or ny != 0.0:
                e = nx * ex + ny * ey
                j2 = nx * (-y) + ny * x
                a00 += nx * nx
                a01 += nx * ny
                a02 += nx * j2
                a11 += ny * ny
                a12 += ny * j2
                a22 += j2 * j2
                g0 += nx * e
                g1 += ny * e
                g2 += j2 * e
                sse += e * e
            else:
                # x row: J = (1, 0, -y); y row: J = (0, 1, x)
                a00 += 1.0
                a02 += -y
                a11 += 1.0
                a12 += x
                a22 += x * x + y * y
                g0 += ex
                g1 += ey
                g2 += -y * ex + x * ey
                sse += dd
            k += 1
        n_corr = k
        if k < 3:
            return 0.0, 0.0, 0.0, k, np.nan
        rms = math.sqrt(sse / k)
        lam = 1e-6 * k + 1e-9
        a00 += lam
        a11 += lam
        a22 += lam
        # solve the symmetric 3x3 system A d = -g (Cramer)
        det = (a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02)
               + a02 * (a01 * a12 - a11 * a02))
        if abs(det) < 1e-18:
            break
        b0_ = -g0
        b1_ = -g1
        b2_ = -g2
        d0 = (b0_ * (a11 * a22 - a12 * a12) - a01 * (b1_ * a22 - a12 * b2_)
              + a02 * (b1_ * a12 - a11 * b2_)) / det
        d1 = (a00 * (b1_ * a22 - a12 * b2_) - b0_ * (a01 * a22 - a12 * a02)
              + a02 * (a01 * b2_ - b1_ * a02)) / det
        d2 = (a00 * (a11 * b2_ - b1_ * a12) - a01 * (a01 * b2_ - b1_ * a02)
              + b0_ * (a01 * a12 - a11 * a02)) / det
        # compose: T <- Delta o T
        cd = math.cos(d2)
        sd = math.sin(d2)
        ntx = cd * tx - sd * ty + d0
        nty = sd * tx + cd * ty + d1
        th += d2
        tx = ntx
        ty = nty
        if abs(d0) < 1e-6 and abs(d1) < 1e-6 and abs(d2) < 1e-7 and it > 0:
            break
    return tx, ty, th, n_corr, rms
