"""Mirror or glass? A verified gap on a line the map draws as a wall may be a mirror (the beams
reflect there) or a pane of glass (most beams pass and return from the mapped room behind it):
behind a mapped pane the points as measured fit the map, and where the layout is regular the
reflected points fit it too, so verification by mirror symmetry cannot tell the two apart.
What each hypothesis predicts for the beams that cross the line does differ:

* **near normal incidence** a mirror returns its own surface (the beam comes straight back);
  a pane lets most of those beams through. Beams within ``glass_normal_deg`` of the line's
  normal that pass the line (return from behind it, or not at all) contradict a mirror;
* **returns at the pane itself**: a mirror returns nothing from its surface away from normal
  incidence, a pane of partial transmission returns a share of the beams at any incidence. A
  pane return sits on the line between beams that passed it: an *isolated* return on the line
  (its neighbours both passed) is what glass does and a mirror cannot (the frame or the wall
  beside a mirror returns runs of beams, not single ones between images). They are counted
  over the gap and ``glass_window`` beams either side (a verified gap may be a sub-gap
  between two pane returns), where the line is crossed within ``glass_reach`` of the gap;
* **how the image moves against the map as the robot moves**: a line found to be glass once
  stays glass (:class:`GlassLines`, map frame); a later gap on it is not a mirror even when
  this scan's beams happen to show no pane return, and a track on it loses its evidence. Each
  scan that sees glass cues on a line adds to that; a mirror, seen from anywhere, never
  shows them.

When the cues say glass the gap is not a mirror: it starts no track and no beam is folded
with it (the points as measured already fit the map: folding a correct return is harm).
The robot's own body seen in a mirror would be a further cue, for scanners that see their
own robot's outline (none of the simulated or shipped recordings has that, so it is not used).

:func:`pane_evidence` is the kernel (per gap; conventions of :mod:`mirror_pre.gaps`),
:func:`is_glass` the decision, :class:`GlassLines` the memory.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .bundles import glass_options
from .measurement import M_CANDIDATE, M_FINITE, M_I, M_J, M_SEG
from .track_kernels import F_EVIDENCE

# pane_evidence's output slots
G_ISOLATED, G_ON, G_THROUGH, G_NORMAL, G_NORMAL_THROUGH = range(5)


@njit(cache=True)
def pane_evidence(scan, seg, gap, opt, out) -> None:
    """The glass cues of the gap = (i, j) (j unwrapped on a full-turn scan) on the line of ``seg``
    (x1, y1, x2, y2; robot frame) over the beams i - window .. j + window that cross the line
    within ``reach`` of the segment's ends at an incidence with |cos| >= ``cos_grazing`` (opt:
    bundles.glass_options, a record). Into ``out`` (5,): isolated returns on the line (within
    ``band`` of it, across the line; both neighbouring beams passed it), returns on the line,
    beams that passed it (returned from at least ``deep`` behind it, or not at all), beams
    within acos(cos_normal) of normal incidence, and of those the ones that passed. Beams
    within acos(cos_surface) of normal incidence (where a mirror may return its surface) are
    left out of the first three."""
    i, j = gap
    o = opt[0]
    window, reach, band, deep = o.window, o.reach, o.band, o.deep
    cos_normal, cos_surface, cos_grazing = o.cos_normal, o.cos_surface, o.cos_grazing
    r = scan.ranges
    valid = scan.valid
    u = scan.u
    lx = scan.laser[0]
    ly = scan.laser[1]
    n = r.shape[0]
    circular = scan.circular
    for q in range(5):
        out[q] = 0.0
    ex = seg[2] - seg[0]
    ey = seg[3] - seg[1]
    ln = math.sqrt(ex * ex + ey * ey)
    if ln < 1e-9:
        return
    ex /= ln
    ey /= ln
    nx = -ey
    ny = ex
    cl = nx * (seg[0] - lx) + ny * (seg[1] - ly)
    if circular and j < i:
        j += n  # a gap across the end of a full-turn scan
    k0 = i - window
    k1 = j + window
    m = k1 - k0 + 1
    if m <= 0:
        return
    lab = np.full(m, -1, dtype=np.int64)  # -1 not crossing / neutral, 0 front, 1 on, 2 passed
    for q in range(m):
        ku = k0 + q
        if circular:
            k = ku % n
        else:
            if ku < 0 or ku >= n:
                continue
            k = ku
        den = nx * u[k, 0] + ny * u[k, 1]
        ci = abs(den)
        if ci < cos_grazing or ci < 1e-9:
            continue
        t = cl / den
        if not t > 0.0:
            continue
        s = ex * (lx + t * u[k, 0] - seg[0]) + ey * (ly + t * u[k, 1] - seg[1])
        if s < -reach or s > ln + reach:
            continue
        # how far the return lies from the line, across it (at grazing incidence a range
        # error along the beam is a small distance from the line)
        dp = (r[k] - t) * ci
        if not valid[k]:
            lb = 2
        elif dp < -band:
            lb = 0
        elif dp <= band:
            lb = 1
        elif dp >= deep:
            lb = 2
        else:
            lb = -1  # just behind the line: neither the pane nor the room behind it
        if ci >= cos_normal:
            out[G_NORMAL] += 1.0
            if lb == 2:
                out[G_NORMAL_THROUGH] += 1.0
        if ci >= cos_surface:
            continue
        lab[q] = lb
        if lb == 1:
            out[G_ON] += 1.0
        elif lb == 2:
            out[G_THROUGH] += 1.0
    for q in range(1, m - 1):
        if lab[q] == 1 and lab[q - 1] == 2 and lab[q + 1] == 2:
            out[G_ISOLATED] += 1.0


@njit(cache=True)
def pane_evidence_rows(scan, rows, opt, out) -> None:
    """pane_evidence for every measurement row (measurement.MEAS: i, j, the segment) of a
    scan, into out (rows, 5): one call per scan."""
    seg = np.empty(4)
    ev = np.empty(5)
    for q in range(rows.shape[0]):
        for e in range(4):
            seg[e] = rows[q, M_SEG + e]
        pane_evidence(scan, seg, (int(rows[q, M_I]), int(rows[q, M_J])), opt, ev)
        for e in range(5):
            out[q, e] = ev[e]


@njit(cache=True)
def glass_rows(ev, rows, measured, opt, out) -> bool:
    """is_glass (opt: bundles.glass_options) for every row (ev from pane_evidence_rows;
    measured: the candidates' scores as measured, by the rows' candidate column) into out
    (bool); whether any is glass."""
    anyg = False
    for q in range(rows.shape[0]):
        out[q] = rows[q, M_FINITE] != 0.0 and is_glass(
            ev[q], measured[int(rows[q, M_CANDIDATE])], opt)
        anyg = anyg or out[q]
    return anyg


@njit(cache=True)
def is_glass(ev: np.ndarray, measured: float, opt) -> bool:
    """The cues of :func:`pane_evidence` say glass (opt: bundles.glass_options): at least
    ``min_isolated`` isolated pane
    returns making at least ``isolated_share`` of the beams on or through the line; or one
    where the points as measured fit the map at least ``both_fit`` (both explanations fit, and
    a pane return says which); or at least ``min_normal_through`` beams near normal
    incidence passing the line (and three quarters of those)."""
    o = opt[0]
    min_isolated, isolated_share = o.min_isolated, o.isolated_share
    min_normal_through, both_fit = o.min_normal_through, o.both_fit
    iso, on, thru = ev[G_ISOLATED], ev[G_ON], ev[G_THROUGH]
    nrm, nthru = ev[G_NORMAL], ev[G_NORMAL_THROUGH]
    if iso >= min_isolated and iso >= isolated_share * (on + thru):
        return True
    if iso >= 1 and measured >= both_fit:
        return True
    return nthru >= min_normal_through and nthru >= 0.75 * nrm


class GlassLines:
    """Lines found to be glass (map frame), so that what one scan showed holds for the run:
    a candidate (or track) on one of them is not a mirror. ``match_deg`` / ``match_m``: how
    near in angle and across the line a segment must lie (and overlap it along the line)."""

    def __init__(self, match_deg: float = 5.0, match_m: float = 0.15) -> None:
        self.cos_match = math.cos(math.radians(match_deg))
        self.match_m = match_m
        self.lines: list[list] = []  # [x1, y1, x2, y2, scans]

    def __len__(self) -> int:
        return len(self.lines)

    def _find(self, a: np.ndarray, b: np.ndarray) -> int:
        d = b - a
        ld = float(np.hypot(*d))
        if ld < 1e-9:
            return -1
        for k, ln in enumerate(self.lines):
            p, q = np.array(ln[0:2]), np.array(ln[2:4])
            e = q - p
            le = float(np.hypot(*e))
            if abs(float(d @ e)) < self.cos_match * ld * le:
                continue
            e = e / le
            nrm = np.array([-e[1], e[0]])
            if max(abs(float((a - p) @ nrm)), abs(float((b - p) @ nrm))) > self.match_m:
                continue
            sa, sb = sorted((float((a - p) @ e), float((b - p) @ e)))
            if min(sb, le) - max(sa, 0.0) > -self.match_m:
                return k
        return -1

    def add(self, a, b) -> None:
        """A segment a-b (map frame) showed glass: a new line or the union with the one it
        lies on."""
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        k = self._find(a, b)
        if k < 0:
            self.lines.append([*a.tolist(), *b.tolist(), 1])
            return
        ln = self.lines[k]
        p, q = np.array(ln[0:2]), np.array(ln[2:4])
        e = (q - p) / float(np.hypot(*(q - p)))
        s = [0.0, float((q - p) @ e), float((a - p) @ e), float((b - p) @ e)]
        lo, hi = min(s), max(s)
        ln[0:4] = [*(p + lo * e).tolist(), *(p + hi * e).tolist()]
        ln[4] += 1

    def covers(self, a, b, min_scans: int = 1) -> bool:
        """Whether a-b lies on a line that showed glass in at least ``min_scans`` scans."""
        k = self._find(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
        return k >= 0 and self.lines[k][4] >= min_scans

    def to_list(self) -> list[dict]:
        return [{"p1": ln[0:2], "p2": ln[2:4], "scans": int(ln[4])} for ln in self.lines]


def to_map(pose: np.ndarray, x: float, y: float) -> tuple[float, float]:
    """A robot-frame point in the map frame at ``pose`` (x, y, yaw)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return pose[0] + c * x - s * y, pose[1] + s * x + c * y


