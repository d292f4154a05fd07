"""numba kernels of the reflection (method step 2): the candidate gaps' returns reflected
across their lines and unfolded through further mirrors, the tracks serving as those
(batch_reflect, with _similar telling a track on the candidate's own line).
Conventions in :mod:`mirror_pre.kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .crossings import trace_ray_masked
from .kernels_common import EPS


@njit(cache=True)
def _similar(nx: float, ny: float, c: float, seg: np.ndarray, cos_gate: float,
             dist_gate: float) -> bool:
    ex = seg[2] - seg[0]
    ey = seg[3] - seg[1]
    ln = math.sqrt(ex * ex + ey * ey)
    if ln < EPS:
        return False
    if abs(nx * (-ey / ln) + ny * (ex / ln)) < cos_gate:
        return False
    return (abs(nx * seg[0] + ny * seg[1] - c) < dist_gate
            and abs(nx * seg[2] + ny * seg[3] - c) < dist_gate)


@njit(cache=True)
def batch_reflect(r: np.ndarray, valid: np.ndarray, u: np.ndarray, lx: float,
                  ly: float, cands: np.ndarray, lines: np.ndarray, which: np.ndarray,
                  tr_segs: np.ndarray, max_bounces: int, cos_gate: float, dist_gate: float,
                  out_ref: np.ndarray, out_dir: np.ndarray, out_raw: np.ndarray,
                  out_idx: np.ndarray, out_depth: np.ndarray, offsets: np.ndarray,
                  max_pts: int = 0) -> int:
    """The returns of the beams strictly between each candidate's i and ju (indices mod n)
    reflected across its line n . x = c (method step 2), the reflected rays unfolded through
    further mirrors up to ``max_bounces - 1`` more times; beams without return are left out,
    returns in front of the line kept as measured. For the candidates ``which`` (indices into
    cands / lines; a line (0, 0, 0) gives none), the tracks in
    ``tr_segs`` (robot frame) serving as further mirrors except those on the candidate's
    own line. Points of candidate which[q] are out_*[offsets[q]:offsets[q + 1]]: reflected,
    as measured but unfolded through the tracks (out_dir), as measured (out_raw);
    out_depth: how far behind the line the return lies (0 in front of it). With ``max_pts``
    > 0 a long gap is thinned to about that many returns (evenly spaced)."""
    n = r.shape[0]
    nt = tr_segs.shape[0]
    # row 0: the candidate's own line (a ray may come back to it after another mirror, as
    # between facing mirrors); rows 1..: the tracks
    segs = np.empty((nt + 1, 4))
    use = np.empty(nt + 1, dtype=np.bool_)
    for s in range(nt):
        segs[s + 1] = tr_segs[s]
    m = 0
    cap = out_ref.shape[0]
    for q in range(which.shape[0]):
        offsets[q] = m
        c = which[q]
        nx = lines[c, 0]
        ny = lines[c, 1]
        cc = lines[c, 2]
        if nx == 0.0 and ny == 0.0:
            continue
        any_use = False
        use[0] = True
        for s in range(nt):
            use[s + 1] = not _similar(nx, ny, cc, tr_segs[s], cos_gate, dist_gate)
            any_use = any_use or use[s + 1]
        # the line, long: beyond the mirror's ends a ray meets the wall and returns there
        segs[0, 0] = cc * nx + 50.0 * ny
        segs[0, 1] = cc * ny - 50.0 * nx
        segs[0, 2] = cc * nx - 50.0 * ny
        segs[0, 3] = cc * ny + 50.0 * nx
        unfold = max_bounces > 1
        cl = cc - (nx * lx + ny * ly)
        i = cands[c, 0]
        ju = cands[c, 1]
        stride = 1
        if max_pts > 0:
            nv = 0
            for ku in range(i + 1, ju):
                if valid[ku % n]:
                    nv += 1
            stride = max(1, (nv + max_pts - 1) // max_pts)
        seen = -1
        for ku in range(i + 1, ju):
            k = ku % n
            if not valid[k]:
                continue
            seen += 1
            if seen % stride:
                continue
            if m >= cap:
                break
            ux = u[k, 0]
            uy = u[k, 1]
            px = lx + r[k] * ux
            py = ly + r[k] * uy
            den = nx * ux + ny * uy
            t = cl / den if abs(den) > EPS else -1.0
            depth = 0.0
            if t <= 0.0 or t >= r[k]:
                qx = px
                qy = py
            else:
                depth = r[k] - t
                hx = lx + t * ux
                hy = ly + t * uy
                rx = ux - 2.0 * den * nx
                ry = uy - 2.0 * den * ny
                if unfold:
                    qx, qy = trace_ray_masked(hx, hy, rx, ry, r[k] - t, segs, use,
                                              max_bounces - 1, 0)
                else:
                    qx = hx + (r[k] - t) * rx
                    qy = hy + (r[k] - t) * ry
            out_raw[m, 0] = px
            out_raw[m, 1] = py
            if any_use and max_bounces > 0:
                use[0] = False  # as measured: without this candidate
                px, py = trace_ray_masked(lx, ly, ux, uy, r[k], segs, use, max_bounces)
                use[0] = True
            out_ref[m, 0] = qx
            out_ref[m, 1] = qy
            out_dir[m, 0] = px
            out_dir[m, 1] = py
            out_idx[m] = k
            out_depth[m] = depth
            m += 1
    offsets[which.shape[0]] = m
    return m
