"""The tracker as plain Python (the reference of mirror_pre.tracking, whose numbers live in
arrays and whose work is done by mirror_pre.track_kernels and track_upkeep): the same update,
gating, ends, confirmation, removal and merging, one measurement at a time.

Below, the original notes of the method (method steps 4 and 5).

A track's state is the line (alpha, rho) in the map frame with its 2x2 covariance; the
endpoints live outside the state. 2x2 algebra is written out in floats: a few tracks are
updated per scan and numpy's per-call overhead would dominate.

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
from dataclasses import dataclass, field

import numpy as np

from mirror_pre.geometry import wrap
from mirror_pre.options import MirrorOptions

KEEP = 200  # end observations kept per side
END_QUALITY = 0.25  # end observations weighing less than this share of the best are not used
END_GOOD = 1.0 / (0.02 ** 2 + 0.1 ** 2)  # ... unless they place the end within ~0.1 m
BRACKET_MAX = 0.3  # an inner/outer bracket wider than this (m) is not used
ROBUST_K = 3  # the k-th most extreme inner end bounds the mirror
MID_NEAR = 0.1  # outer points more than this inside that bound are not ends (m)


class EndBuf:
    """The last KEEP end observations (x, y, weight) of one side of a track."""

    __slots__ = ("a", "n", "pos")

    def __init__(self) -> None:
        self.a = np.empty((KEEP, 3))
        self.n = 0
        self.pos = 0

    def append(self, x: float, y: float, w: float) -> None:
        row = self.a[self.pos]
        row[0] = x
        row[1] = y
        row[2] = w
        self.pos = (self.pos + 1) % KEEP
        self.n = min(self.n + 1, KEEP)

    def view(self) -> np.ndarray:
        return self.a[:self.n]

    def extend(self, other: EndBuf) -> None:
        for x, y, w in other.view():
            self.append(x, y, w)

    def __len__(self) -> int:
        return self.n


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


@dataclass
class Track:
    id: int
    alpha: float
    rho: float
    p_aa: float
    p_ar: float
    p_rr: float
    lo: tuple  # inner extreme points (x, y) on the line, lo has the smaller s
    hi: tuple
    created: int
    last_seen: int
    n_scans: int = 1
    evidence: float = 0.0
    confirmed: bool = False
    known: bool = False
    first_stamp: float = 0.0
    last_stamp: float = 0.0
    inner_lo: EndBuf = field(default_factory=EndBuf)  # inner end points per side (map)
    inner_hi: EndBuf = field(default_factory=EndBuf)
    mid_lo: EndBuf = field(default_factory=EndBuf)  # outer end points (on the wall) per side
    mid_hi: EndBuf = field(default_factory=EndBuf)
    surface_scans: int = 0
    version: int = 0
    _ends_key: tuple = (None, -1)
    _ends: tuple = ((0.0, 0.0), (0.0, 0.0))

    # -- geometry ------------------------------------------------------------------------
    def tangent(self) -> tuple[float, float]:
        return -math.sin(self.alpha), math.cos(self.alpha)

    def s_of(self, p) -> float:
        tx, ty = self.tangent()
        return tx * p[0] + ty * p[1]

    def point(self, s: float) -> tuple[float, float]:
        c, si = math.cos(self.alpha), math.sin(self.alpha)
        return (self.rho * c - s * si, self.rho * si + s * c)

    def dist(self, p) -> float:
        return abs(math.cos(self.alpha) * p[0] + math.sin(self.alpha) * p[1] - self.rho)

    def inner_span(self) -> tuple[float, float]:
        return self.s_of(self.lo), self.s_of(self.hi)

    def ends(self, mode: str = "bounded") -> tuple[tuple, tuple]:
        """The endpoint estimates (p1, p2) on the current line (cached until the next
        update)."""
        key = (mode, self.version)
        if self._ends_key == key:
            return self._ends
        s_lo, s_hi = self.inner_span()
        if mode == "bounded":
            s_lo = -self._robust_end(self.inner_lo, self.mid_lo, -1.0, -s_lo)
            s_hi = self._robust_end(self.inner_hi, self.mid_hi, 1.0, s_hi)
        self._ends = (self.point(s_lo), self.point(s_hi))
        self._ends_key = key
        return self._ends

    def _robust_end(self, inner: EndBuf, outer: EndBuf, sign: float, fallback: float
                    ) -> float:
        """One end, along ``sign`` * s. Every sighting brackets the true end e between its
        inner point q (the first beam inside the mirror, q <= e) and, where the return beside
        the gap lies on the line (the wall or frame), that outer point p (p >= e). With noise
        no e satisfies all brackets; e is where the violations balance: as many inner points
        beyond e as outer points short of it (a median-like crossing, robust to stray
        sightings). Outer points well inside the k-th most extreme inner point (k = 3) are
        surface returns in the middle of the mirror, not ends, and are left out. Without outer
        points: that inner bound. Only sightings that place an end well count: a yaw error of
        the pose moves a crossing along the line by range * dyaw / cos(incidence), so those
        weighing less than END_QUALITY of the best are left out unless they are good anyway
        (END_GOOD: within ~0.1 m)."""
        if not len(inner):
            return fallback
        tx, ty = self.tangent()
        return float(robust_end_ref(inner.view(), outer.view(), tx, ty, sign, fallback, ROBUST_K,
                                    MID_NEAR, END_GOOD, END_QUALITY))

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


def _flip(m: Measurement, ref_alpha: float) -> tuple[float, float, float, float, float]:
    a, r = m.alpha, m.rho
    ca, cb, cd = m.cov
    if abs(wrap(a - ref_alpha)) > 0.5 * math.pi:
        return wrap(a + math.pi), -r, ca, -cb, cd
    return a, r, ca, cb, cd


def _inv2(a: float, b: float, d: float) -> tuple[float, float, float] | None:
    det = a * d - b * b
    if not det > 1e-300:
        return None
    return d / det, -b / det, a / det


class Tracker:
    """The set of mirror tracks, in the map frame."""

    def __init__(self, opts: MirrorOptions) -> None:
        self.opts = opts
        self.tracks: list[Track] = []
        self.next_id = 0
        self.n_created = 0
        self.n_removed = 0
        self.removed_confirmed: list[dict] = []
        self._q_aa = math.radians(opts.process_noise_alpha_deg) ** 2
        self._q_rr = opts.process_noise_rho ** 2

    def reset(self) -> None:
        self.tracks = [t for t in self.tracks if t.known]

    # -- association ---------------------------------------------------------------------
    def gate(self, t: Track, m: Measurement) -> float | None:
        o = self.opts
        a, r, ca, cb, cd = _flip(m, t.alpha)
        na = wrap(a - t.alpha)
        nr = r - t.rho
        if abs(na) > math.radians(o.gate_angle_deg):
            return None
        if max(t.dist(m.a), t.dist(m.b)) > o.gate_distance:
            return None
        sa, sb = sorted((t.s_of(m.a), t.s_of(m.b)))
        lo, hi = t.inner_span()
        if max(0.0, sa - hi, lo - sb) > o.max_end_gap:
            return None
        inv = _inv2(t.p_aa + ca, t.p_ar + cb, t.p_rr + cd)
        if inv is None:
            return None
        ia, ib, id_ = inv
        d2 = na * na * ia + 2.0 * na * nr * ib + nr * nr * id_
        return d2 if d2 <= o.gate_chi2 else None

    def associate(self, m: Measurement) -> Track | None:
        best, bd = None, math.inf
        for t in self.tracks:
            d2 = self.gate(t, m)
            if d2 is not None and d2 < bd:
                best, bd = t, d2
        return best

    # -- update --------------------------------------------------------------------------
    def update(self, m: Measurement, scan: int) -> Track:
        t = self.associate(m)
        if t is None:
            t = self._new(m, scan)
            return t
        if t.last_seen == scan:  # a second piece of the same mirror in this scan: ends only
            self._extend(t, m)
            return t
        a, r, ca, cb, cd = _flip(m, t.alpha)
        # predict: static mirror with a little process noise
        paa = t.p_aa + self._q_aa
        par = t.p_ar
        prr = t.p_rr + self._q_rr
        inv = _inv2(paa + ca, par + cb, prr + cd)
        if inv is not None:
            ia, ib, id_ = inv
            # K = P S^-1
            k11 = paa * ia + par * ib
            k12 = paa * ib + par * id_
            k21 = par * ia + prr * ib
            k22 = par * ib + prr * id_
            na = wrap(a - t.alpha)
            nr = r - t.rho
            t.alpha = wrap(t.alpha + k11 * na + k12 * nr)
            t.rho = t.rho + k21 * na + k22 * nr
            # P = (I - K) P
            n_aa = (1.0 - k11) * paa - k12 * par
            n_ar = (1.0 - k11) * par - k12 * prr
            n_ra = -k21 * paa + (1.0 - k22) * par
            n_rr = -k21 * par + (1.0 - k22) * prr
            t.p_aa = max(n_aa, 1e-12)
            t.p_ar = 0.5 * (n_ar + n_ra)
            t.p_rr = max(n_rr, 1e-12)
            t.version += 1
        t.n_scans += 1
        t.last_seen = scan
        t.last_stamp = m.stamp
        t.evidence = min(t.evidence + self.opts.evidence_hit, self.opts.evidence_max)
        self._extend(t, m)
        self._confirm(t)
        return t

    def _new(self, m: Measurement, scan: int) -> Track:
        t = Track(self.next_id, m.alpha, m.rho, m.cov[0], m.cov[1], m.cov[2], m.a, m.b,
                  scan, scan, evidence=self.opts.evidence_hit, first_stamp=m.stamp,
                  last_stamp=m.stamp)
        self.next_id += 1
        self.n_created += 1
        self._extend(t, m)
        self.tracks.append(t)
        self._confirm(t)
        return t

    def _extend(self, t: Track, m: Measurement) -> None:
        """Endpoint update: the farthest pair of the projected ends (the paper's rule); the
        end observations are kept for the bounded estimate."""
        t.version += 1
        pts = (t.lo, t.hi, m.a, m.b)
        s = [t.s_of(p) for p in pts]
        i_lo = min(range(4), key=s.__getitem__)
        i_hi = max(range(4), key=s.__getitem__)
        t.lo = t.point(s[i_lo])
        t.hi = t.point(s[i_hi])
        sa, sb = s[2], s[3]
        (in_lo, out_lo), (in_hi, out_hi) = (((m.a, m.outer_a), (m.b, m.outer_b)) if sa <= sb
                                            else ((m.b, m.outer_b), (m.a, m.outer_a)))
        w_lo, w_hi = (m.w_a, m.w_b) if sa <= sb else (m.w_b, m.w_a)
        tol = self.opts.segment_tol
        for sign, q, p, w, inner, mids in ((-1.0, in_lo, out_lo, w_lo, t.inner_lo, t.mid_lo),
                                           (1.0, in_hi, out_hi, w_hi, t.inner_hi, t.mid_hi)):
            inner.append(q[0], q[1], w)
            if p is None or t.dist(p) > tol:
                continue
            gap = sign * (t.s_of(p) - t.s_of(q))
            if 0.0 < gap <= BRACKET_MAX:
                mids.append(p[0], p[1], w)

    def grow(self, t: Track, side: int, inner: tuple, outer: tuple | None,
             weight: float = 1.0) -> None:
        """Beams verified one by one beside end ``side`` (+1: hi, -1: lo): the mirror reaches
        ``inner``; ``outer`` (on the line) is where a wall returned the beam after them."""
        t.version += 1
        s_in = t.s_of(inner)
        lo, hi = t.inner_span()
        inner = t.point(s_in)
        if side > 0:
            t.inner_hi.append(inner[0], inner[1], weight)
            if s_in > hi:
                t.hi = inner
            lst = t.mid_hi
        else:
            t.inner_lo.append(inner[0], inner[1], weight)
            if s_in < lo:
                t.lo = inner
            lst = t.mid_lo
        if outer is not None and t.dist(outer) <= self.opts.segment_tol:
            gap = side * (t.s_of(outer) - s_in)
            if 0.0 < gap <= BRACKET_MAX:
                lst.append(outer[0], outer[1], weight)

    def _confirm(self, t: Track) -> None:
        o = self.opts
        if t.confirmed or t.known:
            return
        if (t.n_scans >= o.confirm_scans and t.evidence > 0.0
                and math.sqrt(t.p_aa) <= math.radians(o.confirm_sigma_alpha_deg)
                and t.normal_sigma() <= o.confirm_sigma_rho):
            t.confirmed = True

    # -- existence -----------------------------------------------------------------------
    def surface_evidence(self, t: Track) -> None:
        """This scan's beams returned from the track's surface: a wall, not a mirror."""
        t.surface_scans += 1
        t.evidence = max(t.evidence - self.opts.evidence_miss, -1e9)

    def maintain(self, scan: int) -> list[Track]:
        """Remove tracks that lost their evidence, unconfirmed ones not seen for long and
        ones that stay uncertain; merge tracks that became the same mirror."""
        o = self.opts
        keep, gone = [], []
        for t in self.tracks:
            stale = not t.confirmed and not t.known and scan - t.last_seen > o.drop_after_scans
            uncertain = (not t.confirmed and not t.known
                         and t.n_scans >= 4 * max(o.confirm_scans, 1))
            lost = t.evidence < o.evidence_min and not t.known
            (gone if (stale or uncertain or lost) else keep).append(t)
        for t in gone:
            if t.confirmed:
                self.removed_confirmed.append(t.to_dict(o.endpoint_mode))
        self.n_removed += len(gone)
        self.tracks = keep
        self._merge()
        return gone

    def _merge(self) -> None:
        i = 0
        while i < len(self.tracks):
            a = self.tracks[i]
            j = i + 1
            merged = False
            while j < len(self.tracks):
                b = self.tracks[j]
                m = Measurement(b.alpha, b.rho, (b.p_aa, b.p_ar, b.p_rr), b.lo, b.hi, None,
                                None)
                if self.gate(a, m) is not None:
                    self._fuse(a, b)
                    self.tracks.pop(j)
                    self.n_removed += 1
                    merged = True
                    continue
                j += 1
            if not merged:
                i += 1

    def _fuse(self, a: Track, b: Track) -> None:
        m = Measurement(b.alpha, b.rho, (b.p_aa, b.p_ar, b.p_rr), b.lo, b.hi, None, None)
        al, r, ca, cb, cd = _flip(m, a.alpha)
        inv = _inv2(a.p_aa + ca, a.p_ar + cb, a.p_rr + cd)
        if inv is not None:
            ia, ib, id_ = inv
            k11 = a.p_aa * ia + a.p_ar * ib
            k12 = a.p_aa * ib + a.p_ar * id_
            k21 = a.p_ar * ia + a.p_rr * ib
            k22 = a.p_ar * ib + a.p_rr * id_
            na, nr = wrap(al - a.alpha), r - a.rho
            a.alpha = wrap(a.alpha + k11 * na + k12 * nr)
            a.rho += k21 * na + k22 * nr
            n_aa = (1.0 - k11) * a.p_aa - k12 * a.p_ar
            n_ar = (1.0 - k11) * a.p_ar - k12 * a.p_rr
            n_rr = -k21 * a.p_ar + (1.0 - k22) * a.p_rr
            a.p_aa, a.p_ar, a.p_rr = max(n_aa, 1e-12), n_ar, max(n_rr, 1e-12)
        self._extend(a, m)
        # b's sides may be the other way round along a's line
        same = (a.s_of(b.hi) - a.s_of(b.lo)) >= 0.0
        b_lo, b_hi = (b.inner_lo, b.inner_hi) if same else (b.inner_hi, b.inner_lo)
        m_lo, m_hi = (b.mid_lo, b.mid_hi) if same else (b.mid_hi, b.mid_lo)
        a.inner_lo.extend(b_lo)
        a.inner_hi.extend(b_hi)
        a.mid_lo.extend(m_lo)
        a.mid_hi.extend(m_hi)
        a.version += 1
        a.n_scans += b.n_scans
        a.last_seen = max(a.last_seen, b.last_seen)
        a.first_stamp = min(a.first_stamp, b.first_stamp)
        a.last_stamp = max(a.last_stamp, b.last_stamp)
        a.evidence = min(max(a.evidence, b.evidence), self.opts.evidence_max)
        a.confirmed = a.confirmed or b.confirmed
        a.known = a.known or b.known
        self._confirm(a)

    # -- priors --------------------------------------------------------------------------
    def add_known(self, p1, p2, alpha: float, rho: float, cov) -> Track:
        t = Track(self.next_id, alpha, rho, cov[0][0], cov[0][1], cov[1][1],
                  tuple(p1), tuple(p2), -1, -1, n_scans=0, evidence=self.opts.evidence_max,
                  confirmed=True, known=True)
        if t.s_of(t.lo) > t.s_of(t.hi):
            t.lo, t.hi = t.hi, t.lo
        # snap the ends onto the line
        t.lo, t.hi = t.point(t.s_of(t.lo)), t.point(t.s_of(t.hi))
        self.next_id += 1
        self.tracks.append(t)
        return t

    def segments(self, which: str = "all", mode: str = "bounded", scan: int = 0
                 ) -> np.ndarray:
        """Map-frame segments (m, 4) of the tracks: ``all``, ``confirmed`` or ``fold`` (the
        confirmed ones and those seen in fold_min_scans scans, the last one at most 2 scans
        before ``scan``)."""
        rows = []
        k = self.opts.fold_min_scans
        for t in self.tracks:
            if which == "confirmed" and not (t.confirmed or t.known):
                continue
            if which == "fold" and not (t.confirmed or t.known or (
                    k > 0 and t.n_scans >= k and scan - t.last_seen <= 2)):
                continue
            p1, p2 = t.ends(mode)
            rows.append((p1[0], p1[1], p2[0], p2[1]))
        return np.array(rows, dtype=np.float64).reshape(-1, 4)


def robust_end_ref(q, p, tx, ty, sign, fallback, k, mid_near, w_good, w_rel):
    """NumPy reference of kernels.robust_end (see tracking.Track.ends)."""
    if q.shape[0] == 0:
        return fallback
    w_best = max(q[:, 2].max(), p[:, 2].max() if p.shape[0] else 0.0)
    w_min = min(w_good, w_rel * w_best)
    qs = np.sort(sign * (tx * q[q[:, 2] >= w_min, 0] + ty * q[q[:, 2] >= w_min, 1]))
    if qs.size == 0:
        return fallback
    bound = qs[qs.size - min(k, qs.size)]
    pw = p[p[:, 2] >= w_min] if p.shape[0] else np.zeros((0, 3))
    pv = sign * (tx * pw[:, 0] + ty * pw[:, 1])
    ps = np.sort(pv[pv >= bound - mid_near])
    if ps.size == 0:
        return bound
    v = np.unique(np.concatenate((qs, ps)))
    # f(e) = #(q > e) - #(p < e) below v[0], between neighbours, above v[-1]
    es = np.concatenate(([v[0] - 1.0], 0.5 * (v[1:] + v[:-1]), [v[-1] + 1.0]))
    f = (qs.size - np.searchsorted(qs, es, side="right")) - np.searchsorted(ps, es)
    zero = np.flatnonzero(f == 0)
    below = np.concatenate(([v[0]], v))
    above = np.concatenate((v, [v[-1]]))
    # not beyond both the k-th inner extreme and every outer point
    cap = max(bound, ps[-1])
    if zero.size:
        return min(0.5 * (below[zero[0]] + above[zero[-1]]), cap)
    neg = np.flatnonzero(f < 0)
    if neg.size and neg[0] > 0:
        return min(below[neg[0]], cap)
    return min(v[0], cap)


# -- lines between frames (mirror_pre.measurement.line_to_map) ----------------------------
def line_to_map_ref(alpha_r: float, rho_r: float, sigma_r: np.ndarray, pose: np.ndarray,
                    pose_cov: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Robot-frame line + covariance -> map frame (method step 4), any Sigma_R (2, 2):

        alpha_G = alpha_R + theta,   rho_G = rho_R + x cos(alpha_G) + y sin(alpha_G),
        Sigma_G = J_x P J_x^T + J_M Sigma_R J_M^T.
    """
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    ag = wrap(alpha_r + th)
    c, s = math.cos(ag), math.sin(ag)
    rg = rho_r + x * c + y * s
    d = -x * s + y * c  # d rho_G / d theta = d rho_G / d alpha_R
    jx = np.array([[0.0, 0.0, 1.0], [c, s, d]])
    jm = np.array([[1.0, 0.0], [d, 1.0]])
    p = np.asarray(pose_cov, dtype=np.float64)
    p = 0.5 * (p + p.T)
    sr = np.asarray(sigma_r, dtype=np.float64)
    sr = 0.5 * (sr + sr.T)
    return ag, rg, jx @ p @ jx.T + jm @ sr @ jm.T


def line_to_robot_ref(alpha_g: float, rho_g: float, pose: np.ndarray) -> tuple[float, float]:
    """Map-frame line -> robot frame (rho may come out negative)."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(alpha_g), math.sin(alpha_g)
    return wrap(alpha_g - th), rho_g - x * c - y * s