class GlassScreen:
    """The stage's glass test of a scan's accepted measurements (rows of
    measurement.MEAS): a row whose gap shows the glass cues (:func:`pane_evidence`,
    :func:`is_glass`) or lies on a line found to be glass before (:class:`GlassLines`) is
    taken out; its line (map frame) is remembered, and tracks on a glass line lose their
    evidence (removed by the tracker's maintenance)."""

    def __init__(self, opts) -> None:
        self.opts = opts
        self.lines = GlassLines()
        self.rejected = 0
        o = opts
        self._opt = glass_options(o.glass_window, o.glass_reach, o.glass_band, o.glass_deep,
                                  math.cos(math.radians(o.glass_normal_deg)),
                                  math.cos(math.radians(o.normal_return_deg)),
                                  math.cos(math.radians(o.glass_grazing_deg)),
                                  o.glass_min_isolated, o.glass_isolated_share,
                                  o.glass_min_normal_through, o.glass_both_fit)
        self._ev = np.zeros((8, 5))
        self._glass = np.zeros(8, dtype=np.bool_)

    def reset(self) -> None:
        self.lines = GlassLines()

    def screen(self, sb, rows: np.ndarray, measured: np.ndarray, tracker) -> np.ndarray:
        """The rows to keep; ``measured``: the candidates' scores as measured (the
        verdict's, indexed by the rows' candidate column)."""
        na = rows.shape[0]
        if self._ev.shape[0] < na:
            self._ev = np.zeros((2 * na, 5))
            self._glass = np.zeros(2 * na, dtype=np.bool_)
        ev = self._ev[:na]
        pane_evidence_rows(sb.nb, rows, self._opt, ev)
        glass = self._glass[:na]
        if not glass_rows(ev, rows, measured, self._opt, glass) and not len(self.lines):
            return rows  # the usual case: no cue, no glass line
        keep = np.ones(na, dtype=bool)
        confirm = int(self.opts.glass_confirm_scans)
        pose = sb.pose
        for q in range(na):
            row = rows[q]
            if not row[M_FINITE]:
                continue
            a = to_map(pose, row[M_SEG], row[M_SEG + 1])
            b = to_map(pose, row[M_SEG + 2], row[M_SEG + 3])
            g = bool(glass[q])
            if g:
                self.lines.add(a, b)
            else:
                g = self.lines.covers(a, b, confirm)
            if g:
                keep[q] = False
                self.rejected += 1
        if not keep.all():
            self._discredit(tracker)
            return rows[keep]
        return rows

    def _discredit(self, tracker) -> None:
        """Tracks on a glass line: existence evidence to the floor (tracker.maintain removes
        them, the surface evidence's way)."""
        for t in tracker.tracks:
            if t.known:
                continue
            p1, p2 = t.ends(self.opts.endpoint_mode)
            if self.lines.covers(p1, p2, int(self.opts.glass_confirm_scans)):
                tracker.store.F[t._k, F_EVIDENCE] = -1e9
