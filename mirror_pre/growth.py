"""Beside the tracked mirrors (steps 4 and 5 at the beam level): the beams near a track are
verified one by one, and runs of mirror images extend the track towards its true ends.

* :func:`zone_beams` / :func:`batch_zones`: the beams crossing a mirror's line near or
  beyond its ends (and on unconfirmed tracks), classified;
* :func:`observe_tracks`: per scan, the zone beams of every track, their points to score,
  and the surface evidence against the tracks;
* :func:`verify_beside_tracks`: their verification by mirror symmetry, one by one, and the
  runs (:func:`grow_runs`) that grow a track; :func:`grow_out` what they mean (beams to
  fold, growth rows for the tracker).

Conventions in :mod:`mirror_pre.gaps`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .common import EPS, argsort_small, section_starts
from .crossings import Beams, SurfaceOptions, beam_span, span_beams, surface_hits, trace_ray
from .endpoints import cos_incidence, end_weight
from .raycast import band_blocked, grid_cells
from .wall import placed_on_wall, seg_on_wall, wall_line

#: the columns of a growth row (zones.rows, one per track and side; map frame)
GROW_ROW = ("grew", "side", "inner_x", "inner_y", "weight", "has_outer", "outer_x", "outer_y")
G_GREW, G_SIDE, G_INNER_X, G_INNER_Y, G_WEIGHT, G_HAS_OUTER, G_OUTER_X, G_OUTER_Y = range(8)
WALL_REACH = 1.5  # the wall is looked for this much farther beyond the track's ends (m)


@njit(cache=True)
def zone_beams(scan, seg: np.ndarray, inner_too: bool, unfold, opt, zones, at: int) -> int:
    """Beams of ``scan`` (bundles.Scan) whose ray crosses the line of mirror segment ``seg``
    (x1, y1, x2, y2) within opt.reach beyond its ends (and, with ``inner_too``, on the
    segment itself), at an incidence with |cos| >= opt.cos_max_incidence (opt:
    bundles.GrowOptions). Per beam, into ``zones`` (bundles.Zones) from entry ``at`` on:
    index (beam), coordinate s along p1->p2 (along, 0 at p1), range t to the crossing
    (to_line), class (kind: 0 in front of the line: occluded, 1 passes it by more than
    opt.fold_tol, 2 no return, 3 returns from the line itself: a wall there, 4 the same
    within acos(opt.cos_normal) of normal incidence, where a mirror too returns its
    surface), and for class 1 the return reflected across the line (reflected; unfolded
    through the segments of ``unfold`` = (segments (m, 4), self_idx) up to opt.max_bounces,
    in which this mirror, if present, is row self_idx, -1 none) and as measured (measured).
    In order of beam; only the beams crossings.beam_span (scan.beam_geometry) gives for the
    line within reach of the segment are looked at. Returns how many entries."""
    unfold, self_idx = unfold
    r = scan.ranges
    valid = scan.valid
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    bg = scan.beam_geometry
    grow = opt.reach
    tol = opt.fold_tol
    cos_min = opt.cos_max_incidence
    cos_normal = opt.cos_normal
    max_bounces = opt.max_bounces
    out_k = zones.beam[at:]
    out_s = zones.along[at:]
    out_t = zones.to_line[at:]
    out_cls = zones.kind[at:]
    out_ref = zones.reflected[at:]
    out_dir = zones.measured[at:]
    n = r.shape[0]
    ex = seg[2] - seg[0]
    ey = seg[3] - seg[1]
    ln = math.sqrt(ex * ex + ey * ey)
    if ln < EPS:
        return 0
    dx = ex / ln
    dy = ey / ln
    nx = -dy
    ny = dx
    c = nx * seg[0] + ny * seg[1]
    cl = c - (nx * lx + ny * ly)
    m = 0
    s0, e0, s1, e1 = beam_span((seg[0] - grow * dx, seg[1] - grow * dy, seg[2] + grow * dx,
                                seg[3] + grow * dy), (lx, ly), bg, n)
    for k in span_beams(s0, e0, s1, e1):
        if m >= out_k.shape[0]:
            break
        ux = u[k, 0]
        uy = u[k, 1]
        den = nx * ux + ny * uy
        if abs(den) < cos_min:
            continue
        t = cl / den
        if t <= 0.0:
            continue
        hx = lx + t * ux
        hy = ly + t * uy
        s = dx * (hx - seg[0]) + dy * (hy - seg[1])
        if s < -grow or s > ln + grow:
            continue
        if not inner_too and 0.0 <= s <= ln:
            continue
        if not valid[k]:
            cls = 2
        elif r[k] > t + tol:
            cls = 1
        elif r[k] >= t - tol:
            # from the line itself: a wall, or a mirror seen head-on (it returns its
            # surface near normal incidence)
            cls = 4 if abs(den) >= cos_normal else 3
        else:
            cls = 0
        out_k[m] = k
        out_s[m] = s
        out_t[m] = t
        out_cls[m] = cls
        if cls == 1:
            px = lx + r[k] * ux
            py = ly + r[k] * uy
            rx = ux - 2.0 * den * nx
            ry = uy - 2.0 * den * ny
            if max_bounces > 1 and unfold.shape[0] > 0:
                qx, qy, _, _ = trace_ray((hx, hy, rx, ry, r[k] - t), unfold, self_idx,
                                         max_bounces - 1)
            else:
                qx = hx + (r[k] - t) * rx
                qy = hy + (r[k] - t) * ry
            out_ref[m, 0] = qx
            out_ref[m, 1] = qy
            if max_bounces > 0 and unfold.shape[0] > 0:
                px, py, _, _ = trace_ray((lx, ly, ux, uy, r[k]), unfold, -1, max_bounces)
            out_dir[m, 0] = px
            out_dir[m, 1] = py
        else:
            out_ref[m, 0] = 0.0
            out_ref[m, 1] = 0.0
            out_dir[m, 0] = 0.0
            out_dir[m, 1] = 0.0
        m += 1
    return m


@njit(cache=True)
def batch_zones(scan, tracks, opt, zones) -> int:
    """:func:`zone_beams` for every track of ``tracks`` (bundles: Scan, TrackLines,
    GrowOptions (reach, fold_tol as the passing tolerance, cos_max_incidence, cos_normal,
    max_bounces), Zones), the other confirmed tracks unfolding, concatenated; track q's
    entries are zones.*[offsets[q]:offsets[q + 1]]. Returns how many."""
    nt = tracks.count[0]
    tr_segs = tracks.segs[:nt]
    tr_conf = tracks.confirmed[:nt]
    max_bounces = opt.max_bounces
    offsets = zones.offsets
    nt = tr_segs.shape[0]
    use = np.empty(nt, dtype=np.bool_)
    m = 0
    for q in range(nt):
        offsets[q] = m
        # unfold through the confirmed tracks, this one first (a ray may come back to it
        # after another mirror; it starts on it, so it is skipped for the first leg)
        cnt = 1
        for s in range(nt):
            use[s] = tr_conf[s] and s != q
            if use[s]:
                cnt += 1
        unfold = np.empty((cnt, 4))
        unfold[0] = tr_segs[q]
        cnt = 1
        for s in range(nt):
            if use[s]:
                unfold[cnt] = tr_segs[s]
                cnt += 1
        if max_bounces <= 1:
            unfold = np.empty((0, 4))
        k = zone_beams(scan, tr_segs[q], not tr_conf[q], (unfold, 0), opt, zones, m)
        if tr_conf[q]:
            # the wall beside a confirmed mirror as this scan measures it: its beams are
            # classified against that line, not the track's line as the predicted pose puts
            # it (a yaw error of a degree moves it 0.1 m at 6 m: grazing wall returns beyond
            # the end would pass it and their reflections fit the wall as well)
            ok, wx, wy, wc = measured_wall(scan, tr_segs[q], opt, zones, m)
            if ok:
                seg2 = seg_on_wall(tr_segs[q], (wx, wy, wc))
                if unfold.shape[0] > 0:
                    unfold[0] = seg2
                k = zone_beams(scan, seg2, False, (unfold, 0), opt, zones, m)
            else:
                k = zone_beams(scan, tr_segs[q], False, (unfold, 0), opt, zones, m)
        m += k
    offsets[nt] = m
    return m


@njit(cache=True)
def grow_runs(tracks, entries, judged, opt, out_fold: np.ndarray, out_ev: np.ndarray) -> int:
    """The run logic of the growth beside the tracks (verify_beside_tracks), every track and
    both ends: tracks = (segments (nt, 4), confirmed (nt,)); their zone entries = (offsets
    (nt + 1,), beam, along, kind: zone_beams'); judged = (ok, neutral) per entry: the beam
    verified, neither way; opt: bundles.GrowOptions (step, min_beams, max_fail).
    out_fold (zone entries, bool): beams to fold; out_ev (2 * tracks, 4): per track and side
    (side +1 first) whether it grew, the zone entry of the last verified beam and of the
    outer return (-1 none). Returns the number of grow events."""
    tr_segs, tr_conf = tracks
    offsets, zk, zs, zcls = entries
    ok, neutral = judged
    step = opt.step
    min_ok = opt.min_beams
    max_fail = opt.max_fail
    nt = tr_segs.shape[0]
    m = zs.shape[0]
    for a in range(m):
        out_fold[a] = False
    n_ev = 0
    for q in range(nt):
        a0 = offsets[q]
        a1 = offsets[q + 1]
        seg = tr_segs[q]
        ln = math.sqrt((seg[2] - seg[0]) ** 2 + (seg[3] - seg[1]) ** 2)
        if not tr_conf[q]:
            for a in range(a0, a1):
                if ok[a] and 0.0 <= zs[a] <= ln:
                    out_fold[a] = True
        for si in range(2):
            side = 1.0 if si == 0 else -1.0
            row = 2 * q + si
            out_ev[row, 0] = 0
            out_ev[row, 1] = -1
            out_ev[row, 2] = -1
            out_ev[row, 3] = 0
            # entries beyond this end, nearest first
            cnt = 0
            for a in range(a0, a1):
                if (side > 0 and zs[a] > ln) or (side < 0 and zs[a] < 0.0):
                    cnt += 1
            if cnt == 0:
                continue
            idx = np.empty(cnt, dtype=np.int64)
            key = np.empty(cnt)
            cnt = 0
            for a in range(a0, a1):
                if (side > 0 and zs[a] > ln) or (side < 0 and zs[a] < 0.0):
                    idx[cnt] = a
                    key[cnt] = zs[a] * side
                    cnt += 1
            order = idx[argsort_small(key)]
            prev = ln if side > 0 else 0.0
            run_end = 0  # entries of order[:run_end] that are committed
            n_ok = 0
            fails = 0
            last_ok = -1
            outer = -1
            pend = 0
            for oi in range(cnt):
                a = order[oi]
                if abs(zs[a] - prev) > step:
                    break
                c = zcls[a]
                if c == 0:
                    continue
                prev = zs[a]
                if c == 1 and ok[a]:
                    run_end = oi + 1
                    n_ok += 1
                    fails = 0
                    last_ok = a
                    pend = 0
                elif c == 2 or c == 4 or neutral[a]:
                    pend += 1
                elif c == 1:
                    fails += 1
                    pend += 1
                    if fails > max_fail:
                        break
                else:
                    if pend == 0:
                        outer = a
                    break
            if n_ok < min_ok:
                continue
            for oi in range(run_end):
                a = order[oi]
                if zcls[a] != 0:
                    out_fold[a] = True
            out_ev[row, 0] = 1
            out_ev[row, 1] = last_ok
            out_ev[row, 2] = outer
            n_ev += 1
    return n_ev


# -- the beams beside the tracks, per scan ---------------------------------------------------
@njit(cache=True)
def observe_tracks(scan, tracks, opt, refl, zones, points) -> int:
    """Beside the tracks (bundles: Scan, TrackLines, GrowOptions, Reflections for the layout,
    Zones, Points): the zone beams of every track (:func:`batch_zones`, when opt.enabled),
    those passing a track's line (class 1) listed in zones.passing with their reflected and
    measured points in the map frame in the zone section of the score array, and the surface
    evidence (crossings.surface_hits: beams returning from each track's surface / passing
    it). Returns the number of zone entries (zones.count; zones.passing_count those
    passing)."""
    r = scan.ranges
    valid = scan.valid
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    pose = scan.pose
    nt = tracks.count[0]
    tr_segs = tracks.segs[:nt]
    zref = zones.reflected
    zdir = zones.measured
    zthru = zones.passing
    mz = 0
    nthru = 0
    if nt and opt.enabled:
        mz = batch_zones(scan, tracks, opt, zones)
        zcls = zones.kind
        for a in range(mz):
            if zcls[a] == 1:
                zthru[nthru] = a
                nthru += 1
    zones.count[0] = mz
    zones.passing_count[0] = nthru
    if nt:
        surface_hits(Beams(r, valid, u, lx, ly), tr_segs,
                     SurfaceOptions(opt.fold_tol, opt.cos_max_incidence, opt.cos_normal, 0.1),
                     scan.beam_geometry, zones.surface_hits, zones.passes)
    pts = points.xy
    base, _, _ = section_starts(refl.count[0], nthru, 0)
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    for q in range(nthru):
        a = zthru[q]
        x = zref[a, 0]
        y = zref[a, 1]
        pts[base + q, 0] = pose[0] + c * x - s * y
        pts[base + q, 1] = pose[1] + s * x + c * y
        x = zdir[a, 0]
        y = zdir[a, 1]
        pts[base + nthru + q, 0] = pose[0] + c * x - s * y
        pts[base + nthru + q, 1] = pose[1] + s * x + c * y
    return mz


@njit(cache=True)
def verify_beside_tracks(scan, tracks, opt, refl, zones, grid, scores) -> int:
    """The beam-by-beam verification beside (and on unconfirmed) tracks and the growth runs
    (bundles: Scan, TrackLines, GrowOptions, Reflections for the layout, Zones, MapGrid, the
    scores of the score array): a return passing the line is a mirror image when its
    reflection fits the map (>= opt.tau) and the point as measured does not (direct_max,
    direct_margin; beside a track, through mapped structure on its line, as well as
    measured will do); runs of them (:func:`grow_runs`) extend the track; the beams to fold
    and the growth rows (:func:`grow_out`). Returns the number of rows that grew."""
    r = scan.ranges
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    pose = scan.pose
    cells = grid_cells(grid)
    nt = tracks.count[0]
    tr_segs = tracks.segs[:nt]
    tr_conf = tracks.confirmed[:nt]
    mz = zones.count[0]
    nthru = zones.passing_count[0]
    zk = zones.beam
    zs = zones.along
    zt = zones.to_line
    zcls = zones.kind
    zoff = zones.offsets
    zthru = zones.passing
    ev = zones.runs
    sc = scores
    okz = np.zeros(max(mz, 1), dtype=np.bool_)
    neutral = np.zeros(max(mz, 1), dtype=np.bool_)
    if mz > 0:
        base, _, _ = section_starts(refl.count[0], nthru, 0)
        trk = np.zeros(mz, dtype=np.int64)  # the track of each zone entry
        for qt in range(tr_segs.shape[0]):
            for a in range(zoff[qt], min(zoff[qt + 1], mz)):
                trk[a] = qt
        for q in range(nthru):
            a = zthru[q]
            zr = sc[base + q]
            zd = sc[base + nthru + q]
            if r[zk[a]] - zt[a] < opt.min_depth:
                neutral[a] = True
            elif zr >= opt.tau:
                if zd <= opt.direct_max and zr > zd + opt.direct_margin:
                    okz[a] = True
                elif grid.available and zr >= zd and (zr > zd + opt.direct_margin
                                                      or tr_conf[trk[a]]):
                    # beside a confirmed track, a beam through the mapped wall on its line
                    # whose reflection fits as well as the point as measured continues the
                    # mirror (an image on a mapped wall behind it fits both ways)
                    k = zk[a]
                    okz[a] = band_blocked(pose, (lx, ly, u[k, 0], u[k, 1]), zt[a],
                                          grid.behind_band, cells)
        grow_runs((tr_segs, tr_conf), (zoff, zk[:mz], zs[:mz], zcls[:mz]),
                  (okz[:mz], neutral[:mz]), opt, zones.fold, ev)
    else:
        for row in range(ev.shape[0]):
            ev[row, 0] = 0
    return grow_out(scan, tr_segs, opt, zones)


@njit(cache=True)
def measured_wall(scan, seg: np.ndarray, opt, zones, at: int):
    """:func:`wall_line` of the beams crossing the line of ``seg`` (robot frame) up to
    WALL_REACH + opt.reach beyond its ends and on it (zone_beams into ``zones`` from entry
    ``at`` on: scratch), so that the wall is found while a track is still short of the
    true ends. Returns wall_line's (ok, nx, ny, c)."""
    ex = seg[2] - seg[0]
    ey = seg[3] - seg[1]
    ln = math.sqrt(ex * ex + ey * ey)
    if ln < EPS:
        return False, 0.0, 0.0, 0.0
    dx = ex / ln * WALL_REACH
    dy = ey / ln * WALL_REACH
    ext = np.empty(4)
    ext[0] = seg[0] - dx
    ext[1] = seg[1] - dy
    ext[2] = seg[2] + dx
    ext[3] = seg[3] + dy
    k = zone_beams(scan, ext, True, (np.empty((0, 4)), -1), opt, zones, at)
    return wall_line(scan, seg, zones, (at, at + k))


@njit(cache=True)
def grow_out(scan, tr_segs, opt, zones) -> int:
    """What the growth runs mean: the beams to fold (zones.fold_range the range to the line,
    NaN none; zones.fold_end the return unfolded, NaN for no return) and per track and side
    (side +1 first) a row of zones.rows (columns GROW_ROW: grew, side, inner end x, y,
    weight, has outer, outer x, y; map frame). Where this scan measures the wall beside the
    track (measured_wall, opt: bundles.GrowOptions; scratch entries after zones.count), the
    ends are placed on it (placed_on_wall: the prediction's yaw error taken out), else they
    are weighed by the pose's yaw spread. Returns the number of rows that grew."""
    r = scan.ranges
    lx = scan.laser[0]
    ly = scan.laser[1]
    pose = scan.pose
    mz = zones.count[0]
    zk = zones.beam
    zs = zones.along
    zt = zones.to_line
    zcls = zones.kind
    zref = zones.reflected
    fold_e = zones.fold
    ev = zones.runs
    grow_t = zones.fold_range
    grow_end = zones.fold_end
    grow_rows = zones.rows
    n = r.shape[0]
    for k in range(n):
        grow_t[k] = np.nan
        grow_end[k, 0] = np.nan
        grow_end[k, 1] = np.nan
    for a in range(mz):
        if fold_e[a]:
            k = zk[a]
            grow_t[k] = zt[a]
            if zcls[a] == 1:
                grow_end[k, 0] = zref[a, 0]
                grow_end[k, 1] = zref[a, 1]
            else:
                grow_end[k, 0] = np.nan
                grow_end[k, 1] = np.nan
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    ng = 0
    for row in range(2 * tr_segs.shape[0]):
        grow_rows[row, G_GREW] = 0.0
        if ev[row, 0] == 0:
            continue
        q = row // 2
        side = 1.0 if row % 2 == 0 else -1.0
        seg = tr_segs[q]
        ln = math.sqrt((seg[2] - seg[0]) ** 2 + (seg[3] - seg[1]) ** 2)
        dx = (seg[2] - seg[0]) / ln
        dy = (seg[3] - seg[1]) / ln
        a = ev[row, 1]
        px = seg[0] + zs[a] * dx
        py = seg[1] + zs[a] * dy
        w = end_weight(zt[a], cos_incidence(-dy, dx, px, py, lx, ly))
        grow_rows[row, G_GREW] = 1.0
        grow_rows[row, G_SIDE] = side
        grow_rows[row, G_INNER_X] = pose[0] + c * px - s * py
        grow_rows[row, G_INNER_Y] = pose[1] + s * px + c * py
        grow_rows[row, G_WEIGHT] = w
        b_out = ev[row, 2]
        grow_rows[row, G_HAS_OUTER] = 1.0 if b_out >= 0 else 0.0
        if b_out >= 0:
            ox = seg[0] + zs[b_out] * dx
            oy = seg[1] + zs[b_out] * dy
            grow_rows[row, G_OUTER_X] = pose[0] + c * ox - s * oy
            grow_rows[row, G_OUTER_Y] = pose[1] + s * ox + c * oy
        # where the wall beside the mirror is in this scan, place the ends on it (the
        # prediction's yaw error taken out), the outer return too: the bracket's two sides
        # in the same frame
        ok, wx, wy, wc = measured_wall(scan, seg, opt, zones, mz)
        placed = False
        if ok:
            tm = (pose[0] + c * seg[0] - s * seg[1], pose[1] + s * seg[0] + c * seg[1],
                  pose[0] + c * seg[2] - s * seg[3], pose[1] + s * seg[2] + c * seg[3])
            qx, qy = placed_on_wall(scan, zk[a], (wx, wy, wc), tm)
            if math.isfinite(qx):
                grow_rows[row, G_INNER_X] = qx
                grow_rows[row, G_INNER_Y] = qy
                placed = True
                if b_out >= 0:
                    qx, qy = placed_on_wall(scan, zk[b_out], (wx, wy, wc), tm)
                    if math.isfinite(qx):
                        grow_rows[row, G_OUTER_X] = qx
                        grow_rows[row, G_OUTER_Y] = qy
                    else:
                        grow_rows[row, G_HAS_OUTER] = 0.0
        if not placed:
            # no wall in this scan to take the prediction's yaw error out: the end lies
            # where the predicted pose puts it, t * sigma_yaw / cos(incidence) off
            sy = math.sqrt(max(scan.cov[2, 2], 0.0))
            grow_rows[row, G_WEIGHT] = end_weight(zt[a] * max(sy, 0.0175) / 0.0175,
                                                  cos_incidence(-dy, dx, px, py, lx, ly))
        ng += 1
    return ng
