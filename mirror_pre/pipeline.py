"""The per-scan detection pipeline fused into two numba passes around one call of the (Python)
scoring function, so that a scan costs a handful of calls instead of a few per candidate (see
mirror_pre.stage for what each step means):

* :func:`pass1`: gaps (:func:`propose_gaps`: with confirmed tracks, the sightings of those and
  what they do not explain), initial lines, reflection of every candidate's returns (also as
  measured, with and without unfolding through the tracks), the beams beside the tracks for
  the beam-by-beam verification, surface evidence against the tracks and, when at most
  max_refine candidates can be plausible (the usual case), their ICP, corrected lines and the
  reflections across those; all points to score in one map-frame array;
* :func:`pass2`: per-candidate statistics from the scores, plausibility, the beam-by-beam
  verification and the growth runs beside the tracks, the choice of the candidates to refine
  and :func:`pass3`: final scores, verification, the choice of non-overlapping gaps, best
  first, and their measurements in the map frame (rows of :data:`MEAS`).

When more candidates are plausible pass2 does the ICP of the chosen ones itself and their
reflections are scored in a second call before pass3 (the results are the same either way).
Scalars travel in two parameter arrays (:data:`PAR` / :data:`IPAR` name their slots) to keep
the argument lists short: numba's dispatch cost grows with the number of arguments.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .crossings import explain_beams, surface_hits
from .gaps import _find_gaps, _fit_lines, find_gaps
from .icp import _icp, icp_2d, pad_scan, pad_set, scan_normals
from .kernels_common import argsort_small, sort_small
from .raycast import band_blocked
from .reflect import batch_reflect
from .zones import batch_zones, grow_runs

# float parameters (slots of ``par``)
PAR = ("gap_d", "seg_tol", "min_len", "cos_max_inc", "fit_tol", "cos_gate", "gate_dist",
       "grow_m", "fold_tol", "cos_normal", "min_depth", "trim", "tau", "share",
       "icp_max_dist", "max_dalpha", "max_drho", "grow_tau", "direct_max", "direct_margin",
       "grow_step", "b0", "inc", "end_support", "sigma_alpha", "sigma_rho", "no_icp_factor")
# int parameters (slots of ``ipar``)
IPAR = ("max_span", "circular", "max_checks", "fit_w", "max_bounces", "zones", "max_pts",
        "min_points", "uniform", "icp_window", "icp_iters", "refine", "grow_min",
        "grow_max_fail", "max_refine")
# columns of a measurement row (pass3)
MEAS = ("i", "j", "alpha", "rho", "cov_aa", "cov_ar", "cov_rr", "qa_x", "qa_y", "qb_x",
        "qb_y", "pi_x", "pi_y", "pj_x", "pj_y", "w_a", "w_b", "score", "finite", "seg_x1",
        "seg_y1", "seg_x2", "seg_y2", "candidate")


@njit(cache=True)
def _bg(par, ipar) -> np.ndarray:
    """The beam geometry for kernels.beam_span: (b0, inc, full-turn uniform scan)."""
    bg = np.empty(3)
    bg[0] = par[21]
    bg[1] = par[22]
    bg[2] = 1.0 if (ipar[8] != 0 and ipar[1] != 0) else 0.0
    return bg


@njit(cache=True)
def _to_map(src: np.ndarray, n: int, pose: np.ndarray, dst: np.ndarray, at: int) -> None:
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    for k in range(n):
        x = src[k, 0]
        y = src[k, 1]
        dst[at + k, 0] = pose[0] + c * x - s * y
        dst[at + k, 1] = pose[1] + s * x + c * y


@njit(cache=True)
def propose_gaps(r, valid, u, lx, ly, tr_segs, tr_conf, par, ipar, out, kind, dom,
                 dcnt) -> int:
    """The candidate gaps (i, ju) of a scan, in order of (i, ju), into ``out`` (K, 2); returns
    how many. Without confirmed tracks: :func:`find_gaps` of the scan. With them, the beams a
    confirmed mirror explains (its ray crosses it before the return) are taken as what the
    tracking says they are, and only what is not explained goes the full detection path (the
    paper's tracking: a beam crossing a confirmed mirror is folded):

    * sightings: gaps of the scan whose returns cross one confirmed mirror for at least 60 %
      (:func:`_lines` keeps those on that mirror's line: the measurements of the track);
    * detection: gaps of the scan with the explained beams folded onto their mirror (the
      mirror images of tracked mirrors, and the chords across several of them, vanish; what
      is left are the depth edges nothing explains), with both end beams unexplained.

    A gap of the scan that is neither (mostly explained, but by several mirrors or partly)
    is left out: its returns are, for the most part, mirror images of tracked mirrors.
    ``kind[c]``: 1 for a sighting, 0 for detection; ``dom[c]``: the confirmed track (index
    into tr_segs) whose crossings make at least 60 % of the gap's returns (-1 none), with
    ``dcnt[c]`` of them."""
    n = r.shape[0]
    nt = tr_segs.shape[0]
    circular = ipar[1] != 0
    nconf = 0
    for q in range(nt):
        if tr_conf[q]:
            nconf += 1
    for c in range(out.shape[0]):
        kind[c] = 0
        dom[c] = -1
        dcnt[c] = 0
    if nconf == 0:
        return find_gaps(r, valid, u, lx, ly, par[0], par[1], par[2], par[3], ipar[0],
                         circular, ipar[2], out)
    xq = np.empty(n, dtype=np.int64)
    xt = np.empty(n)
    nx_ = explain_beams(r, valid, u, lx, ly, tr_segs, tr_conf, par[8], _bg(par, ipar), xq,
                        xt)
    kmax = out.shape[0]
    raw = np.empty((kmax, 2), dtype=np.int64)
    if nx_ == 0:
        return find_gaps(r, valid, u, lx, ly, par[0], par[1], par[2], par[3], ipar[0],
                         circular, ipar[2], out)
    # the sightings: per track the returns it explains before each (unwrapped) beam
    pref = np.zeros((nt + 1, 2 * n + 1), dtype=np.int64)
    for ku in range(2 * n):
        k = ku - n if ku >= n else ku
        for q in range(nt + 1):
            pref[q, ku + 1] = pref[q, ku]
        if valid[k]:
            pref[nt, ku + 1] += 1
            if xq[k] >= 0:
                pref[xq[k], ku + 1] += 1
    cr = _find_gaps(r, valid, u, lx, ly, par[0], par[1], par[2], par[3], ipar[0], circular,
                    ipar[2], raw, xq, pref)
    rf = np.empty(n)
    vf = np.empty(n, dtype=np.bool_)
    for k in range(n):
        if xq[k] >= 0:
            rf[k] = xt[k]
            vf[k] = True
        else:
            rf[k] = r[k]
            vf[k] = valid[k]
    fol = np.empty((kmax, 2), dtype=np.int64)
    cf = find_gaps(rf, vf, u, lx, ly, par[0], par[1], par[2], par[3], ipar[0], circular,
                   ipar[2], fol)
    # merge the two sorted lists
    a = 0
    b = 0
    m = 0
    while m < kmax and (a < cr or b < cf):
        if b < cf and (xq[fol[b, 0]] >= 0 or xq[fol[b, 1] % n] >= 0):
            b += 1
            continue
        if b >= cf or (a < cr and (raw[a, 0] < fol[b, 0] or (raw[a, 0] == fol[b, 0]
                                                           and raw[a, 1] <= fol[b, 1]))):
            out[m, 0] = raw[a, 0]
            out[m, 1] = raw[a, 1]
            kind[m] = 1
            if b < cf and raw[a, 0] == fol[b, 0] and raw[a, 1] == fol[b, 1]:
                b += 1
            a += 1
        else:
            out[m, 0] = fol[b, 0]
            out[m, 1] = fol[b, 1]
            b += 1
        m += 1
    _dominant(valid, out, m, xq, nt, dom, dcnt)
    return m


@njit(cache=True)
def _dominant(valid, cands, cnt, xq, nt, dom, dcnt) -> None:
    """Per candidate the track explaining at least 60 % of its returns (-1 none): the
    first of those with the most crossings."""
    n = valid.shape[0]
    cnt_t = np.zeros(max(nt, 1), dtype=np.int64)
    for c in range(cnt):
        for q in range(nt):
            cnt_t[q] = 0
        m = 0
        for ku in range(cands[c, 0] + 1, cands[c, 1]):
            k = ku - n if ku >= n else ku
            if not valid[k]:
                continue
            m += 1
            if xq[k] >= 0:
                cnt_t[xq[k]] += 1
        qb = 0
        for q in range(nt):
            if cnt_t[q] > cnt_t[qb]:
                qb = q
        dom[c] = -1
        dcnt[c] = 0
        if m > 0 and cnt_t[qb] >= 0.6 * m:
            dom[c] = qb
            dcnt[c] = cnt_t[qb]


@njit(cache=True)
def _lines(r, valid, u, lx, ly, cands, cnt, dom, tr_segs, tr_skip, par, ipar, lines,
           fitted) -> None:
    """The initial line of every candidate (kernels.batch_lines: the wall beside the gap,
    else p_i-p_j; (0, 0, 0) when degenerate or dropped). A candidate whose returns are mostly
    a confirmed track's mirror image (dom) is that mirror's image (a second bounce, say)
    unless it lies on that mirror's line; on the line it is a new sighting of the mirror,
    kept unless tr_skip says that track needs no measurement this scan (then it is not
    fitted at all)."""
    circular = ipar[1] != 0
    w = ipar[3]
    mp = 2 * (w + 1)
    side = np.empty(mp, dtype=np.int64)
    px = np.empty(mp)
    py = np.empty(mp)
    pairs = np.empty((mp * mp, 4))
    one = np.empty((1, 2), dtype=np.int64)
    ln1 = np.empty((1, 3))
    ft1 = np.empty(1, dtype=np.bool_)
    for c in range(cnt):
        lines[c, 0] = 0.0
        lines[c, 1] = 0.0
        lines[c, 2] = 0.0
        fitted[c] = False
        if dom[c] < 0:
            one[0, 0] = cands[c, 0]
            one[0, 1] = cands[c, 1]
            _fit_lines(r, valid, u, lx, ly, one, w, par[4], par[1], circular, ln1, ft1, side,
                       px, py, pairs)
            lines[c, 0] = ln1[0, 0]
            lines[c, 1] = ln1[0, 1]
            lines[c, 2] = ln1[0, 2]
            fitted[c] = ft1[0]
    for c in range(cnt):
        q = dom[c]
        if q < 0 or tr_skip[q]:
            continue
        one[0, 0] = cands[c, 0]
        one[0, 1] = cands[c, 1]
        _fit_lines(r, valid, u, lx, ly, one, w, par[4], par[1], circular, ln1, ft1, side, px,
                   py, pairs)
        if _similar_line(ln1[0, 0], ln1[0, 1], ln1[0, 2], tr_segs[q], par[5], par[6]):
            lines[c, 0] = ln1[0, 0]
            lines[c, 1] = ln1[0, 1]
            lines[c, 2] = ln1[0, 2]
            fitted[c] = ft1[0]


@njit(cache=True)
def _similar_line(nx, ny, c, seg, cos_gate, dist_gate) -> bool:
    ex = seg[2] - seg[0]
    ey = seg[3] - seg[1]
    ln = math.sqrt(ex * ex + ey * ey)
    if ln < 1e-12:
        return False
    if abs(nx * (-ey / ln) + ny * (ex / ln)) < cos_gate:
        return False
    return (abs(nx * seg[0] + ny * seg[1] - c) < dist_gate
            and abs(nx * seg[2] + ny * seg[3] - c) < dist_gate)


NSUP_STEPS = 3  # support samples per direction: at 1/3, 2/3 and all of the shift
NSUP = 1 + 4 * NSUP_STEPS  # per gap end: the point and the shifted ones


@njit(cache=True)
def _support_points(r, u, lx, ly, cands, lines, cnt, c, s, pose, pts, at, shift) -> None:
    """Where the line meets the rays of the gap's end beams (map frame): a mirror hangs in a
    wall or frame, so both points lie on mapped structure (a line through open space does
    not). Per end NSUP points: the point and the point moved by up to +-shift[0] along the
    map's x and +-shift[1] along its y in NSUP_STEPS steps (the pose's uncertainty: where the
    pose is uncertain the structure may lie that much off; pass2 keeps the best), candidate
    q's end e at pts[at + NSUP * (2 q + e):][:NSUP]."""
    n = r.shape[0]
    for q in range(cnt):
        nx = lines[q, 0]
        ny = lines[q, 1]
        cl = lines[q, 2] - (nx * lx + ny * ly)
        for e in range(2):
            k = cands[q, 0] if e == 0 else cands[q, 1] % n
            den = nx * u[k, 0] + ny * u[k, 1]
            t = cl / den if abs(den) > 1e-9 else -1.0
            if not (t > 0.0 and t < 2.0 * r[k] + 1.0):
                t = r[k]
            x = lx + t * u[k, 0]
            y = ly + t * u[k, 1]
            mx = pose[0] + c * x - s * y
            my = pose[1] + s * x + c * y
            b = at + NSUP * (2 * q + e)
            pts[b, 0] = mx
            pts[b, 1] = my
            for st in range(NSUP_STEPS):
                f = (st + 1.0) / NSUP_STEPS
                for d in range(4):
                    j = b + 1 + 4 * st + d
                    pts[j, 0] = mx + (f * shift[0] if d == 0 else -f * shift[0] if d == 1
                                      else 0.0)
                    pts[j, 1] = my + (f * shift[1] if d == 2 else -f * shift[1] if d == 3
                                      else 0.0)


@njit(cache=True)
def _scan_points(r, valid, u, lx, ly, ipar, sx, sy, normals):
    """The scan's returns (sx, sy), their normals and (uniform scans) the padded copy for
    the ICP's neighbour search (kernels.pad_scan; one row otherwise)."""
    n = r.shape[0]
    circular = ipar[1] != 0
    window = ipar[9]
    for k in range(n):
        if valid[k]:
            sx[k] = lx + r[k] * u[k, 0]
            sy[k] = ly + r[k] * u[k, 1]
        else:
            sx[k] = 0.0
            sy[k] = 0.0
    scan_normals(sx, sy, valid, circular, 0.3, normals)
    if ipar[8] != 0 and window >= 0 and 2 * window + 1 <= n:
        xyp = np.empty((n + 2 * (window + 2), 2))
        pad_scan(sx, sy, valid, circular, window, xyp)
        return xyp
    return np.empty((1, 2))


@njit(cache=True, inline="always")
def _unrefined(c, lines, lines2, disp, ok) -> None:
    """Candidate c keeps its first line: no ICP motion, no corrected line."""
    lines2[c, 0] = lines[c, 0]
    lines2[c, 1] = lines[c, 1]
    lines2[c, 2] = lines[c, 2]
    disp[c, 0] = np.nan
    disp[c, 1] = np.nan
    disp[c, 2] = np.nan
    ok[c] = False


@njit(cache=True)
def _refine(c, r, valid, u, lx, ly, par, ipar, cands, lines, coff, cref, sx, sy, normals,
            use, xyp, lines2, disp, ok) -> None:
    """ICP of candidate c's reflected returns against the rest of the scan (method step 4:
    the motion (dx, dy, dtheta) for the covariance) and the line corrected by that motion
    (reflecting across L then moving by T is reflecting across L' = T o R_L): disp[c],
    lines2[c], ok[c] (the corrected line is usable). ``use`` (n,) scratch; ``xyp`` the scan
    padded for the neighbour search (kernels.pad_scan of the returns; one row: none)."""
    n = r.shape[0]
    circular = ipar[1] != 0
    window = ipar[9]
    _unrefined(c, lines, lines2, disp, ok)
    a0 = coff[c]
    a1 = coff[c + 1]
    for k in range(n):
        use[k] = valid[k]
    padded = ipar[8] != 0 and xyp.shape[0] > 1
    for ku in range(cands[c, 0] + 1, cands[c, 1]):  # the gap's own beams are not the scan
        k = ku % n
        use[k] = False
        if padded and valid[k]:
            pad_set(xyp, n, window, circular, k, 1e30, 1e30)
    if ipar[8] != 0:
        dx, dy, dth, nc, _ = _icp(cref[a0:a1], sx, sy, normals, use,
                                  xyp if padded else xyp[:1], lx, ly, par[21], par[22],
                                  circular, window, par[14], ipar[10])
    else:
        dx, dy, dth, nc, _ = icp_2d(cref[a0:a1], sx, sy, normals, use, lx, ly, 0.0, 1.0,
                                    False, -1, par[14], ipar[10])
    if padded:
        for ku in range(cands[c, 0] + 1, cands[c, 1]):
            k = ku % n
            if valid[k]:
                pad_set(xyp, n, window, circular, k, sx[k], sy[k])
    if nc < 3 or not (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dth)):
        return
    disp[c, 0] = dx
    disp[c, 1] = dy
    disp[c, 2] = dth
    if ipar[11] == 0:
        return
    nx = lines[c, 0]
    ny = lines[c, 1]
    r0 = lines[c, 2]
    a1_ = math.atan2(ny, nx) + 0.5 * dth
    cth = math.cos(dth)
    sth = math.sin(dth)
    bx = cth * 2.0 * r0 * nx - sth * 2.0 * r0 * ny + dx
    by = sth * 2.0 * r0 * nx + cth * 2.0 * r0 * ny + dy
    n1x = math.cos(a1_)
    n1y = math.sin(a1_)
    r1 = 0.5 * (n1x * bx + n1y * by)
    if abs(0.5 * dth) > par[15] or abs(r1 - r0) > par[16] or not math.isfinite(r1):
        return
    if r1 < 0.0:
        n1x = -n1x
        n1y = -n1y
        r1 = -r1
    lines2[c, 0] = n1x
    lines2[c, 1] = n1y
    lines2[c, 2] = r1
    ok[c] = True


