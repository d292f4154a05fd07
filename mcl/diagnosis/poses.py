"""Reference poses at the scans: sparse anchors filled in along the odometry.

A reference trajectory (GMapping poses of the radish logs, a motion-capture track) may hold
one pose every few scans or seconds: intel's has 910 poses for 12019 scans, 3.4 s apart
(median). Interpolated straight, the poses between two anchors cut every corner the robot
drove and turn it at a constant rate: a scan taken in the middle of a turn is simulated
decimetres and degrees off, which reads as sensor noise of decimetres, hides a laser yaw
offset and smears a mirror's persistent cluster.

The odometry is the robot's own record of the path between the anchors, accurate over short
stretches. :func:`along_odometry` composes its increments from each anchor and distributes
the closure error at the next anchor over the increments between them, so the path meets both
anchors exactly:

- heading: the error ``dyaw = yaw_{k+1} - (yaw_k + sum of the odometry's turns)`` is added
  in shares proportional to each increment's weight ``|dtheta| + YAW_PER_M |ds| + YAW_PER_S
  dt`` (odometry heading errors grow with turning, a little with distance, and a relocalized
  anchor may jump while the robot stands);
- position: the increments are composed with the corrected headings, and the remaining
  position error at the next anchor is added in shares of the distance driven (``|ds| +
  POS_PER_S dt``).

:func:`scan_poses` decides when to do so (``mode="auto"``: the reference is sparser than the
scans, by ``SPARSE_RATIO``, and the recording has odometry) and returns the trajectory the
diagnosis simulates with, at the scan stamps and the anchors.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import TrajectoryError

YAW_PER_M = 0.1  # heading-error weight per metre driven, rad/m, against |dtheta|
YAW_PER_S = 0.01  # ... per second elapsed, rad/s
POS_PER_S = 0.01  # position-error weight per second elapsed, m/s, against |ds|
SPARSE_RATIO = 1.5  # reference spacing over scan spacing (medians) from which it is sparse
MODES = ("auto", "odometry", "linear")


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def _odom_at(t: np.ndarray, odom_t: np.ndarray, odom_p: np.ndarray) -> np.ndarray:
    """Odometry poses at times ``t`` (linear between samples, clamped at the ends)."""
    yaw = np.unwrap(odom_p[:, 2])
    return np.column_stack([np.interp(t, odom_t, odom_p[:, 0]),
                            np.interp(t, odom_t, odom_p[:, 1]), np.interp(t, odom_t, yaw)])


def along_odometry(anchor_t, anchor_p, t, odom_t, odom_p) -> np.ndarray:
    """Base poses (len(t), 3) at times ``t`` inside the anchors' span, along the odometry
    (``odom_t`` increasing, ``odom_p`` (n, 3) in the odometry frame), meeting every anchor
    (``anchor_t`` increasing, ``anchor_p`` (k, 3) map frame) exactly (module docstring).
    Times outside the span are clamped to the first / last anchor."""
    at = np.asarray(anchor_t, np.float64)
    ap = np.asarray(anchor_p, np.float64)
    t = np.asarray(t, np.float64)
    ot = np.asarray(odom_t, np.float64)
    op = np.asarray(odom_p, np.float64)
    if at.size < 2 or ot.size < 2:
        raise TrajectoryError("interpolating along the odometry needs two anchors and two "
                              "odometry poses")
    if not (np.all(np.diff(at) > 0) and np.all(np.diff(ot) > 0)):
        raise TrajectoryError("anchor and odometry stamps must be strictly increasing")
    if not (np.isfinite(ap).all() and np.isfinite(op).all()):
        raise TrajectoryError("anchor or odometry poses are not finite")
    out = np.empty((t.size, 3))
    tc = np.clip(t, at[0], at[-1])
    seg = np.clip(np.searchsorted(at, tc, side="right") - 1, 0, at.size - 2)
    order = np.argsort(tc, kind="stable")
    for k in np.unique(seg):
        q = order[seg[order] == k]  # the times of interval k, in time order
        tau = np.concatenate([[at[k]], tc[q], [at[k + 1]]])
        o = _odom_at(tau, ot, op)
        d = np.diff(o, axis=0)
        c0 = np.cos(o[:-1, 2])
        s0 = np.sin(o[:-1, 2])
        # increments in the robot frame at their start
        lx, ly = c0 * d[:, 0] + s0 * d[:, 1], -s0 * d[:, 0] + c0 * d[:, 1]
        dth = d[:, 2]
        dt = np.diff(tau)
        ds = np.hypot(lx, ly)
        a0, a1 = ap[k], ap[k + 1]
        dyaw = float(_wrap(a1[2] - (a0[2] + dth.sum())))
        wy = np.abs(dth) + YAW_PER_M * ds + YAW_PER_S * dt
        cy = np.concatenate([[0.0], np.cumsum(wy)])
        cy = cy / cy[-1] if cy[-1] > 0 else np.linspace(0.0, 1.0, cy.size)
        yaw = a0[2] + np.concatenate([[0.0], np.cumsum(dth)]) + dyaw * cy
        # compose the increments with the heading at the middle of each (corrected)
        ym = 0.5 * (yaw[:-1] + yaw[1:]) - 0.5 * dth
        px = a0[0] + np.concatenate([[0.0], np.cumsum(np.cos(ym) * lx - np.sin(ym) * ly)])
        py = a0[1] + np.concatenate([[0.0], np.cumsum(np.sin(ym) * lx + np.cos(ym) * ly)])
        wp = ds + POS_PER_S * dt
        cp = np.concatenate([[0.0], np.cumsum(wp)])
        cp = cp / cp[-1] if cp[-1] > 0 else np.linspace(0.0, 1.0, cp.size)
        px += (a1[0] - px[-1]) * cp
        py += (a1[1] - py[-1]) * cp
        out[q] = np.column_stack([px[1:-1], py[1:-1], yaw[1:-1]])
    out[:, 2] = _wrap(out[:, 2])
    return out


def spacing(stamps: np.ndarray) -> float:
    """Median spacing (s) of increasing stamps (inf for fewer than two)."""
    st = np.asarray(stamps, np.float64)
    return float(np.median(np.diff(st))) if st.size >= 2 else float("inf")


def scan_poses(ref_t, ref_p, scan_t, odom_p, mode: str = "auto"
               ) -> tuple[np.ndarray, np.ndarray, str | None]:
    """(stamps, poses, note) of the trajectory to simulate the scans at: the reference
    itself (``mode="linear"``, or ``"auto"`` when it is about as dense as the scans or there
    is no odometry, ``odom_p`` None) or the reference's poses with the scans' poses between
    them along the odometry (:func:`along_odometry`; the scans' own stamps, within the
    reference's span). ``note``: a sentence for the diagnosis's notes, None when the
    reference was taken as it is without remark."""
    if mode not in MODES:
        raise TrajectoryError(f"pose interpolation {mode!r}: choose one of {', '.join(MODES)}")
    ref_t = np.asarray(ref_t, np.float64)
    ref_p = np.asarray(ref_p, np.float64)
    scan_t = np.asarray(scan_t, np.float64)
    ds_ref, ds_scan = spacing(ref_t), spacing(scan_t)
    sparse = ds_ref > SPARSE_RATIO * ds_scan
    n_in = int(((ref_t >= scan_t[0]) & (ref_t <= scan_t[-1])).sum()) if scan_t.size else 0
    desc = (f"{n_in} reference poses over the {scan_t.size} scans' time span, {ds_ref:.2f} s "
            f"apart (median; scans {ds_scan:.2f} s)")
    if mode == "linear" or (mode == "auto" and not sparse):
        note = (f"{desc}: poses between them interpolated straight" if sparse else None)
        return ref_t, ref_p, note
    if odom_p is None:
        if mode == "odometry":
            raise TrajectoryError("pose interpolation 'odometry' needs a recording with "
                                  "odometry")
        return ref_t, ref_p, (f"{desc}: the recording has no odometry, so the poses between "
                              f"them are interpolated straight")
    ok = np.isfinite(np.asarray(odom_p, np.float64)).all(axis=1)
    ot, op = scan_t[ok], np.asarray(odom_p, np.float64)[ok]
    keep = np.concatenate([[True], np.diff(ot) > 0])
    ot, op = ot[keep], op[keep]
    inside = (scan_t > ref_t[0]) & (scan_t < ref_t[-1])
    extra = scan_t[inside]
    extra = extra[~np.isin(extra, ref_t)]
    p = along_odometry(ref_t, ref_p, extra, ot, op)
    t_all = np.concatenate([ref_t, extra])
    p_all = np.concatenate([ref_p, p])
    o = np.argsort(t_all, kind="stable")
    return t_all[o], p_all[o], (f"{desc}: the poses of the scans between them follow the "
                                f"odometry, its drift between each pair distributed along the "
                                f"way (mcl.diagnosis.poses)")


__all__ = ["along_odometry", "scan_poses", "spacing", "MODES"]
