"""EKF tracking of mirror lines in the map frame (method steps 4 and 5).

A track's state is the line (alpha, rho) in the map frame with its 2x2 covariance; the
endpoints live outside the state. The numbers live in a :class:`TrackStore` (arrays, one slot
per track) and the work is done by the numba kernels of :mod:`mirror_pre.track_kernels`, so
that a scan's updates cost a few calls; :class:`Track` is a view of one slot.

Per measurement (already in the map frame, Sigma_G including the pose covariance):

* association: the measurement is flipped onto each track's orientation (wrapped angles) and
  gated by the Mahalanobis distance nu^T (P + Sigma_G)^-1 nu < gate_chi2, plus plain geometric
  gates (angle, distance of its ends from the track line, gap along the line), nearest wins;
* update: standard EKF with H = I (after a small process noise, mirrors being static);
* endpoints (``endpoint_mode``): ``farthest`` is the paper's rule (the pair of the four
  projected endpoints farthest apart). The measured ends are the crossings of the first and
  last beams *inside* the gap with the line, so they never lie beyond the true ends and the
  farthest pair grows toward them. ``bounded`` (default) also keeps the returns just outside
  the gap that lie on the track line (the wall or frame beside the mirror): every sighting
  brackets the end between its inner and its outer point, and the end is where the
  violations of those brackets balance (:meth:`Track.ends`), from the sightings that place an
  end well (near, not grazing: a small pose yaw error moves a far, grazing crossing a lot). It
  halves the bias of the inner points and shrugs off single bad sightings, which the farthest
  pair keeps for ever.
* existence: log-odds evidence, + per scan that sees the track, - per scan whose beams return
  from the track's surface at a clear incidence (a wall there, not a mirror); tracks below
  ``evidence_min`` are removed, as are unconfirmed tracks not seen for ``drop_after_scans``
  and tracks that stay uncertain (unconfirmed after 4 x confirm_scans sightings).
* confirmation: seen in ``confirm_scans`` scans with 1-sigma below the confirm thresholds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import track_kernels as TK
from . import track_upkeep as TU
from .bundles import track_store, tracker_options
from .geometry import wrap
from .options import MirrorOptions

KEEP = 200  # end observations kept per side
END_QUALITY = 0.25  # end observations weighing less than this share of the best are not used
END_GOOD = 1.0 / (0.02 ** 2 + 0.1 ** 2)  # ... unless they place the end within ~0.1 m
BRACKET_MAX = 0.3  # an inner/outer bracket wider than this (m) is not used
ROBUST_K = 3  # the k-th most extreme inner end bounds the mirror
MID_NEAR = 0.1  # outer points more than this inside that bound are not ends (m)


@dataclass
class Measurement:
    """A verified gap in the map frame."""

    alpha: float
    rho: float
    cov: tuple  # (a, b, d): [[a, b], [b, d]]
    a: tuple  # inner end points (x, y), map frame
    b: tuple
    outer_a: tuple | None  # the returns beside the gap (on the side of a / b)
    outer_b: tuple | None
    stamp: float = 0.0
    score: float = 0.0
    w_a: float = 1.0  # weights of the end points (see end_weight)
    w_b: float = 1.0

    def row(self) -> np.ndarray:
        """As a track_kernels measurement row (MCOLS)."""
        oa, ob = self.outer_a, self.outer_b
        return np.array([self.alpha, self.rho, *self.cov, *self.a, *self.b,
                         *(oa if oa is not None else (0.0, 0.0)),
                         *(ob if ob is not None else (0.0, 0.0)),
                         float(oa is not None), float(ob is not None), self.stamp,
                         self.score, self.w_a, self.w_b], dtype=np.float64)


class TrackStore:
    """The arrays of the tracks (see mirror_pre.track_kernels), one slot per track; slots of
    removed tracks are reused. F (floats), I (ints), E (end observations), EC (their counts),
    O (their order) and ``nb``, the bundles.TrackStore over them the kernels take (built
    again when the arrays grow)."""

    def __init__(self, capacity: int = 8) -> None:
        self.F = np.zeros((capacity, TK.NF))
        self.I = np.zeros((capacity, TK.NI), dtype=np.int64)
        self.E = np.zeros((capacity, 4, KEEP, 3))
        self.EC = np.zeros((capacity, 4, 3), dtype=np.int64)
        self.O = np.zeros((capacity, 4, KEEP), dtype=np.int64)
        self.scratch = np.zeros(TK.NM)
        self.free = list(range(capacity - 1, -1, -1))
        self._bundle()

    def _bundle(self) -> None:
        self.nb = track_store(self.F, self.I, self.E, self.EC, self.O, self.scratch)

    def take(self) -> int:
        if not self.free:
            c = self.F.shape[0]
            self.F = np.concatenate([self.F, np.zeros_like(self.F)])
            self.I = np.concatenate([self.I, np.zeros_like(self.I)])
            self.E = np.concatenate([self.E, np.zeros_like(self.E)])
            self.EC = np.concatenate([self.EC, np.zeros_like(self.EC)])
            self.O = np.concatenate([self.O, np.zeros_like(self.O)])
            self.free = list(range(2 * c - 1, c - 1, -1))
            self._bundle()
        return self.free.pop()

    def give(self, k: int) -> None:
        self.free.append(k)


class EndBuf:
    """The end observations (x, y, weight) of one side of a track (a view of the store)."""

    __slots__ = ("_t", "_side")

    def __init__(self, track: Track, side: int) -> None:
        self._t = track
        self._side = side

    def view(self) -> np.ndarray:
        st, k = self._t._st, self._t._k
        return st.E[k, self._side, :st.EC[k, self._side, 0]]

    def append(self, x: float, y: float, w: float) -> None:
        st = self._t._st
        TK.append(st.nb, self._t._k, self._side, (float(x), float(y), float(w)))

    def __len__(self) -> int:
        return int(self._t._st.EC[self._t._k, self._side, 0])


def _fcol(c: int, doc: str):
    def get(self):
        return float(self._st.F[self._k, c])

    def put(self, v):
        self._st.F[self._k, c] = v
        self._st.I[self._k, TK.I_VERSION] += 1  # the cached ends are stale

    return property(get, put, doc=doc)


def _icol(c: int, doc: str, kind=int):
    def get(self):
        return kind(self._st.I[self._k, c])

    def put(self, v):
        self._st.I[self._k, c] = int(v)

    return property(get, put, doc=doc)


def _pcol(c: int, doc: str):
    def get(self):
        F = self._st.F
        return (float(F[self._k, c]), float(F[self._k, c + 1]))

    def put(self, p):
        self._st.F[self._k, c] = p[0]
        self._st.F[self._k, c + 1] = p[1]
        self._st.I[self._k, TK.I_VERSION] += 1

    return property(get, put, doc=doc)


class Track:
    """One tracked mirror: a view of its slot in the tracker's store (map frame)."""

    __slots__ = ("_st", "_k", "inner_lo", "inner_hi", "mid_lo", "mid_hi")

    alpha = _fcol(TK.F_ALPHA, "angle of the line's normal (rad)")
    rho = _fcol(TK.F_RHO, "offset of the line (m): n . x = rho")
    p_aa = _fcol(TK.F_P_AA, "covariance of (alpha, rho)")
    p_ar = _fcol(TK.F_P_AR, "")
    p_rr = _fcol(TK.F_P_RR, "")
    lo = _pcol(TK.F_LO_X, "inner extreme point (x, y) with the smaller s")
    hi = _pcol(TK.F_HI_X, "inner extreme point with the larger s")
    evidence = _fcol(TK.F_EVIDENCE, "existence log-odds")
    first_stamp = _fcol(TK.F_FIRST_STAMP, "")
    last_stamp = _fcol(TK.F_LAST_STAMP, "")
    id = _icol(TK.I_ID, "")
    created = _icol(TK.I_CREATED, "scan that made it (-1: known)")
    last_seen = _icol(TK.I_LAST_SEEN, "")
    n_scans = _icol(TK.I_N_SCANS, "scans that saw it")
    confirmed = _icol(TK.I_CONFIRMED, "", bool)
    known = _icol(TK.I_KNOWN, "a known mirror (mirrors.json)", bool)
    surface_scans = _icol(TK.I_SURFACE_SCANS, "scans whose beams returned from its surface")
    version = _icol(TK.I_VERSION, "bumped by every change of the line or the ends")

    def __init__(self, store: TrackStore, slot: int) -> None:
        self._st = store
        self._k = slot
        self.inner_lo = EndBuf(self, TK.INNER_LO)  # inner end points per side (map)
        self.inner_hi = EndBuf(self, TK.INNER_HI)
        self.mid_lo = EndBuf(self, TK.MID_LO)  # outer end points (on the wall) per side
        self.mid_hi = EndBuf(self, TK.MID_HI)

    def _detach(self) -> None:
        """Keep this track's numbers in a store of its own (its slot is given back)."""
        own = TrackStore(1)
        st, k = self._st, self._k
        own.F[0], own.I[0], own.E[0], own.EC[0], own.O[0] = (st.F[k], st.I[k], st.E[k],
                                                             st.EC[k], st.O[k])
        own.free = []
        self._st.give(self._k)
        self._st, self._k = own, 0

    def __repr__(self) -> str:
        return (f"Track(id={self.id}, alpha={self.alpha:.4f}, rho={self.rho:.4f}, "
                f"n_scans={self.n_scans}, confirmed={self.confirmed}, known={self.known})")

    # -- geometry ------------------------------------------------------------------------
    def tangent(self) -> tuple[float, float]:
        a = self.alpha
        return -math.sin(a), math.cos(a)

    def s_of(self, p) -> float:
        a = self.alpha
        return math.cos(a) * p[1] - math.sin(a) * p[0]

    def point(self, s: float) -> tuple[float, float]:
        a, r = self.alpha, self.rho
        c, si = math.cos(a), math.sin(a)
        return (r * c - s * si, r * si + s * c)

    def dist(self, p) -> float:
        a = self.alpha
        return abs(math.cos(a) * p[0] + math.sin(a) * p[1] - self.rho)

    def inner_span(self) -> tuple[float, float]:
        return self.s_of(self.lo), self.s_of(self.hi)

    def ends(self, mode: str = "bounded") -> tuple[tuple, tuple]:
        """The endpoint estimates (p1, p2) on the current line. ``farthest``: the inner
        extremes (the paper's rule). ``bounded``: every sighting brackets the true end e
        between its inner point q (the first beam inside the mirror, q <= e) and, where the
        return beside the gap lies on the line (the wall or frame), that outer point p
        (p >= e). With noise no e satisfies all brackets; e is where the violations balance:
        as many inner points beyond e as outer points short of it (a median-like crossing,
        robust to stray sightings; endpoints.robust_end). Outer points well inside the k-th
        most extreme inner point (k = 3) are surface returns in the middle of the mirror, not
        ends, and are left out. Without outer points: that inner bound. Only sightings that
        place an end well count: a yaw error of the pose moves a crossing along the line by
        range * dyaw / cos(incidence), so those weighing less than END_QUALITY of the best
        are left out unless they are good anyway (END_GOOD: within ~0.1 m). Cached until the
        next change."""
        st = self._st
        x1, y1, x2, y2 = TU.ends(st.nb, self._k, _TP_ENDS[mode == "bounded"])
        return (x1, y1), (x2, y2)

    def normal_sigma(self, s: float | None = None) -> float:
        """1-sigma offset of the line across itself at coordinate s (default: the middle of
        the segment): var = s^2 P_aa - 2 s P_ar + P_rr (rho alone is large and correlated
        with alpha for lines far from the map origin)."""
        if s is None:
            lo, hi = self.inner_span()
            s = 0.5 * (lo + hi)
        return math.sqrt(max(s * s * self.p_aa - 2.0 * s * self.p_ar + self.p_rr, 0.0))

    def length(self) -> float:
        s_lo, s_hi = self.inner_span()
        return s_hi - s_lo

    def cov(self) -> list[list[float]]:
        return [[self.p_aa, self.p_ar], [self.p_ar, self.p_rr]]

    def to_dict(self, mode: str = "bounded") -> dict:
        p1, p2 = self.ends(mode)
        return {"id": self.id, "p1": [float(p1[0]), float(p1[1])],
                "p2": [float(p2[0]), float(p2[1])], "alpha": float(wrap(self.alpha)),
                "rho": float(self.rho), "cov": self.cov(), "confirmed": bool(self.confirmed),
                "n_scans": int(self.n_scans), "known": bool(self.known),
                "evidence": float(self.evidence),
                "first_stamp": float(self.first_stamp), "last_stamp": float(self.last_stamp)}


