"""The mirror preprocessing stage: one scan in, the corrected scan and what was seen out.

Per scan (robot = base frame; ../shared/docs/mirror-method.md, "Mirror detection and tracking
with a 2D lidar", states the method after Yang & Wang, IEEE/ASME Trans. Mechatronics 16(2),
2011). :meth:`MirrorStage._detect` runs steps 1-5 around one call of the scoring function,
one module per step:

1. gaps (:mod:`~mirror_pre.gaps`, d = gap_distance): no-return beams are skipped by the
   jump tests and lie behind any segment, so they never break a gap; full-turn scans wrap.
   Beams a confirmed mirror explains (they cross it before their return) are what the
   tracking says: the gaps on such a mirror's line are its new sightings (measured as below),
   and only the depth edges left once those beams are folded onto their mirrors go the full
   detection path. The line: fitted to the returns beside the gap that lie on one line (the
   wall or frame the mirror hangs in), else the line through p_i and p_j;
2. reflection and verification by mirror symmetry (:mod:`~mirror_pre.reflection`,
   :mod:`~mirror_pre.verification`): the gap's returns are reflected across the line (and
   unfolded through the tracked mirrors and the line itself, for beams that bounce more than
   once), moved to the map frame and scored with the likelihood field. A gap is a mirror when
   the mean score of its returns well behind the line (min_depth; nearer ones fit alike
   reflected or not) is >= tau (over the best 1 - verify_trim of them: beams that bounced on
   off a mirror not tracked yet), when the points as measured (with and without the known
   mirrors) fit the map at most direct_max and worse than the reflection by direct_margin (a
   doorway or a pane of glass fits as measured, so does a gap the known mirrors explain), and
   when the line meets mapped structure at both ends of the gap (end_support);
3. measurement (:mod:`~mirror_pre.measurement`, :mod:`~mirror_pre.icp`): an ICP of the
   reflected returns against the rest of the scan gives the motion (dx, dy, dtheta) that
   would make the reflection fit; the covariance is the paper's diag(sigma_alpha^2 +
   dtheta^2, sigma_rho^2 + dx^2 + dy^2), and the line is corrected by that motion
   (reflecting across L then moving by T is reflecting across L' = T o R_L) when that fits
   the map better; ends: where the first and last beams inside the gap cross the line
   (inner) and the returns beside it (outer);
4. tracking in the map frame (:mod:`~mirror_pre.tracking`): EKF, gating, confirmation,
   removal; beside each track the beams are verified one by one and runs of mirror images
   extend it (:mod:`~mirror_pre.growth`);
5. endpoints (:mod:`~mirror_pre.endpoints`): the track's ends grow toward the true extent;
6. folding (:mod:`~mirror_pre.folding`): every beam crossing a confirmed mirror (or a gap
   verified in this scan, or verified itself next to a track) at least fold_tol before its
   return is corrected: ``surface`` range to the crossing, ``drop`` NaN, ``reflect`` the
   crossing plus the return moved to its true place, re-rendered into the beam that points
   there (the stage interface carries ranges only, so the moved point is written into the
   beam whose bearing is nearest, when it is nearer than what that beam saw).

Detection pauses while the pose estimate is too uncertain (max_pose_std_*): the map frame
would be wrong. Nothing here returns NaN other than dropped beams, whatever the input.
"""

from __future__ import annotations

import math
import time
import weakref

import numpy as np

from . import detection, folding
from . import track_upkeep as TU
from .bundles import Bundle, ScanWork, fold_options, grid_bundle, options_bundles, scan_bundle
from .consistency import ImageCheck
from .glass import GlassScreen
from .measurement import M_CANDIDATE, M_FINITE, M_I, M_J, M_SCORE, M_SEG
from .mirrors_file import load_mirrors
from .options import MirrorOptions
from .stage_inputs import clean_scores, grid_scores, scan_inputs, score_grid
from .tracking import Tracker

NO_SEGS = np.empty((0, 4))
NO_SCORES = np.empty(0)


