"""Is the pose right right now? The per-scan health assessment behind ``Estimate.health``.

The evidence, per sensor update:

* ``fit``: the share of the scan's valid used beams whose end point, placed at the estimate,
  lies within ``max(fit_sigmas * sigma_hit, fit_min_dist)`` of mapped structure (the likelihood
  field's distance lookup, ~60 lookups). Unlike the covariance, the ESS or the cluster weight,
  it does not depend on how the particles agree with each other, so a compact cloud on the
  wrong pose (a kidnap) scores low however sure of itself it is. People, glass and mirrors
  lower it too, but for a moment and only partly; that is what the hysteresis is for.
* the fit's own level: a running mean and variance of the fit over the recent good scans
  (~``REF_SCANS``), what this sensor gives at a correct pose in this part of the map. A fit
  below ``level - max(fit_drop, fit_drop_sigmas * std)`` is suspect even when it is above
  ``fit_ok`` (a simulated scan fits ~1.0 at the true pose: a kidnap along a corridor left
  0.83-0.90 at the estimate, above fit_ok, for seconds). When ``REF_MISSES`` probes of one
  suspect streak find no clearly better match, the level drops to the best fit any pose
  gives these scans, near the estimate or anywhere (clutter, people, glass: the map fits no
  better anywhere).
* ``ess``, the best cluster's weight and covariance (reported; a cloud that is not converged
  makes the status ``uncertain``, never ``lost``).
* where the estimate is: outside the map grid, or in unknown space.

The status, with hysteresis over scan time (seconds of scan stamps):

* ``lost``
  - when the fit stayed suspect (below ``fit_ok`` or below its level) for ``lost_after`` s
    and ``lost_min_scans`` scans, the scan is matched against the whole map (a *probe*:
    ``probe_candidates`` uniform poses weighed with the sensor model, the best distinct
    ones refined by a local search together with the last probe's matches, so that the
    probes of one streak, every ``probe_every`` s, add up), and
    the best match found is clearly better (by ``max(probe_margin, (1 - fit) / 2)``, and at
    least ``fit_lost``) than the best fit at or near the estimate, at least ``probe_min_dist``
    m / ``probe_min_angle`` rad away; and that match, moved along the odometry, stays better
    on ``confirm_scans`` scans over ``confirm_after`` s (one scan that happens to fit a
    look-alike room is not a kidnap). Up to ``MAX_ALTS`` distinct better matches are
    followed, each nudged per scan to the best of its ``ALT_STEP`` neighbours (odometry
    drift, a probe's coarse pose), against the estimate nudged alike; while suspect or
    confirming, every scan with motion is weighed (:attr:`HealthMonitor.in_doubt`).
    Clutter lowers the fit at the estimate but does not make another place fit better, so
    it stays ``uncertain``. A later probe's match fitting clearly better than the one
    followed replaces it (a look-alike found first, the true place later);
  - at once when the scan *jumped* (it agrees below ``JUMP_AGREE`` with the previous scan
    moved by the odometry, :func:`mcl.scanfit.scan_agreement`; asked only of scans that fit
    poorly) and, within ``JUMP_WINDOW`` s, a probe finds a match that fits like a correct
    pose here (at least ``fit_ok`` and ``fit_low``) while nothing near the estimate does, by
    ``LEVEL_LEAD`` (:func:`mcl.healthmatch.level_win`); after a jump the streak probes from
    ``lost_min_scans`` scans on, not ``lost_after`` s (scans in bursts), and such a lead on
    a followed match counts as a clear win;
  - when a probe's narrower lead (at least ``NARROW_MIN``, while the estimate fits at least
    ``fit_ok``), summed over the scans, reaches ``EVIDENCE_SUM``;
  - when ``BEATEN_PROBES`` probes in a row of one suspect streak each found a clearly
    better match (not necessarily the same place);
  - after a lowering of the level, while the scans fit below the old one, a probe every
    ``WATCH_EVERY`` s (for ``WATCH_FOR`` s), its matches confirmed as above (a good scan
    ends a confirmation only when the match fits it worse, or ``ALT_GOOD_MAX`` in a row);
  - when the fit stayed below ``fit_lost`` for ``nowhere_after`` s (the scan fits nowhere
    near the estimate: the map does not describe where the estimate is);
  - at once when the estimate is outside the map grid;
  ``lost`` persists until the fit is at least ``fit_ok`` with a converged cluster for
  ``ok_after`` s and ``ok_min_scans`` scans;
* ``uncertain`` for everything in between: a single bad scan, a scan with fewer than
  ``min_valid_beams`` valid beams (no evidence: never ``lost`` from scans like that), a fit
  below ``fit_ok`` that no better match explains, an estimate in unknown space, a cloud that
  has not converged;
* ``ok`` otherwise.

While ``lost``, :meth:`HealthMonitor.recovery_share` tells the localizer which share of the
particles to replace (sensor resetting: half around the followed matches that confirmed
it, or the probe's matches, moved along the odometry, half scan-weighted uniform poses),
and the monitor probes again every ``reset_every`` s for fresh candidates. Cost: the fit is
one kernel call per update (~60 lookups); a probe (a few to ~20 ms) runs only while
suspect or lost.
"""

