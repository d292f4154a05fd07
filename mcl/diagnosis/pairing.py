"""Pairing a real recording with the user's simulator recording: the two scanners' bearings
matched (resampled to the real bearings, or refused with the reason) and every real scan
paired with a simulator scan, by stamp when the runs share the timing, else by nearest pose
(pairs farther apart than the tolerances are dropped and counted)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import RecordingError, TrajectoryError
from .residuals import Observations

#: pose pairing: a pair farther apart than this is dropped (and counted)
POSE_TOL_M = 0.10
POSE_TOL_RAD = math.radians(5.0)
#: weight of the heading in the pose distance of the nearest-pose search (m per rad)
HEADING_M_PER_RAD = 0.3
#: the common field of view must hold at least this share of the real scanner's beams
MIN_COMMON_FOV = 0.5
MIN_PAIRS = 10


# -- the two scanners ------------------------------------------------------------------------
@dataclass
class BeamMap:
    """Real beam i is compared with simulator beam ``sim_index[i]`` where ``valid[i]``."""

    sim_index: np.ndarray
    valid: np.ndarray
    resampled: bool
    note: str = ""


def _fov(b: np.ndarray) -> str:
    return f"{len(b)} beams over {math.degrees(b[-1] - b[0]):.1f} deg " \
           f"({math.degrees(b[0]):.1f} .. {math.degrees(b[-1]):.1f} deg)"


def match_bearings(real_b: np.ndarray, sim_b: np.ndarray) -> BeamMap:
    """The real bearings paired with the simulator's: one to one when the scanners agree,
    else each real beam with the simulator's nearest bearing within half its increment
    (resampling to the real bearings). RecordingError naming both scanners when the common
    field of view holds under ``MIN_COMMON_FOV`` of the real beams or the simulator's beams
    are more than 4 times coarser."""
    real_b, sim_b = np.asarray(real_b, float), np.asarray(sim_b, float)
    n = real_b.size
    if sim_b.size == n and np.allclose(real_b, sim_b, atol=1e-6):
        return BeamMap(np.arange(n), np.ones(n, bool), False)
    inc_r = float(np.median(np.abs(np.diff(real_b)))) if n > 1 else 0.0
    inc_s = float(np.median(np.abs(np.diff(sim_b)))) if sim_b.size > 1 else 0.0
    why = (f"the scanners differ: real {_fov(real_b)}, simulator {_fov(sim_b)}")
    if inc_s <= 0 or inc_r <= 0 or inc_s > 4.0 * inc_r:
        raise RecordingError(f"{why}; the simulator's beams are too coarse to resample to the "
                             f"real bearings (set your simulated lidar to the real one's "
                             f"beam count and field of view)")
    order = np.argsort(sim_b)
    sb = sim_b[order]
    k = np.clip(np.searchsorted(sb, real_b), 1, sb.size - 1)
    left, right = sb[k - 1], sb[k]
    pick = np.where(np.abs(real_b - left) <= np.abs(right - real_b), k - 1, k)
    d = np.abs(sb[pick] - real_b)
    valid = d <= 0.5 * inc_s + 1e-9
    if valid.mean() < MIN_COMMON_FOV:
        raise RecordingError(f"{why}; their common field of view holds only "
                             f"{100 * valid.mean():.0f} % of the real beams (need "
                             f"{100 * MIN_COMMON_FOV:.0f} %)")
    return BeamMap(order[pick], valid, True,
                   f"{why}: the simulator's scans were resampled to the real bearings "
                   f"(nearest bearing, {int(valid.sum())} of {n} real beams in the common "
                   f"field of view)")


# -- pairing ---------------------------------------------------------------------------------
@dataclass
class Pairing:
    """Real scan ``real[i]`` (index into the real observations) with simulator scan
    ``sim[i]``; ``gap_m`` / ``gap_rad``: their base pose difference."""

    mode: str
    real: np.ndarray
    sim: np.ndarray
    gap_m: np.ndarray
    gap_rad: np.ndarray
    dropped: int
    candidates: int
    notes: list = field(default_factory=list)
    real_stamps: np.ndarray | None = None
    sim_stamps: np.ndarray | None = None

    def summary(self) -> dict:
        g = self.gap_m
        return {"mode": self.mode, "pairs": int(self.real.size), "dropped": self.dropped,
                "real_scans": self.candidates,
                "tolerance_m": POSE_TOL_M, "tolerance_rad": POSE_TOL_RAD,
                "gap_m_median": float(np.median(g)) if g.size else float("nan"),
                "gap_m_max": float(np.max(g)) if g.size else float("nan"),
                "gap_rad_median": float(np.median(self.gap_rad)) if g.size else float("nan"),
                "gap_rad_max": float(np.max(self.gap_rad)) if g.size else float("nan"),
                "per_pair": [{"real_stamp": float(t), "sim_stamp": float(u), "gap_m": float(a),
                              "gap_rad": float(b)} for t, u, a, b in
                             zip(self.real_stamps, self.sim_stamps, self.gap_m, self.gap_rad)]}


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def stamps_overlap(real: Observations, sim: Observations) -> bool:
    """Whether the two recordings share their timing: at least MIN_PAIRS real scans lie in
    the simulator recording's time span."""
    t0, t1 = sim.stamps[0], sim.stamps[-1]
    return int(np.sum((real.stamps >= t0) & (real.stamps <= t1))) >= MIN_PAIRS


