"""Mirrors and glass panes the map lacks (effects ``mirror`` and ``glass`` of
:mod:`mcl.simulate`): propose them from the residuals, fit them with the simulator's segment
ray caster and score them on held-out scans like every other effect.

Signatures in r = z_real - z_sim (at the current model, reliable beams, both returning):

- mirror: persistent r >> 0 (the real beam was reflected and travelled farther), on beams whose
  *simulated* surface points lie on a line: a mirror hung on a mapped wall puts them on the
  wall, a free-standing one puts them on what stands behind it;
- glass: persistent r << 0 on beams whose *real* end points lie on a line in free space (a
  share of the beams returns from the pane, the others pass it and agree with the map).

Method:

1. Propose: RANSAC lines through those points, split into runs along the line (gaps over
   ``GAP_M``); a run holding at least ``MIN_BEAMS`` beams from ``MIN_SCANS`` scans is a
   candidate segment.
2. Fit: a candidate line (offset along its normal, angle) is scored by re-casting the beams
   that pass near it with the project's segment caster
   (:func:`mcl.kernels.segments.cast_world_rays`: specular reflection with the simulator's
   normal-return rule, glass passing with a probability) against the map grid, with the wall
   cells within ``CARVE_M`` of the segment (and along it) cleared as the simulator clears
   them; the last leg of a
   reflected ray and the leg behind a pane are refined to the wall line like every simulated
   range of the diagnosis (:class:`mcl.diagnosis.residuals.MapCaster`). For one line the
   log-likelihood gain of each beam for "the beam meets the segment" over "it does not" is
   ordered by where the beam crosses the line; the endpoints are the maximum-sum interval of
   that sequence, the exact profile likelihood over the endpoints. Glass transmission is
   maximized in the same loop (its likelihood: the pane return with probability 1 - t, the
   map behind with t); a pane ends where the map is occupied (it can not be told from a
   mapped wall it lies on). Offset and angle: a coarse grid (mirrors: up to
   ``MIRROR_FRONT_M`` in front of the simulated surface and turned by up to 20 deg, for one
   that stands free), then Nelder-Mead.
3. Score: proposal and fit are repeated on the training scans of every fold and the fit is
   scored on the held-out scans against the model without it, with the hit-mixture nuisance
   (w, sigma) of each model fitted on the training scans (:mod:`.fit`). Acceptance is fit.py's
   rule over the held-out folds whose scans see the segment (a surface seen from one stretch
   of the route holds no evidence in the others): gain per beam above the margin, positive
   in all but one of them. Candidates are cross-validated in the order of their in-sample
   gain; the first accepted joins the model and the search goes on with it in place (greedy).
   Uncertainties are the jackknife spread of the fold fits.

The range likelihood is that of :mod:`.fit` (``w N(r; 0, sigma) + (1 - w) / range_max`` over
the reliable beams where the real scan returns); a beam whose first surface is a fitted pane
has the two-component prediction above (residual tables and fit summaries use the component
nearest the real range). Geometric effects are held at the model's values (fitted on all
scans). Beams the real sensor returned nothing for are not scored (a mirror that sends a beam
into the void is seen only through the beams that do return). Beams are gathered for a
candidate along their straight first leg, so a candidate met only after a reflection at an
accepted mirror is not fitted on those beams (they are scored, though).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..kernels.segments import cast_world_rays
from . import effects as fx
from . import fit as _fit
from .residuals import MapCaster, simulate

CARVE_M = 0.1  # as the simulator's world.carve_m
CARVE_ANGLE_DEG = 20.0  # as the simulator's cutting of wall segments under added ones
NORMAL_RETURN_DEG = 2.0  # as world.normal_return_deg: a mirror returns itself below this
MAX_BOUNCES = 3
MIN_BEAMS = 40
MIN_SCANS = 8
MIN_LENGTH_M = 0.2
GAP_M = 0.25
MIRROR_FRONT_M = 0.7
ANGLES_DEG = (-20.0, -10.0, 0.0, 10.0, 20.0)  # mirror turned against the simulated surface
MAX_SEGMENTS = 3  # per kind
MAX_ROUNDS = 4
MAT = {"mirror": 2, "glass": 3}


# -- casting -----------------------------------------------------------------------------------
class SpecularCaster:
    """The map grid plus mirror / glass segments, cast with the simulator's segment kernel."""

    def __init__(self, caster: MapCaster) -> None:
        self.caster = caster
        self.omap = caster.omap
        self.res = caster.res
        self.blocked0 = caster.blocked
        self.work = caster.blocked.copy()
        self.skip = caster.skip
        self.params = np.array([math.radians(NORMAL_RETURN_DEG), MAX_BOUNCES, 0.0, 1.0, 0.0])

    def _carve(self, segs: list) -> tuple[np.ndarray, np.ndarray]:
        """Clear the occupied cells whose centre lies within CARVE_M of a segment's interior
        (the segment replaces them, as in the simulator)."""
        om, res = self.omap, self.res
        h, w = self.work.shape
        iys, ixs = [], []
        for s in segs:
            a, b = np.asarray(s["p1"], float), np.asarray(s["p2"], float)
            g = om.world_to_grid(np.array([a, b]))
            r = CARVE_M / res + 1.0
            x0, x1 = int(max(math.floor(g[:, 0].min() - r), 0)), int(min(math.ceil(
                g[:, 0].max() + r), w - 1))
            y0, y1 = int(max(math.floor(g[:, 1].min() - r), 0)), int(min(math.ceil(
                g[:, 1].max() + r), h - 1))
            if x1 < x0 or y1 < y0:
                continue
            gx, gy = np.meshgrid(np.arange(x0, x1 + 1), np.arange(y0, y1 + 1))
            c = om.grid_to_world(np.stack([gx + 0.5, gy + 0.5], axis=-1))
            e = b - a
            u = ((c[..., 0] - a[0]) * e[0] + (c[..., 1] - a[1]) * e[1]) / float(e @ e)
            d = np.abs((c[..., 0] - a[0]) * e[1] - (c[..., 1] - a[1]) * e[0]) / math.sqrt(
                float(e @ e))
            # only cells of a wall along the segment (their structure-tensor normal within
            # CARVE_ANGLE_DEG of the segment's), not those of walls meeting it at its ends
            na = math.atan2(e[1], e[0]) - float(om.origin[2]) + 0.5 * math.pi
            along = np.abs(np.cos(self.caster.normal[gy, gx] - na)) > math.cos(math.radians(
                CARVE_ANGLE_DEG))
            sel = ((u >= 0) & (u <= 1) & (d <= CARVE_M) & (self.blocked0[gy, gx] > 0)
                   & along)
            iys.append(gy[sel])
            ixs.append(gx[sel])
        if not iys:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        iy, ix = np.concatenate(iys), np.concatenate(ixs)
        self.work[iy, ix] = 0
        return iy, ix

    def occupied_at(self, xy: np.ndarray) -> np.ndarray:
        """Whether map points (R, 2) lie in an occupied cell of the map."""
        g = np.floor(self.omap.world_to_grid(xy)).astype(np.int64)
        h, w = self.blocked0.shape
        inside = (g[:, 0] >= 0) & (g[:, 1] >= 0) & (g[:, 0] < w) & (g[:, 1] < h)
        out = np.zeros(len(xy), bool)
        out[inside] = self.blocked0[g[inside, 1], g[inside, 0]] > 0
        return out

    def _restore(self, cells) -> None:
        iy, ix = cells
        self.work[iy, ix] = self.blocked0[iy, ix]

    def seg_cells(self, segs: list, pass_glass: bool = False) -> np.ndarray:
        out = np.zeros((len(segs), 6))
        for i, s in enumerate(segs):
            out[i, 0:2] = self.omap.world_to_grid(np.asarray(s["p1"], float))
            out[i, 2:4] = self.omap.world_to_grid(np.asarray(s["p2"], float))
            out[i, 4] = MAT[s["kind"]]
            out[i, 5] = 1.0 if (pass_glass and s["kind"] == "glass") else 0.0
        return out

    def _world_cast(self, cells, og, ag, max_cells, uniforms):
        n = og.shape[0]
        out_f = np.empty((n, 4))
        out_i = np.empty((n, 4), dtype=np.int64)
        cast_world_rays(og, ag, float(max_cells), cells, np.zeros((0, 3)), self.work,
                        self.skip, self.params, uniforms, out_f, out_i)
        return out_f, out_i

    def _refined(self, f: np.ndarray, i: np.ndarray, rows: np.ndarray, origins, angles, d,
                 t1, nrm, max_range: float) -> np.ndarray:
        """Ranges (m) of the kernel's results ``f``, ``i`` at ``rows``: a return from the grid
        straight on, or after one reflection at the first segment (the ray meets it at
        ``t1`` with unit normal ``nrm``), refined to the wall line of the cell; others raw."""
        res = self.res
        raw = f[:, 0] * res
        z = np.where(np.isfinite(raw), raw, np.inf)
        grid = i[:, 3] == 0
        straight = grid & (i[:, 0] == 0)
        if straight.any():
            q = rows[straight]
            ref = self.caster.surface(origins[q], angles[q], f[straight, 0], max_range)
            z[straight] = np.where(np.isfinite(ref["range_m"]), ref["range_m"], z[straight])
        one = grid & (i[:, 0] == 1) & (i[:, 1] == 2)
        if one.any():
            q = rows[one]
            dd = d[q]
            dn = (dd * nrm[q]).sum(1)
            rr = dd - 2.0 * dn[:, None] * nrm[q]
            leg = self.caster.surface(origins[q] + dd * t1[q, None], np.arctan2(rr[:, 1],
                                      rr[:, 0]), f[one, 0] - t1[q] / res,
                                      max_range - t1[q] + 1e-3)["range_m"]
            z[one] = np.where(np.isfinite(leg), t1[q] + leg, z[one])
        return z

    def cast(self, segs: list, origins: np.ndarray, angles: np.ndarray, max_range: float
             ) -> dict:
        """Rays from map points (R, 2) along map angles (R,) against the grid and ``segs``
        (dicts kind, p1, p2, transmission for glass). Returns geometric ranges (m, inf: no
        return) ``z_a`` (the beam passes the pane it meets, or meets none) and ``z_b`` (it
        returns from that pane), ``p_a`` the probability of ``z_a`` (the pane's
        transmission; 1 without a pane), ``first`` (R,): index into segs of the first
        surface met when it is one of them, else -1, and ``cross`` (R, 2), where the ray
        meets it."""
        r_n = angles.size
        za = np.full(r_n, np.nan)
        pa = np.ones(r_n)
        first = np.full(r_n, -1, dtype=np.int64)
        cross = np.full((r_n, 2), np.nan)
        if r_n == 0 or not segs:
            return {"z_a": za, "z_b": za.copy(), "p_a": pa, "first": first, "cross": cross}
        og = np.ascontiguousarray(self.omap.world_to_grid(origins))
        ag = np.ascontiguousarray(angles - float(self.omap.origin[2]))
        max_cells = max_range / self.res
        carved = self._carve(segs)
        try:
            f1, i1 = self._world_cast(self.seg_cells(segs), og, ag, max_cells,
                                      np.zeros((r_n, 0)))
            mat1 = i1[:, 1]
            hit_seg = (mat1 == 2) | (mat1 == 3)
            first = np.where(hit_seg, i1[:, 2], -1)
            # where each ray meets its first segment (analytic, map frame)
            d = np.column_stack([np.cos(angles), np.sin(angles)])
            t1 = np.full(r_n, np.nan)
            nrm = np.zeros((r_n, 2))
            k = np.flatnonzero(hit_seg)
            if k.size:
                p1 = np.array([sg["p1"] for sg in segs], float)[first[k]]
                e = np.array([sg["p2"] for sg in segs], float)[first[k]] - p1
                den = d[k, 0] * e[:, 1] - d[k, 1] * e[:, 0]
                wv = p1 - origins[k]
                t1[k] = (wv[:, 0] * e[:, 1] - wv[:, 1] * e[:, 0]) / np.where(den == 0, 1e-12,
                                                                            den)
                cross[k] = origins[k] + d[k] * t1[k, None]
                ee = e / np.linalg.norm(e, axis=1)[:, None]
                nrm[k] = np.column_stack([-ee[:, 1], ee[:, 0]])
            rows = np.arange(r_n)
            zb = self._refined(f1, i1, rows, origins, angles, d, t1, nrm, max_range)
            za = zb.copy()
            # a pane returned the beam (met first, or after a mirror): it passes with the
            # pane's transmission, to what the kernel finds with every pane passed
            gl = np.flatnonzero(hit_seg & (i1[:, 3] == 3))
            if gl.size:
                panes = [j for j, sg in enumerate(segs) if sg["kind"] == "glass"]
                hit_w = self.omap.grid_to_world(f1[gl, 2:4])
                dist = np.stack([_point_segment_distance(hit_w, segs[j]) for j in panes])
                tr = np.array([float(segs[j].get("transmission", 0.5)) for j in panes])
                pa[gl] = tr[np.argmin(dist, axis=0)]
                f2, i2 = self._world_cast(self.seg_cells(segs, pass_glass=True), og[gl],
                                          ag[gl], max_cells, np.zeros((gl.size, 1)))
                za[gl] = self._refined(f2, i2, gl, origins, angles, d, t1, nrm, max_range)
        finally:
            self._restore(carved)
        return {"z_a": za, "z_b": zb, "p_a": pa, "first": first, "cross": cross}


