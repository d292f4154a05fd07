"""The mirror preprocessing stage: one scan in, the corrected scan and what was seen out.

Per scan (robot = base frame; docs/mirror-method.md states the method; the numerical work is
in :mod:`mirror_pre.pipeline`, two numba passes around one call of the scoring function):

1. gaps (:func:`kernels.find_gaps`, d = gap_distance): no-return beams are skipped by the
   jump tests and lie behind any segment, so they never break a gap; full-turn scans wrap.
   Beams a confirmed mirror explains (they cross it before their return) are what the
   tracking says: the gaps on such a mirror's line are its new sightings (measured as below),
   and only the depth edges left once those beams are folded onto their mirrors go the full
   detection path (:func:`pipeline.propose_gaps`);
2. the line: fitted to the returns beside the gap that lie on one line (the wall or frame the
   mirror hangs in, :func:`kernels.fit_gap_line`), else the line through p_i and p_j;
3. verification by mirror symmetry: the gap's returns are reflected across the line (and
   unfolded through the tracked mirrors and the line itself, for beams that bounce more than
   once), moved to the map frame and scored with the likelihood field. A gap is a mirror when
   the mean score of its returns well behind the line (min_depth; nearer ones fit alike
   reflected or not) is >= tau (over the best 1 - verify_trim of them: beams that bounced on
   off a mirror not tracked yet), when the points as measured (with and without the known
   mirrors) fit the map at most direct_max and worse than the reflection by direct_margin (a
   doorway or a pane of glass fits as measured, so does a gap the known mirrors explain), and
   when the line meets mapped structure at both ends of the gap (end_support);
4. measurement: an ICP of the reflected returns against the rest of the scan gives the motion
   (dx, dy, dtheta) that would make the reflection fit; the covariance is the paper's
   diag(sigma_alpha^2 + dtheta^2, sigma_rho^2 + dx^2 + dy^2), and the line is corrected by
   that motion (reflecting across L then moving by T is reflecting across L' = T o R_L) when
   that fits the map better; ends: where the first and last beams inside the gap cross the
   line (inner) and the returns beside it (outer);
5. tracking in the map frame (:mod:`mirror_pre.tracking`): EKF, gating, endpoints,
   confirmation, removal; beside each track the beams are verified one by one and runs of
   mirror images extend it;
6. folding: every beam crossing a confirmed mirror (or a gap verified in this scan, or
   verified itself next to a track) at least fold_tol before its return is corrected:
   ``surface`` range to the crossing, ``drop`` NaN, ``reflect`` the crossing plus the return
   moved to its true place, re-rendered into the beam that points there (the stage interface
   carries ranges only, so the moved point is written into the beam whose bearing is nearest,
   when it is nearer than what that beam saw).

Detection pauses while the pose estimate is too uncertain (max_pose_std_*): the map frame
would be wrong. Nothing here returns NaN other than dropped beams, whatever the input.
"""

from __future__ import annotations

import math
import time
import weakref

import numpy as np

from . import kernels as K
from . import pipeline as PL
from . import track_kernels as TK
from .mirrors_file import load_mirrors
from .options import MirrorOptions
from .raycast import occupied_level
from .tracking import Tracker

MAX_CANDIDATES = 64
MAX_CHECKS = 8  # jump-backs examined per jump-away
NO_GROWTH = np.empty(0)
NO_SEGS = np.empty((0, 4))
NO_INDEX = np.zeros((1, 1), dtype=np.int32)
NO_LUT = np.zeros(1)


