"""Step 2 of the method, reflection: the candidates' returns reflected across their lines
(and unfolded through the tracked mirrors), moved to the map frame for the verification's
scoring (:mod:`mirror_pre.verification`).

* :func:`batch_reflect`: the reflection of some candidates' returns (p'_k = p_k - 2 (n . p_k
  - c) n), with the returns as measured, unfolded through the tracks and raw;
* :func:`reflect_candidates`: every candidate of a scan, all three into the score array;
* :func:`geometric_ok`: whether a candidate has enough returns well behind its line (the
  part of the verification that needs no scores).

Conventions in :mod:`mirror_pre.gaps`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .common import EPS, points_to_map
from .crossings import trace_ray_masked


@njit(cache=True)
def _similar(nx: float, ny: float, c: float, seg: np.ndarray, cos_gate: float,
             dist_gate: float) -> bool:
    ex = seg[2] - seg[0]
    ey = seg[3] - seg[1]
    ln = math.sqrt(ex * ex + ey * ey)
    if ln < EPS:
        return False
    if abs(nx * (-ey / ln) + ny * (ex / ln)) < cos_gate:
        return False
    return (abs(nx * seg[0] + ny * seg[1] - c) < dist_gate
            and abs(nx * seg[2] + ny * seg[3] - c) < dist_gate)


@njit(cache=True)
def batch_reflect(scan, chosen, tr_segs: np.ndarray, opt, out, offsets: np.ndarray) -> int:
    """Method step 2 for the candidates chosen = (gaps, lines, which): ``which`` indices
    into gaps (K, 2) / lines (K, 3) n . x = c (a line (0, 0, 0) gives none), of ``scan``
    (bundles.Scan): the returns of the
    beams strictly between each candidate's i and ju (indices mod n) reflected across its
    line, p'_k = p_k - 2 (n . p_k - c) n, the reflected rays unfolded through further
    mirrors up to ``opt.max_bounces - 1`` more times (opt: bundles.ReflectOptions), the
    tracks in ``tr_segs`` (robot frame) serving as those except the ones on the candidate's
    own line (within opt.cos_gate / opt.gate_distance); beams without return are left out,
    returns in front of the line kept as measured. With ``opt.max_points`` > 0 a long gap is
    thinned to about that many returns (evenly spaced). Into ``out`` (bundles.Reflections),
    candidate which[q]'s points at [offsets[q]:offsets[q + 1]]: ``points`` reflected,
    ``unfolded`` as measured but unfolded through the tracks, ``measured`` as measured,
    ``beam`` the beam, ``depth`` how far behind the line the return lies (0 in front of it).
    Returns the number of points (also out.count)."""
    cands, lines, which = chosen
    r = scan.ranges
    valid = scan.valid
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    max_bounces = opt.max_bounces
    cos_gate = opt.cos_gate
    dist_gate = opt.gate_distance
    max_pts = opt.max_points
    out_ref = out.points
    out_dir = out.unfolded
    out_raw = out.measured
    out_idx = out.beam
    out_depth = out.depth
    n = r.shape[0]
    nt = tr_segs.shape[0]
    # row 0: the candidate's own line (a ray may come back to it after another mirror, as
    # between facing mirrors); rows 1..: the tracks
    segs = np.empty((nt + 1, 4))
    use = np.empty(nt + 1, dtype=np.bool_)
    for s in range(nt):
        segs[s + 1] = tr_segs[s]
    m = 0
    cap = out_ref.shape[0]
    for q in range(which.shape[0]):
        offsets[q] = m
        c = which[q]
        nx = lines[c, 0]
        ny = lines[c, 1]
        cc = lines[c, 2]
        if nx == 0.0 and ny == 0.0:
            continue
        any_use = False
        use[0] = True
        for s in range(nt):
            use[s + 1] = not _similar(nx, ny, cc, tr_segs[s], cos_gate, dist_gate)
            any_use = any_use or use[s + 1]
        # the line, long: beyond the mirror's ends a ray meets the wall and returns there
        segs[0, 0] = cc * nx + 50.0 * ny
        segs[0, 1] = cc * ny - 50.0 * nx
        segs[0, 2] = cc * nx - 50.0 * ny
        segs[0, 3] = cc * ny + 50.0 * nx
        # (without tracks trace_ray_masked has only the candidate's own line, which it skips
        # on the first leg: its walk ends where the straight one does, the same numbers)
        unfold = max_bounces > 1 and nt > 0
        cl = cc - (nx * lx + ny * ly)
        i = cands[c, 0]
        ju = cands[c, 1]
        stride = 1
        if max_pts > 0:
            nv = 0
            for ku in range(i + 1, ju):
                if valid[ku % n]:
                    nv += 1
            stride = max(1, (nv + max_pts - 1) // max_pts)
        seen = -1
        for ku in range(i + 1, ju):
            k = ku % n
            if not valid[k]:
                continue
            seen += 1
            if seen % stride:
                continue
            if m >= cap:
                break
            ux = u[k, 0]
            uy = u[k, 1]
            px = lx + r[k] * ux
            py = ly + r[k] * uy
            den = nx * ux + ny * uy
            t = cl / den if abs(den) > EPS else -1.0
            depth = 0.0
            if t <= 0.0 or t >= r[k]:
                qx = px
                qy = py
            else:
                depth = r[k] - t
                hx = lx + t * ux
                hy = ly + t * uy
                rx = ux - 2.0 * den * nx
                ry = uy - 2.0 * den * ny
                if unfold:
                    qx, qy = trace_ray_masked((hx, hy, rx, ry, r[k] - t), segs, use,
                                              max_bounces - 1, 0)
                else:
                    qx = hx + (r[k] - t) * rx
                    qy = hy + (r[k] - t) * ry
            out_raw[m, 0] = px
            out_raw[m, 1] = py
            if any_use and max_bounces > 0:
                use[0] = False  # as measured: without this candidate
                px, py = trace_ray_masked((lx, ly, ux, uy, r[k]), segs, use, max_bounces, -1)
                use[0] = True
            out_ref[m, 0] = qx
            out_ref[m, 1] = qy
            out_dir[m, 0] = px
            out_dir[m, 1] = py
            out_idx[m] = k
            out_depth[m] = depth
            m += 1
    offsets[which.shape[0]] = m
    out.count[0] = m
    return m


@njit(cache=True)
def reflect_candidates(scan, tracks, cand, opt, refl, points) -> int:
    """Step 2 for every candidate of the scan (bundles: Scan, TrackLines, Candidates,
    ReflectOptions, Reflections, Points): :func:`batch_reflect` of their returns, then the
    reflected points, the points as measured unfolded through the tracks and as measured, in
    the map frame, into the first three sections of the score array (m1 points each; the
    two as-measured sets were written to its later rows as scratch and are moved down).
    Returns m1 (also refl.count)."""
    cnt = cand.count[0]
    nt = tracks.count[0]
    pts = points.xy
    cap = refl.points.shape[0]
    pose = scan.pose
    m1 = 0
    refl.count[0] = 0
    if cnt:
        which = np.arange(cnt)
        m1 = batch_reflect(scan, (cand.gaps[:cnt], cand.lines[:cnt], which), tracks.segs[:nt],
                           opt, refl, refl.offsets)
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    points_to_map(refl.points, m1, pose, pts, 0)
    for q in range(m1):  # forward copies: the destination lies below the source
        x = pts[cap + q, 0]
        y = pts[cap + q, 1]
        pts[m1 + q, 0] = pose[0] + c * x - s * y
        pts[m1 + q, 1] = pose[1] + s * x + c * y
    for q in range(m1):
        x = pts[2 * cap + q, 0]
        y = pts[2 * cap + q, 1]
        pts[2 * m1 + q, 0] = pose[0] + c * x - s * y
        pts[2 * m1 + q, 1] = pose[1] + s * x + c * y
    return m1


@njit(cache=True)
def geometric_ok(valid, cands, refl, c, opt) -> bool:
    """The part of the plausibility test (opt: bundles.VerifyOptions) that needs no scores
    for candidate c of cands (K, 2) with its reflections refl (bundles.Reflections): enough
    returns well behind the line (depth >= opt.min_depth), returns from enough of the gap's
    beams (opt.min_return_share; ``valid`` the scan's returned beams)."""
    offsets = refl.offsets
    depth = refl.depth
    min_depth = opt.min_depth
    min_points = opt.min_points
    share = opt.min_return_share
    n = valid.shape[0]
    nd = 0
    for q in range(offsets[c], offsets[c + 1]):
        if depth[q] >= min_depth:
            nd += 1
    span = cands[c, 1] - cands[c, 0] - 1
    nret = 0
    for ku in range(cands[c, 0] + 1, cands[c, 1]):
        if valid[ku % n]:
            nret += 1
    return nd >= min_points and nret >= share * span
