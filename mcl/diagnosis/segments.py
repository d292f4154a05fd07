"""Mirror and glass segments over the map grid: the diagnosis's segment caster (the
simulator's segment ray kernel, :func:`mcl.kernels.segments.cast_world_rays`, with the wall
cells under a segment carved as the simulator carves them), the flat beam table the specular
family fits on (:class:`Beams`), and the two-component prediction of a beam that meets a pane
(:func:`overlay`, :func:`loglik`, :func:`nearest`). Part of the shared model: a model with
segments simulates its scans through :func:`apply_to_sim`."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..kernels.segments import cast_world_rays
from .residuals import MapCaster

CARVE_M = 0.1  # as the simulator's world.carve_m
CARVE_ANGLE_DEG = 20.0  # as the simulator's cutting of wall segments under added ones
NORMAL_RETURN_DEG = 2.0  # as world.normal_return_deg: a mirror returns itself below this
MAX_BOUNCES = 3
MAT = {"mirror": 2, "glass": 3}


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
        sim = ctx.simulate(model.state())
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


def near(segs: list, b: Beams, along_m: float = 0.15, lo_m: float = -0.15,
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
    k = np.flatnonzero(near(segs, b))
    if k.size == 0:
        return za, zb, pa, first
    out = sc.cast(segs, b.origin[k], b.angle[k], b.rmax / max(b.scale, 1e-3) + 1.0)
    hit = out["first"] >= 0
    kk = k[hit]
    fz = bias(out["z_a"][hit], b)
    za[kk], zb[kk] = fz, bias(out["z_b"][hit], b)
    first[kk] = out["first"][hit]
    pa[kk] = out["p_a"][hit]
    return za, zb, pa, first


def bias(zg: np.ndarray, b: Beams) -> np.ndarray:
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
    sc = ctx.segment_caster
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
