"""numba kernels of the tracker (method steps 4 and 5, :mod:`mirror_pre.tracking` says what
they mean): the tracks live in a store of arrays so that a scan's measurements, growth and
maintenance cost a few calls instead of many Python attribute accesses per measurement.

Store (capacity C tracks, one slot each):

* ``F`` (C, NF) float64, columns :data:`FCOLS`: the line (alpha, rho) and its covariance, the
  inner extreme points lo / hi (map frame, lo has the smaller s), existence evidence, first /
  last stamp, the cached bounded end points;
* ``I`` (C, NI) int64, columns :data:`ICOLS`: id, created, last seen, scans, confirmed,
  known, surface scans, version (bumped by every change of the line or the ends) and the
  version the cached ends belong to;
* ``E`` (C, 4, KEEP, 3): the last KEEP end observations (x, y, weight) per side (inner lo,
  inner hi, outer lo, outer hi; a ring), ``EC`` (C, 4, 3) their count, ring position and
  how many of them ``O`` (C, 4, KEEP) orders (by their position along the line, as last
  sorted: the ends are computed from sorted positions, and the order barely changes).

A track is addressed by its slot; ``act`` (nt,) lists the slots of the tracks in their order.
Measurement rows ``m`` (:data:`MCOLS`): the line in the map frame with its covariance (a, b,
d), the inner ends a and b, the outer ends (with flags), stamp, score, end weights. Tracker
options travel in ``tp`` (:data:`TPAR`). Lines are n . x = rho, n = (cos alpha, sin alpha);
s = t . x with the tangent t = (-sin alpha, cos alpha).

Here: the store's layout, gating and association, the EKF update, new tracks, the end
observations and growth. The upkeep (ends, segments, surface evidence, merging, removal) is
:mod:`mirror_pre.track_upkeep`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .bundles import TRACKER_FIELDS

FCOLS = ("alpha", "rho", "p_aa", "p_ar", "p_rr", "lo_x", "lo_y", "hi_x", "hi_y", "evidence",
         "first_stamp", "last_stamp", "b1_x", "b1_y", "b2_x", "b2_y")
ICOLS = ("id", "created", "last_seen", "n_scans", "confirmed", "known", "surface_scans",
         "version", "ends_version")
MCOLS = ("alpha", "rho", "c_a", "c_b", "c_d", "a_x", "a_y", "b_x", "b_y", "oa_x", "oa_y",
         "ob_x", "ob_y", "has_oa", "has_ob", "stamp", "score", "w_a", "w_b")
TPAR = tuple(TRACKER_FIELDS)
NF = len(FCOLS)
NI = len(ICOLS)
NM = len(MCOLS)
TWO_PI = 2.0 * math.pi
# column indices of F and I (compile-time constants in the kernels)
F_ALPHA = 0
F_RHO = 1
F_P_AA = 2
F_P_AR = 3
F_P_RR = 4
F_LO_X = 5
F_LO_Y = 6
F_HI_X = 7
F_HI_Y = 8
F_EVIDENCE = 9
F_FIRST_STAMP = 10
F_LAST_STAMP = 11
F_B1_X = 12
F_B1_Y = 13
F_B2_X = 14
F_B2_Y = 15
I_ID = 0
I_CREATED = 1
I_LAST_SEEN = 2
I_N_SCANS = 3
I_CONFIRMED = 4
I_KNOWN = 5
I_SURFACE_SCANS = 6
I_VERSION = 7
I_ENDS_VERSION = 8
# sides of E
INNER_LO, INNER_HI, MID_LO, MID_HI = 0, 1, 2, 3


@njit(cache=True)
def _wrap(a: float) -> float:
    return (a + math.pi) % TWO_PI - math.pi


@njit(cache=True)
def s_of(F, k, x, y) -> float:
    a = F[k, F_ALPHA]
    return math.cos(a) * y - math.sin(a) * x


@njit(cache=True)
def point(F, k, s):
    a = F[k, F_ALPHA]
    c = math.cos(a)
    si = math.sin(a)
    return F[k, F_RHO] * c - s * si, F[k, F_RHO] * si + s * c


@njit(cache=True)
def _dist(F, k, x, y) -> float:
    a = F[k, F_ALPHA]
    return abs(math.cos(a) * x + math.sin(a) * y - F[k, F_RHO])


@njit(cache=True)
def span(F, k):
    return s_of(F, k, F[k, F_LO_X], F[k, F_LO_Y]), s_of(F, k, F[k, F_HI_X], F[k, F_HI_Y])


@njit(cache=True)
def flip(m, ref_alpha):
    """The measurement's line on the orientation of ref_alpha (normal within 90 deg)."""
    if abs(_wrap(m[0] - ref_alpha)) > 0.5 * math.pi:
        return _wrap(m[0] + math.pi), -m[1], m[2], -m[3], m[4]
    return m[0], m[1], m[2], m[3], m[4]


