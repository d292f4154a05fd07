"""When does another place fit a scan clearly better than the estimate? The margins and wins
the health monitor (mcl.health) judges a probe's matches by, and the constants they use."""

from __future__ import annotations

import math

import numpy as np

from .beams import BeamSet
from .config import HealthConfig
from .scanfit import Probe
from .types import Pose2D

__all__ = ["ALT_SEP", "EVIDENCE_DRIFT", "EVIDENCE_SUM", "JUMP_AGREE", "JUMP_WINDOW",
           "LEVEL_LEAD", "MAX_ALTS", "NARROW_MIN", "alternatives", "better", "elsewhere",
           "level_win", "margin"]

# A narrow win: a probe's match at least NARROW_MIN better than near the estimate (and at
# least fit_ok itself) but not by the margin is followed too, its lead (match fit less the
# best fit near the estimate, at most probe_margin, less EVIDENCE_DRIFT) summed over the
# scans, at least probe_min_dist m away; lost when the sum
# reaches EVIDENCE_SUM (confirm_after s, confirm_scans scans at least), dropped when the sum
# or the lead turns negative. A kidnap along a corridor leaves the estimate fitting
# 0.90-0.93 and the true place 1.0, less than the margin on any one scan but on every
# scan; the places that outscore a correct pose on intel's map (0.93-0.95 vs 0.85-0.88)
# do so for a few scans. Only while the scan fits at least fit_ok near the estimate (the
# margin's floor, probe_margin, is what stops a clear win there; below it half the misfit
# is the margin): among people a place 14 m away fitting 0.85 vs 0.72-0.77 at the true
# pose led for 0.8 s.
NARROW_MIN, EVIDENCE_DRIFT, EVIDENCE_SUM = 0.04, 0.02, 0.5
# Another place must fit better by max(probe_margin, MISFIT_SHARE * (1 - fit)).
MISFIT_SHARE = 0.5
# A better match being confirmed: at most MAX_ALTS distinct ones (ALT_SEP m / rad apart)
# followed, each moved per scan to the best of its ALT_STEP neighbours (m, m, rad).
MAX_ALTS, ALT_SEP = 4, 0.5
# A scan that agrees with the previous one (moved by the odometry) below JUMP_AGREE jumped
# (scanfit.ScanAgreement: 0.48-1.0 on fr079, intel and among people, 0.0-0.35 at most kidnap
# splices). For JUMP_WINDOW s after it a suspect streak probes from lost_min_scans scans on
# (not lost_after s: intel's bursts), and a match at least probe_min_dist away that fits like
# a correct pose here (at least fit_ok and the level's lower bound fit_low) while nothing
# near the estimate does (its fit and the probe's local fit below fit_low), by LEVEL_LEAD,
# is lost at once; on the scans that follow, such a lead counts as a clear win.
JUMP_AGREE, JUMP_WINDOW, LEVEL_LEAD = 0.45, 3.0, 0.05


def margin(cfg: HealthConfig, f: float) -> float:
    """How much better than fit f another place must fit: probe_margin, or half the
    misfit 1 - f when that is more (it must explain at least half of the beams that do
    not fit at the estimate: people in a crowd misfit at every pose; measured, a quarter
    gave a false lost among people, 0.80 vs 0.67 1.5 m away)."""
    return max(cfg.probe_margin, MISFIT_SHARE * (1.0 - f))


def better(cfg: HealthConfig, alt_fit: float, fit: float) -> bool:
    """alt_fit beats fit by margin(fit) (and fits at least fit_lost)."""
    if not math.isfinite(alt_fit) or alt_fit < cfg.fit_lost:
        return False
    f = fit if math.isfinite(fit) else 0.0
    return alt_fit >= f + margin(cfg, f)


def level_win(cfg: HealthConfig, low: float, alt_fit: float, near: float) -> bool:
    """alt_fit is what a correct pose gives here (at least fit_ok and ``low``, the
    running level's lower bound) and beats ``near`` (the best near the estimate, below
    ``low``) by LEVEL_LEAD."""
    return (math.isfinite(low) and math.isfinite(alt_fit) and math.isfinite(near)
            and alt_fit >= max(cfg.fit_ok, low) and near < low
            and alt_fit - near >= LEVEL_LEAD)


def elsewhere(cfg: HealthConfig, pose: Pose2D, fit: float, probed: Probe,
              narrow: bool = False) -> bool:
    """The probe found a clearly better match away from the estimate (``narrow``: one
    at least NARROW_MIN better and fitting at least fit_ok)."""
    if not math.isfinite(probed.fit) or probed.fit < max(
            cfg.fit_lost, cfg.fit_ok if narrow else 0.0):
        return False
    f0 = f = fit if math.isfinite(fit) else 0.0
    if math.isfinite(probed.local_fit):  # what the scan gives near the estimate
        f = max(f, probed.local_fit)
    if narrow and f < cfg.fit_ok:
        return False
    # (an estimate that fits almost nothing, below fit_lost: the match must explain half
    # its misfit and beat near it by probe_margin, from probe_min_dist away; measured, a
    # mirror left the true place 0.68, the estimate 0.03-0.17 and near it 0.45 for 2 s; a
    # match 1.2 m away, turned, fitting 0.85 vs 0.12 was a mirror's look-alike)
    d = math.hypot(probed.pose.x - pose.x, probed.pose.y - pose.y)
    if not (probed.fit >= f + (NARROW_MIN if narrow else margin(cfg, f)) or (
            not narrow and f0 < cfg.fit_lost and probed.fit >= f0 + margin(cfg, f0)
            and probed.fit >= f + cfg.probe_margin and d >= cfg.probe_min_dist)):
        return False
    a = abs(math.remainder(probed.pose.yaw - pose.yaw, 2.0 * math.pi))
    if narrow:  # a narrow lead counts only from another place, not a turn on the spot
        return d >= cfg.probe_min_dist
    return d >= cfg.probe_min_dist or a >= cfg.probe_min_angle


def alternatives(cfg: HealthConfig, fit_of, pose: Pose2D, fit: float, probed: Probe,
                 beams: BeamSet) -> np.ndarray:
    """The probe's matches (best first) that fit clearly better than the estimate (and
    than near it) away from it, at most MAX_ALTS, ALT_SEP apart: (K, 3), K >= 1.
    ``fit_of(pose, beams)`` -> (fit, n)."""
    f = max(fit, probed.local_fit) if math.isfinite(probed.local_fit) else fit
    keep = [probed.pose.as_array()]
    for p in probed.poses:
        if len(keep) >= MAX_ALTS:
            break
        if any(math.hypot(p[0] - q[0], p[1] - q[1]) < ALT_SEP
               and abs(math.remainder(p[2] - q[2], 2.0 * math.pi)) < ALT_SEP for q in keep):
            continue
        d = math.hypot(p[0] - pose.x, p[1] - pose.y)
        a = abs(math.remainder(p[2] - pose.yaw, 2.0 * math.pi))
        if d < cfg.probe_min_dist and a < cfg.probe_min_angle:
            continue
        if better(cfg, fit_of(Pose2D.from_array(p), beams)[0], f):
            keep.append(np.asarray(p, dtype=np.float64))
    return np.array(keep, dtype=np.float64).reshape(-1, 3)