from __future__ import annotations

import math

import numpy as np

from .beams import BeamSet
from .config import HealthConfig
from .healthmatch import (
    ALT_SEP,
    EVIDENCE_DRIFT,
    EVIDENCE_SUM,
    JUMP_AGREE,
    JUMP_WINDOW,
    NARROW_MIN,
    alternatives,
    better,
    elsewhere,
    level_win,
)
from .likelihood import LikelihoodField
from .scanfit import FitGrid, Probe, climb, move_poses, scan_agreement, scan_fit
from .types import Estimate, Health, Pose2D

__all__ = ["HealthMonitor", "Probe", "scan_fit"]

OK, UNCERTAIN, LOST = "ok", "uncertain", "lost"
# The fit's running level: averaged over about REF_SCANS good scans, used from REF_MIN on.
REF_SCANS, REF_MIN = 20, 5
# ... and lowered to what the scans give near the estimate after REF_MISSES probes of one
# suspect streak found no better match (one probe of a large map can miss the true place).
REF_MISSES = 2
# After such a lowering the scans are still watched against the level from before it: while
# they fit below it (by fit_drop), the whole map is probed every WATCH_EVERY s for up to
# WATCH_FOR s; a clearly better match found then is confirmed as in a suspect streak. (A
# kidnap along a corridor: the estimate slid to a pose fitting 0.92-0.95 while the true
# place fits 1.0; the one probe of the streak found the true place at 0.92 and the lowered
# level then called the wrong pose good for 14 s.)
WATCH_EVERY, WATCH_FOR = 2.0, 30.0
# Good scans in a row that a confirmation survives (they neither count nor, while the match
# still fits them clearly better, end it).
ALT_GOOD_MAX = 2
# Lost also when BEATEN_PROBES probes in a row of one suspect streak each found a clearly
# better match away from the estimate, even if not the same place each time (none of them
# followed long enough: a look-alike found first and dropped, the true place found later).
BEATEN_PROBES = 3
ALT_STEP = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [-0.05, 0.0, 0.0], [0.0, 0.05, 0.0],
                     [0.0, -0.05, 0.0], [0.0, 0.0, 0.03], [0.0, 0.0, -0.03]])