class Work:
    """The buffers of one scan's pipeline for n beams and up to nt_cap tracks (allocated
    again only when n changes or the tracks outgrow them)."""

    def __init__(self, n: int, nt_cap: int) -> None:
        mc = MAX_CANDIDATES
        cap = mc * n
        nt1 = max(nt_cap, 1)
        zc = n * nt1
        f2 = lambda m: np.empty((m, 2))  # noqa: E731
        i64 = lambda m: np.empty(m, np.int64)  # noqa: E731
        self.n, self.nt_cap = n, nt1
        self.cands, self.lines, self.fitted = np.empty((mc, 2), np.int64), np.empty((mc, 3)), \
            np.empty(mc, np.bool_)
        self.kind, self.pre = i64(mc), np.empty(mc, np.bool_)
        self.coff, self.cref, self.cidx, self.cdep = i64(mc + 1), f2(cap), i64(cap), \
            np.empty(cap)
        self.zk, self.zs, self.zt, self.zcls = i64(zc), np.empty(zc), np.empty(zc), i64(zc)
        self.zref, self.zdir, self.zoff, self.zthru = f2(zc), f2(zc), i64(nt1 + 1), i64(zc)
        self.surf, self.thru = i64(nt1), i64(nt1)
        self.lines2, self.disp, self.ok = np.empty((mc, 3)), np.empty((mc, 3)), \
            np.empty(mc, np.bool_)
        self.off2, self.dep2, self.idx2 = i64(mc + 1), np.empty(cap), i64(cap)
        self.scr_a, self.scr_b, self.pts2 = f2(cap), f2(cap), f2(cap)
        self.normals = f2(n)
        self.pts = f2(4 * cap + 2 * zc + 2 * PL.NSUP * mc)
        self.behind = np.zeros(mc, np.bool_)
        self.t_ref, self.m_dir, self.plaus = np.empty(mc), np.empty(mc), \
            np.empty(mc, np.bool_)
        self.fold_e, self.ev = np.empty(zc, np.bool_), np.empty((2 * nt1, 4), np.int64)
        self.grow_t, self.grow_end = np.empty(n), f2(n)
        self.grow_rows = np.empty((2 * nt1, 8))
        self.tr_segs, self.tr_conf, self.tr_skip = np.empty((nt1, 4)), np.empty(nt1, np.bool_), \
            np.empty(nt1, np.bool_)
        self.final_lines, self.final_score, self.order = np.empty((mc, 3)), np.empty(mc), \
            i64(mc)
        self.meas = np.empty((mc, len(PL.MEAS)))
        self.ends = f2(n)