@njit(cache=True)
def _reflect_refined(r, valid, u, lx, ly, par, ipar, cands, lines2, ok, cnt, tr_segs, ref2,
                     scr_a, scr_b, idx2, dep2, off2) -> int:
    """The returns of the candidates with a usable corrected line reflected across it:
    candidate c's in ref2[off2[c]:off2[c + 1]] (empty groups at the running end)."""
    which = np.empty(max(cnt, 1), dtype=np.int64)
    nw = 0
    for c in range(cnt):
        if ok[c]:
            which[nw] = c
            nw += 1
    woff = np.empty(nw + 1, dtype=np.int64)
    m2 = 0
    if nw:
        m2 = batch_reflect(r, valid, u, lx, ly, cands, lines2, which[:nw], tr_segs, ipar[4],
                           par[5], par[6], ref2, scr_a, scr_b, idx2, dep2, woff, ipar[6])
    end = 0
    q = 0
    for c in range(cnt):
        if q < nw and which[q] == c:
            off2[c] = woff[q]
            end = woff[q + 1]
            q += 1
        else:
            off2[c] = end
    off2[cnt] = end
    return m2


@njit(cache=True)
def _geometric(r, valid, cands, coff, cdep, c, min_depth, min_points, share) -> bool:
    """The part of the plausibility test that needs no scores: enough returns well behind
    the line, returns from enough of the gap's beams."""
    n = r.shape[0]
    nd = 0
    for q in range(coff[c], coff[c + 1]):
        if cdep[q] >= min_depth:
            nd += 1
    span = cands[c, 1] - cands[c, 0] - 1
    nret = 0
    for ku in range(cands[c, 0] + 1, cands[c, 1]):
        if valid[ku % n]:
            nret += 1
    return nd >= min_points and nret >= share * span


