"""Steps 3 and 4 of the method, the measurement: an ICP of the reflected returns against the
rest of the scan gives the motion (dx, dy, dtheta) that would make the reflection fit; the
line measurement (alpha, rho) in the map frame gets the covariance

    Sigma = diag(sigma_alpha^2 + dtheta^2, sigma_rho^2 + dx^2 + dy^2)      (robot frame)
    Sigma_G = J_x P_t J_x^T + J_M Sigma J_M^T                              (map frame)

and the line is corrected by that motion (reflecting across L then moving by T is
reflecting across L' = T o R_L) when that fits the map better (decided in
:func:`mirror_pre.verification.verify_and_measure`).

* :func:`refine_sightings`: before the scoring, the ICP of the sightings of confirmed tracks
  that can be plausible (when at most max_refine: the usual case) and the reflections across
  their corrected lines, so that one call of the scoring function usually serves the scan;
* :func:`refine_chosen`: after it, the ICP of the chosen candidates not refined yet;
* :func:`measure_gap`: an accepted gap's measurement row (columns :data:`MEAS`).

The ICP itself is :mod:`mirror_pre.icp`. Conventions in :mod:`mirror_pre.gaps`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .common import points_to_map, section_starts
from .endpoints import cos_incidence, end_weight
from .icp import IcpOptions, IcpScan, icp_2d, icp_padded, pad_scan, pad_set, scan_normals
from .reflection import batch_reflect, geometric_ok

# columns of a measurement row (verification.verify_and_measure, measure_gap)
MEAS = ("i", "j", "alpha", "rho", "cov_aa", "cov_ar", "cov_rr", "qa_x", "qa_y", "qb_x",
        "qb_y", "pi_x", "pi_y", "pj_x", "pj_y", "w_a", "w_b", "score", "finite", "seg_x1",
        "seg_y1", "seg_x2", "seg_y2", "candidate")
M_I, M_J = MEAS.index("i"), MEAS.index("j")
M_SCORE, M_FINITE = MEAS.index("score"), MEAS.index("finite")
M_SEG = MEAS.index("seg_x1")  # the 4 columns of the gap's segment on its line (robot frame)
M_CANDIDATE = MEAS.index("candidate")


@njit(cache=True, inline="always")
def unrefined(c, lines, lines2, disp, ok) -> None:
    """Candidate c keeps its first line: no ICP motion, no corrected line."""
    lines2[c, 0] = lines[c, 0]
    lines2[c, 1] = lines[c, 1]
    lines2[c, 2] = lines[c, 2]
    disp[c, 0] = np.nan
    disp[c, 1] = np.nan
    disp[c, 2] = np.nan
    ok[c] = False


@njit(cache=True)
def scan_points(scan, opt, normals):
    """The scan as the ICP's target (icp.IcpScan): its returns, their normals (into
    ``normals``), a scratch mask of the points to use and (uniform scans) the padded copy for
    the neighbour search (icp.pad_scan; one row otherwise); the beam geometry of a uniform
    scan (the search by bearing), else none (the search over all beams)."""
    r = scan.ranges
    valid = scan.valid
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    n = r.shape[0]
    circular = scan.circular
    window = opt.icp_window
    sx = np.empty(n)
    sy = np.empty(n)
    use = np.empty(n, dtype=np.bool_)
    for k in range(n):
        if valid[k]:
            sx[k] = lx + r[k] * u[k, 0]
            sy[k] = ly + r[k] * u[k, 1]
        else:
            sx[k] = 0.0
            sy[k] = 0.0
    scan_normals(sx, sy, valid, circular, 0.3, normals)
    if scan.uniform and window >= 0 and 2 * window + 1 <= n:
        xyp = np.empty((n + 2 * (window + 2), 2))
        pad_scan(sx, sy, valid, circular, window, xyp)
    else:
        xyp = np.empty((1, 2))
    if scan.uniform:
        return IcpScan(sx, sy, normals, use, xyp, lx, ly, scan.b0, scan.inc, circular)
    return IcpScan(sx, sy, normals, use, xyp, lx, ly, 0.0, 1.0, False)


@njit(cache=True)
def refine_one(c, scan, opt, cand, refl, target, refine) -> None:
    """ICP of candidate c's (bundles.Candidates) reflected returns (refl) against the rest
    of the scan (``target``: scan_points; its use mask and padded copy are changed and
    restored here) for the motion (dx, dy, dtheta) of the covariance, and the line corrected
    by that motion: refine.motion[c], refine.lines[c], refine.usable[c] (the corrected line
    is usable); opt: bundles.MeasureOptions."""
    r = scan.ranges
    valid = scan.valid
    cands = cand.gaps
    lines = cand.lines
    sx = target.x
    sy = target.y
    use = target.use
    xyp = target.padded
    lines2 = refine.lines
    disp = refine.motion
    ok = refine.usable
    n = r.shape[0]
    circular = scan.circular
    window = opt.icp_window
    unrefined(c, lines, lines2, disp, ok)
    a0 = refl.offsets[c]
    a1 = refl.offsets[c + 1]
    cref = refl.points
    for k in range(n):
        use[k] = valid[k]
    padded = scan.uniform and xyp.shape[0] > 1
    for ku in range(cands[c, 0] + 1, cands[c, 1]):  # the gap's own beams are not the scan
        k = ku % n
        use[k] = False
        if padded and valid[k]:
            pad_set(xyp, n, window, circular, k, 1e30, 1e30)
    if scan.uniform:  # (not padded: target.padded is the one row of none)
        dx, dy, dth, nc, _ = icp_padded(cref[a0:a1], target,
                                        IcpOptions(window, opt.icp_max_dist,
                                                   opt.icp_iterations))
    else:  # the search over all beams
        dx, dy, dth, nc, _ = icp_2d(cref[a0:a1], target,
                                    IcpOptions(-1, opt.icp_max_dist, opt.icp_iterations))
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
    if not opt.refine_line:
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
    if abs(0.5 * dth) > opt.max_dalpha or abs(r1 - r0) > opt.max_drho or not math.isfinite(r1):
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
def reflect_refined(scan, tracks, cand, ropt, refine, refl_refined) -> int:
    """The returns of the candidates with a usable corrected line reflected across it
    (reflection.batch_reflect into refl_refined): candidate c's at [offsets[c]:offsets[c +
    1]] (empty groups at the running end). Returns how many points."""
    cnt = cand.count[0]
    nt = tracks.count[0]
    ok = refine.usable
    off2 = refl_refined.offsets
    which = np.empty(max(cnt, 1), dtype=np.int64)
    nw = 0
    for c in range(cnt):
        if ok[c]:
            which[nw] = c
            nw += 1
    woff = np.empty(nw + 1, dtype=np.int64)
    m2 = 0
    if nw:
        m2 = batch_reflect(scan, (cand.gaps[:cnt], refine.lines[:cnt], which[:nw]),
                           tracks.segs[:nt], ropt, refl_refined, woff)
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
    refl_refined.count[0] = m2
    return m2


@njit(cache=True)
def refine_sightings(scan, w, o) -> int:
    """Before the scoring (w: bundles.DetectionWork, o: bundles.StepOptions): the ICP and
    corrected lines (w.refine) of the sightings (w.cand, w.refl) of confirmed tracks that can
    be plausible (reflection.geometric_ok with o.verify; w.refine.early marks them) when at
    most o.measure.max_refine are, and the reflections across the corrected lines
    (w.refl_refined, o.reflect), in the map frame, into the last section of the score array
    w.points (common.section_starts). Returns how many points (0: none refined)."""
    tracks = w.tracks
    cand = w.cand
    refl = w.refl
    refine = w.refine
    refl_refined = w.refl_refined
    vopt = o.verify
    mopt = o.measure
    valid = scan.valid
    cnt = cand.count[0]
    kind = cand.kind
    ok = refine.usable
    pre = refine.early
    off2 = refl_refined.offsets
    for q in range(cnt):
        ok[q] = False
        pre[q] = False
        off2[q] = 0
    off2[cnt] = 0
    refl_refined.count[0] = 0
    ng = 0
    for q in range(cnt):
        pre[q] = kind[q] == 1 and geometric_ok(valid, cand.gaps, refl, q, vopt)
        if pre[q]:
            ng += 1
    if ng > mopt.max_refine:
        for q in range(cnt):
            pre[q] = False
        ng = 0
    if ng == 0:
        return 0
    target = scan_points(scan, mopt, refine.normals)
    for q in range(cnt):
        if pre[q]:
            refine_one(q, scan, mopt, cand, refl, target, refine)
    _, _, rbase = section_starts(refl.count[0], w.zones.passing_count[0], cnt)
    m2 = reflect_refined(scan, tracks, cand, o.reflect, refine, refl_refined)
    points_to_map(refl_refined.points, m2, scan.pose, w.points.xy, rbase)
    return m2


@njit(cache=True)
def refine_chosen(scan, w, o) -> int:
    """After the scoring, when a candidate chosen for refinement (verification.
    choose_for_refinement: w.verdict.chosen) was not refined before: its ICP (w.refine,
    o.measure), then the reflections across every usable corrected line (o.reflect), in the
    map frame, in w.refl_refined.points (to be scored for verification.verify_and_measure).
    Returns how many points."""
    cand = w.cand
    refine = w.refine
    refl_refined = w.refl_refined
    cnt = cand.count[0]
    sel = w.verdict.chosen
    pre = refine.early
    target = scan_points(scan, o.measure, refine.normals)
    for c in range(cnt):
        if sel[c] and not pre[c]:
            refine_one(c, scan, o.measure, cand, w.refl, target, refine)
    m2 = reflect_refined(scan, w.tracks, cand, o.reflect, refine, refl_refined)
    pts2 = refl_refined.points
    points_to_map(pts2, m2, scan.pose, pts2, 0)
    return m2


@njit(cache=True)
def line_to_map(alpha, rho, s11, s22, pose, cov):
    """A robot-frame line measurement (alpha, rho) with covariance diag(s11, s22) in the map
    frame of ``pose`` with covariance ``cov`` (3, 3): alpha_G = alpha + theta, rho_G = rho +
    x cos(alpha_G) + y sin(alpha_G), Sigma_G = J_x P J_x^T + J_M Sigma J_M^T. Returns
    (alpha_G wrapped to [-pi, pi), rho_G, cov_aa, cov_ar, cov_rr)."""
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
    return ag, rg, a11 + s11, a12 + b12, a22 + b22


@njit(cache=True)
def measure_gap(scan, opt, gap, line, d, scored, row) -> None:
    """The measurement of accepted gap = (i, ju) with its final line (nx, ny, c) and ICP
    motion d (dx, dy, dtheta; NaN: no ICP, the sigmas times opt.no_icp_factor), into ``row``
    (columns :data:`MEAS`; scored = (its final score, the candidate's index)): the line in
    the map frame (alpha, rho) with its covariance (:func:`line_to_map` of Sigma =
    diag(sigma_alpha^2 + dtheta^2, sigma_rho^2 + dx^2 + dy^2)); the inner ends (where the
    first and last beams inside the gap cross the line) and the outer ones (p_i, p_j), map
    frame; their weights; the gap's segment on its line (robot frame, for folding with the
    gaps verified in this scan)."""
    i, ju = gap
    score, candidate = scored
    r = scan.ranges
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    pose = scan.pose
    n = r.shape[0]
    j = ju % n
    row[M_I] = i
    row[M_J] = j
    row[M_SCORE] = score
    row[M_CANDIDATE] = candidate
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
    sa = opt.sigma_alpha
    sr = opt.sigma_rho
    if math.isfinite(d[0]) and math.isfinite(d[1]) and math.isfinite(d[2]):
        s11 = sa * sa + d[2] * d[2]
        s22 = sr * sr + d[0] * d[0] + d[1] * d[1]
    else:
        f = opt.no_icp_factor
        s11 = (f * sa) ** 2
        s22 = (f * sr) ** 2
    ag, rg, caa, car, crr = line_to_map(alpha, rho, s11, s22, pose, scan.cov)
    row[2] = ag
    row[3] = rg
    row[4] = caa
    row[5] = car
    row[6] = crr
    x = pose[0]
    y = pose[1]
    th = pose[2]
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
    row[15] = end_weight(math.sqrt((qax - lx) ** 2 + (qay - ly) ** 2),
                         cos_incidence(nx, ny, qax, qay, lx, ly))
    row[16] = end_weight(math.sqrt((qbx - lx) ** 2 + (qby - ly) ** 2),
                         cos_incidence(nx, ny, qbx, qby, lx, ly))
    good = True
    for q in range(2, 15):
        if not math.isfinite(row[q]):
            good = False
    row[M_FINITE] = 1.0 if good else 0.0
    # the segment of the line between the rays of beams i and j (else p_i-p_j): folding
    # with the gaps verified in this scan
    row[M_SEG] = pix
    row[M_SEG + 1] = piy
    row[M_SEG + 2] = pjx
    row[M_SEG + 3] = pjy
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
        row[M_SEG + q] = sg[q]
