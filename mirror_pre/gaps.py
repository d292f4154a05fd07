"""Step 1 of the method, prediction: the gaps of a scan and the candidates' initial lines.

* :func:`find_gaps` / :func:`find_gaps_filtered`: the gap search (z_{i+1} - z_i > d, z_{j-1} - z_j >
  d, every beam between behind the segment p_i-p_j);
* :func:`fit_gap_line` / :func:`fit_lines`: the mirror line of a gap from the wall or frame
  beside it (else the line through p_i and p_j);
* :func:`find_candidates`: a scan's candidates with confirmed tracks in view
  (:func:`propose_gaps`: their sightings and the depth edges they do not explain) and their
  initial lines (:func:`initial_lines`).

Conventions (all kernels of the stage): robot (base) frame, metres; beams start at the laser
(lx, ly) along the unit directions ``u`` (n, 2) of their bearings; ``valid[k]``: beam k
returned (a no-return beam counts as infinitely far); segments are (m, 4) x1, y1, x2, y2.
Nothing here returns NaN for degenerate input (degenerate candidates are skipped).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .bundles import scan_with_ranges
from .common import EPS, line_through, on_track_line
from .crossings import Beams, explain_beams


@njit(cache=True)
def find_gaps(scan, opt, out: np.ndarray) -> int:
    """Gap search (method step 1) of ``scan`` (bundles.Scan: ranges, valid, u, laser,
    max_span, circular) with the options ``opt`` (bundles.GapOptions: distance d,
    segment_tol, min_length, cos_max_incidence, max_checks). Writes candidate pairs (i, j)
    into ``out`` (K, 2) int64 and returns how many: beam i returned, the next beam that
    returned is more than d farther, beam j returned, the last beam before it that returned
    (inside the gap) is more than d farther than j, and every beam between lies behind the
    segment p_i-p_j (at most segment_tol in front of it). No-return beams are skipped by the
    jump tests and lie behind any segment, so they never break a gap (nor make one: a gap
    needs returns). j is unwrapped (i < j < i + n) when scan.circular (a full-turn scan),
    else j < n. Per i, candidates are listed in order of j, at most max_checks jump-backs
    examined; gaps span at most scan.max_span beams. Segments shorter than min_length, seen
    with incidence beyond acos(cos_max_incidence) at both ends, or spanning an angle >= 170
    deg are skipped.
    """
    return find_gaps_filtered(scan, opt, out, np.empty(0, dtype=np.int64),
                              np.empty((0, 1), np.int64))


@njit(cache=True)
def find_gaps_filtered(scan, opt, out, xq, pref) -> int:
    """find_gaps; with ``xq`` (n,) given (the track whose mirror each beam crosses, -1 none,
    propose_gaps) only the sightings: gaps with an end beam no track explains and
    at least 60 % of their returns explained by one track (``pref`` (tracks + 1, 2 n + 1):
    row q < tracks counts the returns track q explains before each unwrapped beam, the last
    row all returns), the others are not tested further."""
    r = scan.ranges
    valid = scan.valid
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    circular = scan.circular
    d = opt.distance
    tol = opt.segment_tol
    min_len = opt.min_length
    cos_max_inc = opt.cos_max_incidence
    max_checks = opt.max_checks
    n = r.shape[0]
    sight = xq.shape[0] == n
    nt = pref.shape[0] - 1
    kmax = out.shape[0]
    cnt = 0
    last = n if circular else n - 1
    max_span = min(scan.max_span, n)  # a full turn at most (indices below stay under 2 n)
    jb = _jump_backs(r, valid, d, circular)
    for i in range(last):
        if cnt >= kmax:
            break
        if not valid[i]:
            continue
        # the jump away: to the first beam after i that returned (no-return beams in
        # between are skipped; a gap without any return inside is no candidate)
        k1 = -1
        k1u = -1
        for ku in range(i + 1, i + max_span):
            if not circular and ku >= n:
                break
            k = ku - n if ku >= n else ku
            if valid[k]:
                k1 = k
                k1u = ku
                break
        if k1 < 0 or not (r[k1] - r[i] > d):
            continue
        pix = lx + r[i] * u[i, 0]
        piy = ly + r[i] * u[i, 1]
        a1 = 0.0  # the bearing of p_i, once needed
        have_a1 = False
        checks = 0
        jmax = i + max_span
        if not circular and jmax > n - 1:
            jmax = n - 1
        jmax = min(jmax, i + n - 1)  # back at i: a full turn
        # the jump backs j after k1 (the last return before j, inside the gap, is more than
        # d farther than j), in order (_jump_backs: the next one from each beam on)
        next_ju = jb[k1u + 1]
        while next_ju <= jmax:
            ju = next_ju
            next_ju = jb[ju + 1]
            j = ju - n if ju >= n else ju
            checks += 1
            if checks > max_checks:
                break
            # (the tests below only select: the cheap ones first)
            if sight:
                if xq[i] >= 0 and xq[j] >= 0:
                    continue
                m_all = pref[nt, ju] - pref[nt, i + 1]
                best = 0
                for q in range(nt):
                    best = max(best, pref[q, ju] - pref[q, i + 1])
                if not (m_all > 0 and best >= 0.6 * m_all):
                    continue
            pjx = lx + r[j] * u[j, 0]
            pjy = ly + r[j] * u[j, 1]
            nx, ny, c, ln = line_through(pix, piy, pjx, pjy)
            if ln < min_len:
                continue
            ci = abs(nx * u[i, 0] + ny * u[i, 1])
            cj = abs(nx * u[j, 0] + ny * u[j, 1])
            if ci < cos_max_inc and cj < cos_max_inc:
                continue
            # angular span of the gap as seen from the laser
            if not have_a1:
                a1 = math.atan2(piy - ly, pix - lx)
                have_a1 = True
            a2 = math.atan2(pjy - ly, pjx - lx)
            span = abs((a2 - a1 + math.pi) % (2.0 * math.pi) - math.pi)
            if span >= 170.0 * math.pi / 180.0:
                continue
            cl = c - (nx * lx + ny * ly)
            ok = True
            for ku in range(i + 1, ju):
                k = ku - n if ku >= n else ku
                if not valid[k]:
                    continue
                den = nx * u[k, 0] + ny * u[k, 1]
                if abs(den) < EPS:
                    continue
                t = cl / den
                if t <= 0.0:
                    continue
                if r[k] < t - tol:
                    ok = False
                    break
            if ok:
                out[cnt, 0] = i
                out[cnt, 1] = ju
                cnt += 1
                if cnt >= kmax:
                    break
    return cnt


@njit(cache=True)
def _jump_backs(r, valid, d, circular) -> np.ndarray:
    """The jump backs of a scan as find_gaps_filtered walks them: ``out[ku]`` (ku in 0..2 n)
    is the first unwrapped beam ju >= ku (ju < 2 n when ``circular``, else < n) that
    returned and whose previous return (cyclically when circular) is more than ``d``
    farther; 2 n when there is none."""
    n = r.shape[0]
    isjb = np.zeros(n, dtype=np.bool_)
    pv = -1
    if circular:
        for k in range(n - 1, -1, -1):
            if valid[k]:
                pv = k
                break
    for k in range(n):
        if not valid[k]:
            continue
        if pv >= 0 and r[pv] - r[k] > d:
            isjb[k] = True
        pv = k
    out = np.empty(2 * n + 1, dtype=np.int64)
    out[2 * n] = 2 * n
    for ku in range(2 * n - 1, -1, -1):
        if ku >= n and not circular:
            out[ku] = 2 * n
        elif isjb[ku - n if ku >= n else ku]:
            out[ku] = ku
        else:
            out[ku] = out[ku + 1]
    return out


@njit(cache=True)
def line_fit_scratch(w: int):
    """The scratch of fit_gap_line for w = fit_beams: (side (m,) int64, px (m,), py (m,),
    pairs (m^2, 4)) with m = 2 (w + 1)."""
    m = 2 * (w + 1)
    return (np.empty(m, dtype=np.int64), np.empty(m), np.empty(m), np.empty((m * m, 4)))


@njit(cache=True)
def fit_gap_line(scan, i, ju, opt, scratch):
    """The mirror line of gap (i, ju) from the returns beside it: among the lines through one
    return of beams i-w..i and one of j..j+w, the one with the most returns of both sides
    within ``tol`` (ties: the smaller squared residual), which keeps every return inside the
    gap behind it (at most seg_tol in front), refined by a least-squares fit of its inliers.
    Mirrors hang flush in walls or frames, so the wall either side is usually on the line
    even when the gap's own end beams are not (mirror images of a nearby corner, a frame
    edge). ``scan``: bundles.Scan; ``opt``: bundles.GapOptions (w = fit_beams, tol =
    fit_tol, seg_tol = segment_tol); ``scratch``: :func:`line_fit_scratch` (w). Returns (nx,
    ny, c, inliers) of n . x = c; inliers 0 when nothing fits."""
    r = scan.ranges
    valid = scan.valid
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    circular = scan.circular
    w = opt.fit_beams
    tol = opt.fit_tol
    seg_tol = opt.segment_tol
    side, px, py, pairs = scratch
    n = r.shape[0]
    # candidate points (beam index unwrapped)
    m = 0
    for dk in range(w + 1):
        ku = i - dk
        if ku < 0:
            if not circular:
                break
            ku += n
        k = ku % n
        if valid[k]:
            px[m] = lx + r[k] * u[k, 0]
            py[m] = ly + r[k] * u[k, 1]
            side[m] = 0
            m += 1
    for dk in range(w + 1):
        ku = ju + dk
        if not circular and ku >= n:
            break
        k = ku % n
        if valid[k]:
            px[m] = lx + r[k] * u[k, 0]
            py[m] = ly + r[k] * u[k, 1]
            side[m] = 1
            m += 1
    # every pair's line and inlier count first (branch-free: the inlier test is
    # unpredictable); then the pairs in order of the key -count + min(sse / (tol^2 (m + 1)),
    # 0.999) (sse: the inliers' squared residuals; the first of equal keys), the costly check
    # that the gap's returns lie behind the line for each in turn until one passes. The key's
    # fraction is below 1, so that order is by count first: the keys (their sse) are computed
    # per count, the highest first, for the pairs of that count only (rows npair.. of
    # ``pairs`` hold them: at most (w + 1)^2 of its (2 (w + 1))^2 rows are pairs)
    npair = 0
    for a in range(m):
        if side[a] != 0:
            continue
        for b in range(m):
            if side[b] != 1:
                continue
            nx, ny, c, ln = line_through(px[a], py[a], px[b], py[b])
            if ln < 0.1:
                continue
            cnt = 0
            for q in range(m):
                cnt += 1 if abs(nx * px[q] + ny * py[q] - c) <= tol else 0
            pairs[npair, 0] = nx
            pairs[npair, 1] = ny
            pairs[npair, 2] = c
            pairs[npair, 3] = cnt
            npair += 1
    best_in = 0
    bnx = 0.0
    bny = 0.0
    bc = 0.0
    above = np.inf  # the counts >= this are done
    found = False
    while not found:
        top = -1.0
        for q in range(npair):
            v = pairs[q, 3]
            if v < above and v > top:
                top = v
        if top < 0.0:
            break
        above = top
        ng = 0
        for q in range(npair):
            key = np.inf
            if pairs[q, 3] == top:
                nx = pairs[q, 0]
                ny = pairs[q, 1]
                c = pairs[q, 2]
                sse = 0.0
                for e in range(m):
                    dd = abs(nx * px[e] + ny * py[e] - c)
                    sse += dd * dd if dd <= tol else 0.0
                key = -top + min(sse / (tol * tol * (m + 1)), 0.999)
                ng += 1
            pairs[npair + q, 0] = key
        for _ in range(ng):  # best first (selection: the first one usually passes)
            q0 = -1
            kmin = np.inf
            for q in range(npair):
                if pairs[npair + q, 0] < kmin:
                    kmin = pairs[npair + q, 0]
                    q0 = q
            if q0 < 0:
                break
            nx = pairs[q0, 0]
            ny = pairs[q0, 1]
            c = pairs[q0, 2]
            pairs[npair + q0, 0] = np.inf
            cl = c - (nx * lx + ny * ly)
            ok = True
            for ku in range(i + 1, ju):
                k = ku - n if ku >= n else ku
                if not valid[k]:
                    continue
                den = nx * u[k, 0] + ny * u[k, 1]
                if abs(den) < EPS:
                    continue
                t = cl / den
                if t > 0.0 and r[k] < t - seg_tol:
                    ok = False
                    break
            if ok:
                best_in = int(-math.floor(kmin))
                bnx = nx
                bny = ny
                bc = c
                found = True
                break
    # total least squares over the inliers
    sx = 0.0
    sy = 0.0
    cnt = 0
    for q in range(m):
        if abs(bnx * px[q] + bny * py[q] - bc) <= tol:
            sx += px[q]
            sy += py[q]
            cnt += 1
    mx = sx / cnt
    my = sy / cnt
    sxx = 0.0
    sxy = 0.0
    syy = 0.0
    for q in range(m):
        if abs(bnx * px[q] + bny * py[q] - bc) <= tol:
            dx = px[q] - mx
            dy = py[q] - my
            sxx += dx * dx
            sxy += dx * dy
            syy += dy * dy
    # direction of the largest spread
    th = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    nx = -math.sin(th)
    ny = math.cos(th)
    if nx * bnx + ny * bny < 0.0:
        nx = -nx
        ny = -ny
    return nx, ny, nx * mx + ny * my, best_in


@njit(cache=True)
def fit_lines(scan, cands, opt, out, fitted, scratch) -> None:
    """Initial line (nx, ny, c) with c >= 0 of every candidate (cands (K, 2) of ``scan``)
    into ``out`` (K, 3): fit_gap_line when at least 3 returns fit (``fitted``), else the line
    through p_i and p_j; (0, 0, 0) when degenerate. opt and scratch as fit_gap_line's."""
    r = scan.ranges
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    n = r.shape[0]
    for c in range(cands.shape[0]):
        i = cands[c, 0]
        ju = cands[c, 1]
        nx, ny, cc, k = fit_gap_line(scan, i, ju, opt, scratch)
        fitted[c] = k >= 3
        if k < 3:
            j = ju % n
            pix = lx + r[i] * u[i, 0]
            piy = ly + r[i] * u[i, 1]
            pjx = lx + r[j] * u[j, 0]
            pjy = ly + r[j] * u[j, 1]
            nx, ny, cc, ln = line_through(pix, piy, pjx, pjy)
            if ln < EPS:
                nx = 0.0
                ny = 0.0
                cc = 0.0
        if cc < 0.0:
            nx = -nx
            ny = -ny
            cc = -cc
        out[c, 0] = nx
        out[c, 1] = ny
        out[c, 2] = cc


