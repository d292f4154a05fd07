"""The mirror preprocessing stage: one scan in, the corrected scan and what was seen out.

Per scan (robot = base frame; docs/mirror-method.md states the method; the numerical work is
in :mod:`mirror_pre.pipeline`, three numba passes around two calls of the scoring function):

1. gaps (:func:`kernels.find_gaps`, d = gap_distance): no-return beams are skipped by the
   jump tests and lie behind any segment, so they never break a gap; full-turn scans wrap;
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

import numpy as np

from . import kernels as K
from . import pipeline as PL
from .geometry import line_from_points, to_map
from .mirrors_file import load_mirrors
from .options import MirrorOptions
from .tracking import Measurement, Tracker, end_weight

MAX_CANDIDATES = 64
MAX_CHECKS = 8  # jump-backs examined per jump-away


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
        self._cands = np.empty((MAX_CANDIDATES, 2), dtype=np.int64)
        self._buf: dict = {}
        self._buf_key: tuple = ()
        self._par: tuple = ()
        self._par_key: tuple = ()
        self._geom = None
        self._u = np.empty((0, 2))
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
        out = r.copy()
        report = {"mirror_beams": 0, "candidates": 0, "verified": 0}
        pose = np.asarray(pose, dtype=np.float64).reshape(-1)
        cov = np.asarray(covariance, dtype=np.float64)
        lxy = np.asarray(laser_xy, dtype=np.float64).reshape(-1)
        n = r.size
        ok_inputs = (n >= 4 and pose.size == 3 and np.all(np.isfinite(pose))
                     and cov.shape == (3, 3) and np.all(np.isfinite(cov))
                     and lxy.size == 2 and np.all(np.isfinite(lxy))
                     and np.all(np.isfinite(b)))
        if not ok_inputs:
            report.update(self._track_report())
            return out, report
        self.scan_count += 1
        scan = self.scan_count
        o = self.opts
        lx, ly = float(lxy[0]), float(lxy[1])
        valid = K.valid_mask(r, o.min_range, o.max_range)
        uniform, circular, inc, u = self._beam_geometry(b)
        self._u = u
        std_xy = math.sqrt(max(cov[0, 0], cov[1, 1], 0.0))
        std_yaw = math.sqrt(max(cov[2, 2], 0.0))
        detect = (std_xy <= o.max_pose_std_xy
                  and std_yaw <= math.radians(o.max_pose_std_yaw_deg)
                  and int(valid.sum()) >= 3)
        if not detect:
            self.skipped_uncertain += 1
        cov = 0.5 * (cov + cov.T)

        tracks = list(self.tracker.tracks)
        tr_segs = _segs_to_robot(self.tracker.segments("all", o.endpoint_mode), pose)
        accepted: list[tuple] = []
        n_cand = 0
        grown: dict[int, float] = {}
        if detect:
            n_cand, accepted, grown = self._detect(r, valid, b, lx, ly, pose, cov, score,
                                                   stamp, scan, uniform, circular, inc,
                                                   tracks, tr_segs)
        report["candidates"] = n_cand
        report["verified"] = len(accepted)

        self.tracker.maintain(scan)

        # folding: beams crossing a confirmed mirror or a gap verified in this scan, and the
        # beams verified one by one beside or on a tracked mirror
        rows = []
        conf = self.tracker.segments("fold", o.endpoint_mode, scan)
        if conf.shape[0]:
            rows.append(_segs_to_robot(conf, pose, o.end_margin))
        if o.fold_unconfirmed and accepted:
            rows.append(np.array([a[1] for a in accepted], dtype=np.float64).reshape(-1, 4))
        folded = np.zeros(n, dtype=bool)
        t_cross = np.full(n, np.nan)
        want_ends = o.fold == "reflect"
        ends = np.full((n, 2), np.nan) if want_ends else np.empty((1, 2))
        if rows and (detect or conf.shape[0]):
            segs = np.ascontiguousarray(np.vstack(rows))
            seg_idx = np.empty(n, dtype=np.int64)
            nf = K.cross_segments(r, valid, u, lx, ly, segs, o.fold_tol, o.max_bounces,
                                  want_ends, t_cross, seg_idx, ends)
            if nf:
                folded = seg_idx >= 0
        for k, (t, end) in grown.items():
            if not folded[k]:
                folded[k] = True
                t_cross[k] = t
                if want_ends:
                    ends[k] = end
        if folded.any():
            if o.fold == "drop":
                out[folded] = np.nan
            else:
                out[folded] = t_cross[folded]
                if want_ends:
                    self._rerender(out, ends, folded & valid, lx, ly, b, uniform, circular,
                                   inc)
        nm = int(folded.sum())
        report["mirror_beams"] = nm
        report.update(self._track_report())
        self.total["candidates"] += n_cand
        self.total["verified"] += len(accepted)
        self.total["mirror_beams"] += nm
        self.total["beams"] += n
        self.total["scans_with_mirror"] += int(nm > 0)
        self.last = {"stamp": float(stamp), "pose": pose.copy(), "ranges": r, "out": out,
                     "bearings": b, "laser_xy": (lx, ly), "folded": folded,
                     "accepted": accepted}
        if self.record:
            self.records.append({"stamp": float(stamp), "folded": folded.copy(),
                                 "verified": [(a[0][0], a[0][1]) for a in accepted],
                                 "pose": pose.copy(), "detect": detect})
        self.time_ms.append((time.perf_counter() - t0) * 1e3)
        return out, report

    def _beam_geometry(self, b: np.ndarray):
        """(uniform spacing, full turn, increment, unit directions (n, 2)), cached while the
        bearings stay the same (they do for a recording)."""
        g = self._geom
        if g is not None and g[0].shape == b.shape and np.array_equal(g[0], b):
            return g[1]
        n = b.size
        d = np.diff(b)
        inc = float(d[0]) if n > 1 else 0.0
        uniform = bool(inc != 0.0 and np.all(np.abs(d - inc) <= 1e-6 * max(1.0, abs(inc))))
        circular = uniform and abs(inc) * n >= 2.0 * math.pi - 1.5 * abs(inc)
        u = np.ascontiguousarray(np.column_stack([np.cos(b), np.sin(b)]))
        res = (uniform, circular, inc, u)
        self._geom = (b.copy(), res)
        return res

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
        tr = self.tracker.tracks
        return {"tracks": len(tr), "confirmed": sum(1 for t in tr if t.confirmed or t.known)}

    def _buffers(self, n: int, n_tracks: int) -> dict:
        need = (n, max(n_tracks, 1))
        if self._buf_key != need:
            cap = MAX_CANDIDATES * n
            zc = n * max(n_tracks, 1)
            nt1 = max(n_tracks, 1)
            mc = MAX_CANDIDATES
            f2 = lambda m: np.empty((m, 2))  # noqa: E731
            self._buf = {
                "cands": np.empty((mc, 2), np.int64), "lines": np.empty((mc, 3)),
                "fitted": np.empty(mc, np.bool_), "coff": np.empty(mc + 1, np.int64),
                "cref": f2(cap), "cdir": f2(cap), "craw": f2(cap),
                "cidx": np.empty(cap, np.int64), "cdep": np.empty(cap),
                "pts": f2(3 * cap + 2 * zc + 2 * mc),
                "zk": np.empty(zc, np.int64), "zs": np.empty(zc), "zt": np.empty(zc),
                "zcls": np.empty(zc, np.int64), "zref": f2(zc), "zdir": f2(zc),
                "zoff": np.empty(nt1 + 1, np.int64), "zthru": np.empty(zc, np.int64),
                "surf": np.empty(nt1, np.int64), "thru": np.empty(nt1, np.int64),
                "t_ref": np.empty(mc), "m_dir": np.empty(mc), "plaus": np.empty(mc, np.bool_),
                "lines2": np.empty((mc, 3)), "disp": np.empty((mc, 3)),
                "ok": np.empty(mc, np.bool_), "off2": np.empty(mc + 1, np.int64),
                "ref2": f2(cap), "dir2": f2(cap), "raw2": f2(cap),
                "idx2": np.empty(cap, np.int64), "dep2": np.empty(cap), "pts2": f2(cap),
                "normals": f2(n), "fold_e": np.empty(zc, np.bool_),
                "ev": np.empty((2 * nt1, 4), np.int64), "final_lines": np.empty((mc, 3)),
                "final_score": np.empty(mc), "use_refined": np.empty(mc, np.bool_),
                "order": np.empty(mc, np.int64),
            }
            self._buf_key = need
        return self._buf

    def _params(self, n: int, circular: bool, uniform: bool, b0: float, inc: float):
        o = self.opts
        key = (n, circular, uniform, b0, inc)
        if self._par_key == key:
            return self._par
        cos_max_inc = math.cos(math.radians(o.max_incidence_deg))
        cos_gate = math.cos(math.radians(o.gate_angle_deg))
        p1 = np.array([o.gap_distance, o.segment_tol, o.min_length, cos_max_inc,
                       o.line_fit_tol, cos_gate, o.gate_distance, o.grow_m, o.fold_tol,
                       math.cos(math.radians(o.normal_return_deg))])
        i1 = np.array([o.max_gap_beams if o.max_gap_beams > 0 else n // 2, int(circular),
                       MAX_CHECKS, o.line_fit_beams, o.max_bounces, int(o.grow_m > 0),
                       o.max_gap_points], dtype=np.int64)
        p2 = np.array([o.min_depth, o.verify_trim, o.tau, o.min_return_share, o.icp_max_dist,
                       math.radians(o.refine_max_deg), o.refine_max_rho, o.grow_tau,
                       o.direct_max, o.direct_margin, o.grow_step, b0, inc, cos_gate,
                       o.gate_distance, o.end_support])
        i2 = np.array([o.min_points, int(uniform), int(circular), o.icp_window,
                       o.icp_iterations, int(o.refine_line), o.max_bounces, o.grow_min_beams,
                       o.grow_max_fail, o.max_gap_points, o.max_refine], dtype=np.int64)
        p3 = np.array([o.min_depth, o.verify_trim, o.tau, o.direct_max, o.direct_margin])
        i3 = np.array([o.min_points], dtype=np.int64)
        self._par = (p1, i1, p2, i2, p3, i3)
        self._par_key = key
        return self._par

    def _detect(self, r, valid, b, lx, ly, pose, cov, score, stamp, scan, uniform, circular,
                inc, tracks, tr_segs):
        """Steps 1-5 for one scan (mirror_pre.pipeline does the numerical work): gaps,
        verification, measurements and track updates, the beam-by-beam growth beside
        tracks, the surface evidence against them. Returns (candidates, accepted, beams to
        fold)."""
        n = r.size
        nt = len(tracks)
        buf = self._buffers(n, nt)
        p1, i1, p2, i2, p3, i3 = self._params(n, circular, uniform, float(b[0]), inc)
        tr_conf = np.array([t.confirmed or t.known for t in tracks], dtype=np.bool_)
        # mature tracks need not be measured every scan (the growth beside them goes on)
        tr_skip = np.array([self._skip_measurement(t, scan) for t in tracks], dtype=np.bool_)
        u = self._u
        cnt, m1, mz, nthru = PL.pass1(
            r, valid, u, lx, ly, pose, tr_segs, tr_conf, tr_skip, p1, i1, buf["cands"],
            buf["lines"],
            buf["fitted"], buf["coff"], buf["cref"], buf["cdir"], buf["craw"], buf["cidx"],
            buf["cdep"], buf["pts"], buf["zk"], buf["zs"], buf["zt"], buf["zcls"],
            buf["zref"], buf["zdir"], buf["zoff"], buf["zthru"], buf["surf"], buf["thru"])
        if nt:  # surface evidence: this scan's beams return from a track's surface
            for t, sfc, th in zip(tracks, buf["surf"][:nt], buf["thru"][:nt]):
                if sfc >= 5 and sfc > 2 * th:
                    self.tracker.surface_evidence(t)
        npts = 3 * m1 + 2 * nthru + 2 * cnt
        if npts == 0:
            return cnt, [], {}
        sc = _score_map(score, buf["pts"][:npts])
        m2 = PL.pass2(
            r, valid, u, lx, ly, pose, tr_segs, tr_conf, p2, i2, sc, cnt, m1, buf["cands"],
            buf["lines"], buf["coff"], buf["cref"], buf["cdep"], mz, nthru, buf["zk"],
            buf["zs"], buf["zt"], buf["zcls"], buf["zoff"], buf["zthru"], buf["t_ref"],
            buf["m_dir"], buf["plaus"], buf["lines2"], buf["disp"], buf["ok"], buf["off2"],
            buf["ref2"], buf["dir2"], buf["raw2"], buf["idx2"], buf["dep2"], buf["pts2"],
            buf["normals"], buf["fold_e"], buf["ev"])
        grown = self._grow(tracks, tr_segs, buf, mz, pose, lx, ly) if mz else {}
        if cnt == 0 or not buf["plaus"][:cnt].any():
            return cnt, [], grown
        sc2 = _score_map(score, buf["pts2"][:m2]) if m2 else np.zeros(0)
        na = PL.pass3(n, sc2, cnt, buf["cands"], buf["lines"], buf["lines2"], buf["ok"],
                      buf["off2"], buf["dep2"], buf["t_ref"], buf["m_dir"], buf["plaus"], p3,
                      i3, buf["final_lines"], buf["final_score"], buf["use_refined"],
                      buf["order"])
        accepted = []
        cands, coff = buf["cands"], buf["coff"]
        for c in buf["order"][:na]:
            c = int(c)
            i, ju = int(cands[c, 0]), int(cands[c, 1])
            nx, ny, cc = buf["final_lines"][c]
            line = (math.atan2(ny, nx), float(cc))
            d = buf["disp"][c]
            sig_disp = (float(d[0]), float(d[1]), float(d[2])) if np.all(np.isfinite(d)) \
                else None
            mr = float(buf["final_score"][c])
            meas = self._measure(r, b, lx, ly, i, ju, line, sig_disp, pose, cov, stamp, mr)
            if meas is None:
                continue
            self.tracker.update(meas, scan)
            j = ju % n
            seg = _on_line(line, lx, ly, b[i], b[j],
                           (lx + r[i] * math.cos(b[i]), ly + r[i] * math.sin(b[i]),
                            lx + r[j] * math.cos(b[j]), ly + r[j] * math.sin(b[j])))
            a0, a1 = coff[c], coff[c + 1]
            accepted.append(((i, j), seg, mr, buf["cref"][a0:a1].copy(),
                             buf["cidx"][a0:a1].copy()))
        return cnt, accepted, grown

    def _skip_measurement(self, t, scan: int) -> bool:
        o = self.opts
        if o.measure_every <= 1 or not (t.confirmed or t.known):
            return False
        if t.n_scans < o.mature_scans:
            return False
        return (scan + t.id) % o.measure_every != 0

    def _grow(self, tracks, tr_segs, buf, mz, pose, lx, ly) -> dict:
        """Beam-by-beam verification beside (and on unconfirmed) tracks (the runs are found
        in pipeline.pass2 by kernels.grow_runs): a return passing the line is a mirror image
        when its reflection fits the map (>= grow_tau) and the point as measured does not.
        Runs of such beams next to a track's end extend it (no-return beams, the mirror's own
        surface seen head-on and returns just behind the line are neutral inside a run; up to
        grow_max_fail unverified passing beams in a row are skipped, the mirror image of a
        mirror not yet tracked); the return from the line that stops a run (the wall or frame
        beside the mirror) is an outer bound of the end. Returns {beam: (range to the line,
        unfolded end point)} of the beams to fold."""
        fold: dict[int, tuple] = {}
        fe = np.flatnonzero(buf["fold_e"][:mz])
        if fe.size:
            zk, zt, zcls, zref = buf["zk"], buf["zt"], buf["zcls"], buf["zref"]
            for a in fe:
                end = (zref[a, 0], zref[a, 1]) if zcls[a] == 1 else (math.nan, math.nan)
                fold[int(zk[a])] = (float(zt[a]), end)
        ev = buf["ev"][:2 * len(tracks)]
        for row in np.flatnonzero(ev[:, 0]):
            q, side = divmod(int(row), 2)
            side = 1 if side == 0 else -1
            seg = tr_segs[q]
            ln = math.hypot(seg[2] - seg[0], seg[3] - seg[1])
            dx, dy = (seg[2] - seg[0]) / ln, (seg[3] - seg[1]) / ln
            a = int(ev[row, 1])
            s_in = float(buf["zs"][a])
            p_in = (seg[0] + s_in * dx, seg[1] + s_in * dy)
            w = end_weight(float(buf["zt"][a]), _cos_inc(-dy, dx, p_in, lx, ly))
            b_out = int(ev[row, 2])
            rows = [p_in]
            if b_out >= 0:
                s_out = float(buf["zs"][b_out])
                rows.append((seg[0] + s_out * dx, seg[1] + s_out * dy))
            pts = _to_map_pts(rows, pose)
            self.tracker.grow(tracks[q], side, pts[0], pts[1] if b_out >= 0 else None, w)
        return fold

    def _measure(self, r, b, lx, ly, i, ju, line, sig_disp, pose, cov, stamp,
                 mean_score) -> Measurement | None:
        o = self.opts
        n = r.size
        j = ju % n
        pix, piy = lx + r[i] * math.cos(b[i]), ly + r[i] * math.sin(b[i])
        pjx, pjy = lx + r[j] * math.cos(b[j]), ly + r[j] * math.sin(b[j])
        if line is None:
            try:
                alpha, rho = line_from_points(pix, piy, pjx, pjy)
            except ValueError:
                return None
        else:
            alpha, rho = line
        nx, ny = math.cos(alpha), math.sin(alpha)
        cl = rho - (nx * lx + ny * ly)

        def crossing(k):
            den = nx * math.cos(b[k]) + ny * math.sin(b[k])
            t = cl / den if abs(den) > 1e-9 else -1.0
            if not (t > 0.0 and math.isfinite(t)):
                return None
            return lx + t * math.cos(b[k]), ly + t * math.sin(b[k])

        qa = crossing((i + 1) % n) or (pix, piy)
        qb = crossing((ju - 1) % n) or (pjx, pjy)
        sa = math.radians(o.sigma_alpha_deg)
        sr = o.sigma_rho
        if sig_disp is not None:
            dx, dy, dth = sig_disp
            sig_r = np.array([[sa * sa + dth * dth, 0.0], [0.0, sr * sr + dx * dx + dy * dy]])
        else:
            f = o.no_icp_factor
            sig_r = np.array([[(f * sa) ** 2, 0.0], [0.0, (f * sr) ** 2]])
        ag, rg, sg = to_map(alpha, rho, sig_r, pose, cov)
        pts = _to_map_pts([qa, qb, (pix, piy), (pjx, pjy)], pose)
        if not (all(math.isfinite(v) for p in pts for v in p) and math.isfinite(ag)
                and math.isfinite(rg) and np.all(np.isfinite(sg))):
            return None
        wa = end_weight(math.hypot(qa[0] - lx, qa[1] - ly), _cos_inc(nx, ny, qa, lx, ly))
        wb = end_weight(math.hypot(qb[0] - lx, qb[1] - ly), _cos_inc(nx, ny, qb, lx, ly))
        return Measurement(ag, rg, (float(sg[0, 0]), float(sg[0, 1]), float(sg[1, 1])),
                           tuple(pts[0]), tuple(pts[1]), tuple(pts[2]), tuple(pts[3]),
                           float(stamp), mean_score, wa, wb)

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
    sc = np.asarray(score(pts_map), dtype=np.float64).reshape(-1)
    if sc.size != pts_map.shape[0]:
        raise ValueError(f"mirror stage: score returned {sc.size} values for "
                         f"{pts_map.shape[0]} points")
    return np.ascontiguousarray(np.where(np.isfinite(sc), np.clip(sc, 0.0, 1.0), 0.0))


def _to_map_pts(rows, pose) -> list[tuple[float, float]]:
    c, s_ = math.cos(pose[2]), math.sin(pose[2])
    x0, y0 = float(pose[0]), float(pose[1])
    return [(x0 + c * x - s_ * y, y0 + s_ * x + c * y) for x, y in rows]


def _cos_inc(nx: float, ny: float, p, lx: float, ly: float) -> float:
    d = math.hypot(p[0] - lx, p[1] - ly)
    return abs(nx * (p[0] - lx) + ny * (p[1] - ly)) / d if d > 0 else 1.0


def _on_line(line, lx: float, ly: float, bi: float, bj: float, fallback) -> tuple:
    """The segment of ``line`` between the rays of beams i and j (fallback: p_i-p_j)."""
    if line is None:
        return tuple(float(v) for v in fallback)
    a, rho = line
    nx, ny = math.cos(a), math.sin(a)
    cl = rho - (nx * lx + ny * ly)
    out = []
    for bb in (bi, bj):
        den = nx * math.cos(bb) + ny * math.sin(bb)
        t = cl / den if abs(den) > 1e-9 else -1.0
        if not (t > 0.0 and math.isfinite(t) and t < 1e3):
            return tuple(float(v) for v in fallback)
        out += [lx + t * math.cos(bb), ly + t * math.sin(bb)]
    return tuple(out)


def _segs_to_robot(segs_map: np.ndarray, pose: np.ndarray, margin: float = 0.0
                   ) -> np.ndarray:
    if segs_map.shape[0] == 0:
        return np.empty((0, 4))
    return K.segs_to_robot(np.ascontiguousarray(segs_map, dtype=np.float64), pose, margin)
