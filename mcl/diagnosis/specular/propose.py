"""Step 1 of the specular fit: candidate mirror / glass segments from the residuals (RANSAC
lines through the simulated surface points of longer-than-simulated returns, or the real end
points of shorter ones, split into runs along the line)."""

from __future__ import annotations

import math

import numpy as np

from ..segments import Beams

MIN_BEAMS = 40
MIN_SCANS = 8
MIN_LENGTH_M = 0.2
GAP_M = 0.25
MAX_SEGMENTS = 3  # per kind


def ransac(pts: np.ndarray, scans: np.ndarray, tol: float, rng: np.random.Generator,
            max_segments: int = MAX_SEGMENTS) -> list[dict]:
    """Line runs through ``pts``: dicts p1, p2, n_beams, n_scans, members (indices)."""
    out = []
    remaining = np.arange(pts.shape[0])
    for _ in range(max_segments + 2):
        if remaining.size < MIN_BEAMS or len(out) >= max_segments:
            break
        p = pts[remaining]
        q = p[rng.choice(p.shape[0], min(p.shape[0], 1500), replace=False)]
        best, best_n = None, 0
        for _ in range(250):
            i, j = rng.integers(q.shape[0], size=2)
            dv = q[j] - q[i]
            ln = math.hypot(*dv)
            if ln < 0.05 or ln > 4.0:
                continue
            nv = np.array([-dv[1], dv[0]]) / ln
            cnt = int((np.abs((q - q[i]) @ nv) < tol).sum())
            if cnt > best_n:
                best, best_n = (q[i], nv), cnt
        if best is None:
            break
        c, nv = best
        for _ in range(3):  # least squares on the inliers
            inl = np.abs((p - c) @ nv) < tol
            if inl.sum() < 2:
                break
            c = p[inl].mean(0)
            _, _, vt = np.linalg.svd(p[inl] - c, full_matrices=False)
            nv = vt[1]
        inl = np.flatnonzero(np.abs((p - c) @ nv) < tol)
        uv = np.array([nv[1], -nv[0]])
        t = (p[inl] - c) @ uv
        order = np.argsort(t)
        ts = t[order]
        cuts = np.flatnonzero(np.diff(ts) > GAP_M) + 1
        runs = np.split(np.arange(ts.size), cuts)
        run = max(runs, key=len)
        members = remaining[inl[order[run]]]
        n_sc = np.unique(scans[members]).size
        lo, hi = ts[run[0]], ts[run[-1]]
        if len(run) < MIN_BEAMS or n_sc < MIN_SCANS or hi - lo < MIN_LENGTH_M:
            # the best line is no segment; take its inliers out and look again once more
            remaining = np.setdiff1d(remaining, remaining[inl])
            continue
        out.append({"p1": tuple(c + lo * uv), "p2": tuple(c + hi * uv), "n_beams": len(run),
                    "n_scans": int(n_sc), "members": members})
        remaining = np.setdiff1d(remaining, members)
    return out


def _threshold(b: Beams, sigma: float) -> float:
    return max(0.15, 8.0 * sigma)


def propose(b: Beams, kind: str, sigma: float, seed: int = 0, mapped: bool = False
            ) -> list[dict]:
    """Candidate segments of ``kind`` from the beams ``b`` at the current model. ``mapped``
    (glass): a pane the map draws as a wall, proposed like a mirror from the simulated
    surface points of longer-than-simulated returns (the beams that pass it return from
    what lies behind)."""
    free = b.first < 0  # not explained by a segment already in the model
    zc = np.where(free, b.za, np.nan)
    with np.errstate(invalid="ignore"):
        r = b.zr - zc
    thr = _threshold(b, sigma)
    rng = np.random.default_rng(seed)
    if kind == "mirror" or mapped:
        sel = np.flatnonzero(np.isfinite(r) & (r > thr))
        pts, tol = b.surf[sel], 0.03
    else:
        sel = np.flatnonzero(np.isfinite(r) & (r < -thr))
        pts, tol = b.real_xy[sel], max(0.03, 3.0 * sigma)
    if sel.size < MIN_BEAMS:
        return []
    props = ransac(pts, b.scan[sel], tol, rng)
    for p in props:
        p["kind"] = kind
        p["mapped"] = bool(mapped and kind == "glass")
        p["members"] = sel[p["members"]]
    return props