@njit(cache=True)
def pass1(r, valid, u, lx, ly, pose, tr_segs, tr_conf, tr_skip, par, ipar, cands, kind,
          lines, fitted, coff, cref, cidx, cdep, zk, zs, zt, zcls, zref, zdir, zoff, zthru,
          surf, thru, lines2, disp, ok, pre, off2, dep2, scr_a, scr_b, idx2, normals, pts,
          sup_shift):
    """Everything before the scoring: gaps, lines, the reflections (also as measured, with
    and without unfolding through the tracks), the beams beside the tracks, the surface
    evidence and the ICP and corrected lines of the sightings of confirmed tracks that can
    be plausible (when at most max_refine: the usual case; ``pre`` marks them), so that one
    call of the scoring function usually serves the scan. The points to score (map frame) go
    to ``pts``:

        [reflected m1 | as measured, unfolded m1 | as measured m1 | zone beams passing a
         track, reflected nthru | the same as measured nthru | line support 2 NSUP cnt |
         reflected across the corrected lines m2]

    Returns (candidates, m1, zone entries, nthru, m2)."""
    nt = tr_segs.shape[0]
    n = r.shape[0]
    cap = cref.shape[0]
    dom = np.empty(cands.shape[0], dtype=np.int64)
    dcnt = np.empty(cands.shape[0], dtype=np.int64)
    cnt = propose_gaps(r, valid, u, lx, ly, tr_segs, tr_conf, par, ipar, cands, kind, dom,
                       dcnt)
    m1 = 0
    if cnt:
        cv = cands[:cnt]
        _lines(r, valid, u, lx, ly, cands, cnt, dom, tr_segs, tr_skip, par, ipar, lines, fitted)
        which = np.arange(cnt)
        # as measured (unfolded / raw) straight into the score array, moved down below
        m1 = batch_reflect(r, valid, u, lx, ly, cv, lines[:cnt], which, tr_segs, ipar[4],
                           par[5], par[6], cref, pts[cap:2 * cap], pts[2 * cap:3 * cap], cidx,
                           cdep, coff, ipar[6])
    mz = 0
    nthru = 0
    if nt and ipar[5] != 0:
        mz = batch_zones(r, valid, u, lx, ly, tr_segs, tr_conf, par[7], par[8], par[3],
                         par[9], ipar[4], _bg(par, ipar), zk, zs, zt, zcls, zref, zdir, zoff)
        for a in range(mz):
            if zcls[a] == 1:
                zthru[nthru] = a
                nthru += 1
    if nt:
        surface_hits(r, valid, u, lx, ly, tr_segs, par[8], par[3], par[9], 0.1,
                     _bg(par, ipar), surf, thru)
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    _to_map(cref, m1, pose, pts, 0)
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
    base = 3 * m1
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
    sbase = 3 * m1 + 2 * nthru
    _support_points(r, u, lx, ly, cands, lines, cnt, c, s, pose, pts, sbase, sup_shift)
    # the ICP now for the sightings that can be plausible (they nearly always are)
    for q in range(cnt):
        ok[q] = False
        pre[q] = False
        off2[q] = 0
    off2[cnt] = 0
    ng = 0
    for q in range(cnt):
        pre[q] = kind[q] == 1 and _geometric(r, valid, cands, coff, cdep, q, par[10], ipar[7],
                                              par[13])
        if pre[q]:
            ng += 1
    if ng > ipar[14]:
        for q in range(cnt):
            pre[q] = False
        ng = 0
    if ng == 0:
        return cnt, m1, mz, nthru, 0
    sx = np.empty(n)
    sy = np.empty(n)
    xyp = _scan_points(r, valid, u, lx, ly, ipar, sx, sy, normals)
    use = np.empty(n, dtype=np.bool_)
    for q in range(cnt):
        if pre[q]:
            _refine(q, r, valid, u, lx, ly, par, ipar, cands, lines, coff, cref, sx, sy,
                    normals, use, xyp, lines2, disp, ok)
    rbase = sbase + 2 * NSUP * cnt
    m2 = _reflect_refined(r, valid, u, lx, ly, par, ipar, cands, lines2, ok, cnt, tr_segs,
                          pts[rbase:rbase + cap], scr_a, scr_b, idx2, dep2, off2)
    for q in range(m2):
        x = pts[rbase + q, 0]
        y = pts[rbase + q, 1]
        pts[rbase + q, 0] = pose[0] + c * x - s * y
        pts[rbase + q, 1] = pose[1] + s * x + c * y
    return cnt, m1, mz, nthru, m2


