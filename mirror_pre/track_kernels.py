"""numba kernels of the tracker (method steps 4 and 5, :mod:`mirror_pre.tracking` says what
they mean): the tracks live in a store of arrays so that a scan's measurements, growth and
maintenance cost a few calls instead of many Python attribute accesses per measurement.

The store (bundles.TrackStore, capacity C tracks, one slot each; every kernel takes it as
``st``):

* ``st.floats`` (C, NF) float64, columns :data:`FCOLS` (F_*): the line (alpha, rho) and its
  covariance, the inner extreme points lo / hi (map frame, lo has the smaller s), existence
  evidence, first / last stamp, the cached bounded end points;
* ``st.ints`` (C, NI) int64, columns :data:`ICOLS` (I_*): id, created, last seen, scans,
  confirmed, known, surface scans, version (bumped by every change of the line or the ends)
  and the version the cached ends belong to;
* ``st.end_obs`` (C, 4, KEEP, 3): the last KEEP end observations (x, y, weight) per side
  (inner lo, inner hi, outer lo, outer hi; a ring), ``st.end_count`` (C, 4, 3) their count,
  ring position and how many of them ``st.end_order`` (C, 4, KEEP) orders (by their position
  along the line, as last sorted: the ends are computed from sorted positions, and the order
  barely changes);
* ``st.scratch`` (NM,): a measurement row to work in.

A track is addressed by its slot; ``act`` (nt,) lists the slots of the tracks in their order.
Measurement rows ``m`` (:data:`MCOLS`, columns M_*): the line in the map frame with its
covariance (a, b, d), the inner ends a and b, the outer ends (with flags), stamp, score, end
weights. Tracker options travel in ``tp`` (a record, bundles.TRACKER_FIELDS: ``tp[0].
gate_angle``). Lines are n . x = rho, n = (cos alpha, sin alpha); s = t . x with the tangent
t = (-sin alpha, cos alpha).

Here: the store's layout, gating and association, the EKF update, new tracks, the end
observations and growth. The upkeep (ends, segments, surface evidence, merging, removal) is
:mod:`mirror_pre.track_upkeep`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .bundles import TRACKER_FIELDS
from .growth import (
    G_GREW,
    G_HAS_OUTER,
    G_INNER_X,
    G_INNER_Y,
    G_OUTER_X,
    G_OUTER_Y,
    G_SIDE,
    G_WEIGHT,
)
from .measurement import MEAS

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
# columns of a measurement m (MCOLS)
M_ALPHA, M_RHO, M_C_A, M_C_B, M_C_D = 0, 1, 2, 3, 4
M_A_X, M_A_Y, M_B_X, M_B_Y = 5, 6, 7, 8
M_OA_X, M_OA_Y, M_OB_X, M_OB_Y, M_HAS_OA, M_HAS_OB = 9, 10, 11, 12, 13, 14
M_STAMP, M_SCORE, M_W_A, M_W_B = 15, 16, 17, 18
# the columns of a measurement.MEAS row that meas_from_row reads
R_ALPHA = MEAS.index("alpha")
R_QA_X = MEAS.index("qa_x")
R_W_A = MEAS.index("w_a")
R_W_B = MEAS.index("w_b")
R_SCORE = MEAS.index("score")
R_FINITE = MEAS.index("finite")
# sides of st.end_obs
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
    """The measurement's line (alpha, rho, c_a, c_b, c_d) on the orientation of ref_alpha
    (normal within 90 deg)."""
    if abs(_wrap(m[M_ALPHA] - ref_alpha)) > 0.5 * math.pi:
        return _wrap(m[M_ALPHA] + math.pi), -m[M_RHO], m[M_C_A], -m[M_C_B], m[M_C_D]
    return m[M_ALPHA], m[M_RHO], m[M_C_A], m[M_C_B], m[M_C_D]


@njit(cache=True)
def gate(st, k, m, tp) -> float:
    """Mahalanobis distance^2 of measurement m to track k, -1 when outside the gates (angle,
    distance of the measurement's ends from the line, gap along it, chi2)."""
    F = st.floats
    o = tp[0]
    a, r, ca, cb, cd = flip(m, F[k, F_ALPHA])
    na = _wrap(a - F[k, F_ALPHA])
    nr = r - F[k, F_RHO]
    if abs(na) > o.gate_angle:
        return -1.0
    if max(_dist(F, k, m[M_A_X], m[M_A_Y]), _dist(F, k, m[M_B_X], m[M_B_Y])) > o.gate_distance:
        return -1.0
    sa = s_of(F, k, m[M_A_X], m[M_A_Y])
    sb = s_of(F, k, m[M_B_X], m[M_B_Y])
    if sa > sb:
        sa, sb = sb, sa
    lo, hi = span(F, k)
    if max(0.0, sa - hi, lo - sb) > o.max_end_gap:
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
    return d2 if d2 <= o.gate_chi2 else -1.0


@njit(cache=True)
def associate(st, act, m, tp) -> int:
    """The slot of the nearest track within the gates (the first of equals), -1 none."""
    best = -1
    bd = np.inf
    for q in range(act.shape[0]):
        k = act[q]
        d2 = gate(st, k, m, tp)
        if d2 >= 0.0 and d2 < bd:
            best = k
            bd = d2
    return best


@njit(cache=True)
def append(st, k, side, obs) -> None:
    """The end observation obs = (x, y, weight) into side ``side`` of track k (a ring of
    KEEP)."""
    E = st.end_obs
    EC = st.end_count
    pos = EC[k, side, 1]
    E[k, side, pos, 0] = obs[0]
    E[k, side, pos, 1] = obs[1]
    E[k, side, pos, 2] = obs[2]
    keep = E.shape[2]
    EC[k, side, 1] = (pos + 1) % keep
    EC[k, side, 0] = min(EC[k, side, 0] + 1, keep)


@njit(cache=True)
def extend(st, k, m, tp) -> None:
    """Endpoint update: the farthest pair of the projected ends (the paper's rule); the end
    observations are kept for the bounded estimate (inner per side, and the outer one when
    it lies on the line just beyond the inner one)."""
    F = st.floats
    st.ints[k, I_VERSION] += 1
    s = np.empty(4)
    s[0] = s_of(F, k, F[k, F_LO_X], F[k, F_LO_Y])
    s[1] = s_of(F, k, F[k, F_HI_X], F[k, F_HI_Y])
    s[2] = s_of(F, k, m[M_A_X], m[M_A_Y])
    s[3] = s_of(F, k, m[M_B_X], m[M_B_Y])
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
            qx, qy, w = m[M_A_X], m[M_A_Y], m[M_W_A]
            px, py, has_p = m[M_OA_X], m[M_OA_Y], m[M_HAS_OA] != 0.0
        else:
            qx, qy, w = m[M_B_X], m[M_B_Y], m[M_W_B]
            px, py, has_p = m[M_OB_X], m[M_OB_Y], m[M_HAS_OB] != 0.0
        sign = -1.0 if lo_side else 1.0
        append(st, k, INNER_LO if lo_side else INNER_HI, (qx, qy, w))
        if not has_p or _dist(F, k, px, py) > tol:
            continue
        g = sign * (s_of(F, k, px, py) - s_of(F, k, qx, qy))
        if 0.0 < g <= tp[0].bracket_max:
            append(st, k, MID_LO if lo_side else MID_HI, (px, py, w))


@njit(cache=True)
def normal_sigma(F, k) -> float:
    lo, hi = span(F, k)
    s = 0.5 * (lo + hi)
    return math.sqrt(max(s * s * F[k, F_P_AA] - 2.0 * s * F[k, F_P_AR] + F[k, F_P_RR], 0.0))


@njit(cache=True)
def confirm(st, k, tp) -> None:
    """Confirmed when seen in confirm_scans scans, with positive evidence and 1-sigma below
    the confirm thresholds."""
    F = st.floats
    I = st.ints  # noqa: E741
    if I[k, I_CONFIRMED] != 0 or I[k, I_KNOWN] != 0:
        return
    o = tp[0]
    if (I[k, I_N_SCANS] >= o.confirm_scans and F[k, F_EVIDENCE] > 0.0
            and math.sqrt(F[k, F_P_AA]) <= o.confirm_sigma_alpha
            and normal_sigma(F, k) <= o.confirm_sigma_rho):
        I[k, I_CONFIRMED] = 1


@njit(cache=True)
def init_track(st, k, m, tid, scan, tp) -> None:
    """A new track with id tid in slot k from measurement m, made in scan ``scan``; scan -1:
    a known mirror (confirmed, never seen; created -1)."""
    F = st.floats
    I = st.ints  # noqa: E741
    EC = st.end_count
    for c in range(F.shape[1]):
        F[k, c] = 0.0
    for c in range(I.shape[1]):
        I[k, c] = 0
    for sd in range(4):
        EC[k, sd, 0] = 0
        EC[k, sd, 1] = 0
        EC[k, sd, 2] = 0
    F[k, F_ALPHA] = m[M_ALPHA]
    F[k, F_RHO] = m[M_RHO]
    F[k, F_P_AA] = m[M_C_A]
    F[k, F_P_AR] = m[M_C_B]
    F[k, F_P_RR] = m[M_C_D]
    F[k, F_LO_X] = m[M_A_X]
    F[k, F_LO_Y] = m[M_A_Y]
    F[k, F_HI_X] = m[M_B_X]
    F[k, F_HI_Y] = m[M_B_Y]
    F[k, F_FIRST_STAMP] = m[M_STAMP]
    F[k, F_LAST_STAMP] = m[M_STAMP]
    I[k, I_ID] = tid
    I[k, I_ENDS_VERSION] = -1
    if scan < 0:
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
def new_track(st, k, m, tid, scan, tp) -> None:
    """Tracker._new: init, endpoint update, confirmation."""
    init_track(st, k, m, tid, scan, tp)
    extend(st, k, m, tp)
    confirm(st, k, tp)


@njit(cache=True)
def ekf_step(F, k, meas, prior, symmetric) -> bool:
    """The (alpha, rho) EKF update of row k (H = I) with the measurement meas = (a, r, ca,
    cb, cd) (the line and its covariance [[ca, cb], [cb, cd]]) and the prior covariance
    prior = (paa, par, prr); the off-diagonal of the posterior is the mean of both
    (``symmetric``) or its upper one. False (nothing changed) when S is singular."""
    a, r, ca, cb, cd = meas
    paa, par, prr = prior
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
def update_track(st, k, m, scan, tp) -> None:
    """The EKF update (H = I, after a little process noise: mirrors are static) of track k
    with its associated measurement m, then ends and confirmation; a second piece of the
    same mirror in the same scan updates the ends only."""
    F = st.floats
    I = st.ints  # noqa: E741
    o = tp[0]
    if I[k, I_LAST_SEEN] == scan:
        extend(st, k, m, tp)
        return
    prior = (F[k, F_P_AA] + o.q_aa, F[k, F_P_AR], F[k, F_P_RR] + o.q_rr)
    if ekf_step(F, k, flip(m, F[k, F_ALPHA]), prior, True):
        I[k, I_VERSION] += 1
    I[k, I_N_SCANS] += 1
    I[k, I_LAST_SEEN] = scan
    F[k, F_LAST_STAMP] = m[M_STAMP]
    F[k, F_EVIDENCE] = min(F[k, F_EVIDENCE] + o.evidence_hit, o.evidence_max)
    extend(st, k, m, tp)
    confirm(st, k, tp)


@njit(cache=True)
def update_rows(st, act, rows, first, stamp, scan, tp) -> int:
    """The measurements of a scan (rows of measurement.MEAS, from row ``first`` on; rows not
    finite are skipped) associated and applied in order. Stops at a row no track takes
    (returns its index: the caller makes a new track of it, see :func:`meas_from_row`) and
    returns len(rows) when all are done. The measurement is built in st.scratch."""
    m = st.scratch
    for q in range(first, rows.shape[0]):
        if rows[q, R_FINITE] == 0.0:
            continue
        meas_from_row(rows[q], stamp, m)
        k = associate(st, act, m, tp)
        if k < 0:
            return q
        update_track(st, k, m, scan, tp)
    return rows.shape[0]


@njit(cache=True)
def meas_from_row(row, stamp, m) -> None:
    """A measurement row (measurement.MEAS) as a measurement m (MCOLS): the line and its
    covariance, the inner ends qa, qb and the outer ends p_i, p_j (both present), stamp,
    score, end weights."""
    for c in range(5):  # alpha, rho, cov_aa, cov_ar, cov_rr
        m[M_ALPHA + c] = row[R_ALPHA + c]
    for c in range(8):  # qa, qb, pi, pj (x, y each)
        m[M_A_X + c] = row[R_QA_X + c]
    m[M_HAS_OA] = 1.0
    m[M_HAS_OB] = 1.0
    m[M_STAMP] = stamp
    m[M_SCORE] = row[R_SCORE]
    m[M_W_A] = row[R_W_A]
    m[M_W_B] = row[R_W_B]


@njit(cache=True)
def grow(st, k, g, tp) -> None:
    """Beams verified one by one beside one end of track k (growth row g, growth.GROW_ROW:
    side +1 hi, -1 lo): the mirror reaches the inner point; the outer one (on the line, when
    there is one) is where a wall returned the beam after them."""
    F = st.floats
    st.ints[k, I_VERSION] += 1
    side = g[G_SIDE]
    w = g[G_WEIGHT]
    s_in = s_of(F, k, g[G_INNER_X], g[G_INNER_Y])
    lo, hi = span(F, k)
    px, py = point(F, k, s_in)
    if side > 0:
        append(st, k, INNER_HI, (px, py, w))
        if s_in > hi:
            F[k, F_HI_X] = px
            F[k, F_HI_Y] = py
        lst = MID_HI
    else:
        append(st, k, INNER_LO, (px, py, w))
        if s_in < lo:
            F[k, F_LO_X] = px
            F[k, F_LO_Y] = py
        lst = MID_LO
    ox = g[G_OUTER_X]
    oy = g[G_OUTER_Y]
    if g[G_HAS_OUTER] != 0.0 and _dist(F, k, ox, oy) <= tp[0].segment_tol:
        d = side * (s_of(F, k, ox, oy) - s_in)
        if 0.0 < d <= tp[0].bracket_max:
            append(st, k, lst, (ox, oy, w))


@njit(cache=True)
def grow_all(st, act, rows, tp) -> None:
    """:func:`grow` for the rows of growth.grow_out (per track of act and side) that grew."""
    for row in range(min(rows.shape[0], 2 * act.shape[0])):
        if rows[row, G_GREW] == 0.0:
            continue
        grow(st, act[row // 2], rows[row], tp)