# -- the candidates of a scan (the stage's step 1) -------------------------------------------
@njit(cache=True)
def find_candidates(scan, tracks, opt, cand) -> int:
    """Step 1 for one scan (bundles.Scan, TrackLines, GapOptions, Candidates): the candidate
    gaps (:func:`propose_gaps`) and their initial lines (:func:`initial_lines`) into
    ``cand``; returns (and sets cand.count to) how many."""
    nt = tracks.count[0]
    dom = np.empty(cand.gaps.shape[0], dtype=np.int64)
    dcnt = np.empty(cand.gaps.shape[0], dtype=np.int64)
    cnt = propose_gaps(scan, (tracks.segs[:nt], tracks.confirmed[:nt]), opt, cand.gaps,
                       cand.kind, (dom, dcnt))
    if cnt:
        initial_lines(scan, cand, cnt, dom, (tracks.segs[:nt], tracks.skip[:nt]), opt)
    cand.count[0] = cnt
    return cnt


@njit(cache=True)
def propose_gaps(scan, tracks, opt, out, kind, dominant) -> int:
    """The candidate gaps (i, ju) of a scan, in order of (i, ju), into ``out`` (K, 2); returns
    how many; tracks = (segments (nt, 4), confirmed (nt,)) in the robot frame. Without confirmed
    tracks: :func:`find_gaps` of the scan. With them, the beams a confirmed mirror explains (its
    ray crosses it before the return) are taken as what the tracking says they are, and only
    what is not explained goes the full detection path (the paper's tracking: a beam crossing a
    confirmed mirror is folded):

    * sightings: gaps of the scan whose returns cross one confirmed mirror for at least 60 %
      (:func:`initial_lines` keeps those on that mirror's line: the measurements of the
      track);
    * detection: gaps of the scan with the explained beams folded onto their mirror (the
      mirror images of tracked mirrors, and the chords across several of them, vanish; what
      is left are the depth edges nothing explains), with both end beams unexplained.

    A gap of the scan that is neither (mostly explained, but by several mirrors or partly)
    is left out: its returns are, for the most part, mirror images of tracked mirrors.
    ``kind[c]``: 1 for a sighting, 0 for detection; dominant = (dom, dcnt): ``dom[c]`` the
    confirmed track (index into the tracks) whose crossings make at least 60 % of the gap's
    returns (-1 none), with ``dcnt[c]`` of them."""
    tr_segs, tr_conf = tracks
    dom, dcnt = dominant
    r = scan.ranges
    valid = scan.valid
    n = r.shape[0]
    nt = tr_segs.shape[0]
    nconf = 0
    for q in range(nt):
        if tr_conf[q]:
            nconf += 1
    for c in range(out.shape[0]):
        kind[c] = 0
        dom[c] = -1
        dcnt[c] = 0
    no_xq = np.empty(0, dtype=np.int64)
    no_pref = np.empty((0, 1), np.int64)
    if nconf == 0:
        return find_gaps_filtered(scan, opt, out, no_xq, no_pref)
    xq = np.empty(n, dtype=np.int64)
    xt = np.empty(n)
    nx_ = explain_beams(Beams(r, valid, scan.u, scan.laser[0], scan.laser[1]), tr_segs,
                        tr_conf, opt.explain_tol, scan.beam_geometry, xq, xt)
    kmax = out.shape[0]
    raw = np.empty((kmax, 2), dtype=np.int64)
    if nx_ == 0:
        return find_gaps_filtered(scan, opt, out, no_xq, no_pref)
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
    cr = find_gaps_filtered(scan, opt, raw, xq, pref)
    # detection: the gaps of the scan with the explained beams folded onto their mirror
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
    cf = find_gaps_filtered(scan_with_ranges(scan, rf, vf), opt, fol, no_xq, no_pref)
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
def initial_lines(scan, cand, cnt, dom, tracks, opt) -> None:
    """The initial line (cand.lines, cand.fitted) of each of the first cnt candidates
    (cand.gaps; :func:`fit_lines`: the wall beside the gap, else p_i-p_j; (0, 0, 0) when
    degenerate or dropped); tracks = (segments (nt, 4), skip (nt,)). A candidate whose returns
    are mostly a confirmed track's mirror image (dom) is that mirror's image (a second bounce,
    say) unless it lies on that mirror's line; on the line it is a new sighting of the mirror,
    kept unless tr_skip says that track needs no measurement this scan (then it is not fitted at
    all). A candidate with returns from fewer than opt.min_return_share of its beams gets no
    line either (the verification rejects it whatever its line: reflection gives it no
    points)."""
    cands = cand.gaps
    lines = cand.lines
    fitted = cand.fitted
    tr_segs, tr_skip = tracks
    scratch = line_fit_scratch(opt.fit_beams)
    one = np.empty((1, 2), dtype=np.int64)
    ln1 = np.empty((1, 3))
    ft1 = np.empty(1, dtype=np.bool_)
    r = scan.ranges
    valid = scan.valid
    n = r.shape[0]
    short = np.zeros(max(cnt, 1), dtype=np.bool_)
    for c in range(cnt):
        lines[c, 0] = 0.0
        lines[c, 1] = 0.0
        lines[c, 2] = 0.0
        fitted[c] = False
        # returns from too few of its beams (opt.min_return_share, the verification's
        # rule): it cannot be verified, nor measured; no line
        nret = 0
        for ku in range(cands[c, 0] + 1, cands[c, 1]):
            if valid[ku % n]:
                nret += 1
        short[c] = nret < opt.min_return_share * (cands[c, 1] - cands[c, 0] - 1)
        if short[c]:
            continue
        if dom[c] < 0:
            one[0, 0] = cands[c, 0]
            one[0, 1] = cands[c, 1]
            fit_lines(scan, one, opt, ln1, ft1, scratch)
            lines[c, 0] = ln1[0, 0]
            lines[c, 1] = ln1[0, 1]
            lines[c, 2] = ln1[0, 2]
            fitted[c] = ft1[0]
    for c in range(cnt):
        q = dom[c]
        if q < 0 or tr_skip[q] or short[c]:
            continue
        one[0, 0] = cands[c, 0]
        one[0, 1] = cands[c, 1]
        fit_lines(scan, one, opt, ln1, ft1, scratch)
        if on_track_line(ln1[0, 0], ln1[0, 1], ln1[0, 2], tr_segs[q], opt.cos_gate,
                          opt.gate_distance):
            lines[c, 0] = ln1[0, 0]
            lines[c, 1] = ln1[0, 1]
            lines[c, 2] = ln1[0, 2]
            fitted[c] = ft1[0]