@njit(cache=True)
def _tmean_off(scores, a, b, use, trim):
    """Trimmed mean (the best 1 - trim share) of scores[a:b] where use[a:b]; (trimmed, mean,
    count)."""
    m = 0
    tot = 0.0
    for q in range(a, b):
        if use[q]:
            m += 1
            tot += scores[q]
    if m == 0:
        return 0.0, 0.0, 0
    mean = tot / m
    k = max(1, int(math.ceil(m * (1.0 - trim))))
    if k >= m:
        return mean, mean, m
    sel = np.empty(m)
    j = 0
    for q in range(a, b):
        if use[q]:
            sel[j] = scores[q]
            j += 1
    sort_small(sel)
    srt = sel
    tt = 0.0
    for q in range(m - k, m):
        tt += srt[q]
    return tt / k, mean, m


@njit(cache=True)
def _end_weight(range_m: float, cos_inc: float) -> float:
    """tracking.end_weight: 1 / (2 cm^2 + (range * 1 deg / cos(incidence))^2)."""
    a = range_m * 0.0175 / max(abs(cos_inc), 0.1)
    return 1.0 / (0.02 ** 2 + a * a)


@njit(cache=True)
def _cos_inc(nx, ny, px, py, lx, ly) -> float:
    d = math.sqrt((px - lx) ** 2 + (py - ly) ** 2)
    return abs(nx * (px - lx) + ny * (py - ly)) / d if d > 0 else 1.0


