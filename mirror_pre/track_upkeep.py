"""numba kernels of the tracks' upkeep (method steps 4 and 5 around the measurements,
:mod:`mirror_pre.tracking` says what they mean), on the store ``st`` (bundles.TrackStore) of
:mod:`mirror_pre.track_kernels` (its layout, the columns F_* and I_*, is described there);
the endpoint rule (``tp[0].bounded``) and the fold margin are tracker options:

* :func:`ends` (and :func:`end_estimate`): a track's endpoint estimates, cached in the store;
* :func:`segments`, :func:`scan_tracks`, :func:`fold_segments`: the tracks' segments (map
  frame, in a scan's robot frame, to fold with);
* :func:`surface`: surface evidence against a track (a wall, not a mirror);
* :func:`merge` (:func:`fuse`): tracks that became the same mirror;
* :func:`removable`, :func:`n_confirmed`: removal and the confirmed count.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .common import segs_to_robot_into
from .endpoints import EndOptions, EndSightings, robust_end_ordered
from .track_kernels import (
    F_ALPHA,
    F_B1_X,
    F_B1_Y,
    F_B2_X,
    F_B2_Y,
    F_EVIDENCE,
    F_FIRST_STAMP,
    F_HI_X,
    F_HI_Y,
    F_LAST_STAMP,
    F_LO_X,
    F_LO_Y,
    F_P_AA,
    F_P_AR,
    F_P_RR,
    I_CONFIRMED,
    I_ENDS_VERSION,
    I_ID,
    I_KNOWN,
    I_LAST_SEEN,
    I_N_SCANS,
    I_SURFACE_SCANS,
    I_VERSION,
    INNER_HI,
    INNER_LO,
    M_HAS_OA,
    M_HAS_OB,
    M_SCORE,
    M_STAMP,
    M_W_A,
    M_W_B,
    MID_HI,
    MID_LO,
    NM,
    append,
    confirm,
    ekf_step,
    extend,
    flip,
    gate,
    point,
    s_of,
    span,
)


@njit(cache=True)
def end_estimate(st, k, hi, fallback, tp) -> float:
    """One bounded end of track k (the hi side, else the lo one) along the line's tangent
    from its inner and outer end observations (endpoints.robust_end_ordered: their order is
    kept in st.end_order between calls); ``fallback`` (the inner extreme) without any."""
    E = st.end_obs
    EC = st.end_count
    inner = INNER_HI if hi else INNER_LO
    outer = MID_HI if hi else MID_LO
    nq = EC[k, inner, 0]
    if nq == 0:
        return fallback
    npp = EC[k, outer, 0]
    a = st.floats[k, F_ALPHA]
    o = tp[0]
    v = robust_end_ordered(
        EndSightings(E[k, inner, :nq], st.end_order[k, inner], EC[k, inner, 2]),
        EndSightings(E[k, outer, :npp], st.end_order[k, outer], EC[k, outer, 2]),
        (-math.sin(a), math.cos(a), 1.0 if hi else -1.0), fallback,
        EndOptions(int(o.robust_k), o.mid_near, o.end_good, o.end_quality))
    EC[k, inner, 2] = nq
    EC[k, outer, 2] = npp
    return v


@njit(cache=True)
def ends(st, k, tp):
    """The endpoint estimates (x1, y1, x2, y2) on the current line: with ``tp[0].bounded``
    where the sightings' brackets balance (endpoints.robust_end, on the end observations kept
    sorted between calls; cached in the store until the next change), else the farthest pair
    (the inner extremes)."""
    F = st.floats
    I = st.ints  # noqa: E741
    s_lo, s_hi = span(F, k)
    if tp[0].bounded == 0.0:
        x1, y1 = point(F, k, s_lo)
        x2, y2 = point(F, k, s_hi)
        return x1, y1, x2, y2
    if I[k, I_ENDS_VERSION] != I[k, I_VERSION]:
        lo = -end_estimate(st, k, False, -s_lo, tp)
        hi = end_estimate(st, k, True, s_hi, tp)
        F[k, F_B1_X], F[k, F_B1_Y] = point(F, k, lo)
        F[k, F_B2_X], F[k, F_B2_Y] = point(F, k, hi)
        I[k, I_ENDS_VERSION] = I[k, I_VERSION]
    return F[k, F_B1_X], F[k, F_B1_Y], F[k, F_B2_X], F[k, F_B2_Y]


@njit(cache=True)
def segments(st, act, which, scan, tp, out) -> int:
    """Map-frame segments (x1, y1, x2, y2) into ``out`` of the tracks of act: which 0 all, 1
    confirmed (or known), 2 to fold (those and the unconfirmed ones seen in fold_min_scans
    scans, the last at most 2 scans before ``scan``). Returns how many."""
    I = st.ints  # noqa: E741
    m = 0
    kf = tp[0].fold_min_scans
    for q in range(act.shape[0]):
        k = act[q]
        conf = I[k, I_CONFIRMED] != 0 or I[k, I_KNOWN] != 0
        if which == 1 and not conf:
            continue
        if which == 2 and not (conf or (kf > 0 and I[k, I_N_SCANS] >= kf
                                        and scan - I[k, I_LAST_SEEN] <= 2)):
            continue
        x1, y1, x2, y2 = ends(st, k, tp)
        out[m, 0] = x1
        out[m, 1] = y1
        out[m, 2] = x2
        out[m, 3] = y2
        m += 1
    return m


@njit(cache=True)
def scan_tracks(st, act, scan, tp, pose, out) -> None:
    """At the start of a scan, into ``out`` (bundles.TrackLines, a row per track of act):
    every track's segment in the robot frame of ``pose``, whether it is confirmed (or known)
    and whether it skips its measurement this scan (mature tracks, measure_every)."""
    I = st.ints  # noqa: E741
    segs = out.segs
    conf = out.confirmed
    skip = out.skip
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    for q in range(act.shape[0]):
        k = act[q]
        x1, y1, x2, y2 = ends(st, k, tp)
        for e in range(2):
            dx = (x1 if e == 0 else x2) - pose[0]
            dy = (y1 if e == 0 else y2) - pose[1]
            segs[q, 2 * e] = c * dx + s * dy
            segs[q, 2 * e + 1] = -s * dx + c * dy
        cf = I[k, I_CONFIRMED] != 0 or I[k, I_KNOWN] != 0
        conf[q] = cf
        every = int(tp[0].measure_every)
        skip[q] = (every > 1 and cf and I[k, I_N_SCANS] >= tp[0].mature_scans
                   and (scan + I[k, I_ID]) % every != 0)


@njit(cache=True)
def surface(F, I, act, surf, thru, tp) -> None:  # noqa: E741
    """Surface evidence: a track whose surface this scan's beams returned from (at least 5,
    more than twice those that passed it) loses evidence_miss (a wall, not a mirror). (F, I:
    the store's floats and ints; the kernels called from Python once per scan that read no
    more take those two arrays, cheaper to dispatch than the store's structref.)"""
    for q in range(act.shape[0]):
        if surf[q] >= 5 and surf[q] > 2 * thru[q]:
            k = act[q]
            I[k, I_SURFACE_SCANS] += 1
            F[k, F_EVIDENCE] = max(F[k, F_EVIDENCE] - tp[0].evidence_miss, -1e9)


@njit(cache=True, inline="always")
def line_as_measurement(F, kb, m) -> None:
    """Track kb's line, covariance and ends (F[kb, 0:9]) into the measurement row m."""
    for q in range(9):
        m[q] = F[kb, q]


@njit(cache=True)
def fuse(st, ka, kb, tp, m) -> None:
    """Merge track kb into ka: kb's line as a measurement of ka (no process noise), its ends
    and end observations, counts, stamps, evidence, flags. ``m``: (NM,) with kb's line in
    m[0:9] (line_as_measurement, as merge gated it)."""
    F = st.floats
    I = st.ints  # noqa: E741
    E = st.end_obs
    EC = st.end_count
    m[M_HAS_OA] = 0.0
    m[M_HAS_OB] = 0.0
    m[M_STAMP] = 0.0
    m[M_SCORE] = 0.0
    m[M_W_A] = 1.0
    m[M_W_B] = 1.0
    ekf_step(F, ka, flip(m, F[ka, F_ALPHA]), (F[ka, F_P_AA], F[ka, F_P_AR], F[ka, F_P_RR]),
             False)
    extend(st, ka, m, tp)
    # kb's sides may be the other way round along ka's line
    same = (s_of(F, ka, F[kb, F_HI_X], F[kb, F_HI_Y])
            - s_of(F, ka, F[kb, F_LO_X], F[kb, F_LO_Y])) >= 0.0
    for sd in range(4):
        src = sd
        if not same:
            src = sd ^ 1  # lo <-> hi
        nsrc = EC[kb, src, 0]
        for a in range(nsrc):
            append(st, ka, sd, (E[kb, src, a, 0], E[kb, src, a, 1], E[kb, src, a, 2]))
    I[ka, I_VERSION] += 1
    I[ka, I_N_SCANS] += I[kb, I_N_SCANS]
    I[ka, I_LAST_SEEN] = max(I[ka, I_LAST_SEEN], I[kb, I_LAST_SEEN])
    F[ka, F_FIRST_STAMP] = min(F[ka, F_FIRST_STAMP], F[kb, F_FIRST_STAMP])
    F[ka, F_LAST_STAMP] = max(F[ka, F_LAST_STAMP], F[kb, F_LAST_STAMP])
    F[ka, F_EVIDENCE] = min(max(F[ka, F_EVIDENCE], F[kb, F_EVIDENCE]), tp[0].evidence_max)
    I[ka, I_CONFIRMED] = 1 if (I[ka, I_CONFIRMED] != 0 or I[kb, I_CONFIRMED] != 0) else 0
    I[ka, I_KNOWN] = 1 if (I[ka, I_KNOWN] != 0 or I[kb, I_KNOWN] != 0) else 0
    confirm(st, ka, tp)


@njit(cache=True)
def merge(st, act, tp, gone) -> int:
    """Tracks that became the same mirror are merged, in list order: each track takes the
    later ones that pass its gate (their line and ends as a measurement) and is checked
    again after a merge. ``gone[q]``: track act[q] was merged into an earlier one. Returns
    how many."""
    nt = act.shape[0]
    m = np.zeros(NM)
    for q in range(nt):
        gone[q] = False
    ng = 0
    i = 0
    while i < nt:
        if gone[i]:
            i += 1
            continue
        ka = act[i]
        merged = False
        for j in range(i + 1, nt):
            if gone[j]:
                continue
            kb = act[j]
            line_as_measurement(st.floats, kb, m)
            if gate(st, ka, m, tp) >= 0.0:
                fuse(st, ka, kb, tp, m)
                gone[j] = True
                ng += 1
                merged = True
        if not merged:
            i += 1
    return ng


@njit(cache=True)
def removable(F, I, act, scan, tp, out) -> int:  # noqa: E741
    """Tracks to remove (out[q]): lost their evidence (not known), unconfirmed and not seen
    for drop_after_scans, or unconfirmed after 4 x confirm_scans sightings (F, I: as for
    :func:`surface`). Returns how many."""
    cnt = 0
    for q in range(act.shape[0]):
        k = act[q]
        soft = I[k, I_CONFIRMED] == 0 and I[k, I_KNOWN] == 0
        stale = soft and scan - I[k, I_LAST_SEEN] > tp[0].drop_after_scans
        uncertain = soft and I[k, I_N_SCANS] >= 4 * max(tp[0].confirm_scans, 1.0)
        lost = F[k, F_EVIDENCE] < tp[0].evidence_min and I[k, I_KNOWN] == 0
        out[q] = stale or uncertain or lost
        if out[q]:
            cnt += 1
    return cnt


@njit(cache=True)
def fold_segments(st, act, scan, tp, pose, extra, out) -> int:
    """The segments to fold with, robot frame of ``pose``: the tracks to fold (segments
    which 2), each extended by tp[0].end_margin at both ends, then the rows of ``extra``
    (robot frame already: the gaps verified in this scan). Returns how many rows of
    ``out``."""
    m = segments(st, act, 2, scan, tp, out)
    segs_to_robot_into(out, m, pose, tp[0].end_margin, out)
    for q in range(extra.shape[0]):
        for e in range(4):
            out[m, e] = extra[q, e]
        m += 1
    return m


@njit(cache=True)
def n_confirmed(I, act) -> int:  # noqa: E741
    """Tracks of act that are confirmed or known (I: the store's ints)."""
    cnt = 0
    for q in range(act.shape[0]):
        k = act[q]
        if I[k, I_CONFIRMED] != 0 or I[k, I_KNOWN] != 0:
            cnt += 1
    return cnt
