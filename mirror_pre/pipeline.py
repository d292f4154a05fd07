"""The per-scan detection pipeline fused into three numba passes around the two calls of the
(Python) scoring function, so that a scan costs a handful of calls instead of a few per
candidate (see mirror_pre.stage for what each step means):

* :func:`pass1`: gaps, initial lines, reflection of every candidate's returns (also as
  measured, with and without unfolding through the tracks), the beams beside the tracks for
  the beam-by-beam verification, surface evidence against the tracks; all points to score in
  one map-frame array;
* :func:`pass2`: per-candidate statistics from the scores, plausibility, ICP and line
  refinement of the plausible ones and their reflection across the refined line (the second
  array to score); the beam-by-beam verification and the growth runs beside the tracks;
* :func:`pass3`: final scores, verification, and the choice of non-overlapping gaps, best
  first.

Scalars travel in small parameter arrays (``P1``/``I1`` ... below name their slots) to keep
the argument lists short: numba's dispatch cost grows with the number of arguments.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .kernels import (
    batch_lines,
    batch_reflect,
    batch_zones,
    find_gaps,
    grow_runs,
    icp_2d,
    scan_normals,
    surface_hits,
)

# float parameters of pass1
P1 = ("gap_d", "seg_tol", "min_len", "cos_max_inc", "fit_tol", "cos_gate", "gate_dist",
      "grow_m", "fold_tol", "cos_normal")
# int parameters of pass1
I1 = ("max_span", "circular", "max_checks", "fit_w", "max_bounces", "zones", "max_pts")
P2 = ("min_depth", "trim", "tau", "share", "icp_max_dist", "max_dalpha", "max_drho",
      "grow_tau", "direct_max", "direct_margin", "grow_step", "b0", "inc", "cos_gate",
      "gate_dist", "end_support")
I2 = ("min_points", "uniform", "circular", "icp_window", "icp_iters", "refine", "max_bounces",
      "grow_min", "grow_max_fail", "max_pts", "max_refine")
P3 = ("min_depth", "trim", "tau", "direct_max", "direct_margin")
I3 = ("min_points",)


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
def _screen(r, valid, u, lx, ly, cands, lines, tr_segs, tr_conf, tr_skip, tol, cos_gate,
            dist_gate) -> None:
    """Drop (zero the line of) candidates whose returns are mostly explained by confirmed
    tracks: when at least 60 % of the gap's returns cross a confirmed mirror before them,
    the gap is that mirror's image (a second bounce, say) unless it lies on that mirror's
    line; on the line it is a new sighting of the mirror, kept unless tr_skip says that
    track needs no measurement this scan."""
    n = r.shape[0]
    nt = tr_segs.shape[0]
    cnt_t = np.zeros(nt, dtype=np.int64)
    for c in range(cands.shape[0]):
        if lines[c, 0] == 0.0 and lines[c, 1] == 0.0:
            continue
        for q in range(nt):
            cnt_t[q] = 0
        m = 0
        for ku in range(cands[c, 0] + 1, cands[c, 1]):
            k = ku % n
            if not valid[k]:
                continue
            m += 1
            ux = u[k, 0]
            uy = u[k, 1]
            tbest = r[k] - tol
            best = -1
            for q in range(nt):
                if not tr_conf[q]:
                    continue
                ax = tr_segs[q, 0]
                ay = tr_segs[q, 1]
                ex = tr_segs[q, 2] - ax
                ey = tr_segs[q, 3] - ay
                den = ux * ey - uy * ex
                if abs(den) < 1e-12:
                    continue
                wx = ax - lx
                wy = ay - ly
                t = (wx * ey - wy * ex) / den
                if t <= 0.0 or t >= tbest:
                    continue
                v = (wx * uy - wy * ux) / den
                if v < 0.0 or v > 1.0:
                    continue
                tbest = t
                best = q
            if best >= 0:
                cnt_t[best] += 1
        if m == 0:
            continue
        qb = 0
        for q in range(nt):
            if cnt_t[q] > cnt_t[qb]:
                qb = q
        if cnt_t[qb] < 0.6 * m:
            continue
        on_line = _similar_line(lines[c, 0], lines[c, 1], lines[c, 2], tr_segs[qb], cos_gate,
                                dist_gate)
        if not on_line or tr_skip[qb]:
            lines[c, 0] = 0.0
            lines[c, 1] = 0.0
            lines[c, 2] = 0.0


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


@njit(cache=True)
def pass1(r, valid, u, lx, ly, pose, tr_segs, tr_conf, tr_skip, par, ipar, cands, lines,
          fitted, coff, cref, cdir, craw, cidx, cdep, pts, zk, zs, zt, zcls, zref, zdir, zoff,
          zthru, surf, thru):
    """Returns (candidates, candidate points m1, zone entries mz, passing zone beams)."""
    nt = tr_segs.shape[0]
    circular = ipar[1] != 0
    cnt = find_gaps(r, valid, u, lx, ly, par[0], par[1], par[2], par[3], ipar[0], circular,
                    ipar[2], cands)
    m1 = 0
    if cnt:
        cv = cands[:cnt]
        batch_lines(r, valid, u, lx, ly, cv, ipar[3], par[4], par[1], circular,
                    lines[:cnt], fitted[:cnt])
        if nt:
            _screen(r, valid, u, lx, ly, cv, lines[:cnt], tr_segs, tr_conf, tr_skip, par[8],
                    par[5], par[6])
        which = np.arange(cnt)
        m1 = batch_reflect(r, valid, u, lx, ly, cv, lines[:cnt], which, tr_segs, ipar[4],
                           par[5], par[6], cref, cdir, craw, cidx, cdep, coff, ipar[6])
    mz = 0
    nthru = 0
    if nt and ipar[5] != 0:
        mz = batch_zones(r, valid, u, lx, ly, tr_segs, tr_conf, par[7], par[8], par[3],
                         par[9], ipar[4], zk, zs, zt, zcls, zref, zdir, zoff)
        for a in range(mz):
            if zcls[a] == 1:
                zthru[nthru] = a
                nthru += 1
    if nt:
        surface_hits(r, valid, u, lx, ly, tr_segs, par[8], par[3], par[9], 0.1, surf, thru)
    # everything to score, in the map frame
    _to_map(cref, m1, pose, pts, 0)
    _to_map(cdir, m1, pose, pts, m1)
    _to_map(craw, m1, pose, pts, 2 * m1)
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    # support: where the line meets the rays of the gap's end beams; a mirror hangs in a wall
    # or frame, so both points lie on mapped structure (a line through open space does not)
    sbase = 3 * m1 + 2 * nthru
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
            pts[sbase + 2 * q + e, 0] = pose[0] + c * x - s * y
            pts[sbase + 2 * q + e, 1] = pose[1] + s * x + c * y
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
    return cnt, m1, mz, nthru


@njit(cache=True)
def _tmean_off(scores, a, b, use, trim):
    """_tmean with the mask indexed like the scores."""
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
    srt = np.sort(sel)
    tt = 0.0
    for q in range(m - k, m):
        tt += srt[q]
    return tt / k, mean, m


@njit(cache=True)
def pass2(r, valid, u, lx, ly, pose, tr_segs, tr_conf, par, ipar, sc, cnt, m1, cands, lines,
          coff, cref, cdep, mz, nthru, zk, zs, zt, zcls, zoff, zthru, t_ref, m_dir, plaus,
          lines2, disp, ok, off2, ref2, dir2, raw2, idx2, dep2, pts2, normals, fold_e, ev):
    """Returns the number of points to score in pts2."""
    n = r.shape[0]
    min_depth = par[0]
    trim = par[1]
    tau = par[2]
    min_points = ipar[0]
    sbase = 3 * m1 + 2 * nthru
    deep = np.empty(max(m1, 1), dtype=np.bool_)
    for q in range(m1):
        deep[q] = cdep[q] >= min_depth
    any_plaus = False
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
        sup = min(sc[sbase + 2 * c], sc[sbase + 2 * c + 1])
        plaus[c] = (nd >= min_points and nret >= par[3] * span
                    and (tr >= tau or tr > m_dir[c]) and sup >= par[15])
        any_plaus = any_plaus or plaus[c]
    # the beam-by-beam verification beside the tracks and the growth runs
    if mz > 0:
        okz = np.zeros(mz, dtype=np.bool_)
        neutral = np.zeros(mz, dtype=np.bool_)
        base = 3 * m1
        for q in range(nthru):
            a = zthru[q]
            zr = sc[base + q]
            zd = sc[base + nthru + q]
            if r[zk[a]] - zt[a] < min_depth:
                neutral[a] = True
            elif zr >= par[7] and zd <= par[8] and zr > zd + par[9]:
                okz[a] = True
        grow_runs(tr_segs, tr_conf, zoff, zk[:mz], zs[:mz], zcls[:mz], okz, neutral, par[10],
                  ipar[7], ipar[8], fold_e, ev)
    for c in range(cnt):
        ok[c] = False
        off2[c] = 0
    off2[cnt] = 0
    if not any_plaus:
        return 0
    # ICP against the rest of the scan, the refined line, its reflection
    circular = ipar[2] != 0
    sx = np.empty(n)
    sy = np.empty(n)
    for k in range(n):
        if valid[k]:
            sx[k] = lx + r[k] * u[k, 0]
            sy[k] = ly + r[k] * u[k, 1]
        else:
            sx[k] = 0.0
            sy[k] = 0.0
    scan_normals(sx, sy, valid, circular, 0.3, normals)
    use = np.empty(n, dtype=np.bool_)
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
    order = idx[:npl][np.argsort(key[:npl], kind="mergesort")]
    covered = np.zeros(n, dtype=np.int64)
    nsel = 0
    for q in range(npl):
        if nsel >= ipar[10]:
            break
        c = order[q]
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
    nplaus = 0
    for c in range(cnt):
        lines2[c, 0] = lines[c, 0]
        lines2[c, 1] = lines[c, 1]
        lines2[c, 2] = lines[c, 2]
        disp[c, 0] = np.nan
        disp[c, 1] = np.nan
        disp[c, 2] = np.nan
        if not sel[c]:
            continue
        nplaus += 1
        a0 = coff[c]
        a1 = coff[c + 1]
        for k in range(n):
            use[k] = valid[k]
        for ku in range(cands[c, 0] + 1, cands[c, 1]):
            use[ku % n] = False
        if ipar[1] != 0:
            dx, dy, dth, nc, _ = icp_2d(cref[a0:a1], sx, sy, normals, use, lx, ly, par[11],
                                        par[12], circular, ipar[3], par[4], ipar[4])
        else:
            dx, dy, dth, nc, _ = icp_2d(cref[a0:a1], sx, sy, normals, use, lx, ly, 0.0, 1.0,
                                        False, -1, par[4], ipar[4])
        if nc < 3 or not (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dth)):
            continue
        disp[c, 0] = dx
        disp[c, 1] = dy
        disp[c, 2] = dth
        if ipar[5] == 0:
            continue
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
        if abs(0.5 * dth) > par[5] or abs(r1 - r0) > par[6] or not math.isfinite(r1):
            continue
        if r1 < 0.0:
            n1x = -n1x
            n1y = -n1y
            r1 = -r1
        lines2[c, 0] = n1x
        lines2[c, 1] = n1y
        lines2[c, 2] = r1
        ok[c] = True
    # reflect the refined ones: points of candidate c in [off2[c], off2[c + 1])
    which = np.empty(cnt, dtype=np.int64)
    nw = 0
    for c in range(cnt):
        if ok[c]:
            which[nw] = c
            nw += 1
    woff = np.empty(nw + 1, dtype=np.int64)
    m2 = 0
    if nw:
        m2 = batch_reflect(r, valid, u, lx, ly, cands, lines2, which[:nw], tr_segs, ipar[6],
                           par[13], par[14], ref2, dir2, raw2, idx2, dep2, woff, ipar[9])
    # offsets per candidate, empty groups at the running end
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
    _to_map(ref2, m2, pose, pts2, 0)
    return m2


@njit(cache=True)
def pass3(n, sc2, cnt, cands, lines, lines2, ok, off2, dep2, t_ref, m_dir, plaus, par, ipar,
          final_lines, final_score, use_refined, order_out):
    """Returns the number of accepted candidates, listed in order_out (best first)."""
    min_depth = par[0]
    trim = par[1]
    tau = par[2]
    m2 = off2[cnt]
    deep = np.empty(max(m2, 1), dtype=np.bool_)
    for q in range(m2):
        deep[q] = dep2[q] >= min_depth
    good = np.zeros(cnt, dtype=np.bool_)
    for c in range(cnt):
        final_lines[c, 0] = lines[c, 0]
        final_lines[c, 1] = lines[c, 1]
        final_lines[c, 2] = lines[c, 2]
        final_score[c] = t_ref[c]
        use_refined[c] = False
        if not plaus[c]:
            continue
        if ok[c] and off2[c + 1] > off2[c]:
            t2, _, nd2 = _tmean_off(sc2, off2[c], off2[c + 1], deep, trim)
            if t2 >= t_ref[c] and nd2 >= ipar[0]:  # a refinement that fits worse is dropped
                final_lines[c, 0] = lines2[c, 0]
                final_lines[c, 1] = lines2[c, 1]
                final_lines[c, 2] = lines2[c, 2]
                final_score[c] = t2
                use_refined[c] = True
        s = final_score[c]
        good[c] = s >= tau and m_dir[c] <= par[3] and s > m_dir[c] + par[4]
    idx = np.empty(cnt, dtype=np.int64)
    key = np.empty(cnt)
    ng = 0
    for c in range(cnt):
        if good[c]:
            idx[ng] = c
            key[ng] = -final_score[c]
            ng += 1
    order = idx[:ng][np.argsort(key[:ng], kind="mergesort")]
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
        na += 1
    return na