@njit(cache=True)
def _grow_out(r, lx, ly, pose, tr_segs, mz, zk, zs, zt, zcls, zref, fold_e, ev, grow_t,
              grow_end, grow_rows) -> int:
    """What the growth runs mean: the beams to fold (grow_t the range to the line, NaN none;
    grow_end the return unfolded, NaN for no return) and per track and side (side +1 first)
    a row (grew, side, inner end x, y, weight, has outer, outer x, y; map frame). Returns
    the number of rows that grew."""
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
        grow_rows[row, 0] = 0.0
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
        w = _end_weight(zt[a], _cos_inc(-dy, dx, px, py, lx, ly))
        grow_rows[row, 0] = 1.0
        grow_rows[row, 1] = side
        grow_rows[row, 2] = pose[0] + c * px - s * py
        grow_rows[row, 3] = pose[1] + s * px + c * py
        grow_rows[row, 4] = w
        b_out = ev[row, 2]
        grow_rows[row, 5] = 1.0 if b_out >= 0 else 0.0
        if b_out >= 0:
            ox = seg[0] + zs[b_out] * dx
            oy = seg[1] + zs[b_out] * dy
            grow_rows[row, 6] = pose[0] + c * ox - s * oy
            grow_rows[row, 7] = pose[1] + s * ox + c * oy
        ng += 1
    return ng


@njit(cache=True)
def _best(sc, at) -> float:
    """The best of the NSUP support scores from sc[at]."""
    b = sc[at]
    for j in range(1, NSUP):
        b = max(b, sc[at + j])
    return b