class MirrorStage:
    """Detect, track and fold mirror reflections (a scan preprocessing stage: ``mcl`` calls
    :meth:`process` per filter update, :meth:`reset` when it is re-initialised and
    :meth:`summary` for the run's results)."""

    name = "mirror"

    def __init__(self, options: MirrorOptions | dict | None = None) -> None:
        if not isinstance(options, MirrorOptions):
            options = MirrorOptions.from_dict(options)
        self.opts = options
        self.tracker = Tracker(options)
        self.known = []
        if options.known_mirrors:
            self.known = load_mirrors(options.known_mirrors, confirmed_only=True)
            sa = math.radians(options.known_sigma_alpha_deg) ** 2
            sr = options.known_sigma_rho ** 2
            for m in self.known:
                cov = m.cov if m.cov is not None else ((sa, 0.0), (0.0, sr))
                self.tracker.add_known(m.p1, m.p2, alpha=m.alpha, rho=m.rho, cov=cov)
        # the kernels' options, one bundle per step (bundles.options_bundles)
        self.step_options = options_bundles(options)
        self._opts_nb = self.step_options["all"].nb
        self._glass = GlassScreen(options)
        self._image = ImageCheck(options)
        self.fold_options = fold_options(options)
        self._work: ScanWork | None = None
        self._scan: Bundle | None = None  # bundles.scan_bundle, kept while n stays
        self._grid_source = None  # weak reference to the scoring object the grid is of
        self._grid = None  # its stage_inputs.score_grid (None: a plain function)
        self._grid_nb: Bundle | None = None  # the grid for the behind-the-wall test
        self._geom = None
        self._b_prev = np.empty(0)
        self.record = False  # keep per-scan details in self.records (tests, figures)
        self.records: list[dict] = []
        self.last: dict = {}
        self._reset_counters()
        folding.warm_up()

    def _reset_counters(self) -> None:
        self.scan_count = 0
        self.skipped_uncertain = 0
        self.total = {"candidates": 0, "verified": 0, "mirror_beams": 0, "beams": 0,
                      "scans_with_mirror": 0}
        self.time_ms: list[float] = []

    # -- the stage interface (mcl.preprocess.ScanStage) -----------------------------------
    def reset(self) -> None:
        """Called when the localizer is re-initialised: the map-frame tracks were made with
        the old pose and are dropped (known mirrors stay), and so are the glass lines."""
        self.tracker.reset()
        self._glass.reset()

    def process(self, ranges, bearings, laser_xy, pose, covariance, score, stamp):
        """One scan: ranges (n,) m and bearings (n,) rad in the base frame, laser_xy (2,) the
        laser in the base frame, pose (3,) and covariance (3, 3) of the base in the map
        frame, score the likelihood field (map-frame points (k, 2) -> [0, 1]), stamp (s).
        Returns the corrected ranges (n,) (NaN: dropped) and a report of what was seen."""
        t0 = time.perf_counter()
        r = np.ascontiguousarray(ranges, dtype=np.float64)
        b = np.ascontiguousarray(bearings, dtype=np.float64)
        if r.ndim != 1 or b.shape != r.shape:
            raise ValueError(f"mirror stage: ranges {r.shape} and bearings {b.shape} differ")
        report = {"mirror_beams": 0, "candidates": 0, "verified": 0}
        pose = np.ascontiguousarray(pose, dtype=np.float64).reshape(-1)
        cov = np.ascontiguousarray(covariance, dtype=np.float64)
        lxy = np.ascontiguousarray(laser_xy, dtype=np.float64).reshape(-1)
        n = r.size
        o = self.opts
        ok_inputs = n >= 4 and pose.size == 3 and cov.shape == (3, 3) and lxy.size == 2
        if ok_inputs:
            sb = self._scan_buffers(n)
            same_b, finite, n_valid = scan_inputs(sb.nb, r, b, self._b_prev, pose, cov, lxy,
                                                  o.min_range, o.max_range)
            ok_inputs = finite
        if not ok_inputs:
            report.update(self._track_report())
            return r.copy(), report
        self.scan_count += 1
        scan_no = self.scan_count
        lx, ly = float(lxy[0]), float(lxy[1])
        uniform, circular, inc, u = self._beam_geometry(b, same_b)
        sb = self._scan
        valid = sb.valid
        std_xy = math.sqrt(max(float(cov[0, 0]), float(cov[1, 1]), 0.0))
        std_yaw = math.sqrt(max(float(cov[2, 2]), 0.0))
        detect = (std_xy <= o.max_pose_std_xy
                  and std_yaw <= math.radians(o.max_pose_std_yaw_deg) and n_valid >= 3)
        if not detect:
            self.skipped_uncertain += 1

        accepted: list[tuple] = []
        n_cand = 0
        grown = False
        if detect:
            n_cand, accepted, grown = self._detect(sb, score, stamp, scan_no)
            if o.image_check and self.tracker.tracks:
                # how the image moves against the map (mirror_pre.consistency)
                self._image.check(sb, lambda pts: self._score(score, pts), self.tracker)
        report["candidates"] = n_cand
        report["verified"] = len(accepted)

        self.tracker.maintain(scan_no)
        w = self._buffers(n, 0)

        # 6. folding: beams crossing a confirmed mirror or a gap verified in this scan, and
        # the beams verified one by one beside or on a tracked mirror
        fold_now = [a[1] for a in accepted if a[3]]  # not those both explanations fit
        extra = (np.array(fold_now, dtype=np.float64).reshape(-1, 4)
                 if o.fold_unconfirmed and fold_now else NO_SEGS)
        # (no tracks: the segments are those of the gaps, as Tracker.fold_segments says)
        segs = self.tracker.fold_segments(pose, extra, scan_no) if self.tracker.tracks else extra
        ends = w.fold_ends
        if segs.shape[0] or grown:
            out = np.empty(n)
            folded = np.empty(n, dtype=np.bool_)
            nm = folding.fold_beams(sb.nb, segs, self.fold_options.nb, grown,
                                    w.zones.fold_range, w.zones.fold_end, out, folded, ends)
        else:  # nothing to fold with: what fold_beams returns then, without the call
            out = r.copy()
            folded = np.zeros(n, dtype=np.bool_)
            nm = 0
            if o.fold == "reflect":
                ends.fill(np.nan)
        if nm and o.fold == "surface" and o.surface_from == "scan":
            # a folded beam gets the range to the mirror surface where this scan measured it
            # (folding.surface_from_segments); a surface placed from a track and the
            # predicted pose is no measurement: every particle would be pulled towards it
            folding.surface_from_segments(sb.nb, np.ascontiguousarray(extra), o.surface_reach,
                                          o.surface_match, out, folded)
        if nm and o.fold == "reflect":
            folding.rerender(out, ends, folded & valid, lx, ly, b, uniform, circular, inc,
                             o.min_range)
        report["mirror_beams"] = nm
        report.update(self._track_report())
        tot = self.total
        tot["candidates"] += n_cand
        tot["verified"] += len(accepted)
        tot["mirror_beams"] += nm
        tot["beams"] += n
        tot["scans_with_mirror"] += int(nm > 0)
        self.last = {"stamp": float(stamp), "pose": pose.copy(), "ranges": r, "out": out,
                     "bearings": b, "laser_xy": (lx, ly), "folded": folded,
                     "accepted": accepted}
        if self.record:
            self.records.append({"stamp": float(stamp), "folded": folded.copy(),
                                 "verified": [(a[0][0], a[0][1]) for a in accepted],
                                 "pose": pose.copy(), "detect": detect})
        self.time_ms.append((time.perf_counter() - t0) * 1e3)
        return out, report

    def summary(self) -> dict:
        o = self.opts
        mirrors = [t.to_dict(o.endpoint_mode) for t in self.tracker.tracks]
        tm = np.asarray(self.time_ms) if self.time_ms else np.zeros(1)
        return {
            "mirrors": mirrors,
            "n_tracks": len(mirrors),
            "n_confirmed": sum(1 for m in mirrors if m["confirmed"]),
            "tracks_created": self.tracker.n_created,
            "tracks_removed": self.tracker.n_removed,
            "removed_confirmed": self.tracker.removed_confirmed,
            "known_mirrors": len(self.known),
            "glass_lines": self._glass.lines.to_list(),
            "glass_rejected": self._glass.rejected,
            "image_contradicted": self._image.contradicted,
            "scans": self.scan_count,
            "scans_skipped_uncertain_pose": self.skipped_uncertain,
            "scans_with_mirror_beams": self.total["scans_with_mirror"],
            "candidates": self.total["candidates"],
            "verified": self.total["verified"],
            "mirror_beams": self.total["mirror_beams"],
            "mirror_beam_share": (self.total["mirror_beams"] / self.total["beams"]
                                  if self.total["beams"] else 0.0),
            "stage_ms_median": float(np.median(tm)),
            "stage_ms_p99": float(np.percentile(tm, 99)),
            "fold": o.fold,
            "options": o.to_dict(),
        }

    # -- steps 1-5 ------------------------------------------------------------------------
    def _detect(self, sb: Bundle, score, stamp: float, scan_no: int):
        """Steps 1-5 for one scan (mirror_pre.detection drives the kernels of one module per
        step, around one call of the scoring function): gaps, reflection, the beams beside
        the tracks, the ICP of the tracks' sightings, scoring, verification, the
        beam-by-beam verification and growth beside the tracks, the ICP of the other chosen
        candidates, measurements and track updates. Returns (candidates, accepted, whether
        zones.fold_range holds beams to fold)."""
        tracker = self.tracker
        act = tracker.act()
        nt = act.size
        w = self._buffers(sb.ranges.size, nt)
        opts = self._opts_nb
        w.tracks.count[0] = nt
        if nt:  # the tracks in the robot frame; mature ones need no measurement every scan
            TU.scan_tracks(tracker.store.nb, act, scan_no, tracker.tp, sb.pose, w.tracks.nb)
        self._support_shift(sb)
        # 1. gaps, 2. their reflections, the beams beside the tracks, 3. the ICP of the
        # tracks' sightings (mirror_pre.detection.before_scoring)
        cnt, mz, npts = detection.before_scoring(sb.nb, w.nb, opts)
        if nt:  # surface evidence: this scan's beams return from a track's surface
            tracker.surface_rows(act, w.zones.surface_hits[:nt], w.zones.passes[:nt])
        if npts == 0:
            return cnt, [], False
        grid = self._map_grid(score)
        # the likelihood field's scores: looked up in the kernels, as needed, where the
        # scoring object carries its grid; else of every point, in one call
        scores = NO_SCORES if self._grid is not None else self._score(score,
                                                                      w.points.xy[:npts])
        # 2. verification, 4./5. the beams beside the tracks verified one by one and the
        # runs that grow the tracks, 3. the ICP of the chosen candidates, measurements
        na, _, m2 = detection.after_scoring(sb.nb, w.nb, opts, grid.nb, scores)
        if mz:
            tracker.grow_rows(act, w.zones.rows)
            if not self.opts.fold_unconfirmed_growth:
                self._unfold_unconfirmed_growth(w, nt, mz)
        if m2 >= 0:  # corrected lines that were not refined before the scoring
            refined = (self._score(score, w.refl_refined.points[:m2]) if m2
                       else np.zeros(0))
            na = detection.finish(sb.nb, w.nb, opts, refined)
        accepted = []
        if na and self.opts.glass_check:
            # mirror or glass (mirror_pre.glass): gaps whose beams show a pane are not mirrors
            rows = self._glass.screen(sb, w.verdict.measurements[:na],
                                     w.verdict.measured_score, tracker)
            na = rows.shape[0]
        if na:
            # 4. tracking: the measurements update (or start) tracks
            rows = (w.verdict.measurements[:na] if not self.opts.glass_check else rows)
            tracker.update_rows(rows, float(stamp), scan_no)
            # ((i, j), the gap's segment on its line (robot frame), score, whether to fold
            # with it now: only where its points as measured fit the map at most
            # fold_measured_max - where they fit, both explanations may)
            ms = w.verdict.measured_score
            fmax = self.opts.fold_measured_max
            accepted = [((int(row[M_I]), int(row[M_J])), row[M_SEG:M_SEG + 4], row[M_SCORE],
                         fmax >= 1.0 or ms[int(row[M_CANDIDATE])] <= fmax)
                        for row in rows.tolist() if row[M_FINITE]]
        return cnt, accepted, mz > 0

    # -- internals -----------------------------------------------------------------------
    @staticmethod
    def _unfold_unconfirmed_growth(w: ScanWork, nt: int, mz: int) -> None:
        """The beams verified one by one beside an unconfirmed track are not folded (its
        growth still counts): through mapped structure on its line both explanations may
        fit (glass), and folding a correct return is harm; once confirmed they are."""
        z = w.zones
        off = np.minimum(z.offsets[:nt + 1], mz)
        trk = np.repeat(np.arange(nt), np.diff(off))
        sel = z.fold[:trk.size] & ~w.tracks.confirmed[:nt][trk]
        if sel.any():
            z.fold_range[z.beam[:trk.size][sel]] = np.nan

    def _track_report(self) -> dict:
        return {"tracks": len(self.tracker.tracks), "confirmed": self.tracker.n_confirmed()}

    def _buffers(self, n: int, n_tracks: int) -> ScanWork:
        """The work buffers for n beams and at least n_tracks tracks (kept while n stays and
        the tracks fit: the fold step reuses this scan's)."""
        w = self._work
        if w is None or w.n != n or w.nt_cap < n_tracks:
            cap = max(n_tracks, 2 * w.nt_cap if w is not None and w.n == n else 4)
            self._work = w = ScanWork(n, cap)
        return w

    def _scan_buffers(self, n: int) -> Bundle:
        """The scan bundle for n beams (its geometry is set by _beam_geometry)."""
        if self._scan is None or self._scan.ranges.size != n:
            self._scan = scan_bundle(n, np.zeros((n, 2)), 0.0, 0.0, False, False,
                                     self._max_span(n))
            self._geom = None
        return self._scan

    def _max_span(self, n: int) -> int:
        o = self.opts
        return int(o.max_gap_beams if o.max_gap_beams > 0 else n // 2)

    def _beam_geometry(self, b: np.ndarray, same: bool):
        """(uniform spacing, full turn, increment, unit directions (n, 2)), cached while the
        bearings stay the same (they do for a recording); a change rebuilds the scan bundle
        around the same buffers."""
        if same and self._geom is not None:
            return self._geom
        n = b.size
        d = np.diff(b)
        inc = float(d[0]) if n > 1 else 0.0
        uniform = bool(inc != 0.0 and np.all(np.abs(d - inc) <= 1e-6 * max(1.0, abs(inc))))
        circular = uniform and abs(inc) * n >= 2.0 * math.pi - 1.5 * abs(inc)
        u = np.ascontiguousarray(np.column_stack([np.cos(b), np.sin(b)]))
        self._geom = (uniform, circular, inc, u)
        old = self._scan
        self._scan = scan_bundle(n, u, float(b[0]) if n else 0.0, inc, circular, uniform,
                                 self._max_span(n), reuse=old)
        self._b_prev = b.copy()
        return self._geom

    def _support_shift(self, sb: Bundle) -> None:
        """How far (map x, y) the end-support test looks for mapped structure where the
        beams pass mapped structure on the line: support_sigmas standard deviations of the
        pose, at most max_pose_std_xy (beyond that detection pauses); into sb.support_shift."""
        o = self.opts
        f = o.support_sigmas
        cov = sb.cov
        sb.support_shift[0] = min(f * math.sqrt(max(cov[0, 0], 0.0)), o.max_pose_std_xy)
        sb.support_shift[1] = min(f * math.sqrt(max(cov[1, 1], 0.0)), o.max_pose_std_xy)

    def _map_grid(self, score) -> Bundle:
        """The grid the scoring object carries (stage_inputs.score_grid; None for a plain
        function) as a bundles.MapGrid for the behind-the-wall test (off without a grid),
        kept for the last scoring object seen (one per run)."""
        src = self._grid_source
        if self._grid_nb is None or src is None or src() is not score:
            self._grid = score_grid(score)
            self._grid_nb = grid_bundle(self._grid, self.opts.behind_share,
                                        self.opts.behind_band)
            try:
                self._grid_source = weakref.ref(score)
            except TypeError:  # not weakly referable (a builtin): looked up again next time
                self._grid_source = None
        return self._grid_nb

    def _score(self, score, pts_map: np.ndarray) -> np.ndarray:
        """The scores of map-frame points (K, 2), clipped to [0, 1], NaN as 0. A scoring
        object that carries its grid (mcl's LikelihoodField.score_points does) is looked up
        in a kernel, the same numbers without the call; otherwise it is called."""
        self._map_grid(score)
        grid = self._grid
        if grid is not None:
            out = np.empty(pts_map.shape[0])
            grid_scores(pts_map, grid[0], grid[1], grid[2], grid[3], out)
            return out
        sc = np.ascontiguousarray(score(pts_map), dtype=np.float64).reshape(-1)
        if sc.size != pts_map.shape[0]:
            raise ValueError(f"mirror stage: score returned {sc.size} values for "
                             f"{pts_map.shape[0]} points")
        return clean_scores(sc)