def _point_segment_distance(xy: np.ndarray, seg: dict) -> np.ndarray:
    a, b = np.asarray(seg["p1"], float), np.asarray(seg["p2"], float)
    e = b - a
    u = np.clip(((xy - a) @ e) / float(e @ e), 0.0, 1.0)
    return np.hypot(*(xy - (a + u[:, None] * e)).T)


# -- the beams of one recording ----------------------------------------------------------------
@dataclass
class Beams:
    """Flat arrays over the reliable beams the real scan returns, at the current model."""

    scan: np.ndarray  # scan index
    flat: np.ndarray  # index into the (S, B) arrays
    origin: np.ndarray  # (N, 2)
    angle: np.ndarray
    zr: np.ndarray
    z0: np.ndarray  # the model without specular segments
    zg0: np.ndarray  # its geometric range (before range_bias)
    surf: np.ndarray  # (N, 2) simulated surface point (model without specular segments)
    real_xy: np.ndarray
    scale: float
    offset: float
    rmax: float
    # the current model (with its accepted segments)
    za: np.ndarray | None = None
    zb: np.ndarray | None = None
    pa: np.ndarray | None = None
    first: np.ndarray | None = None

    def take(self, m: np.ndarray) -> Beams:
        kw = {k: (v[m] if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}
        return Beams(**kw)


def beams_of(ctx, model, sim: dict | None = None) -> Beams:
    """The beams of all scans at the model's geometry (``sim``: its simulation of all scans,
    computed when not given)."""
    obs = ctx.obs
    if sim is None:
        sim = simulate(obs, ctx.caster, model.state())
        ctx.tick()
    use = ctx.reliable & np.isfinite(obs.z)
    flat = np.flatnonzero(use.ravel())
    ang = sim["angle"].reshape(-1)[flat]
    org = sim["origin"].reshape(-1, 2)[flat]
    zr = obs.z.reshape(-1)[flat]
    st = model.state()
    return Beams(np.repeat(np.arange(obs.n_scans), obs.n_beams)[flat], flat, org, ang, zr,
                 sim["z"].reshape(-1)[flat], sim["z_geom"].reshape(-1)[flat],
                 sim["hit_xy"].reshape(-1, 2)[flat],
                 org + np.column_stack([np.cos(ang), np.sin(ang)]) * zr[:, None],
                 float(st.scale), float(st.offset_m), float(obs.range_max))


def _near(segs: list, b: Beams, along_m: float = 0.15, lo_m: float = -0.15,
          hi_m: float = 0.15) -> np.ndarray:
    """Beams whose ray (to the model's range + 0.3 m, or range_max) passes through the
    rectangle around a segment: [-along_m, L + along_m] along it, [lo_m, hi_m] across (sides by
    the segment's own normal ``n = (-e_y, e_x) / |e|``)."""
    out = np.zeros(b.angle.size, bool)
    if not segs or b.angle.size == 0:
        return out
    ln = np.where(np.isfinite(b.zg0), b.zg0 + 0.3, b.rmax + 1.0)
    d = np.column_stack([np.cos(b.angle), np.sin(b.angle)])
    for s in segs:
        a = np.asarray(s["p1"], float)
        e = np.asarray(s["p2"], float) - a
        le = float(np.linalg.norm(e))
        u = e / le
        n = np.array([-u[1], u[0]])
        q = b.origin - a
        pu, pv = q @ u, q @ n
        du, dv = d @ u, d @ n
        t0, t1 = np.zeros(ln.size), ln.copy()
        for p, dp, lo, hi in ((pu, du, -along_m - s.get("lo_ext", 0.0),
                               le + along_m + s.get("hi_ext", 0.0)), (pv, dv, lo_m, hi_m)):
            with np.errstate(divide="ignore", invalid="ignore"):
                ta = (lo - p) / dp
                tb = (hi - p) / dp
            tmin = np.where(dp == 0, np.where((p >= lo) & (p <= hi), -np.inf, np.inf),
                            np.minimum(ta, tb))
            tmax = np.where(dp == 0, np.where((p >= lo) & (p <= hi), np.inf, -np.inf),
                            np.maximum(ta, tb))
            t0, t1 = np.maximum(t0, tmin), np.minimum(t1, tmax)
        out |= t0 <= t1
    return out


def overlay(sc: SpecularCaster, segs: list, b: Beams) -> tuple:
    """(z_a, z_b, p_a, first) of beams ``b`` under the model's segments ``segs``."""
    za, zb = b.z0.copy(), b.z0.copy()
    pa = np.ones(b.z0.size)
    first = np.full(b.z0.size, -1, dtype=np.int64)
    if not segs:
        return za, zb, pa, first
    k = np.flatnonzero(_near(segs, b))
    if k.size == 0:
        return za, zb, pa, first
    out = sc.cast(segs, b.origin[k], b.angle[k], b.rmax / max(b.scale, 1e-3) + 1.0)
    hit = out["first"] >= 0
    kk = k[hit]
    fz = _bias(out["z_a"][hit], b)
    za[kk], zb[kk] = fz, _bias(out["z_b"][hit], b)
    first[kk] = out["first"][hit]
    pa[kk] = out["p_a"][hit]
    return za, zb, pa, first


def _bias(zg: np.ndarray, b: Beams) -> np.ndarray:
    z = b.scale * zg + b.offset
    return np.where(np.isfinite(z) & (z < b.rmax), z, np.inf)


def loglik(zr, za, zb, pa, w: float, sigma: float, rmax: float) -> np.ndarray:
    """Per-beam log-likelihood of the hit mixture with a two-component prediction."""
    c = w / (sigma * math.sqrt(2.0 * math.pi))
    with np.errstate(invalid="ignore", over="ignore"):
        ga = np.where(np.isfinite(za), np.exp(-0.5 * ((zr - np.where(np.isfinite(za), za, 0))
                                                      / sigma) ** 2), 0.0)
        gb = np.where(np.isfinite(zb), np.exp(-0.5 * ((zr - np.where(np.isfinite(zb), zb, 0))
                                                      / sigma) ** 2), 0.0)
    return np.log(c * (pa * ga + (1.0 - pa) * gb) + (1.0 - w) / rmax)


def nearest(zr, za, zb) -> np.ndarray:
    """The component of a two-component prediction nearest the real range."""
    da = np.abs(np.where(np.isfinite(za), zr - np.where(np.isfinite(za), za, 0), np.inf))
    db = np.abs(np.where(np.isfinite(zb), zr - np.where(np.isfinite(zb), zb, 0), np.inf))
    return np.where(da <= db, za, zb)


def apply_to_sim(ctx, model, sim: dict, idx: np.ndarray, component: str = "nearest") -> dict:
    """``sim`` (from residuals.simulate for scans ``idx`` under the model's geometry) with the
    model's mirror / glass segments in: ``z`` of the beams that meet one (for a pane the
    component nearest the real range, or with ``component="pass"`` the beam passing it)."""
    segs = model.specular
    if not segs:
        return sim
    sc = _caster(ctx)
    obs = ctx.obs
    s_n, b_n = sim["z"].shape
    st = model.state()
    b = Beams(np.repeat(idx, b_n), np.arange(s_n * b_n), sim["origin"].reshape(-1, 2),
              sim["angle"].reshape(-1), obs.z[idx].reshape(-1), sim["z"].reshape(-1),
              sim["z_geom"].reshape(-1), sim["hit_xy"].reshape(-1, 2), None, float(st.scale),
              float(st.offset_m), float(obs.range_max))
    za, zb, _, first = overlay(sc, segs, b)
    z = np.where(first >= 0, za if component == "pass" else nearest(b.zr, za, zb), b.z0)
    out = dict(sim)
    out["z"] = z.reshape(s_n, b_n)
    return out


def _caster(ctx) -> SpecularCaster:
    sc = getattr(ctx, "_specular_caster", None)
    if sc is None or sc.caster is not ctx.caster:
        sc = SpecularCaster(ctx.caster)
        ctx._specular_caster = sc
    return sc


# -- proposals ---------------------------------------------------------------------------------
def _ransac(pts: np.ndarray, scans: np.ndarray, tol: float, rng: np.random.Generator,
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


def propose(b: Beams, kind: str, sigma: float, seed: int = 0) -> list[dict]:
    """Candidate segments of ``kind`` from the beams ``b`` at the current model."""
    free = b.first < 0  # not explained by a segment already in the model
    zc = np.where(free, b.za, np.nan)
    with np.errstate(invalid="ignore"):
        r = b.zr - zc
    thr = _threshold(b, sigma)
    rng = np.random.default_rng(seed)
    if kind == "mirror":
        sel = np.flatnonzero(np.isfinite(r) & (r > thr))
        pts, tol = b.surf[sel], 0.03
    else:
        sel = np.flatnonzero(np.isfinite(r) & (r < -thr))
        pts, tol = b.real_xy[sel], max(0.03, 3.0 * sigma)
    if sel.size < MIN_BEAMS:
        return []
    props = _ransac(pts, b.scan[sel], tol, rng)
    for p in props:
        p["kind"] = kind
        p["members"] = sel[p["members"]]
    return props


# -- fitting one segment -----------------------------------------------------------------------
def _kadane(s: np.ndarray, d: np.ndarray) -> tuple[float, float, float]:
    """(best sum, s_lo, s_hi) of the maximum-sum run of ``d`` ordered by ``s``."""
    if s.size == 0:
        return 0.0, 0.0, 0.0
    o = np.argsort(s)
    ss, dd = s[o], d[o]
    pre = np.concatenate([[0.0], np.cumsum(dd)])
    mins = np.minimum.accumulate(pre[:-1])
    vals = pre[1:] - mins
    j = int(np.argmax(vals)) + 1
    if vals[j - 1] <= 0:
        return 0.0, 0.0, 0.0
    i = int(np.argmin(pre[:j]))
    lo = 0.5 * (ss[i - 1] + ss[i]) if i > 0 else ss[i] - 0.005
    hi = 0.5 * (ss[j - 1] + ss[j]) if j < ss.size else ss[j - 1] + 0.005
    return float(vals[j - 1]), float(lo), float(hi)


T_GRID = np.linspace(0.01, 0.99, 99)


class SegmentFit:
    """Profile likelihood of one candidate line over the beams near it (training scans)."""

    def __init__(self, sc: SpecularCaster, segs: list, b: Beams, prop: dict, w: float,
                 sigma: float) -> None:
        self.sc, self.segs, self.kind = sc, segs, prop["kind"]
        a, e = np.asarray(prop["p1"], float), np.asarray(prop["p2"], float)
        self.m0 = 0.5 * (a + e)
        self.alpha0 = math.atan2(e[1] - a[1], e[0] - a[0])
        self.half = 0.5 * float(np.linalg.norm(e - a))
        u0 = (e - a) / (2 * self.half)
        self.n0 = np.array([-u0[1], u0[0]])
        # sensors' side of the line
        side = float(np.median((b.origin[prop["members"]] - self.m0) @ self.n0))
        if side < 0:
            self.n0 = -self.n0
        self.ext = 0.5
        lo, hi = (-0.08, MIRROR_FRONT_M + 0.1) if self.kind == "mirror" else (-0.1, 0.1)
        probe = {"p1": tuple(self.m0 - u0 * self.half), "p2": tuple(self.m0 + u0 * self.half),
                 "lo_ext": self.ext, "hi_ext": self.ext}
        # the rectangle in the probe's own normal: flip the across range if n0 was flipped
        nn = np.array([-u0[1], u0[0]])
        lo_m, hi_m = (lo, hi) if float(nn @ self.n0) > 0 else (-hi, -lo)
        self.b = b.take(_near([probe], b, 0.0, lo_m, hi_m))
        self.w, self.sigma = w, sigma
        self.ll_cur = loglik(self.b.zr, self.b.za, self.b.zb, self.b.pa, w, sigma, b.rmax)
        self.n_evals = 0

    def line(self, c: float, da: float) -> tuple[np.ndarray, np.ndarray]:
        al = self.alpha0 + da
        u = np.array([math.cos(al), math.sin(al)])
        return self.m0 + c * self.n0, u

    def evaluate(self, x, sigma: float | None = None, t_fixed: float | None = None,
                 sub: np.ndarray | None = None) -> dict:
        """Best endpoints (and transmission) for the line x = (offset, angle change), over
        the beams ``sub`` of the fit's beams (None: all)."""
        self.n_evals += 1
        c, da = float(x[0]), float(x[1])
        bb = self.b if sub is None else self.b.take(sub)
        ll_cur = self.ll_cur if sub is None else self.ll_cur[sub]
        p0, u = self.line(c, da)
        s_lo, s_hi = -self.half - self.ext, self.half + self.ext
        cand = {"kind": self.kind, "p1": tuple(p0 + s_lo * u), "p2": tuple(p0 + s_hi * u),
                "transmission": 0.5}
        segs = self.segs + [cand]
        out = self.sc.cast(segs, bb.origin, bb.angle, bb.rmax / max(bb.scale, 1e-3) + 1.0)
        k = np.flatnonzero(out["first"] == len(segs) - 1)
        res = {"gain": 0.0, "s": (0.0, 0.0), "t": None, "p0": p0, "u": u}
        if k.size == 0:
            return res
        sg = self.sigma if sigma is None else sigma
        zr = bb.zr[k]
        za, zb = _bias(out["z_a"][k], bb), _bias(out["z_b"][k], bb)
        if sigma is None:
            cur = ll_cur[k]
        else:
            cur = loglik(zr, bb.za[k], bb.zb[k], bb.pa[k], self.w, sg, bb.rmax)
        s = (out["cross"][k] - p0) @ u
        if self.kind == "mirror":
            d = loglik(zr, za, zb, out["p_a"][k], self.w, sg, self.b.rmax) - cur
            g, lo, hi = _kadane(s, d)
            res.update(gain=g, s=(lo, hi))
            return res
        # glass: alternate between the interval and the transmission. A pane can not be
        # told from a mapped wall it lies on, so it ends where the map is occupied.
        on_wall = self.sc.occupied_at(out["cross"][k])
        cw = self.w / (sg * math.sqrt(2 * math.pi))
        with np.errstate(invalid="ignore", over="ignore"):
            ga = np.where(np.isfinite(za), np.exp(-0.5 * ((zr - np.nan_to_num(za, posinf=0))
                                                          / sg) ** 2), 0.0)
            gb = np.where(np.isfinite(zb), np.exp(-0.5 * ((zr - np.nan_to_num(zb, posinf=0))
                                                          / sg) ** 2), 0.0)
        u0 = (1 - self.w) / self.b.rmax
        t = 0.5 if t_fixed is None else t_fixed
        g, lo, hi = 0.0, 0.0, 0.0
        for _ in range(3):
            d = np.log(cw * (t * ga + (1 - t) * gb) + u0) - cur
            d[on_wall] = -50.0
            g, lo, hi = _kadane(s, d)
            if g <= 0 or t_fixed is not None:
                break
            inside = (s >= lo) & (s <= hi)
            tab = np.log(cw * (T_GRID[None, :] * ga[inside, None]
                               + (1 - T_GRID[None, :]) * gb[inside, None]) + u0).sum(0)
            j = int(np.argmax(tab))
            t = float(T_GRID[j])
            if 0 < j < T_GRID.size - 1:  # parabola through the grid maximum
                den = tab[j - 1] - 2 * tab[j] + tab[j + 1]
                if den < 0:
                    t += 0.5 * (tab[j - 1] - tab[j + 1]) / den * (T_GRID[1] - T_GRID[0])
        res.update(gain=g, s=(lo, hi), t=t)
        return res

    def run(self) -> dict | None:
        """The fitted segment {kind, p1, p2, transmission, gain} or None."""
        from scipy.optimize import minimize

        if self.b.zr.size == 0:
            return None
        coarse_sigma = max(self.sigma, 0.03)
        sub = np.arange(0, self.b.zr.size, 3)  # coarse stages on every third beam
        c0 = a0 = 0.0
        if self.kind == "mirror":  # it may stand up to MIRROR_FRONT_M in front, turned
            grid = [(c, a) for a in np.radians(ANGLES_DEG)
                    for c in np.arange(-0.05, MIRROR_FRONT_M + 1e-9, 0.1)]
            vals = [self.evaluate(x, max(coarse_sigma, 0.1), sub=sub)["gain"] for x in grid]
            c0, a0 = grid[int(np.argmax(vals))]
            grid = [(c, a) for a in a0 + np.radians([-3.0, 0.0, 3.0])
                    for c in c0 + np.arange(-0.06, 0.06 + 1e-9, 0.03)]
            vals = [self.evaluate(x, max(coarse_sigma, 0.05), sub=sub)["gain"] for x in grid]
            c0, a0 = grid[int(np.argmax(vals))]
        grid = c0 + np.arange(-0.04, 0.04 + 1e-9, 0.01)
        vals = [self.evaluate((c, a0), coarse_sigma, sub=sub)["gain"] for c in grid]
        c0 = float(grid[int(np.argmax(vals))])
        if max(vals) <= 0:
            return None
        best = {"x": np.array([c0, a0]), "f": -self.evaluate((c0, a0))["gain"]}

        def f(x):
            v = -self.evaluate(x)["gain"]
            if v < best["f"]:
                best.update(x=np.array(x, float), f=v)
            return v

        simplex = np.array([[c0, a0], [c0 + 0.01, a0], [c0, a0 + 0.004]])
        minimize(f, simplex[0], method="Nelder-Mead",
                 options={"initial_simplex": simplex, "xatol": 1e-3, "fatol": 0.5,
                          "maxiter": 25})
        r = self.evaluate(best["x"])
        if r["gain"] <= 0:
            return None
        lo, hi = r["s"]
        seg = {"kind": self.kind, "p1": tuple(float(v) for v in r["p0"] + lo * r["u"]),
               "p2": tuple(float(v) for v in r["p0"] + hi * r["u"]), "gain": r["gain"]}
        if self.kind == "glass":
            seg["transmission"] = r["t"]
        if hi - lo < MIN_LENGTH_M / 2:
            return None
        return seg


# -- cross-validation and greedy selection ------------------------------------------------------
def _mixture(b: Beams, za, zb, pa, first) -> tuple[float, float]:
    z = np.where(first >= 0, nearest(b.zr, za, zb), b.z0)
    with np.errstate(invalid="ignore"):
        r = np.where(np.isfinite(z), b.zr - np.where(np.isfinite(z), z, 0), np.nan)
    return _fit.fit_mixture(r, b.rmax)


def _same(a: dict, b: dict) -> bool:
    """Two segments on about the same line, overlapping."""
    pa1, pa2 = np.asarray(a["p1"]), np.asarray(a["p2"])
    pb1, pb2 = np.asarray(b["p1"]), np.asarray(b["p2"])
    ua = (pa2 - pa1) / np.linalg.norm(pa2 - pa1)
    ub = (pb2 - pb1) / np.linalg.norm(pb2 - pb1)
    if abs(float(ua @ ub)) < math.cos(math.radians(15)):
        return False
    na = np.array([-ua[1], ua[0]])
    mb = 0.5 * (pb1 + pb2)
    if abs(float((mb - pa1) @ na)) > 0.8:
        return False
    ta = sorted([0.0, float((pa2 - pa1) @ ua)])
    tb = sorted([float((pb1 - pa1) @ ua), float((pb2 - pa1) @ ua)])
    return min(ta[1], tb[1]) - max(ta[0], tb[0]) > -0.2


def _oriented(seg: dict, ref: dict) -> list:
    p1, p2 = np.asarray(seg["p1"]), np.asarray(seg["p2"])
    r1, r2 = np.asarray(ref["p1"]), np.asarray(ref["p2"])
    if np.hypot(*(p1 - r1)) + np.hypot(*(p2 - r2)) > np.hypot(*(p2 - r1)) + np.hypot(*(p1 - r2)):
        p1, p2 = p2, p1
    return [float(p1[0]), float(p1[1]), float(p2[0]), float(p2[1])]


@dataclass
class _State:
    sc: SpecularCaster
    beams: Beams  # all scans, current model
    segs: list  # accepted, in order


def _refresh(st: _State) -> None:
    b = st.beams
    b.za, b.zb, b.pa, b.first = overlay(st.sc, st.segs, b)


def _fit_on(st: _State, train: np.ndarray, kind: str, target: dict | None, seed: int
            ) -> dict | None:
    """Propose and fit a segment of ``kind`` on the beams of scans ``train``; with
    ``target`` the proposal on about the same line as target."""
    bt = st.beams.take(np.isin(st.beams.scan, train))
    w, s = _mixture(bt, bt.za, bt.zb, bt.pa, bt.first)
    props = propose(bt, kind, s, seed)
    if target is not None:
        props = [p for p in props if _same(target, p)]
    if not props:
        return None
    prop = props[0]
    f = SegmentFit(st.sc, st.segs, bt, prop, w, s).run()
    if f is not None:
        f["proposal_beams"] = prop["n_beams"]
    return f


def _score(st: _State, seg: dict, train: np.ndarray, test: np.ndarray) -> float:
    """Held-out log-likelihood gain (nats) of adding ``seg`` on scans ``test``."""
    b = st.beams
    mtr, mte = np.isin(b.scan, train), np.isin(b.scan, test)
    segs = st.segs + [seg]
    bt = b.take(mtr)
    cur_tr = (bt.za, bt.zb, bt.pa, bt.first)
    new_tr = overlay(st.sc, segs, bt)
    w0, s0 = _mixture(bt, *cur_tr)
    w1, s1 = _mixture(bt, *new_tr)
    be = b.take(mte)
    ll0 = loglik(be.zr, be.za, be.zb, be.pa, w0, s0, be.rmax).sum()
    za, zb, pa, _ = overlay(st.sc, segs, be)
    ll1 = loglik(be.zr, za, zb, pa, w1, s1, be.rmax).sum()
    return float(ll1 - ll0)


def _cv(ctx, st: _State, kind: str, full: dict) -> _fit.Candidate:
    gains, fold_fits, n_beams, seen = [], [], 0, []
    b = st.beams
    for k, test in enumerate(ctx.folds):
        train = ctx.train_of(k)
        f = _fit_on(st, train, kind, full, seed=k + 1)
        gains.append(float(_score(st, f, train, test)) if f is not None else 0.0)
        if f is not None:
            fold_fits.append(f)
        n_beams += int(ctx.obs.z[test].size)
        # does the held-out fold see the segment at all (beams meeting the full fit)?
        be = b.take(np.isin(b.scan, test))
        seen.append(int((overlay(st.sc, st.segs + [full], be)[3] == len(st.segs)).sum()))
        ctx.tick()
    seg = [round(v, 4) for v in _oriented(full, full)]
    params = {"segments": [seg], "length_m": float(math.dist(full["p1"], full["p2"]))}
    unc: dict = {}
    if len(fold_fits) >= 2:
        arr = np.array([_oriented(f, full) for f in fold_fits])
        kk = len(fold_fits)
        unc["segments"] = [[round(float(v), 5) for v in np.sqrt(
            (kk - 1) / kk * ((arr - arr.mean(0)) ** 2).sum(0))]]
    if kind == "glass":
        params["transmission"] = round(float(full["transmission"]), 4)
        if len(fold_fits) >= 2:
            tv = np.array([f["transmission"] for f in fold_fits])
            kk = tv.size
            unc["transmission"] = round(float(math.sqrt((kk - 1) / kk * ((tv - tv.mean()) ** 2)
                                                        .sum())), 4)
    c = _fit.Candidate(kind, params, unc, gains, n_beams, float(sum(gains)) / max(n_beams, 1))
    c.fold_found = len(fold_fits)
    c.fold_seen = seen
    c.segment = full
    return c


def _accept(ctx, c) -> None:
    """fit.py's rule, over the held-out folds that see the segment (a fold whose scans never
    look at it holds no evidence either way): gain per beam above the margin, positive in all
    but at most one of them (at least two), the segment long enough to matter, and found in
    all but at most one training set."""
    gains = [g for g, n in zip(c.gains, c.fold_seen) if n >= MIN_BEAMS // 4]
    n_pos = sum(g > 0 for g in gains)
    c.accepted = False
    if c.gain_per_beam <= ctx.margin:
        c.reason = (f"held-out gain {c.gain_per_beam:.4f} nats/beam is below the margin "
                    f"{ctx.margin}")
    elif len(gains) < 2:
        c.reason = f"seen by {len(gains)} of {len(c.gains)} held-out folds; need 2"
    elif n_pos < len(gains) - 1:
        c.reason = f"improves only {n_pos} of the {len(gains)} held-out folds that see it"
    elif not fx.practically_significant(c.name, c.params, ctx.nominal_sigma):
        c.reason = "the segment is too short to matter"
    elif c.fold_found < len(ctx.folds) - 1:
        c.reason = f"found in only {c.fold_found} of {len(ctx.folds)} training sets"
    else:
        c.accepted = True


def _rmse(r: np.ndarray) -> float:
    r = np.where(np.isfinite(r), r, np.nan)
    fin = r[np.isfinite(r)]
    return float(np.sqrt(np.mean(fin ** 2))) if fin.size else float("nan")


def select_specular(ctx, model) -> tuple[list, list]:
    """Greedy search for mirror and glass segments on top of ``model`` (its geometric effects
    held). Sets ``model.specular`` and returns (accepted findings, rejected candidates): at
    most one finding per kind, holding all its accepted segments."""
    sc = _caster(ctx)
    sim = simulate(ctx.obs, ctx.caster, model.state())
    ctx.tick()
    b = beams_of(ctx, model, sim)
    st = _State(sc, b, [])
    _refresh(st)
    allidx = np.arange(ctx.obs.n_scans)
    accepted: list = []
    rejected: list = []
    tried: list = []  # rejected segments: not proposed again
    for _ in range(MAX_ROUNDS):
        fulls = []  # the full-data fit of the best proposal of each kind
        for kind in ("mirror", "glass"):
            if sum(s["kind"] == kind for s in st.segs) >= MAX_SEGMENTS:
                continue
            w, s = _mixture(b, b.za, b.zb, b.pa, b.first)
            props = [p for p in propose(b, kind, s) if not any(_same(t, p) for t in tried)]
            for prop in props[:2]:
                full = SegmentFit(sc, st.segs, b, prop, w, s).run()
                ctx.tick()
                if full is not None:
                    fulls.append((kind, full))
                    break
                tried.append(prop)
        # cross-validate in the order of the in-sample gain; the first accepted joins the
        # model and the proposals are made again with it (a mirror's own near-normal
        # returns look like an opaque pane until the mirror is in)
        added = False
        for kind, full in sorted(fulls, key=lambda kf: -kf[1]["gain"]):
            c = _cv(ctx, st, kind, full)
            _accept(ctx, c)
            if not c.accepted:
                tried.append(full)
                rejected.append(c)
                continue
            st.segs.append({k: full[k] for k in ("kind", "p1", "p2", "transmission")
                            if k in full})
            c.seg_index = len(st.segs) - 1
            accepted.append(c)
            _refresh(st)
            added = True
            break
        if not added:
            break
    for kind in ("mirror", "glass"):
        if not any(c.name == kind for c in accepted + rejected):
            c = _fit.Candidate(kind, {"segments": []}, {}, [], 0, 0.0)
            c.reason = ("no persistent cluster of " + (
                "longer-than-simulated returns whose simulated surface points lie on a line"
                if kind == "mirror" else
                "shorter-than-simulated returns whose end points lie on a line") + " (at least "
                f"{MIN_BEAMS} beams from {MIN_SCANS} scans) that the model does not explain")
            rejected.append(c)
    model.specular = [dict(s) for s in st.segs]
    findings = _merge(ctx, st, accepted, apply_to_sim(ctx, model, sim, allidx, "pass")["z"]
                      ) if accepted else []
    return findings, rejected


def _merge(ctx, st: _State, accepted: list, z_after: np.ndarray) -> list:
    """One finding per kind. Its residual RMSE (before: the model without the segments,
    after: with them) is over the beams that meet its segments and lie at least 2 beams from
    a depth edge of the simulation with them (``z_after``, (S, B); reflected rays graze
    corners, where the grid and the real geometry disagree by a cell); its explained share is
    the part of the squared mismatch of all scored beams (each residual clipped at 1 m) that
    it removes."""
    from .residuals import edge_distance

    b = st.beams
    out = []
    calm = edge_distance(z_after).reshape(-1)[b.flat] >= 2
    # total squared mismatch (clipped at 1 m) of all scored beams, before any segment
    with np.errstate(invalid="ignore"):
        r0 = np.where(np.isfinite(b.z0), b.zr - np.where(np.isfinite(b.z0), b.z0, 0), 1.0)
    sse0 = float((np.clip(r0, -1, 1) ** 2).sum())
    for kind in ("mirror", "glass"):
        cs = [c for c in accepted if c.name == kind]
        if not cs:
            continue
        idxs = [c.seg_index for c in cs]
        gains = [float(g) for g in np.sum([c.gains for c in cs], axis=0)]
        segs = [[round(v, 4) for v in c.params["segments"][0]] for c in cs]
        params = {"segments": segs, "length_m": [c.params["length_m"] for c in cs]}
        unc = {"segments": [c.uncertainty.get("segments", [[float("nan")] * 4])[0]
                            for c in cs]}
        if kind == "glass":
            params["transmission"] = [c.params["transmission"] for c in cs]
            unc["transmission"] = [c.uncertainty.get("transmission", float("nan")) for c in cs]
            if len(cs) == 1:
                params["transmission"] = params["transmission"][0]
                unc["transmission"] = unc["transmission"][0]
        m = _fit.Candidate(kind, params, unc, gains, cs[0].n_beams,
                           float(sum(c.gain_per_beam for c in cs)), accepted=True)
        hit = np.isin(b.first, idxs)
        met = hit.copy()
        hit &= calm
        zm = np.where(b.first >= 0, nearest(b.zr, b.za, b.zb), b.z0)
        with np.errstate(invalid="ignore"):
            rb = np.where(np.isfinite(b.z0), b.zr - np.where(np.isfinite(b.z0), b.z0, 0),
                          np.nan)
            ra = np.where(np.isfinite(zm), b.zr - np.where(np.isfinite(zm), zm, 0), np.nan)
        m.rmse_before, m.rmse_after = _rmse(rb[hit]), _rmse(ra[hit])
        m.residuals_before, m.residuals_after = rb[hit], ra[hit]
        rb1 = np.where(np.isfinite(rb), rb, 1.0)
        ra1 = np.where(np.isfinite(ra), ra, 1.0)
        d = float((np.clip(rb1[met], -1, 1) ** 2).sum() - (np.clip(ra1[met], -1, 1) ** 2).sum())
        m.explained_share = max(0.0, d / sse0) if sse0 > 0 else 0.0
        m.where = {"frame": "world", "segments": segs, "beams": int(met.sum()),
                   "scans_seen": int(np.unique(b.scan[met]).size),
                   "look_at": "; ".join(
                       f"the {kind} from ({s[0]:.2f}, {s[1]:.2f}) to ({s[2]:.2f}, {s[3]:.2f})"
                       for s in segs) + " (map frame, m); the residual RMSE is over the "
                       "beams that meet it, away from simulated depth edges"}
        out.append(m)
    return out


# -- report ------------------------------------------------------------------------------------
def summary(model) -> dict:
    """The model's segments as effects sections {mirror: {segments}, glass: {segments,
    transmission}} (for fit summaries)."""
    out: dict = {}
    for s in getattr(model, "specular", []) or []:
        sec = out.setdefault(s["kind"], {"segments": []})
        sec["segments"].append([*map(float, s["p1"]), *map(float, s["p2"])])
        if s["kind"] == "glass":
            sec.setdefault("transmission", []).append(float(s["transmission"]))
    return out


def explanation(name: str, p: dict) -> str:
    segs = p.get("segments", [])
    n = len(segs)
    tot = sum(p.get("length_m", [])) if isinstance(p.get("length_m"), list) else p.get(
        "length_m", 0.0)
    if name == "mirror":
        return (f"{n} mirror segment(s) ({tot:.2f} m in all) that the map lacks: beams "
                f"meeting them are reflected and return from the mirrored structure, longer "
                f"than the map says (a specular surface, e.g. a mirror or polished panel).")
    t = p.get("transmission")
    ts = ", ".join(f"{v:.2f}" for v in (t if isinstance(t, list) else [t]))
    return (f"{n} glass pane(s) ({tot:.2f} m in all) that the map lacks: a beam meeting one "
            f"passes with probability {ts} and otherwise returns from the pane, shorter than "
            f"the map says (transparent glass).")


def profile_section(name: str, p: dict, unc: dict) -> dict:
    out = {"segments": [list(map(float, s)) for s in p["segments"]]}
    if "segments" in unc:
        out["segments_std"] = unc["segments"]
    if name == "glass":
        out["transmission"] = p["transmission"]
        if "transmission" in unc:
            out["transmission_std"] = unc["transmission"]
    return out


def plot_data(ctx, model) -> dict | None:
    """End points (map frame) of the beams meeting the model's segments: real, simulated
    without and with them, for the before/after figure."""
    if not model.specular:
        return None
    sc = _caster(ctx)
    b = beams_of(ctx, model)  # the geometry only: z0 is without the segments
    za, zb, pa, first = overlay(sc, model.specular, b)
    hit = np.flatnonzero(first >= 0)
    if hit.size > 20000:
        hit = hit[np.linspace(0, hit.size - 1, 20000).astype(int)]
    d = np.column_stack([np.cos(b.angle[hit]), np.sin(b.angle[hit])])
    za_n = nearest(b.zr[hit], za[hit], zb[hit])
    fin0, fin1 = np.isfinite(b.z0[hit]), np.isfinite(za_n)
    return {"real": b.real_xy[hit],
            "before": (b.origin[hit] + d * np.nan_to_num(b.z0[hit], posinf=0)[:, None])[fin0],
            "after": (b.origin[hit] + d * np.nan_to_num(za_n, posinf=0)[:, None])[fin1],
            "segments": [dict(s) for s in model.specular]}


def figure(out, data: dict | None, omap) -> list[str]:
    """``specular.png``: real end points and simulated ones without (left) and with (right)
    the fitted mirror / glass segments, which are drawn (unfolded: a reflected beam's end
    point lies on the line of its whole path, behind the mirror)."""
    if not data:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plotting import map_rgb

    pts = np.vstack([data["real"], *[np.array([s["p1"], s["p2"]]) for s in data["segments"]]])
    lo, hi = pts.min(0) - 0.5, pts.max(0) + 0.5
    x0, x1, y0, y1 = omap.extent()
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), sharex=True, sharey=True)
    for ax, key, title in ((axes[0], "before", "before: simulated in the map"),
                           (axes[1], "after", "after: with the fitted segments")):
        ax.imshow(map_rgb(omap.data), origin="lower", extent=(x0, x1, y0, y1))
        for s in data["segments"]:
            col = "c" if s["kind"] == "mirror" else "g"
            ax.plot([s["p1"][0], s["p2"][0]], [s["p1"][1], s["p2"][1]], "-", color=col, lw=2.5,
                    alpha=0.8, zorder=5, label=f"fitted {s['kind']}")
        ax.plot(data["real"][:, 0], data["real"][:, 1], "k.", ms=3, alpha=0.3, zorder=3,
                label="real end points")
        ax.plot(data[key][:, 0], data[key][:, 1], "r." if key == "before" else "b.", ms=1.5,
                alpha=0.5, zorder=4, label="simulated end points")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(title)
    handles, labels = axes[1].get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    axes[1].legend(uniq.values(), uniq.keys(), loc="best", fontsize=8, markerscale=6)
    fig.tight_layout()
    fig.savefig(out / "specular.png", dpi=90)
    plt.close(fig)
    return ["specular.png"]


def draw_segments(ax, findings: list) -> None:
    """The fitted mirror (cyan) and glass (green) segments on a map axis."""
    for f in findings:
        if f["effect"] not in MAT:
            continue
        col = "c" if f["effect"] == "mirror" else "g"
        for s in f["parameters"]["segments"]:
            ax.plot([s[0], s[2]], [s[1], s[3]], "-", color=col, lw=2.5)