@njit(cache=True)
def _behind_line(r, u, lx, ly, pose, line, cidx, deep, a, b, min_points, gidx, glut,
                 gpar, band) -> bool:
    """Whether at least the share gpar[5] (and min_points) of a candidate's returns well
    behind its line (deep, beams cidx[a:b]) pass mapped structure where they cross the line
    (raycast.band_blocked, within ``band``)."""
    nx = line[0]
    ny = line[1]
    cl = line[2] - (nx * lx + ny * ly)
    nb = 0
    m = 0
    for q in range(a, b):
        if not deep[q]:
            continue
        k = cidx[q]
        den = nx * u[k, 0] + ny * u[k, 1]
        if abs(den) < 1e-9:
            continue
        t = cl / den
        if not (t > 0.0 and t < r[k]):
            continue
        m += 1
        if band_blocked(pose, lx, ly, u[k, 0], u[k, 1], t, band, gidx, glut, gpar[:3],
                        gpar[3], gpar[4]):
            nb += 1
    return m >= min_points and nb >= gpar[5] * m


@njit(cache=True)
def pass2(r, valid, u, lx, ly, pose, cov, tr_segs, tr_conf, par, ipar, sc, cnt, m1, mz,
          nthru, cands, lines, coff, cref, cdep, zk, zs, zt, zcls, zref, zoff, zthru, t_ref,
          m_dir, plaus, lines2, disp, ok, pre, off2, dep2, scr_a, scr_b, idx2, normals, pts2,
          fold_e, ev, grow_t, grow_end, grow_rows, final_lines, final_score, order, meas,
          cidx, gidx, glut, gpar, behind, sup_shift):
    """Everything after the scoring: per-candidate statistics and plausibility, the
    beam-by-beam verification beside the tracks and its growth runs (:func:`_grow_out`),
    the choice of the candidates to refine (the best max_refine plausible ones that do not
    mostly repeat a better one; the others keep their first line) and, when pass1 did the
    ICP of all those, the verification and the measurements (:func:`pass3`). Returns
    (accepted, points to score in pts2, pass3 to do): when a chosen candidate was not
    refined in pass1 its ICP is done here and the corrected lines' reflections in pts2 are
    to be scored for :func:`pass3`."""
    n = r.shape[0]
    min_depth = par[10]
    trim = par[11]
    tau = par[12]
    min_points = ipar[7]
    sbase = 3 * m1 + 2 * nthru
    deep = np.empty(max(m1, 1), dtype=np.bool_)
    for q in range(m1):
        deep[q] = cdep[q] >= min_depth
    any_plaus = False
    grid = gpar[3] > 0.0 and gpar[5] <= 1.0
    band = gpar[6] + max(sup_shift[0], sup_shift[1])
    for c in range(cnt):
        a0 = coff[c]
        a1 = coff[c + 1]
        tr, _, nd = _tmean_off(sc, a0, a1, deep, trim)
        # as measured, judged like the reflection (the same trimmed mean): with or without
        # the known mirrors, the better fit counts
        md, _, _ = _tmean_off(sc[m1:], a0, a1, deep, trim)
        mw, _, _ = _tmean_off(sc[2 * m1:], a0, a1, deep, trim)
        t_ref[c] = tr
        m_dir[c] = max(md, mw)
        span = cands[c, 1] - cands[c, 0] - 1
        nret = 0
        for ku in range(cands[c, 0] + 1, cands[c, 1]):
            if valid[ku % n]:
                nret += 1
        base_ok = (nd >= min_points and nret >= par[13] * span
                   and (tr >= tau or tr > m_dir[c]))
        sup = min(sc[sbase + NSUP * 2 * c], sc[sbase + NSUP * (2 * c + 1)])
        # returns behind mapped structure on the line (the map has a wall where the mirror
        # is and the beams went through it): for those the fit as measured is no argument
        # against a mirror (direct_max is waived; the reflection must still fit better by
        # direct_margin: through a pane of glass mapped as a wall the points as measured
        # fit), and that structure is the support: the ends may lie within the pose's
        # uncertainty of mapped structure (sup_shift; the band searched on the beams grows
        # by as much). gpar: see MirrorStage._behind_grid
        behind[c] = False
        if grid and base_ok and (m_dir[c] > par[18] or sup < par[23]):
            behind[c] = _behind_line(r, u, lx, ly, pose, lines[c], cidx, deep, coff[c],
                                     coff[c + 1], min_points, gidx, glut, gpar, band)
        if behind[c]:
            sup = min(_best(sc, sbase + NSUP * 2 * c), _best(sc, sbase + NSUP * (2 * c + 1)))
        plaus[c] = base_ok and sup >= par[23]
        any_plaus = any_plaus or plaus[c]
    # the beam-by-beam verification beside the tracks and the growth runs
    okz = np.zeros(max(mz, 1), dtype=np.bool_)
    neutral = np.zeros(max(mz, 1), dtype=np.bool_)
    if mz > 0:
        base = 3 * m1
        trk = np.zeros(mz, dtype=np.int64)  # the track of each zone entry
        for qt in range(tr_segs.shape[0]):
            for a in range(zoff[qt], min(zoff[qt + 1], mz)):
                trk[a] = qt
        for q in range(nthru):
            a = zthru[q]
            zr = sc[base + q]
            zd = sc[base + nthru + q]
            if r[zk[a]] - zt[a] < min_depth:
                neutral[a] = True
            elif zr >= par[17]:
                if zd <= par[18] and zr > zd + par[19]:
                    okz[a] = True
                elif grid and zr >= zd and (zr > zd + par[19] or tr_conf[trk[a]]):
                    # beside a confirmed track, a beam through the mapped wall on its line
                    # whose reflection fits as well as the point as measured continues the
                    # mirror (an image on a mapped wall behind it fits both ways)
                    k = zk[a]
                    okz[a] = band_blocked(pose, lx, ly, u[k, 0], u[k, 1], zt[a], gpar[6],
                                          gidx, glut, gpar[:3], gpar[3], gpar[4])
        grow_runs(tr_segs, tr_conf, zoff, zk[:mz], zs[:mz], zcls[:mz], okz[:mz],
                  neutral[:mz], par[20], ipar[12], ipar[13], fold_e, ev)
    else:
        for row in range(ev.shape[0]):
            ev[row, 0] = 0
    _grow_out(r, lx, ly, pose, tr_segs, mz, zk, zs, zt, zcls, zref, fold_e, ev, grow_t,
              grow_end, grow_rows)
    if not any_plaus:
        for c in range(cnt):
            ok[c] = False
            off2[c] = 0
        off2[cnt] = 0
        return 0, 0, False
    # refine only the best plausible candidates that do not mostly repeat a better one
    sel = np.zeros(cnt, dtype=np.bool_)
    idx = np.empty(cnt, dtype=np.int64)
    key = np.empty(cnt)
    npl = 0
    for c in range(cnt):
        if plaus[c]:
            idx[npl] = c
            key[npl] = -t_ref[c]
            npl += 1
    order_pl = idx[:npl][argsort_small(key[:npl])]
    covered = np.zeros(n, dtype=np.int64)
    nsel = 0
    for q in range(npl):
        if nsel >= ipar[14]:
            break
        c = order_pl[q]
        tot = 0
        dup = 0
        for ku in range(cands[c, 0] + 1, cands[c, 1]):
            tot += 1
            if covered[ku % n] > 0:
                dup += 1
        if tot > 0 and dup > 0.5 * tot:
            continue
        sel[c] = True
        nsel += 1
        for ku in range(cands[c, 0] + 1, cands[c, 1]):
            covered[ku % n] += 1
    late = False
    for c in range(cnt):
        if sel[c] and not pre[c]:
            late = True
        if not sel[c]:  # the others keep their first line
            _unrefined(c, lines, lines2, disp, ok)
    if not late:  # pass1 refined the chosen ones
        rbase = sbase + 2 * NSUP * cnt
        na = pass3(r, u, lx, ly, pose, cov, par, ipar, sc[rbase:], cnt, cands, lines,
                   lines2, disp, ok, off2, dep2, t_ref, m_dir, plaus, behind, final_lines,
                   final_score, order, meas)
        return na, 0, False
    sx = np.empty(n)
    sy = np.empty(n)
    xyp = _scan_points(r, valid, u, lx, ly, ipar, sx, sy, normals)
    use = np.empty(n, dtype=np.bool_)
    for c in range(cnt):
        if sel[c] and not pre[c]:
            _refine(c, r, valid, u, lx, ly, par, ipar, cands, lines, coff, cref, sx, sy,
                    normals, use, xyp, lines2, disp, ok)
    m2 = _reflect_refined(r, valid, u, lx, ly, par, ipar, cands, lines2, ok, cnt, tr_segs,
                          pts2, scr_a, scr_b, idx2, dep2, off2)
    _to_map(pts2, m2, pose, pts2, 0)
    return 0, m2, True


