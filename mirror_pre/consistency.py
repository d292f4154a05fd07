"""Is a track's image consistent as the robot moves? (issue 14: how the image moves against the
map.) A mirror reflects the mapped world into the same place from every pose: the beams that
pass a true mirror's segment return from points whose reflection across the mirror fits the
map, scan after scan, and their points as measured (the image, behind the mirror) do not. A
line that verified by coincidence (a room symmetric about a line through open space, a
doorway between two pieces of furniture) fits only from some poses: from the others the
reflection of the same beams misses the map while the points as measured fit it - from
there no mirror explains the beams, the room as mapped does.

Per scan, for every track that is not a known mirror, :func:`image_points` takes the beams
that cross the track's segment (its ends by the stage's endpoint_mode, END_MARGIN inside
them, at an incidence less edge-on than ``cos_grazing``) and return at least ``min_depth``
beyond it, and gives their points as measured and reflected across the segment's line (map
frame); the likelihood field scores them (one call) and :func:`image_verdicts` gives per
track the trimmed means (the verification's: the best 1 - trim share) of both and the
count. A scan *contradicts* the track when at least ``min_points`` beams pass it, their
reflection fits the map less than ``tau`` and the points as measured fit it better by
``image_margin``: the track then loses ``image_miss`` of existence evidence (the tracker
removes it below ``evidence_min``; a confirmed one goes to its removed list).

On the simulated mirror scenes no scan contradicts a true mirror (its image lies where the
map has nothing, or - mirror_office - its reflection fits better); on the real lab bag a
third of the scans that see the lab's false line do (the reflection misses, the wall as
measured fits).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .track_kernels import F_EVIDENCE
from .verification import trimmed_mean

END_MARGIN = 0.1  # (m) beams crossing a track this near its ends are left out (ends are uncertain)
IMAGE_DTYPE = np.dtype([("cos_grazing", np.float64), ("min_depth", np.float64),
                        ("end_margin", np.float64), ("trim", np.float64)])


def image_options(cos_grazing: float, min_depth: float, trim: float,
                  end_margin: float = END_MARGIN) -> np.ndarray:
    """The options of :func:`image_points` / :func:`image_verdicts` as a record (1,)."""
    rec = np.zeros(1, dtype=IMAGE_DTYPE)
    rec[0]["cos_grazing"] = cos_grazing
    rec[0]["min_depth"] = min_depth
    rec[0]["end_margin"] = end_margin
    rec[0]["trim"] = trim
    return rec


@njit(cache=True)
def image_points(scan, segs, opt, pts, owner) -> int:
    """The beams of ``scan`` (bundles.Scan: ranges, valid, u, laser, pose) crossing the
    map-frame segments ``segs`` (k, 4) more than opt.end_margin inside their ends, at
    |cos incidence| >= opt.cos_grazing, returning at least opt.min_depth beyond the crossing
    (along the beam): their points as measured into pts[2 m] and reflected across the
    segment's line into pts[2 m + 1] (map frame), the segment's index into owner[m],
    segment by segment. Returns m."""
    o = opt[0]
    cos_grazing, min_depth, end_margin = o.cos_grazing, o.min_depth, o.end_margin
    r = scan.ranges
    valid = scan.valid
    u = scan.u
    pose = scan.pose
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    ox = pose[0] + c * scan.laser[0] - s * scan.laser[1]
    oy = pose[1] + s * scan.laser[0] + c * scan.laser[1]
    n = r.shape[0]
    m = 0
    for q in range(segs.shape[0]):
        x1, y1 = segs[q, 0], segs[q, 1]
        ex = segs[q, 2] - x1
        ey = segs[q, 3] - y1
        ln = math.sqrt(ex * ex + ey * ey)
        if ln <= 2.0 * end_margin:
            continue
        ex /= ln
        ey /= ln
        nx = -ey
        ny = ex
        cl = nx * (x1 - ox) + ny * (y1 - oy)
        for k in range(n):
            if not valid[k]:
                continue
            ux = c * u[k, 0] - s * u[k, 1]
            uy = s * u[k, 0] + c * u[k, 1]
            den = nx * ux + ny * uy
            if abs(den) < cos_grazing or abs(den) < 1e-9:
                continue
            t = cl / den
            if not t > 0.0 or r[k] - t < min_depth:
                continue
            sa = ex * (ox + t * ux - x1) + ey * (oy + t * uy - y1)
            if sa < end_margin or sa > ln - end_margin:
                continue
            px = ox + r[k] * ux
            py = oy + r[k] * uy
            d = nx * (px - x1) + ny * (py - y1)
            pts[2 * m, 0] = px
            pts[2 * m, 1] = py
            pts[2 * m + 1, 0] = px - 2.0 * d * nx
            pts[2 * m + 1, 1] = py - 2.0 * d * ny
            owner[m] = q
            m += 1
    return m


@njit(cache=True)
def image_verdicts(scores, owner, m, opt, out) -> None:
    """Per segment q (out (k, 3)): the trimmed mean (opt.trim) of the scores of its reflected
    points, of its points as measured, and their count (``scores`` of image_points' 2 m
    points, measured / reflected interleaved; owner sorted, as image_points leaves it)."""
    trim = opt[0].trim
    k = out.shape[0]
    for q in range(k):
        out[q, 0] = 0.0
        out[q, 1] = 0.0
        out[q, 2] = 0.0
    meas = np.empty(max(m, 1))
    refl = np.empty(max(m, 1))
    use = np.ones(max(m, 1), dtype=np.bool_)
    for i in range(m):
        meas[i] = scores[2 * i]
        refl[i] = scores[2 * i + 1]
    a = 0
    while a < m:
        q = owner[a]
        b = a
        while b < m and owner[b] == q:
            b += 1
        tr, _, cnt = trimmed_mean(refl, a, b, use, trim)
        tm, _, _ = trimmed_mean(meas, a, b, use, trim)
        out[q, 0] = tr
        out[q, 1] = tm
        out[q, 2] = cnt
        a = b


class ImageCheck:
    """The stage's per-scan image-consistency test of its tracks (module docstring): tracks
    whose image this pose contradicts lose ``image_miss`` existence evidence."""

    def __init__(self, opts) -> None:
        self.opts = opts
        self._opt = image_options(math.cos(math.radians(opts.glass_grazing_deg)),
                                  opts.min_depth, opts.verify_trim)
        self.contradicted = 0  # track-scans contradicted over the run

    def check(self, sb, score, tracker) -> int:
        """One scan (``sb``: the stage's scan bundle, pose set; ``score``: map-frame points
        (k, 2) -> [0, 1]); returns the tracks contradicted."""
        o = self.opts
        tracks = [t for t in tracker.tracks if not t.known]
        if not tracks:
            return 0
        segs = np.empty((len(tracks), 4))
        for q, t in enumerate(tracks):
            p1, p2 = t.ends(o.endpoint_mode)
            segs[q] = (p1[0], p1[1], p2[0], p2[1])
        n = sb.ranges.size
        pts = np.empty((2 * n * len(tracks), 2))
        owner = np.empty(n * len(tracks), dtype=np.int64)
        m = image_points(sb.nb, segs, self._opt, pts, owner)
        if m < o.min_points:
            return 0
        sc = score(pts[:2 * m])
        out = np.zeros((len(tracks), 3))
        image_verdicts(sc, owner, m, self._opt, out)
        hit = 0
        F = tracker.store.F
        for q, t in enumerate(tracks):
            tr, tm, cnt = out[q]
            if cnt >= o.min_points and tr < o.tau and tm >= tr + o.image_margin:
                F[t._k, F_EVIDENCE] = max(F[t._k, F_EVIDENCE] - o.image_miss, -1e9)
                hit += 1
        self.contradicted += hit
        return hit