class MirrorStage:
    """Detect, track and fold mirror reflections (``mcl`` calls ``process`` per update)."""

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
                self.tracker.add_known(m.p1, m.p2, m.alpha, m.rho, cov)
        self._work: Work | None = None
        self._par: tuple = ()
        self._par_key: tuple = ()
        self._behind_key = None  # the grid the behind-the-wall test reads (_behind_grid)
        self._behind = None
        self._geom = None
        self._b_prev = np.empty(0)
        self._bg = np.zeros(3)
        self.record = False  # keep per-scan details in self.records (tests, figures)
        self.records: list[dict] = []
        self.last: dict = {}
        self._reset_counters()
        K.warm_up()

    def _reset_counters(self) -> None:
        self.scan_count = 0
        self.skipped_uncertain = 0
        self.total = {"candidates": 0, "verified": 0, "mirror_beams": 0, "beams": 0,
                      "scans_with_mirror": 0}
        self.time_ms: list[float] = []

    # -- the stage interface -------------------------------------------------------------
    def reset(self) -> None:
        """Called when the localizer is re-initialised: the map-frame tracks were made with
        the old pose and are dropped (known mirrors stay)."""
        self.tracker.reset()

    def process(self, ranges, bearings, laser_xy, pose, covariance, score, stamp):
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
            valid = np.empty(n, dtype=np.bool_)
            same_b, finite, n_valid = K.scan_inputs(r, b, self._b_prev, pose, cov, lxy,
                                                    o.min_range, o.max_range, valid)
            ok_inputs = finite
        if not ok_inputs:
            report.update(self._track_report())
            return r.copy(), report
        self.scan_count += 1
        scan = self.scan_count
        lx, ly = float(lxy[0]), float(lxy[1])
        uniform, circular, inc, u = self._beam_geometry(b, same_b)
        c00, c11, c22 = float(cov[0, 0]), float(cov[1, 1]), float(cov[2, 2])
        std_xy = math.sqrt(max(c00, c11, 0.0))
        std_yaw = math.sqrt(max(c22, 0.0))
        detect = (std_xy <= o.max_pose_std_xy
                  and std_yaw <= math.radians(o.max_pose_std_yaw_deg) and n_valid >= 3)
        if not detect:
            self.skipped_uncertain += 1

        accepted: list[tuple] = []
        n_cand = 0
        grown = False
        if detect:
            n_cand, accepted, grown = self._detect(r, valid, b, u, lx, ly, pose, cov, score,
                                                   stamp, scan, uniform, circular, inc)
        report["candidates"] = n_cand
        report["verified"] = len(accepted)

        self.tracker.maintain(scan)
        w = self._buffers(n, 0)

        # folding: beams crossing a confirmed mirror or a gap verified in this scan, and the
        # beams verified one by one beside or on a tracked mirror
        extra = (np.array([a[1] for a in accepted], dtype=np.float64).reshape(-1, 4)
                 if o.fold_unconfirmed and accepted else NO_SEGS)
        segs = self.tracker.fold_segments(pose, o.end_margin, extra, scan, o.endpoint_mode)
        want_ends = o.fold == "reflect"
        out = np.empty(n)
        folded = np.empty(n, dtype=np.bool_)
        ends = w.ends
        nm = K.fold_beams(r, valid, u, lx, ly, segs, o.fold_tol,
                          o.max_bounces, want_ends, w.grow_t if grown else NO_GROWTH,
                          w.grow_end, o.fold == "drop", self._bg, out, folded, ends)
        if nm and o.fold == "surface" and o.surface_from == "scan":
            self._surface_from_scan(r, valid, u, lx, ly, extra, out, folded)
        if nm and want_ends:
            self._rerender(out, ends, folded & valid, lx, ly, b, uniform, circular, inc)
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

    def _beam_geometry(self, b: np.ndarray, same: bool):
        """(uniform spacing, full turn, increment, unit directions (n, 2)), cached while the
        bearings stay the same (they do for a recording)."""
        if same and self._geom is not None:
            return self._geom
        n = b.size
        d = np.diff(b)
        inc = float(d[0]) if n > 1 else 0.0
        uniform = bool(inc != 0.0 and np.all(np.abs(d - inc) <= 1e-6 * max(1.0, abs(inc))))
        circular = uniform and abs(inc) * n >= 2.0 * math.pi - 1.5 * abs(inc)
        u = np.ascontiguousarray(np.column_stack([np.cos(b), np.sin(b)]))
        self._geom = (uniform, circular, inc, u)
        self._bg = np.array([float(b[0]) if n else 0.0, inc, float(uniform and circular)])
        self._b_prev = b.copy()
        return self._geom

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

    # -- internals -----------------------------------------------------------------------
    def _track_report(self) -> dict:
        return {"tracks": len(self.tracker.tracks), "confirmed": self.tracker.n_confirmed()}

    def _buffers(self, n: int, n_tracks: int) -> Work:
        """The work buffers for n beams and at least n_tracks tracks (kept while n stays and
        the tracks fit: the fold step reuses this scan's)."""
        w = self._work
        if w is None or w.n != n or w.nt_cap < n_tracks:
            cap = max(n_tracks, 2 * w.nt_cap if w is not None and w.n == n else 4)
            self._work = w = Work(n, cap)
        return w

    def _params(self, n: int, circular: bool, uniform: bool, b0: float, inc: float):
        o = self.opts
        key = (n, circular, uniform, b0, inc)
        if self._par_key == key:
            return self._par
        cos_max_inc = math.cos(math.radians(o.max_incidence_deg))
        cos_gate = math.cos(math.radians(o.gate_angle_deg))
        par = {"gap_d": o.gap_distance, "seg_tol": o.segment_tol, "min_len": o.min_length,
               "cos_max_inc": cos_max_inc, "fit_tol": o.line_fit_tol, "cos_gate": cos_gate,
               "gate_dist": o.gate_distance, "grow_m": o.grow_m, "fold_tol": o.fold_tol,
               "cos_normal": math.cos(math.radians(o.normal_return_deg)),
               "min_depth": o.min_depth, "trim": o.verify_trim, "tau": o.tau,
               "share": o.min_return_share, "icp_max_dist": o.icp_max_dist,
               "max_dalpha": math.radians(o.refine_max_deg), "max_drho": o.refine_max_rho,
               "grow_tau": o.grow_tau, "direct_max": o.direct_max,
               "direct_margin": o.direct_margin, "grow_step": o.grow_step, "b0": b0,
               "inc": inc, "end_support": o.end_support,
               "sigma_alpha": math.radians(o.sigma_alpha_deg), "sigma_rho": o.sigma_rho,
               "no_icp_factor": o.no_icp_factor}
        ipar = {"max_span": o.max_gap_beams if o.max_gap_beams > 0 else n // 2,
                "circular": int(circular), "max_checks": MAX_CHECKS,
                "fit_w": o.line_fit_beams, "max_bounces": o.max_bounces,
                "zones": int(o.grow_m > 0), "max_pts": o.max_gap_points,
                "min_points": o.min_points, "uniform": int(uniform),
                "icp_window": o.icp_window, "icp_iters": o.icp_iterations,
                "refine": int(o.refine_line), "grow_min": o.grow_min_beams,
                "grow_max_fail": o.grow_max_fail, "max_refine": o.max_refine}
        self._par = (np.array([par[k] for k in PL.PAR], dtype=np.float64),
                     np.array([ipar[k] for k in PL.IPAR], dtype=np.int64))
        self._par_key = key
        return self._par

    def _detect(self, r, valid, b, u, lx, ly, pose, cov, score, stamp, scan, uniform,
                circular, inc):
        """Steps 1-5 for one scan (mirror_pre.pipeline does the numerical work): gaps,
        verification, measurements and track updates, the beam-by-beam growth beside
        tracks, the surface evidence against them. Returns (candidates, accepted, whether
        the work buffers' grow_t holds beams to fold)."""
        tracker = self.tracker
        st = tracker.store
        act = tracker.act()
        nt = act.size
        w = self._buffers(r.size, nt)
        par, ipar = self._params(r.size, circular, uniform, float(b[0]), inc)
        tr_segs, tr_conf, tr_skip = w.tr_segs[:nt], w.tr_conf[:nt], w.tr_skip[:nt]
        if nt:
            # mature tracks need not be measured every scan (the growth beside them goes on)
            TK.scan_tracks(st.F, st.I, st.E, st.EC, st.O, act,
                           self.opts.endpoint_mode == "bounded",
                           scan, tracker.tp, pose, tr_segs, tr_conf, tr_skip)
        shift = self._support_shift(cov)
        cnt, m1, mz, nthru, m2 = PL.pass1(
            r, valid, u, lx, ly, pose, tr_segs, tr_conf, tr_skip, par, ipar, w.cands, w.kind,
            w.lines, w.fitted, w.coff, w.cref, w.cidx, w.cdep, w.zk, w.zs, w.zt, w.zcls,
            w.zref, w.zdir, w.zoff, w.zthru, w.surf, w.thru, w.lines2, w.disp, w.ok, w.pre,
            w.off2, w.dep2, w.scr_a, w.scr_b, w.idx2, w.normals, w.pts, shift)
        if nt:  # surface evidence: this scan's beams return from a track's surface
            tracker.surface_rows(act, w.surf[:nt], w.thru[:nt])
        npts = 3 * m1 + 2 * nthru + 2 * PL.NSUP * cnt + m2
        if npts == 0:
            return cnt, [], False
        sc = _score_map(score, w.pts[:npts])
        gidx, glut, gpar = self._behind_grid(score)
        na, m2b, need3 = PL.pass2(
            r, valid, u, lx, ly, pose, cov, tr_segs, tr_conf, par, ipar, sc, cnt, m1, mz,
            nthru, w.cands, w.lines, w.coff, w.cref, w.cdep, w.zk, w.zs, w.zt, w.zcls, w.zref,
            w.zoff, w.zthru, w.t_ref, w.m_dir, w.plaus, w.lines2, w.disp, w.ok, w.pre,
            w.off2, w.dep2, w.scr_a, w.scr_b, w.idx2, w.normals, w.pts2, w.fold_e, w.ev,
            w.grow_t, w.grow_end, w.grow_rows, w.final_lines, w.final_score, w.order,
            w.meas, w.cidx, gidx, glut, gpar, w.behind, shift)
        if mz:
            # beam-by-beam verification beside (and on unconfirmed) tracks (the runs are
            # found in pipeline.pass2 by kernels.grow_runs): a return passing the line is a
            # mirror image when its reflection fits the map (>= grow_tau) and the point as
            # measured does not. Runs of such beams next to a track's end extend it (no-return
            # beams, the mirror's own surface seen head-on and returns just behind the line
            # are neutral inside a run; up to grow_max_fail unverified passing beams in a row
            # are skipped, the mirror image of a mirror not yet tracked); the return from the
            # line that stops a run (the wall or frame beside the mirror) is an outer bound of
            # the end
            tracker.grow_rows(act, w.grow_rows)
        if need3:
            sc2 = _score_map(score, w.pts2[:m2b]) if m2b else np.zeros(0)
            na = PL.pass3(r, u, lx, ly, pose, cov, par, ipar, sc2, cnt, w.cands, w.lines,
                          w.lines2, w.disp, w.ok, w.off2, w.dep2, w.t_ref, w.m_dir, w.plaus,
                          w.behind, w.final_lines, w.final_score, w.order, w.meas)
        accepted = []
        if na:
            rows = w.meas[:na]
            tracker.update_rows(rows, float(stamp), scan)
            # ((i, j), the gap's segment on its line (robot frame), score)
            accepted = [((int(row[0]), int(row[1])), row[19:23], row[17])
                        for row in rows.tolist() if row[18]]
        return cnt, accepted, mz > 0

    def _surface_from_scan(self, r, valid, u, lx, ly, extra, out, folded) -> None:
        """surface_from 'scan': a folded beam gets the range to the mirror surface where this
        scan measured that surface: the line of a gap verified in this scan (fitted to this
        scan's returns beside it, used up to surface_reach beyond the gap), when the beam's
        first mirror crossing lies on it (within surface_match), else no return (NaN;
        kernels.surface_from_segments). A surface placed from a track and the predicted pose
        is no measurement: every particle would be pulled towards the prediction."""
        o = self.opts
        K.surface_from_segments(r, valid, u, lx, ly, np.ascontiguousarray(extra),
                                o.surface_reach, o.surface_match, self._bg, out, folded)

    def _support_shift(self, cov: np.ndarray) -> np.ndarray:
        """How far (map x, y) the end-support test looks for mapped structure where the
        beams pass mapped structure on the line: support_sigmas standard deviations of the
        pose, at most max_pose_std_xy (beyond that detection pauses)."""
        o = self.opts
        f = o.support_sigmas
        return np.array([min(f * math.sqrt(max(cov[0, 0], 0.0)), o.max_pose_std_xy),
                         min(f * math.sqrt(max(cov[1, 1], 0.0)), o.max_pose_std_xy)])

    def _behind_grid(self, score):
        """(index, lut, gpar) for the behind-the-wall test of pipeline.pass2: gpar = (origin
        x, y, yaw, resolution, occupied score, behind_share, behind_band); resolution 0 (test
        off) for a scoring function that carries no grid."""
        grid = _grid_of(score)
        if self._behind_key is not grid or self._behind is None:
            if grid is None:
                self._behind = (NO_INDEX, NO_LUT, np.zeros(7))
            else:
                index, lut, origin, res = grid
                gpar = np.array([origin[0], origin[1], origin[2], res,
                                 occupied_level(lut), self.opts.behind_share,
                                 self.opts.behind_band])
                self._behind = (index, lut, gpar)
            self._behind_key = grid
        return self._behind

    def _rerender(self, out, ends, moved, lx, ly, b, uniform, circular, inc) -> None:
        """reflect mode: write moved returns into the beams that point at them."""
        if not uniform or not moved.any():
            return
        n = out.size
        e = ends[moved]
        ok = np.all(np.isfinite(e), axis=1)
        e = e[ok]
        if e.size == 0:
            return
        rr = np.hypot(e[:, 0] - lx, e[:, 1] - ly)
        ang = np.arctan2(e[:, 1] - ly, e[:, 0] - lx)
        if inc > 0:
            kk = np.rint(((ang - b[0]) % (2 * math.pi)) / inc).astype(np.int64)
        else:
            kk = np.rint(((b[0] - ang) % (2 * math.pi)) / -inc).astype(np.int64)
        if circular:
            kk %= n
        keep = (kk >= 0) & (kk < n)
        for k, v in zip(kk[keep], rr[keep]):
            cur = out[k]
            if not (math.isfinite(cur) and cur >= self.opts.min_range) or v < cur:
                out[k] = v