@njit(cache=True)
def _measurement(r, u, lx, ly, pose, cov, par, i, ju, line, d, row) -> None:
    """The measurement of an accepted gap (method steps 3 and 4), into ``row``: the line in
    the map frame (alpha, rho) with the covariance J_x P J_x^T + J_M Sigma_R J_M^T, Sigma_R =
    diag(sigma_alpha^2 + dtheta^2, sigma_rho^2 + dx^2 + dy^2) from the ICP motion d (NaN:
    no_icp_factor times the sigmas); the inner ends (where the first and last beams inside the
    gap cross the line) and the outer ones (p_i, p_j), map frame; their weights. See
    :data:`MEAS` for the columns."""
    n = r.shape[0]
    j = ju % n
    pix = lx + r[i] * u[i, 0]
    piy = ly + r[i] * u[i, 1]
    pjx = lx + r[j] * u[j, 0]
    pjy = ly + r[j] * u[j, 1]
    alpha = math.atan2(line[1], line[0])
    rho = line[2]
    nx = math.cos(alpha)
    ny = math.sin(alpha)
    cl = rho - (nx * lx + ny * ly)
    qax = pix
    qay = piy
    qbx = pjx
    qby = pjy
    for e in range(2):
        k = (i + 1) % n if e == 0 else (ju - 1) % n
        den = nx * u[k, 0] + ny * u[k, 1]
        t = cl / den if abs(den) > 1e-9 else -1.0
        if t > 0.0 and math.isfinite(t):
            if e == 0:
                qax = lx + t * u[k, 0]
                qay = ly + t * u[k, 1]
            else:
                qbx = lx + t * u[k, 0]
                qby = ly + t * u[k, 1]
    sa = par[24]
    sr = par[25]
    if math.isfinite(d[0]) and math.isfinite(d[1]) and math.isfinite(d[2]):
        s11 = sa * sa + d[2] * d[2]
        s22 = sr * sr + d[0] * d[0] + d[1] * d[1]
    else:
        f = par[26]
        s11 = (f * sa) ** 2
        s22 = (f * sr) ** 2
    # geometry.to_map
    x = pose[0]
    y = pose[1]
    th = pose[2]
    ag = (alpha + th + math.pi) % (2.0 * math.pi) - math.pi
    c = math.cos(ag)
    s = math.sin(ag)
    rg = rho + x * c + y * s
    dd = -x * s + y * c
    p00 = cov[0, 0]
    p11 = cov[1, 1]
    p22 = cov[2, 2]
    p01 = 0.5 * (cov[0, 1] + cov[1, 0])
    p02 = 0.5 * (cov[0, 2] + cov[2, 0])
    p12 = 0.5 * (cov[1, 2] + cov[2, 1])
    a11 = p22
    a12 = c * p02 + s * p12 + dd * p22
    a22 = (c * c * p00 + s * s * p11 + dd * dd * p22
           + 2.0 * (c * s * p01 + c * dd * p02 + s * dd * p12))
    b12 = dd * s11
    b22 = dd * dd * s11 + s22
    row[2] = ag
    row[3] = rg
    row[4] = a11 + s11
    row[5] = a12 + b12
    row[6] = a22 + b22
    cp = math.cos(th)
    sp = math.sin(th)
    for q in range(4):
        if q == 0:
            px, py = qax, qay
        elif q == 1:
            px, py = qbx, qby
        elif q == 2:
            px, py = pix, piy
        else:
            px, py = pjx, pjy
        row[7 + 2 * q] = x + cp * px - sp * py
        row[8 + 2 * q] = y + sp * px + cp * py
    row[15] = _end_weight(math.sqrt((qax - lx) ** 2 + (qay - ly) ** 2),
                          _cos_inc(nx, ny, qax, qay, lx, ly))
    row[16] = _end_weight(math.sqrt((qbx - lx) ** 2 + (qby - ly) ** 2),
                          _cos_inc(nx, ny, qbx, qby, lx, ly))
    good = True
    for q in range(2, 15):
        if not math.isfinite(row[q]):
            good = False
    row[18] = 1.0 if good else 0.0
    # the segment of the line between the rays of beams i and j (else p_i-p_j): folding
    # with the gaps verified in this scan
    row[19] = pix
    row[20] = piy
    row[21] = pjx
    row[22] = pjy
    sg = np.empty(4)
    for e in range(2):
        k = i if e == 0 else j
        den = nx * u[k, 0] + ny * u[k, 1]
        t = cl / den if abs(den) > 1e-9 else -1.0
        if not (t > 0.0 and math.isfinite(t) and t < 1e3):
            return
        sg[2 * e] = lx + t * u[k, 0]
        sg[2 * e + 1] = ly + t * u[k, 1]
    for q in range(4):
        row[19 + q] = sg[q]