def pair_scans(real: Observations, sim: Observations, mode: str | None = None) -> Pairing:
    """Pair every real scan with a simulator scan: ``"stamp"`` the nearest stamp within half
    a scan period, ``"pose"`` the nearest base pose (position plus ``HEADING_M_PER_RAD`` times
    heading). ``None``: by stamp when the stamps overlap and the paired poses agree, else by
    pose. Pairs whose poses differ by more than ``POSE_TOL_M`` / ``POSE_TOL_RAD`` are dropped
    and counted. TrajectoryError when the recordings share no time (``"stamp"``) or fewer
    than MIN_PAIRS pairs remain (they do not overlap in space)."""
    if mode not in (None, "stamp", "pose"):
        raise ValueError(f"pairing mode {mode!r}: stamp or pose")
    pr = real.poses_at(real.stamps)
    ps = sim.poses_at(sim.stamps)
    notes: list = []
    if mode is None:
        if stamps_overlap(real, sim):
            try:
                p = pair_scans(real, sim, "stamp")
                n_ok = p.real.size
            except TrajectoryError:
                p, n_ok = None, 0
            if p is not None and n_ok >= max(MIN_PAIRS, 0.5 * p.candidates):
                return p
            notes.append(f"the stamps overlap but only {n_ok} of {real.n_scans} real "
                         f"scans have a simulator scan at the same time within "
                         f"{POSE_TOL_M:.2f} m / {math.degrees(POSE_TOL_RAD):.0f} deg of its "
                         f"pose: paired by nearest pose instead")
        else:
            notes.append("the stamps do not overlap: paired by nearest pose")
        mode = "pose"
    if mode == "stamp":
        if not stamps_overlap(real, sim):
            raise TrajectoryError(
                f"the recordings do not overlap in time: real {real.stamps[0]:.3f} .. "
                f"{real.stamps[-1]:.3f} s, simulator {sim.stamps[0]:.3f} .. "
                f"{sim.stamps[-1]:.3f} s (pair by pose with --pair pose)")
        period = float(np.median(np.diff(sim.stamps))) if sim.n_scans > 1 else 0.1
        k = np.clip(np.searchsorted(sim.stamps, real.stamps), 1, sim.n_scans - 1)
        j = np.where(np.abs(real.stamps - sim.stamps[k - 1]) <= np.abs(sim.stamps[k]
                                                                          - real.stamps),
                     k - 1, k)
        ok_t = np.abs(sim.stamps[j] - real.stamps) <= 0.5 * period + 1e-6
    else:
        d = (np.hypot(pr[:, None, 0] - ps[None, :, 0], pr[:, None, 1] - ps[None, :, 1])
             + HEADING_M_PER_RAD * np.abs(_wrap(pr[:, None, 2] - ps[None, :, 2])))
        j = np.argmin(d, axis=1)
        ok_t = np.ones(real.n_scans, bool)
    gap_m = np.hypot(pr[:, 0] - ps[j, 0], pr[:, 1] - ps[j, 1])
    gap_r = np.abs(_wrap(pr[:, 2] - ps[j, 2]))
    ok = ok_t & (gap_m <= POSE_TOL_M) & (gap_r <= POSE_TOL_RAD)
    idx = np.flatnonzero(ok)
    p = Pairing(mode, idx, j[idx], gap_m[idx], gap_r[idx], int(real.n_scans - idx.size),
                real.n_scans, notes, real.stamps[idx], sim.stamps[j[idx]])
    if mode == "pose" and idx.size < MIN_PAIRS:
        raise TrajectoryError(
            f"the recordings do not overlap in space: only {idx.size} of {real.n_scans} real "
            f"scans have a simulator scan within {POSE_TOL_M:.2f} m and "
            f"{math.degrees(POSE_TOL_RAD):.0f} deg of their pose (median gap "
            f"{float(np.median(gap_m)):.2f} m); need {MIN_PAIRS}")
    if mode == "stamp" and idx.size < MIN_PAIRS:
        raise TrajectoryError(
            f"the recordings share their timing but not their route: only {idx.size} of "
            f"{int(ok_t.sum())} scans at the same time are within {POSE_TOL_M:.2f} m / "
            f"{math.degrees(POSE_TOL_RAD):.0f} deg of each other (median gap "
            f"{float(np.median(gap_m[ok_t])) if ok_t.any() else float('nan'):.2f} m); "
            f"pair by pose with --pair pose")
    if p.dropped:
        p.notes.append(f"{p.dropped} of {real.n_scans} real scans had no simulator scan within "
                       f"{POSE_TOL_M:.2f} m / {math.degrees(POSE_TOL_RAD):.0f} deg"
                       + (" at the same time" if mode == "stamp" else "")
                       + " and were left out of the beam-by-beam comparison")
    return p