def end_weight(range_m: float, cos_inc: float) -> float:
    """Weight of an end observation: 1 / (2 cm^2 + (range * 1 deg / cos(incidence))^2)."""
    a = range_m * 0.0175 / max(abs(cos_inc), 0.1)
    return 1.0 / (0.02 ** 2 + a * a)


def tracker_params(o: MirrorOptions, endpoint_mode: str | None = None) -> np.ndarray:
    """The tracker's options as the kernels take them (bundles.tracker_options: a record of
    the fields of track_kernels.TPAR; angles in radians, variances), with another endpoint
    rule than o.endpoint_mode if given."""
    mode = o.endpoint_mode if endpoint_mode is None else endpoint_mode
    v = {"gate_angle": math.radians(o.gate_angle_deg), "gate_distance": o.gate_distance,
         "max_end_gap": o.max_end_gap, "gate_chi2": o.gate_chi2,
         "q_aa": math.radians(o.process_noise_alpha_deg) ** 2,
         "q_rr": o.process_noise_rho ** 2, "evidence_hit": o.evidence_hit,
         "evidence_max": o.evidence_max, "segment_tol": o.segment_tol,
         "confirm_scans": o.confirm_scans,
         "confirm_sigma_alpha": math.radians(o.confirm_sigma_alpha_deg),
         "confirm_sigma_rho": o.confirm_sigma_rho, "evidence_miss": o.evidence_miss,
         "bracket_max": BRACKET_MAX, "robust_k": ROBUST_K, "mid_near": MID_NEAR,
         "end_good": END_GOOD, "end_quality": END_QUALITY, "measure_every": o.measure_every,
         "mature_scans": o.mature_scans, "fold_min_scans": o.fold_min_scans,
         "evidence_min": o.evidence_min, "drop_after_scans": o.drop_after_scans,
         "bounded": mode == "bounded", "end_margin": o.end_margin}
    return tracker_options(v)