@njit(cache=True)
def pass3(r, u, lx, ly, pose, cov, par, ipar, sc2, cnt, cands, lines, lines2, disp, ok,
          off2, dep2, t_ref, m_dir, plaus, behind, final_lines, final_score, order_out,
          meas):
    """Final scores (the corrected line where it fits at least as well), verification (tau,
    direct_max unless the returns lie behind mapped structure on the line (``behind``),
    direct_margin), the choice of non-overlapping gaps, best first, and their measurements
    (:func:`_measurement`) in ``meas`` (columns :data:`MEAS`). Returns the number of
    accepted candidates, listed in order_out."""
    n = r.shape[0]
    min_depth = par[10]
    trim = par[11]
    tau = par[12]
    m2 = off2[cnt]
    deep = np.empty(max(m2, 1), dtype=np.bool_)
    for q in range(m2):
        deep[q] = dep2[q] >= min_depth
    good = np.zeros(max(cnt, 1), dtype=np.bool_)
    use_disp = np.empty(3)
    for c in range(cnt):
        final_lines[c, 0] = lines[c, 0]
        final_lines[c, 1] = lines[c, 1]
        final_lines[c, 2] = lines[c, 2]
        final_score[c] = t_ref[c]
        if not plaus[c]:
            continue
        if ok[c] and off2[c + 1] > off2[c]:
            t2, _, nd2 = _tmean_off(sc2, off2[c], off2[c + 1], deep, trim)
            if t2 >= t_ref[c] and nd2 >= ipar[7]:  # a refinement that fits worse is dropped
                final_lines[c, 0] = lines2[c, 0]
                final_lines[c, 1] = lines2[c, 1]
                final_lines[c, 2] = lines2[c, 2]
                final_score[c] = t2
        s = final_score[c]
        good[c] = (s >= tau and (m_dir[c] <= par[18] or behind[c])
                   and s > m_dir[c] + par[19])
    idx = np.empty(max(cnt, 1), dtype=np.int64)
    key = np.empty(max(cnt, 1))
    ng = 0
    for c in range(cnt):
        if good[c]:
            idx[ng] = c
            key[ng] = -final_score[c]
            ng += 1
    order = idx[:ng][argsort_small(key[:ng])]
    taken = np.zeros(n, dtype=np.bool_)
    na = 0
    for q in range(ng):
        c = order[q]
        clash = False
        for ku in range(cands[c, 0] + 1, cands[c, 1]):
            if taken[ku % n]:
                clash = True
                break
        if clash:
            continue
        for ku in range(cands[c, 0] + 1, cands[c, 1]):
            taken[ku % n] = True
        order_out[na] = c
        row = meas[na]
        row[0] = cands[c, 0]
        row[1] = cands[c, 1] % n
        row[17] = final_score[c]
        row[23] = c
        for e in range(3):
            use_disp[e] = disp[c, e]
        _measurement(r, u, lx, ly, pose, cov, par, cands[c, 0], cands[c, 1],
                     final_lines[c], use_disp, row)
        na += 1
    return na