@njit(cache=True)
def gate(F, k, m, tp) -> float:
    """Mahalanobis distance^2 of measurement m to track k, -1 when outside the gates (angle,
    distance of the measurement's ends from the line, gap along it, chi2)."""
    a, r, ca, cb, cd = flip(m, F[k, F_ALPHA])
    na = _wrap(a - F[k, F_ALPHA])
    nr = r - F[k, F_RHO]
    if abs(na) > tp[0].gate_angle:
        return -1.0
    if max(_dist(F, k, m[5], m[6]), _dist(F, k, m[7], m[8])) > tp[0].gate_distance:
        return -1.0
    sa = s_of(F, k, m[5], m[6])
    sb = s_of(F, k, m[7], m[8])
    if sa > sb:
        sa, sb = sb, sa
    lo, hi = span(F, k)
    if max(0.0, sa - hi, lo - sb) > tp[0].max_end_gap:
        return -1.0
    s11 = F[k, F_P_AA] + ca
    s12 = F[k, F_P_AR] + cb
    s22 = F[k, F_P_RR] + cd
    det = s11 * s22 - s12 * s12
    if not det > 1e-300:
        return -1.0
    ia = s22 / det
    ib = -s12 / det
    id_ = s11 / det
    d2 = na * na * ia + 2.0 * na * nr * ib + nr * nr * id_
    return d2 if d2 <= tp[0].gate_chi2 else -1.0


@njit(cache=True)
def associate(F, act, m, tp) -> int:
    """The slot of the nearest track within the gates (the first of equals), -1 none."""
    best = -1
    bd = np.inf
    for q in range(act.shape[0]):
        k = act[q]
        d2 = gate(F, k, m, tp)
        if d2 >= 0.0 and d2 < bd:
            best = k
            bd = d2
    return best


@njit(cache=True)
def append(E, EC, k, side, x, y, w) -> None:
    pos = EC[k, side, 1]
    E[k, side, pos, 0] = x
    E[k, side, pos, 1] = y
    E[k, side, pos, 2] = w
    keep = E.shape[2]
    EC[k, side, 1] = (pos + 1) % keep
    EC[k, side, 0] = min(EC[k, side, 0] + 1, keep)


@njit(cache=True)
def extend(F, I, E, EC, k, m, tp) -> None:
    """Endpoint update: the farthest pair of the projected ends (the paper's rule); the end
    observations are kept for the bounded estimate (inner per side, and the outer one when
    it lies on the line just beyond the inner one)."""
    I[k, I_VERSION] += 1
    s = np.empty(4)
    s[0] = s_of(F, k, F[k, F_LO_X], F[k, F_LO_Y])
    s[1] = s_of(F, k, F[k, F_HI_X], F[k, F_HI_Y])
    s[2] = s_of(F, k, m[5], m[6])
    s[3] = s_of(F, k, m[7], m[8])
    i_lo = 0
    i_hi = 0
    for q in range(1, 4):
        if s[q] < s[i_lo]:
            i_lo = q
        if s[q] > s[i_hi]:
            i_hi = q
    F[k, F_LO_X], F[k, F_LO_Y] = point(F, k, s[i_lo])
    F[k, F_HI_X], F[k, F_HI_Y] = point(F, k, s[i_hi])
    a_first = s[2] <= s[3]
    tol = tp[0].segment_tol
    for e in range(2):
        lo_side = e == 0
        # the measurement's end on this side: a (with outer_a) when a has the smaller s
        use_a = a_first == lo_side
        if use_a:
            qx, qy, px, py, has_p, w = m[5], m[6], m[9], m[10], m[13] != 0.0, m[17]
        else:
            qx, qy, px, py, has_p, w = m[7], m[8], m[11], m[12], m[14] != 0.0, m[18]
        sign = -1.0 if lo_side else 1.0
        append(E, EC, k, INNER_LO if lo_side else INNER_HI, qx, qy, w)
        if not has_p or _dist(F, k, px, py) > tol:
            continue
        g = sign * (s_of(F, k, px, py) - s_of(F, k, qx, qy))
        if 0.0 < g <= tp[0].bracket_max:
            append(E, EC, k, MID_LO if lo_side else MID_HI, px, py, w)


