"""Step 2 of the method, verification by mirror symmetry: a gap is a mirror when its returns,
reflected across its line, fit the map (the likelihood field's scores of the points of
:mod:`mirror_pre.reflection`) and the points as measured do not.

* :func:`support_points`: the end support, where the line meets the rays of the gap's end
  beams (a mirror hangs in a wall or frame: both lie on mapped structure);
* :func:`judge_candidates`: per candidate the trimmed mean score of the reflected returns
  well behind the line and of the returns as measured, and whether the candidate is
  plausible (enough such returns, the reflection fits at least tau or better than as
  measured, end support; returns behind mapped structure on the line, :func:`behind_line`,
  waive direct_max);
* :func:`choose_for_refinement`: the best plausible candidates that do not mostly repeat a
  better one (their line is corrected by the ICP, :mod:`mirror_pre.measurement`);
* :func:`verify_and_measure`: the verification (tau, direct_max, direct_margin on the final
  line: the corrected one where it fits at least as well), the choice of non-overlapping
  gaps, best first, and their measurements (measurement.measure_gap).

Conventions in :mod:`mirror_pre.gaps`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .common import NSUP, NSUP_STEPS, argsort_small, section_starts, sort_small
from .measurement import measure_gap, unrefined
from .raycast import band_blocked, grid_cells
from .stage_inputs import grid_frame, grid_score, grid_scores

# the relative and absolute margin of judge_candidates' bounds on the trimmed means (far
# above the rounding of a sum of at most a few thousand scores in [0, 1])
BOUND_TOL = 1e-9


@njit(cache=True)
def score_range(xy, a, b, grid, out) -> None:
    """The scores of the map-frame points xy[a:b] from the map grid (bundles.MapGrid with
    lookup; stage_inputs.grid_scores: the scoring object's numbers) into out[a:b]."""
    if b > a:
        grid_scores(xy[a:b], grid.index, grid.lut, grid.origin, grid.resolution, out[a:b])


@njit(cache=True)
def trimmed_mean(scores, a, b, use, trim):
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
    tt = 0.0
    for q in range(m - k, m):
        tt += sel[q]
    return tt / k, mean, m


@njit(cache=True)
def support_points(scan, cand, refl, zones, points) -> None:
    """Where the line meets the rays of the gap's end beams (map frame): a mirror hangs in a
    wall or frame, so both points lie on mapped structure (a line through open space does
    not). Per end NSUP points: the point and the point moved by up to +-shift[0] along the
    map's x and +-shift[1] along its y in NSUP_STEPS steps (shift = scan.support_shift, the
    pose's uncertainty: where the pose is uncertain the structure may lie that much off;
    judge_candidates keeps the best), candidate q's end e at the support section's
    [NSUP * (2 q + e):][:NSUP]."""
    r = scan.ranges
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    pose = scan.pose
    shift = scan.support_shift
    cands = cand.gaps
    lines = cand.lines
    cnt = cand.count[0]
    pts = points.xy
    _, at, _ = section_starts(refl.count[0], zones.passing_count[0], cnt)
    n = r.shape[0]
    c = math.cos(pose[2])
    s = math.sin(pose[2])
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
def _best(sc, at) -> float:
    """The best of the NSUP support scores from sc[at]."""
    b = sc[at]
    for j in range(1, NSUP):
        b = max(b, sc[at + j])
    return b


@njit(cache=True)
def behind_line(scan, line, returns, min_points, grid, band) -> bool:
    """Whether at least the share grid.behind_share (and min_points) of a candidate's
    returns well behind its line (``returns`` = (beams, deep, a, b): the beams[q] with
    deep[q], q in [a, b)) pass mapped structure where they cross the line
    (raycast.band_blocked, within ``band``; grid: bundles.MapGrid)."""
    beams, deep, a, b = returns
    cells = grid_cells(grid)
    r = scan.ranges
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    pose = scan.pose
    nx = line[0]
    ny = line[1]
    cl = line[2] - (nx * lx + ny * ly)
    nb = 0
    m = 0
    for q in range(a, b):
        if not deep[q]:
            continue
        k = beams[q]
        den = nx * u[k, 0] + ny * u[k, 1]
        if abs(den) < 1e-9:
            continue
        t = cl / den
        if not (t > 0.0 and t < r[k]):
            continue
        m += 1
        if band_blocked(pose, (lx, ly, u[k, 0], u[k, 1]), t, band, cells):
            nb += 1
    return m >= min_points and nb >= grid.behind_share * m


@njit(cache=True)
def judge_candidates(scan, w, o, grid, scores) -> bool:
    """Per candidate (bundles: Scan; DetectionWork w: its cand, refl, zones for the layout,
    the verdicts filled; StepOptions o: o.verify; MapGrid; the scores of the score array):
    the trimmed mean score of its reflected returns well behind the line (reflected_score)
    and of its returns as measured, with or without the known mirrors, the better of the two
    (measured_score); plausible: enough returns, the reflection fits (>= tau or better than
    as measured), end support. Returns whether any is plausible. A candidate that bounds on
    the trimmed means rule out (too few returns, or the reflection's upper bound below tau
    and below the lower bound as measured) is not plausible without them: its
    reflected_score holds that upper bound, measured_score the lower one (1 and 0 where too
    few returns; the decisions are those of the exact means: the bounds keep a margin of
    BOUND_TOL). ``scores`` empty: the kernel looks the scores it needs up in the map grid
    (grid.lookup; :func:`score_range`) into w.points.scores, at the score array's places."""
    cand = w.cand
    refl = w.refl
    zones = w.zones
    opt = o.verify
    verdict = w.verdict
    r = scan.ranges
    valid = scan.valid
    n = r.shape[0]
    min_depth = opt.min_depth
    trim = opt.trim
    tau = opt.tau
    min_points = opt.min_points
    cnt = cand.count[0]
    cands = cand.gaps
    m1 = refl.count[0]
    coff = refl.offsets
    cdep = refl.depth
    sc = scores
    t_ref = verdict.reflected_score
    m_dir = verdict.measured_score
    plaus = verdict.plausible
    behind = verdict.behind_wall
    _, sbase, _ = section_starts(m1, zones.passing_count[0], cnt)
    deep = np.empty(max(m1, 1), dtype=np.bool_)
    for q in range(m1):
        deep[q] = cdep[q] >= min_depth
    any_plaus = False
    use_grid = grid.available
    shift = scan.support_shift
    band = grid.behind_band + max(shift[0], shift[1])
    # no tracks: nothing unfolds, the points as measured with and without the known
    # mirrors are the same (reflection.batch_reflect), so are their scores
    unfolds = w.tracks.count[0] > 0
    lazy = scores.shape[0] == 0  # look the scores up here, those needed only
    if lazy:
        sc = w.points.scores
    xy = w.points.xy
    frame = grid_frame(grid.origin, grid.resolution)
    for c in range(cnt):
        a0 = coff[c]
        a1 = coff[c + 1]
        span = cands[c, 1] - cands[c, 0] - 1
        nret = 0
        for ku in range(cands[c, 0] + 1, cands[c, 1]):
            if valid[ku % n]:
                nret += 1
        nd = 0
        for q in range(a0, a1):
            if deep[q]:
                nd += 1
        base_ok = nd >= min_points and nret >= opt.min_return_share * span
        hi = 1.0  # too few returns: the bounds are those of any score
        lo = 0.0
        if base_ok:
            # bounds first (no sort): the trimmed mean of the reflection is at most min(max,
            # sum / k), the ones as measured at least their mean (scores >= 0), and so at
            # least the sum of any of their scores / nd: where these rule the candidate out
            # (most gaps of a scan: doorways, furniture, people), neither the trimmed means
            # nor the rest of its scores as measured are needed
            if lazy:
                score_range(xy, a0, a1, grid, sc)
            s_r = 0.0
            x_r = 0.0
            for q in range(a0, a1):
                if deep[q]:
                    v = sc[q]
                    s_r += v
                    x_r = max(x_r, v)
            k = max(1, int(math.ceil(nd * (1.0 - trim))))
            hi = min(x_r, s_r / k) * (1.0 + BOUND_TOL) + BOUND_TOL
            s_d = 0.0
            out = False
            if hi < tau:  # as measured, point by point until it fits better than hi can
                for q in range(a0, a1):
                    if deep[q]:
                        if lazy:
                            sc[m1 + q] = grid_score(grid.index, grid.lut, frame,
                                                    xy[m1 + q, 0], xy[m1 + q, 1])
                        s_d += sc[m1 + q]
                        lo = s_d / nd * (1.0 - BOUND_TOL) - BOUND_TOL
                        if lo > hi:
                            out = True
                            break
            elif lazy:
                score_range(xy, m1 + a0, m1 + a1, grid, sc)
            if not out and unfolds:
                if lazy:
                    score_range(xy, 2 * m1 + a0, 2 * m1 + a1, grid, sc)
                s_w = 0.0
                for q in range(a0, a1):
                    if deep[q]:
                        s_w += sc[2 * m1 + q]
                lo = max(lo, s_w / nd * (1.0 - BOUND_TOL) - BOUND_TOL)
                out = hi < tau and lo > hi
            base_ok = not out
        if base_ok:
            tr, _, _ = trimmed_mean(sc, a0, a1, deep, trim)
            # as measured, judged like the reflection (the same trimmed mean): with or
            # without the known mirrors, the better fit counts
            md, _, _ = trimmed_mean(sc[m1:], a0, a1, deep, trim)
            mw = md
            if unfolds:
                mw, _, _ = trimmed_mean(sc[2 * m1:], a0, a1, deep, trim)
            t_ref[c] = tr
            m_dir[c] = max(md, mw)
            base_ok = tr >= tau or tr > m_dir[c]
        else:  # ruled out: the bounds (the reflection's upper, as measured the lower)
            t_ref[c] = hi
            m_dir[c] = lo
        behind[c] = False
        plaus[c] = False
        if not base_ok:
            continue
        if lazy:  # the end support (both ends, the shifted points too)
            score_range(xy, sbase + NSUP * 2 * c, sbase + NSUP * (2 * c + 2), grid, sc)
        sup = min(sc[sbase + NSUP * 2 * c], sc[sbase + NSUP * (2 * c + 1)])
        # returns behind mapped structure on the line (the map has a wall where the mirror
        # is and the beams went through it): for those the fit as measured is no argument
        # against a mirror (direct_max is waived; the reflection must still fit better by
        # direct_margin: through a pane of glass mapped as a wall the points as measured
        # fit), and that structure is the support: the ends may lie within the pose's
        # uncertainty of mapped structure (support_shift; the band searched on the beams
        # grows by as much)
        if use_grid and (m_dir[c] > opt.direct_max or sup < opt.end_support):
            behind[c] = behind_line(scan, cand.lines[c], (refl.beam, deep, coff[c], coff[c + 1]),
                                    min_points, grid, band)
        if behind[c]:
            sup = min(_best(sc, sbase + NSUP * 2 * c), _best(sc, sbase + NSUP * (2 * c + 1)))
        plaus[c] = sup >= opt.end_support
        any_plaus = any_plaus or plaus[c]
    return any_plaus


@njit(cache=True)
def choose_for_refinement(scan, cand, verdict, refine, mopt) -> bool:
    """The candidates whose line the ICP corrects (verdict.chosen): the best mopt.max_refine
    plausible ones (by reflected score) that do not mostly repeat a better one (more than
    half of their beams in better chosen gaps); the others keep their first line
    (measurement.unrefined). Returns whether a chosen one was not refined before the
    scoring (refine.early): then measurement.refine_chosen is to run and its points to be
    scored."""
    n = scan.ranges.shape[0]
    cnt = cand.count[0]
    cands = cand.gaps
    plaus = verdict.plausible
    t_ref = verdict.reflected_score
    sel = verdict.chosen
    for c in range(cnt):
        sel[c] = False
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
        if nsel >= mopt.max_refine:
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
        if sel[c] and not refine.early[c]:
            late = True
        if not sel[c]:  # the others keep their first line
            unrefined(c, cand.lines, refine.lines, refine.motion, refine.usable)
    return late


@njit(cache=True)
def verify_and_measure(scan, w, o, refined_scores) -> int:
    """Final scores (the corrected line where its reflection fits at least as well:
    ``refined_scores`` of w.refl_refined's points), verification (o.verify: tau, direct_max
    unless the returns lie behind mapped structure on the line (verdict.behind_wall),
    direct_margin), the choice of non-overlapping gaps (w.cand, w.refine), best first, and
    their measurements (measurement.measure_gap, o.measure) in w.verdict.measurements
    (columns measurement.MEAS). Returns the number of accepted candidates, listed in
    w.verdict.order."""
    cand = w.cand
    refine = w.refine
    refl_refined = w.refl_refined
    verdict = w.verdict
    opt = o.verify
    mopt = o.measure
    r = scan.ranges
    n = r.shape[0]
    min_depth = opt.min_depth
    trim = opt.trim
    tau = opt.tau
    cnt = cand.count[0]
    cands = cand.gaps
    lines = cand.lines
    lines2 = refine.lines
    disp = refine.motion
    ok = refine.usable
    off2 = refl_refined.offsets
    dep2 = refl_refined.depth
    t_ref = verdict.reflected_score
    m_dir = verdict.measured_score
    plaus = verdict.plausible
    behind = verdict.behind_wall
    final_lines = verdict.final_lines
    final_score = verdict.final_score
    order_out = verdict.order
    meas = verdict.measurements
    sc2 = refined_scores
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
            t2, _, nd2 = trimmed_mean(sc2, off2[c], off2[c + 1], deep, trim)
            if t2 >= t_ref[c] and nd2 >= opt.min_points:  # a worse-fitting refinement: dropped
                final_lines[c, 0] = lines2[c, 0]
                final_lines[c, 1] = lines2[c, 1]
                final_lines[c, 2] = lines2[c, 2]
                final_score[c] = t2
        s = final_score[c]
        # the verification of the method: the reflection fits at least tau, the points as
        # measured do not (or lie behind mapped structure), and worse than the reflection
        good[c] = (s >= tau and (m_dir[c] <= opt.direct_max or behind[c])
                   and s > m_dir[c] + opt.direct_margin)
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
        for e in range(3):
            use_disp[e] = disp[c, e]
        measure_gap(scan, mopt, (cands[c, 0], cands[c, 1]), final_lines[c], use_disp,
                    (final_score[c], c), row)
        na += 1
    return na