# Track.ends() reads only the fixed constants and the endpoint rule
_TP_ENDS = {b: tracker_params(MirrorOptions(), "bounded" if b else "farthest")
            for b in (True, False)}


class Tracker:
    """The set of mirror tracks, in the map frame."""

    def __init__(self, opts: MirrorOptions) -> None:
        self.opts = opts
        self.store = TrackStore()
        self.tracks: list[Track] = []
        self.next_id = 0
        self.n_created = 0
        self.n_removed = 0
        self.removed_confirmed: list[dict] = []
        self.tp = tracker_params(opts)
        self._tp_modes = {"bounded" if opts.endpoint_mode == "bounded" else "farthest": self.tp}
        self._act = np.empty(0, dtype=np.int64)
        self._act_key: tuple = ()

    def reset(self) -> None:
        keep = []
        for t in self.tracks:
            if t.known:
                keep.append(t)
            else:
                t._detach()
        self.tracks = keep

    def act(self) -> np.ndarray:
        """The slots of the tracks, in order (cached while the list stays)."""
        tr = self.tracks
        key = (id(tr), len(tr))
        if self._act_key != key:
            self._act = np.array([t._k for t in tr], dtype=np.int64)
            self._act_key = key
        return self._act

    def n_confirmed(self) -> int:
        """Tracks confirmed (or known)."""
        return int(TU.n_confirmed(self.store.I, self.act())) if self.tracks else 0

    def _tp_for(self, mode: str) -> np.ndarray:
        """The tracker's options with endpoint rule ``mode`` (bounded, else farthest)."""
        mode = "bounded" if mode == "bounded" else "farthest"
        if mode not in self._tp_modes:
            self._tp_modes[mode] = tracker_params(self.opts, mode)
        return self._tp_modes[mode]

    def _own(self, t: Track) -> None:
        if t._st is not self.store:
            raise ValueError("track of another tracker")

    # -- association ---------------------------------------------------------------------
    def gate(self, t: Track, m: Measurement) -> float | None:
        self._own(t)
        d2 = TK.gate(self.store.nb, t._k, m.row(), self.tp)
        return None if d2 < 0.0 else float(d2)

    def associate(self, m: Measurement) -> Track | None:
        k = TK.associate(self.store.nb, self.act(), m.row(), self.tp)
        return None if k < 0 else self._by_slot(k)

    def _by_slot(self, k: int) -> Track:
        for t in self.tracks:
            if t._k == k:
                return t
        raise KeyError(k)

    # -- update --------------------------------------------------------------------------
    def update(self, m: Measurement, scan: int) -> Track:
        """Associate m and apply it (EKF, ends, confirmation), or start a new track."""
        st = self.store
        row = m.row()
        k = TK.associate(st.nb, self.act(), row, self.tp)
        if k < 0:
            return self._new(row, scan)
        TK.update_track(st.nb, k, row, scan, self.tp)
        return self._by_slot(k)

    def update_rows(self, rows: np.ndarray, stamp: float, scan: int) -> None:
        """update() for a scan's measurement rows (measurement.MEAS; those not finite are
        skipped), in order."""
        st = self.store
        q = 0
        while q < rows.shape[0]:
            q = TK.update_rows(st.nb, self.act(), rows, q, stamp, scan, self.tp)
            if q < rows.shape[0]:  # no track takes row q: a new one
                m = np.empty(TK.NM)
                TK.meas_from_row(rows[q], stamp, m)
                self._new(m, scan)
                q += 1

    def _new(self, row: np.ndarray, scan: int) -> Track:
        st = self.store
        k = st.take()
        TK.new_track(st.nb, k, row, self.next_id, scan, self.tp)
        self.next_id += 1
        self.n_created += 1
        t = Track(st, k)
        self.tracks.append(t)
        self._act_key = ()
        return t

    def grow(self, t: Track, side: int, inner: tuple, outer: tuple | None,
             weight: float = 1.0) -> None:
        """Beams verified one by one beside end ``side`` (+1: hi, -1: lo): the mirror reaches
        ``inner``; ``outer`` (on the line) is where a wall returned the beam after them."""
        self._own(t)
        st = self.store
        ox, oy = outer if outer is not None else (0.0, 0.0)
        g = np.array([1.0, side, inner[0], inner[1], weight, outer is not None, ox, oy],
                     dtype=np.float64)  # a growth row (growth.GROW_ROW)
        TK.grow(st.nb, t._k, g, self.tp)

    def grow_rows(self, act: np.ndarray, rows: np.ndarray) -> None:
        """grow() for the rows of growth.grow_out (per track of ``act`` and side)."""
        st = self.store
        TK.grow_all(st.nb, act, rows, self.tp)

    # -- existence -----------------------------------------------------------------------
    def surface_evidence(self, t: Track) -> None:
        """This scan's beams returned from the track's surface: a wall, not a mirror."""
        t.surface_scans += 1
        st = self.store
        st.F[t._k, TK.F_EVIDENCE] = max(st.F[t._k, TK.F_EVIDENCE] - self.opts.evidence_miss,
                                       -1e9)

    def surface_rows(self, act: np.ndarray, surf: np.ndarray, thru: np.ndarray) -> None:
        """surface_evidence for the tracks of ``act`` whose surface this scan's beams
        returned from (surf: beams returning from it, thru: passing it)."""
        TU.surface(self.store.F, self.store.I, act, surf, thru, self.tp)

    def maintain(self, scan: int) -> list[Track]:
        """Remove tracks that lost their evidence, unconfirmed ones not seen for long and
        ones that stay uncertain; merge tracks that became the same mirror."""
        if not self.tracks:
            return []
        st = self.store
        act = self.act()
        out = np.empty(act.size, dtype=np.bool_)
        gone = []
        if TU.removable(st.F, st.I, act, scan, self.tp, out):
            keep = []
            for t, g in zip(self.tracks, out.tolist()):
                (gone if g else keep).append(t)
            for t in gone:
                if t.confirmed:
                    self.removed_confirmed.append(t.to_dict(self.opts.endpoint_mode))
                t._detach()
            self.n_removed += len(gone)
            self.tracks = keep
            act = self.act()
        if len(self.tracks) > 1:
            merged = np.empty(act.size, dtype=np.bool_)
            if TU.merge(st.nb, act, self.tp, merged):
                keep = []
                for t, g in zip(self.tracks, merged.tolist()):
                    if g:
                        t._detach()
                        self.n_removed += 1
                    else:
                        keep.append(t)
                self.tracks = keep
        return gone

    # -- priors --------------------------------------------------------------------------
    def add_known(self, p1, p2, alpha: float, rho: float, cov) -> Track:
        st = self.store
        k = st.take()
        m = Measurement(alpha, rho, (cov[0][0], cov[0][1], cov[1][1]), tuple(p1), tuple(p2),
                        None, None).row()
        TK.init_track(st.nb, k, m, self.next_id, -1, self.tp)  # scan -1: known
        t = Track(st, k)
        if t.s_of(t.lo) > t.s_of(t.hi):
            t.lo, t.hi = t.hi, t.lo
        # snap the ends onto the line
        t.lo, t.hi = t.point(t.s_of(t.lo)), t.point(t.s_of(t.hi))
        self.next_id += 1
        self.tracks.append(t)
        self._act_key = ()
        return t

    def fold_segments(self, pose: np.ndarray, extra: np.ndarray, scan: int) -> np.ndarray:
        """The robot-frame segments (m, 4) to fold with: the tracks to fold (see segments,
        ends by the options' endpoint_mode) extended by the options' end_margin, then the
        rows of ``extra`` (robot frame)."""
        if not self.tracks:
            return np.array(extra, dtype=np.float64).reshape(-1, 4)
        out = np.empty((len(self.tracks) + extra.shape[0], 4))
        m = TU.fold_segments(self.store.nb, self.act(), scan, self.tp, pose, extra, out)
        return out[:m]

    def segments(self, which: str = "all", mode: str = "bounded", scan: int = 0
                 ) -> np.ndarray:
        """Map-frame segments (m, 4) of the tracks: ``all``, ``confirmed`` or ``fold`` (the
        confirmed ones and those seen in fold_min_scans scans, the last one at most 2 scans
        before ``scan``)."""
        code = {"all": 0, "confirmed": 1, "fold": 2}[which]
        out = np.empty((len(self.tracks), 4))
        m = TU.segments(self.store.nb, self.act(), code, scan, self._tp_for(mode), out)
        return out[:m]