@njit(cache=True)
def normal_sigma(F, k) -> float:
    lo, hi = span(F, k)
    s = 0.5 * (lo + hi)
    return math.sqrt(max(s * s * F[k, F_P_AA] - 2.0 * s * F[k, F_P_AR] + F[k, F_P_RR], 0.0))


@njit(cache=True)
def confirm(F, I, k, tp) -> None:
    """Confirmed when seen in confirm_scans scans, with positive evidence and 1-sigma below
    the confirm thresholds."""
    if I[k, I_CONFIRMED] != 0 or I[k, I_KNOWN] != 0:
        return
    if (I[k, I_N_SCANS] >= tp[0].confirm_scans and F[k, F_EVIDENCE] > 0.0
            and math.sqrt(F[k, F_P_AA]) <= tp[0].confirm_sigma_alpha
            and normal_sigma(F, k) <= tp[0].confirm_sigma_rho):
        I[k, I_CONFIRMED] = 1


@njit(cache=True)
def init_track(F, I, EC, k, m, tid, scan, known, tp) -> None:
    """A new track in slot k from measurement m (or a known mirror: confirmed, never
    seen)."""
    for c in range(F.shape[1]):
        F[k, c] = 0.0
    for c in range(I.shape[1]):
        I[k, c] = 0
    for sd in range(4):
        EC[k, sd, 0] = 0
        EC[k, sd, 1] = 0
        EC[k, sd, 2] = 0
    F[k, F_ALPHA] = m[0]
    F[k, F_RHO] = m[1]
    F[k, F_P_AA] = m[2]
    F[k, F_P_AR] = m[3]
    F[k, F_P_RR] = m[4]
    F[k, F_LO_X] = m[5]
    F[k, F_LO_Y] = m[6]
    F[k, F_HI_X] = m[7]
    F[k, F_HI_Y] = m[8]
    F[k, F_FIRST_STAMP] = m[15]
    F[k, F_LAST_STAMP] = m[15]
    I[k, I_ID] = tid
    I[k, I_ENDS_VERSION] = -1
    if known:
        I[k, I_CREATED] = -1
        I[k, I_LAST_SEEN] = -1
        I[k, I_N_SCANS] = 0
        F[k, F_EVIDENCE] = tp[0].evidence_max
        F[k, F_FIRST_STAMP] = 0.0
        F[k, F_LAST_STAMP] = 0.0
        I[k, I_CONFIRMED] = 1
        I[k, I_KNOWN] = 1
    else:
        I[k, I_CREATED] = scan
        I[k, I_LAST_SEEN] = scan
        I[k, I_N_SCANS] = 1
        F[k, F_EVIDENCE] = tp[0].evidence_hit


@njit(cache=True)
def new_track(F, I, E, EC, k, m, tid, scan, tp) -> None:
    """Tracker._new: init, endpoint update, confirmation."""
    init_track(F, I, EC, k, m, tid, scan, False, tp)
    extend(F, I, E, EC, k, m, tp)
    confirm(F, I, k, tp)


@njit(cache=True)
def ekf_step(F, k, a, r, paa, par, prr, ca, cb, cd, symmetric) -> bool:
    """The (alpha, rho) EKF update of row k (H = I) with prior covariance (paa, par, prr) and
    measurement (a, r) of covariance (ca, cb, cd); the off-diagonal of the posterior is the
    mean of both (``symmetric``) or its upper one. False (nothing changed) when S is
    singular."""
    s11 = paa + ca
    s12 = par + cb
    s22 = prr + cd
    det = s11 * s22 - s12 * s12
    if det <= 1e-300:
        return False
    ia = s22 / det
    ib = -s12 / det
    id_ = s11 / det
    # K = P S^-1
    k11 = paa * ia + par * ib
    k12 = paa * ib + par * id_
    k21 = par * ia + prr * ib
    k22 = par * ib + prr * id_
    na = _wrap(a - F[k, F_ALPHA])
    nr = r - F[k, F_RHO]
    F[k, F_ALPHA] = _wrap(F[k, F_ALPHA] + k11 * na + k12 * nr)
    F[k, F_RHO] = F[k, F_RHO] + k21 * na + k22 * nr
    # P = (I - K) P
    n_aa = (1.0 - k11) * paa - k12 * par
    n_ar = (1.0 - k11) * par - k12 * prr
    n_rr = -k21 * par + (1.0 - k22) * prr
    F[k, F_P_AA] = max(n_aa, 1e-12)
    F[k, F_P_AR] = 0.5 * (n_ar + (-k21 * paa + (1.0 - k22) * par)) if symmetric else n_ar
    F[k, F_P_RR] = max(n_rr, 1e-12)
    return True