class HealthMonitor:
    """The health state machine of one localizer (see the module docstring).

    ``assess(est, beams)`` after each sensor update, ``carry(est)`` on a step without one;
    both return a :class:`mcl.types.Health`. ``reset()`` forgets the history (a new initial
    pose or global localization)."""

    def __init__(self, cfg: HealthConfig, field: LikelihoodField) -> None:
        self.cfg = cfg
        self.field = field
        self.map = field.map
        self.band = max(cfg.fit_sigmas * field.sigma_hit, cfg.fit_min_dist)
        self._fit = FitGrid(field, self.band)
        ox, oy, oyaw = self.map.origin
        self._frame = (float(ox), float(oy), math.cos(oyaw), math.sin(oyaw),
                       1.0 / self.map.resolution)
        self._unknown = self.map.unknown  # (the property compares the whole grid per call)
        self.reset()

    def reset(self) -> None:
        self.status = UNCERTAIN
        self.reason = "no scan assessed yet"
        self.suspect_since: float | None = None  # fit < fit_ok since
        self.suspect_scans = 0
        self.bad_since: float | None = None  # fit < fit_lost since
        self.good_since: float | None = None
        self.good_scans = 0
        self.lost_since: float | None = None
        self.last_reset: float | None = None
        self.last_probe_t: float | None = None
        self.probe: Probe | None = None  # the last probe's result
        # the better match a probe found (a pose and the odometry then: it moves with the
        # odometry), while it is confirmed on the following scans; the probe's candidates
        self.alt_rel: Pose2D | None = None  # alt pose relative to the estimate then
        self.alt: tuple[Pose2D, Pose2D] | None = None  # (alt pose, odometry then)
        self.alt_since: float | None = None
        self.alt_scans = 0
        self.alt_good = 0  # good scans in a row while confirming (they do not count)
        self.alt_sum = 0.0  # the match's summed lead over the estimate (see EVIDENCE_SUM)
        self.alt_n = 0  # scans the match was kept on
        self.alt_narrow = False  # found as a narrow win (see NARROW_MIN)
        self.alt_first = 0.0  # when the match was found
        self.alt_fit = math.nan
        self.cands: tuple[np.ndarray, Pose2D] | None = None  # (poses (K, 3), odometry)
        # the probe's distinct better matches (K, 3) followed along the odometry (and each
        # nudged to its best neighbour per scan) while confirming, the odometry then
        self.alts: np.ndarray | None = None
        self.alt_fits = np.zeros(0)  # their fits on the last scan
        # the last probe's matches (poses (K, 3), odometry then): seeds of the next probe,
        # so that its search adds to this one's while the pose stays suspect
        self.seeds: tuple[np.ndarray, Pose2D] | None = None
        self.misses = 0  # probes of this suspect streak that found no better match
        self.beaten = 0  # probes in a row of this streak that found a clearly better match
        # the level before a lowering, watched against until watch_until (NaN: no watch)
        self.watch_ref = math.nan
        self.watch_until = -math.inf
        self.last_watch_t: float | None = None
        self.alts_odom: Pose2D | None = None
        # the fit's running level on good scans (what a correct pose gives here) and variance
        self.fit_ref = math.nan
        self.fit_var = 0.0
        self.ref_n = 0
        self.last: Health | None = None
        self.n_lost_episodes = 0
        self.n_probes = 0
        self.jump_t = -math.inf  # stamp of the last scan that jumped (see JUMP_AGREE)
        self.jump_agree = math.nan  # how well it agreed with the scan before
        # lost at a jump: the recovery waits (pending since) while its matches are followed
        self.pending: float | None = None
        self.pending_scans = 0
        self.prev_scan: tuple[BeamSet, Pose2D] | None = None  # the last scan assessed

    @property
    def in_doubt(self) -> bool:
        """True while the pose is in doubt but not yet lost: a streak of scans that fit
        poorly, or a better match being confirmed. Every scan is evidence then, so the
        localizer weighs each one (with any motion) instead of waiting for update_min_d /
        update_min_a: the streaks take scans and seconds, not metres of travel (real logs
        update at 2-5 Hz otherwise; a robot that stands still after being carried would
        never be confirmed lost). Once lost, the recovery keeps the normal gate: weighing
        every scan of a lost cloud makes it confident in the wrong place sooner."""
        return (self.suspect_scans > 0 or self.alt is not None) and self.status != LOST

    @property
    def fit_low(self) -> float:
        """The fit below which a scan is suspect although >= fit_ok: its running level less
        max(fit_drop, fit_drop_sigmas standard deviations); -inf before REF_MIN good scans."""
        if self.ref_n < REF_MIN:
            return -math.inf
        cfg = self.cfg
        return self.fit_ref - max(cfg.fit_drop, cfg.fit_drop_sigmas * math.sqrt(self.fit_var))

    def _track_level(self, fit: float) -> None:
        """The running level and variance of the fit (exponential, over ~REF_SCANS scans)."""
        if self.ref_n == 0 or not math.isfinite(self.fit_ref):
            self.fit_ref, self.fit_var = fit, 0.0
        else:
            a = 1.0 / min(self.ref_n + 1, REF_SCANS)
            d = fit - self.fit_ref
            self.fit_ref += a * d
            self.fit_var = (1.0 - a) * (self.fit_var + a * d * d)
        self.ref_n += 1

    # -- evidence ----------------------------------------------------------------------------
    def where(self, pose: Pose2D) -> str:
        """'' when the pose lies in a known cell of the map, else why not."""
        if not pose.is_finite():
            return "estimate is not finite"
        ox, oy, c, s, inv_res = self._frame
        dx, dy = pose.x - ox, pose.y - oy
        gx, gy = (c * dx + s * dy) * inv_res, (-s * dx + c * dy) * inv_res
        if not (0.0 <= gx < self.map.width and 0.0 <= gy < self.map.height):
            return "estimate outside the map"
        ix, iy = int(gx), int(gy)
        if not (ix < self.map.width and iy < self.map.height):
            return "estimate outside the map"
        if self._unknown[iy, ix]:
            return "estimate in unknown space"
        return ""

    # -- per step ----------------------------------------------------------------------------
    def fit(self, pose: Pose2D, beams: BeamSet) -> tuple[float, int]:
        """(fit, valid beams) of ``beams`` at base pose ``pose``."""
        return self._fit(pose, beams)

    def assess(self, est: Estimate, beams: BeamSet | None, probe=None,
               odom: Pose2D | None = None) -> Health:
        """Health after a sensor update with ``beams`` (None / empty: no scan evidence).
        ``probe``: a callable () -> :class:`Probe` matching the scan against the whole map,
        called only when the evidence asks for it (None: never; lost then needs a scan that
        fits nowhere or an estimate off the map). ``odom``: the odometry pose of this scan
        (a better match found is moved along it; None: along the estimate)."""
        cfg = self.cfg
        odom = odom if odom is not None else est.pose
        t = est.stamp if math.isfinite(est.stamp) else 0.0
        fit, n_fit = (self._fit(est.pose, beams)
                      if beams is not None and beams.size > 0 else (math.nan, 0))
        n_valid = beams.n_valid if beams is not None else 0
        place = self.where(est.pose)
        if n_fit < max(cfg.min_valid_beams, 1):
            evidence = "none"
        elif fit < cfg.fit_lost:
            evidence = "bad"
        elif fit >= cfg.fit_ok and fit >= self.fit_low:
            evidence = "good"
        else:
            evidence = "fair"
        # did the scan jump? (only asked of a scan that fits poorly: ~20 us)
        agree, prev = math.nan, self.prev_scan
        if beams is not None and beams.size > 0:
            self.prev_scan = (beams, odom)
            if prev is not None and evidence in ("bad", "fair") and self.status != LOST:
                agree = scan_agreement(prev[0], prev[1], beams, odom,
                                       min_beams=max(cfg.min_valid_beams, 1))
        if agree < JUMP_AGREE:
            self.jump_t, self.jump_agree = t, agree
        jumped = t - self.jump_t <= JUMP_WINDOW and self.status != LOST
        if self.status == LOST or t > self.watch_until:
            self.watch_ref = math.nan
        watching = math.isfinite(self.watch_ref)
        if watching and evidence == "good" and fit >= self.watch_ref:
            self.watch_ref = math.nan  # a scan fits as before the lowering again
            watching = False
        below_old = watching and evidence == "good" and fit < self.watch_ref - cfg.fit_drop
        # streaks: scans without evidence neither count nor break them
        if evidence in ("bad", "fair"):
            if self.suspect_since is None:
                self.suspect_since = t
            self.suspect_scans += 1
        elif evidence == "good":
            self.suspect_since, self.suspect_scans = None, 0
            self.last_probe_t = None
            if not below_old:
                self.seeds = None
                self.beaten = 0
            self.misses = 0
        if evidence == "bad":
            self.bad_since = t if self.bad_since is None else self.bad_since
        elif evidence != "none":
            self.bad_since = None
        if evidence == "good" and est.converged and not place:
            if self.good_since is None:
                self.good_since = t
            self.good_scans += 1
        elif evidence != "none":
            self.good_since, self.good_scans = None, 0
        suspect_for = (t - self.suspect_since) if self.suspect_since is not None else 0.0
        bad_for = (t - self.bad_since) if self.bad_since is not None else 0.0
        good_for = (t - self.good_since) if self.good_since is not None else 0.0

        probed, level = None, False
        want_probe = (probe is not None and evidence in ("bad", "fair")
                      and self.suspect_scans >= cfg.lost_min_scans
                      and (suspect_for >= cfg.lost_after or jumped)
                      and (self.last_probe_t is None
                           or t - self.last_probe_t >= cfg.probe_every))
        watch_probe = (probe is not None and below_old and self.alt is None
                       and (self.last_watch_t is None or t - self.last_watch_t >= WATCH_EVERY))
        if watch_probe:
            want_probe = True
            self.last_watch_t = t
        if self.status == LOST and probe is not None and cfg.recovery and (
                self.last_reset is None or t - self.last_reset >= cfg.reset_every) and (
                self.last_probe_t is None or t - self.last_probe_t >= cfg.probe_every):
            want_probe = True  # fresh candidates for the recovery
        if self.status == LOST and self.pending is not None and evidence != "none":
            # lost at a jump: follow the matches, keep those within NARROW_MIN of the best
            # (a symmetric twin fits one scan as well, not the motion); then recover from
            # them (measured: from the probe's whole list the cloud settled on the twin room)
            _, best = self._follow(odom, beams)
            keep = self.alt_fits >= best - NARROW_MIN
            self.alts, self.pending_scans = self.alts[keep], self.pending_scans + 1
            if (self.pending_scans >= cfg.confirm_scans - 1
                    and t - self.pending >= cfg.confirm_after):
                self.cands, self.pending, self.last_reset = (self.alts.copy(), odom), None, None
        # a better match found earlier: does it still fit better, moved with the estimate?
        confirmed = False
        if self.alt is not None and self.status != LOST and evidence != "none":
            alt, self.alt_fit = self._follow(odom, beams)
            # the estimate gets the same nudge as the matches (a fair comparison)
            fit_near = max(climb(self._fit, est.pose.as_array(), beams, ALT_STEP)[1], fit)
            # A good scan (not below a watched level) does not count for the match; it ends
            # the confirmation when the match fits it worse than the estimate does, and
            # ALT_GOOD_MAX of them in a row end it anyway. (Measured: ending it on any good
            # scan let fr079 confirm a place fitting 1.0 vs 0.85-0.90 only 3 s later, its
            # scans 0.2 s apart, one fitting 0.90 in the middle; keeping it through good
            # scans and counting them gave a false lost on intel, a place 3.9 m away fitting
            # 0.92 vs 0.80 at the reference pose.)
            neutral = evidence == "good" and not below_old
            self.alt_good = self.alt_good + 1 if neutral else 0
            lead = self.alt_fit - fit_near
            high = fit_near >= cfg.fit_ok  # the regime of narrow leads (see NARROW_MIN)
            if high:  # (a lead at the level counts up to twice probe_margin: fr079, a match
                # fitting 1.0 vs 0.78-0.82 at a level of 0.98 took 2.4 s at one margin a scan)
                win = level_win(cfg, self.fit_low, self.alt_fit, fit_near)
                cap = cfg.probe_margin * (2.0 if win else 1.0)
                self.alt_sum += min(lead, cap) - EVIDENCE_DRIFT
            # (a narrow match never confirms by single clear wins: those are measured
            # against a nudge of the estimate, a lead the probe's wider search near the
            # estimate did not leave it; on intel, 0.93 vs 0.70 at the estimate, 0.85 near it)
            clear = not neutral and (
                (not self.alt_narrow and better(cfg, self.alt_fit, fit_near))
                or (jumped and level_win(cfg, self.fit_low, self.alt_fit, fit_near)))
            keep = (lead >= 0.0 and self.alt_good <= ALT_GOOD_MAX if neutral
                    else clear or (lead > 0.0 and self.alt_sum > 0.0 and high))
            if keep:
                self.alt = (alt, odom)
                self.alt_rel = alt.relative_to(est.pose)
                self.alt_n += 1
                if clear:
                    self.alt_scans += 1
                    confirmed = (self.alt_scans >= cfg.confirm_scans
                                 and t - self.alt_since >= cfg.confirm_after)
                elif not neutral:  # a narrow lead: the run of clear wins starts again
                    self.alt_scans, self.alt_since = 0, t
                confirmed = confirmed or (
                    self.alt_sum >= EVIDENCE_SUM and self.alt_n >= cfg.confirm_scans
                    and t - self.alt_first >= cfg.confirm_after
                    and math.hypot(self.alt_rel.x, self.alt_rel.y) >= cfg.probe_min_dist)
            else:
                self.alt, self.alts = None, None
        if want_probe:
            probed = probe()
            self.probe = probed
            self.last_probe_t = t
            self.n_probes += 1
            self.seeds = (probed.poses, odom)
            far = elsewhere(cfg, est.pose, fit, probed)
            narrow = not far and elsewhere(cfg, est.pose, fit, probed, narrow=True)
            near = max(fit, probed.local_fit) if math.isfinite(probed.local_fit) else fit
            level = (jumped and level_win(cfg, self.fit_low, probed.fit, near) and math.hypot(
                probed.pose.x - est.pose.x, probed.pose.y - est.pose.y) >= cfg.probe_min_dist)
            self.beaten = self.beaten + 1 if far else 0
            # a match clearly better than the one followed replaces it (a look-alike found
            # first, the true place by a later probe: fr079, 0.93 then 1.0 vs 0.85-0.90)
            fresh = (far or narrow) and (self.alt is None or (
                probed.fit >= self.alt_fit + NARROW_MIN and math.hypot(
                    probed.pose.x - self.alt[0].x, probed.pose.y - self.alt[0].y) >= ALT_SEP))
            if (self.status == LOST and self.last_reset is not None) or fresh or level:
                self.cands = (probed.poses, odom)  # (not over a jump's followed matches)
            if self.status != LOST and fresh:
                self.alt = (probed.pose, odom)
                self.alts = alternatives(self.cfg, self._fit, est.pose, fit, probed, beams)
                self.alts_odom = odom
                self.alt_rel = probed.pose.relative_to(est.pose)
                self.alt_since, self.alt_scans, self.alt_fit = t, int(far), probed.fit
                self.alt_good, self.alt_sum, self.alt_first, self.alt_n = 0, 0.0, t, 1
                self.alt_narrow = narrow
            elif self.status != LOST and not far and not watch_probe:
                self.misses += 1
                if self.misses >= REF_MISSES and math.isfinite(self.fit_ref):
                    # nothing in the map fits these scans clearly better: the best any pose
                    # gives them, near the estimate or anywhere, is what a correct pose
                    # gives here now (clutter, people, glass). Not what they give near the
                    # estimate alone: measured, a kidnap along a corridor (0.85 near the
                    # estimate, 0.92 found 2.9 m away, 1.0 at the true place) and one on
                    # fr079 (0.88 vs 0.93) then fitted 'good' at the wrong pose for 7-14 s
                    near = (max(fit, probed.local_fit) if math.isfinite(probed.local_fit)
                            else fit)
                    if not math.isfinite(self.watch_ref):
                        self.watch_ref = self.fit_ref
                        self.last_watch_t = None
                    self.watch_until = t + WATCH_FOR
                    self.fit_ref = min(self.fit_ref, max(near, probed.fit))

        if place in ("estimate outside the map", "estimate is not finite"):
            status, reason = LOST, place
        elif self.status == LOST:
            if (evidence == "good" and self.good_scans >= cfg.ok_min_scans
                    and good_for >= cfg.ok_after):
                status, reason = OK, ""
            else:
                status, reason = LOST, self.reason or "lost"
        elif level and probed is not None:
            status = LOST
            self.alts = alternatives(cfg, self._fit, est.pose, fit, probed, beams)
            self.alts_odom, self.pending, self.pending_scans = odom, t, 0
            d = math.hypot(probed.pose.x - est.pose.x, probed.pose.y - est.pose.y)
            reason = (f"scan jumped (agreed {self.jump_agree:.2f} with the last one moved by the "
                      f"odometry {t - self.jump_t:.1f} s ago)"
                      f" and fits the map {d:.1f} m away as a correct pose does here (fit "
                      f"{probed.fit:.2f}, level {self.fit_ref:.2f}; {near:.2f} near the "
                      f"estimate)")
        elif confirmed:
            status = LOST
            if self.alts is not None and len(self.alts):
                # the recovery starts from the matches followed over the confirming scans,
                # not from the probe's whole list: a look-alike of the true place fits this
                # scan as well but has not been followed (a symmetric room: measured, the
                # whole list let the cloud settle on the twin 21 m away)
                self.cands = (self.alts.copy(), odom)
            d = math.hypot(self.alt_rel.x, self.alt_rel.y)
            if self.alt_scans >= cfg.confirm_scans:
                reason = (f"scan fits the map {d:.1f} m away better than at the estimate, "
                          f"{self.alt_scans} scans over {t - self.alt_since:.1f} s (fit "
                          f"{self.alt_fit:.2f} vs {fit:.2f})")
            else:
                reason = (f"scan fits the map {d:.1f} m away better than at the estimate on "
                          f"every one of {self.alt_n} scans over {t - self.alt_first:.1f} s "
                          f"(summed lead {self.alt_sum:.2f}; fit {self.alt_fit:.2f} vs "
                          f"{fit:.2f})")
        elif self.beaten >= BEATEN_PROBES and probed is not None:
            status = LOST
            self.cands = (probed.poses, odom)
            d = math.hypot(probed.pose.x - est.pose.x, probed.pose.y - est.pose.y)
            reason = (f"{self.beaten} probes in a row found the scan fitting the map clearly "
                      f"better away from the estimate (last: {d:.1f} m away, fit "
                      f"{probed.fit:.2f} vs {fit:.2f})")
        elif self.alt is not None and evidence != "none":
            status = UNCERTAIN
            reason = (f"a better match {math.hypot(self.alt_rel.x, self.alt_rel.y):.1f} m away "
                      f"(fit {self.alt_fit:.2f} vs {fit:.2f}): confirming")
        elif (evidence == "bad" and bad_for >= cfg.nowhere_after
              and self.suspect_scans >= cfg.lost_min_scans):
            status = LOST
            reason = (f"scan fits the map nowhere near the estimate: fit {fit:.2f} < "
                      f"{cfg.fit_lost:g} for {bad_for:.1f} s")
        elif place:
            status, reason = UNCERTAIN, place
        elif evidence == "none":
            status = UNCERTAIN
            reason = (f"only {n_fit} valid beams (min_valid_beams {cfg.min_valid_beams})"
                      if beams is not None else "no scan")
        elif evidence in ("bad", "fair"):
            status = UNCERTAIN
            reason = (f"fit {fit:.2f} < fit_ok {cfg.fit_ok:g} for {suspect_for:.1f} s"
                      if fit < cfg.fit_ok else
                      f"fit {fit:.2f} below its level {self.fit_ref:.2f} (< {self.fit_low:.2f}) "
                      f"for {suspect_for:.1f} s")
            if self.probe is not None and self.last_probe_t is not None:
                reason += f" (no better match in the map: {self.probe.fit:.2f})"
        elif not est.converged:
            status = UNCERTAIN
            reason = (f"particles not converged (cluster weight {est.cluster_weight:.2f}, "
                      f"{est.n_clusters} clusters)")
        else:
            status, reason = OK, ""
        if status == OK and evidence == "good":
            self._track_level(fit)
        if status == LOST and self.status != LOST:
            self.beaten = 0
            self.lost_since = t
            self.last_reset = None
            self.n_lost_episodes += 1
        elif status != LOST:
            self.lost_since = self.pending = None
        self.status, self.reason = status, reason
        cov = est.covariance
        details = {"beams_valid": int(n_valid), "beams_fit": int(n_fit), "evidence": evidence,
                   "agreement": agree,
                   "suspect_s": suspect_for, "n_clusters": est.n_clusters,
                   "converged": bool(est.converged)}
        if probed is not None:
            details.update(probe_fit=probed.fit, probe_local_fit=probed.local_fit,
                           probe_x=probed.pose.x, probe_y=probed.pose.y,
                           probe_yaw=probed.pose.yaw)
        h = Health(status, reason, fit, est.ess, est.cluster_weight, float(cov[0, 0]),
                   float(cov[1, 1]), float(cov[2, 2]), details)
        self.last = h
        return h

    def _follow(self, odom: Pose2D, beams: BeamSet) -> tuple[Pose2D, float]:
        """The better matches moved along the odometry to this scan, each to the best of its
        neighbours (ALT_STEP, in its own frame: odometry drift, a probe's coarse pose);
        the ones that fit nowhere (< fit_lost) dropped unless none is left. Returns the
        best (pose, fit)."""
        if self.alts is None or not len(self.alts):
            self.alts = self.alt[0].as_array()[None, :]
            self.alts_odom = self.alt[1]
        poses = move_poses(self.alts, odom.relative_to(self.alts_odom))
        best_f = np.full(len(poses), -1.0)
        for i in range(len(poses)):
            poses[i], best_f[i] = climb(self._fit, poses[i], beams, ALT_STEP)
        keep = best_f >= self.cfg.fit_lost
        if keep.any():
            poses, best_f = poses[keep], best_f[keep]
        self.alts, self.alts_odom, self.alt_fits = poses, odom, best_f
        b = int(np.argmax(best_f))
        return Pose2D.from_array(poses[b]), float(best_f[b])

    def recovery_poses(self, odom: Pose2D) -> np.ndarray | None:
        """The last probe's candidates (K, 3) moved along the odometry since, to ``odom``
        (the odometry pose, or the estimate when assess was given none)."""
        if self.cands is None:
            return None
        poses, odom0 = self.cands
        return move_poses(poses, odom.relative_to(odom0))

    def probe_seeds(self, odom: Pose2D) -> np.ndarray | None:
        """The last probe's matches (K, 3) moved along the odometry to ``odom`` (None: no
        probe in this suspect streak)."""
        if self.seeds is None:
            return None
        poses, odom0 = self.seeds
        return move_poses(poses, odom.relative_to(odom0))

    def carry(self, est: Estimate) -> Health:
        """Health on a step without a sensor update: the last assessment, with the place of
        the carried pose checked again (driving off the map is lost at once)."""
        place = self.where(est.pose)
        last = self.last
        cov = est.covariance
        if last is None:
            status = LOST if place == "estimate outside the map" else UNCERTAIN
            h = Health(status, place or "no scan assessed yet", math.nan, est.ess,
                       est.cluster_weight, float(cov[0, 0]), float(cov[1, 1]),
                       float(cov[2, 2]), {"beams_valid": 0, "evidence": "none"})
        else:
            status, reason = last.status, last.reason
            if place in ("estimate outside the map", "estimate is not finite"):
                status, reason = LOST, place
            elif place and status == OK:
                status, reason = UNCERTAIN, place
            h = Health(status, reason, last.fit, last.ess, last.cluster_weight, last.cov_xx,
                       last.cov_yy, last.cov_aa, {**last.details, "carried": True})
        if h.status == LOST and self.status != LOST:
            self.lost_since = est.stamp if math.isfinite(est.stamp) else 0.0
            self.n_lost_episodes += 1
        self.status = h.status
        self.reason = h.reason
        return h

    def recovery_share(self, stamp: float) -> float:
        """Share of the particles to replace by scan-weighted candidates at this update: 0
        unless lost (and recovery on); ``reset_share`` on the update that declared lost and
        every ``reset_every`` s after, ``inject_share`` in between."""
        cfg = self.cfg
        if self.status != LOST or not cfg.recovery or self.pending is not None:
            return 0.0  # (pending: lost at a jump, its matches still being followed)
        t = stamp if math.isfinite(stamp) else 0.0
        if self.last_reset is None or t - self.last_reset >= cfg.reset_every:
            self.last_reset = t
            return cfg.reset_share
        return cfg.inject_share