def _score_map(score, pts_map: np.ndarray) -> np.ndarray:
    """The scores of map-frame points (K, 2), clipped to [0, 1], NaN as 0. A score object
    that carries its grid (kernels.score_grid: mcl's LikelihoodField.score_points does) is
    looked up in a kernel, the same numbers without the call; otherwise it is called."""
    grid = _grid_of(score)
    if grid is not None:
        out = np.empty(pts_map.shape[0])
        K.grid_scores(pts_map, grid[0], grid[1], grid[2], grid[3], out)
        return out
    sc = np.ascontiguousarray(score(pts_map), dtype=np.float64).reshape(-1)
    if sc.size != pts_map.shape[0]:
        raise ValueError(f"mirror stage: score returned {sc.size} values for "
                         f"{pts_map.shape[0]} points")
    return K.clean_scores(sc)


_GRID: list = [None, None]  # (weak reference to the last score object, its grid or None)


def _grid_of(score):
    """kernels.score_grid(score), kept for the last score object seen (one per run)."""
    ref = _GRID[0]
    if ref is not None and ref() is score:
        return _GRID[1]
    grid = K.score_grid(score)
    try:
        _GRID[0] = weakref.ref(score)
        _GRID[1] = grid
    except TypeError:  # not weakly referable (a builtin): not kept
        _GRID[0] = _GRID[1] = None
    return grid