@njit(cache=True)
def update_track(F, I, E, EC, k, m, scan, tp) -> None:
    """The EKF update (H = I, after a little process noise: mirrors are static) of track k
    with its associated measurement m, then ends and confirmation; a second piece of the
    same mirror in the same scan updates the ends only."""
    if I[k, I_LAST_SEEN] == scan:
        extend(F, I, E, EC, k, m, tp)
        return
    a, r, ca, cb, cd = flip(m, F[k, F_ALPHA])
    if ekf_step(F, k, a, r, F[k, F_P_AA] + tp[0].q_aa, F[k, F_P_AR], F[k, F_P_RR] + tp[0].q_rr,
                 ca, cb, cd, True):
        I[k, I_VERSION] += 1
    I[k, I_N_SCANS] += 1
    I[k, I_LAST_SEEN] = scan
    F[k, F_LAST_STAMP] = m[15]
    F[k, F_EVIDENCE] = min(F[k, F_EVIDENCE] + tp[0].evidence_hit, tp[0].evidence_max)
    extend(F, I, E, EC, k, m, tp)
    confirm(F, I, k, tp)


@njit(cache=True)
def update_rows(F, I, E, EC, act, rows, first, stamp, scan, tp, m) -> int:
    """The measurements of a scan (rows of measurement.MEAS, from row ``first`` on; rows not
    finite are skipped) associated and applied in order. Stops at a row no track takes
    (returns its index: the caller makes a new track of it, see :func:`meas_from_row`) and
    returns len(rows) when all are done. ``m``: scratch measurement (NM,)."""
    for q in range(first, rows.shape[0]):
        if rows[q, 18] == 0.0:
            continue
        meas_from_row(rows[q], stamp, m)
        k = associate(F, act, m, tp)
        if k < 0:
            return q
        update_track(F, I, E, EC, k, m, scan, tp)
    return rows.shape[0]


@njit(cache=True)
def meas_from_row(row, stamp, m) -> None:
    """A measurement row (measurement.MEAS) as a measurement m (MCOLS): inner ends
    qa, qb, outer ends p_i, p_j."""
    m[0] = row[2]
    m[1] = row[3]
    m[2] = row[4]
    m[3] = row[5]
    m[4] = row[6]
    for c in range(8):
        m[5 + c] = row[7 + c]
    m[13] = 1.0
    m[14] = 1.0
    m[15] = stamp
    m[16] = row[17]
    m[17] = row[15]
    m[18] = row[16]


@njit(cache=True)
def grow(F, I, E, EC, k, side, ix, iy, has_out, ox, oy, w, tp) -> None:
    """Beams verified one by one beside end ``side`` (+1: hi, -1: lo) of track k: the mirror
    reaches the inner point; the outer one (on the line) is where a wall returned the beam
    after them."""
    I[k, I_VERSION] += 1
    s_in = s_of(F, k, ix, iy)
    lo, hi = span(F, k)
    px, py = point(F, k, s_in)
    if side > 0:
        append(E, EC, k, INNER_HI, px, py, w)
        if s_in > hi:
            F[k, F_HI_X] = px
            F[k, F_HI_Y] = py
        lst = MID_HI
    else:
        append(E, EC, k, INNER_LO, px, py, w)
        if s_in < lo:
            F[k, F_LO_X] = px
            F[k, F_LO_Y] = py
        lst = MID_LO
    if has_out and _dist(F, k, ox, oy) <= tp[0].segment_tol:
        g = side * (s_of(F, k, ox, oy) - s_in)
        if 0.0 < g <= tp[0].bracket_max:
            append(E, EC, k, lst, ox, oy, w)


@njit(cache=True)
def grow_all(F, I, E, EC, act, rows, tp) -> None:
    """:func:`grow` for the rows of growth.grow_out (per track of act and side)."""
    for row in range(min(rows.shape[0], 2 * act.shape[0])):
        if rows[row, 0] == 0.0:
            continue
        grow(F, I, E, EC, act[row // 2], rows[row, 1], rows[row, 2], rows[row, 3],
             rows[row, 5] != 0.0, rows[row, 6], rows[row, 7], rows[row, 4], tp)
