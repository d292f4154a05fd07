"""Mixed pixels at depth edges (effect ``mixed_pixels`` of :mod:`mcl.sim`).

The simulator gives a beam whose footprint ``[bearing - w, bearing + w]`` (w =
``beam_width_rad``) holds a depth edge the mean range of ``sub_rays`` (9) sub-rays spread
evenly over it: a beam whose centre lies at a distance x (rad) from the edge on its own side
returns ``z_own + q (z_other - z_own)`` with ``q`` the share of sub-rays beyond the edge,
``#{i : w (2 i / 8 - 1) > x} / 9`` (x < 0: the centre lies beyond the edge), so never beyond
the midpoint of the two. A beam without footprint (w = 0) returns ``z_own`` or, when the edge
lies on the other side of its centre, ``z_other``.

For every beam within one beam of a simulated depth edge a fan of ``FAN`` rays over +-1.3
beam spacings is cast on the map grid: it gives the edge's bearing (neighbouring fan rays
jump by more than 0.3 m and more than the simulator's edge rule allows a plane), ``z_own``
(the centre ray) and ``z_other`` (the other side, at the edge), both re-cast with the
diagnosis's surface refinement. The map's grid locates an edge only to about a cell: the real
edge lies at ``x = d -+ beta / z_near + N(0, s / z_near)`` (d: the simulated distance; - on
the near side, + on the far side: a corner cell makes the near object look ``beta`` larger).
The beam likelihood, with the edge position integrated out (Gauss-Hermite, ``GH_NODES``)::

    p(z) = wh * E_x[ N(z; z_own + q(x, w) (z_other - z_own), sigma(q)) ] + (1 - wh) / range_max

with ``sigma`` interpolating between ``hypot(sn, sg tan(incidence))`` of the two surfaces
(range noise and the map's error on oblique surfaces). beta, s, sn, sg and wh are nuisance
parameters fitted for every model on its training scans (Nelder-Mead), w = 0 for the model
without the effect; w starts from the best of a grid of beam-spacing eighths and is refined
jointly with them. ``sub_rays`` and ``edge_tol_m`` are the simulator's defaults (9, 0.1 m)
and go to the profile as such.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...kernels.sensor import cast_rays
from ..model import Candidate, jackknife_std, rmse
from ..residuals import EDGE_JUMP_M, edge_distance

SUB_RAYS = 9  # the simulator's default footprint sampling (written to the profile)
EDGE_TOL_M = 0.1  # the simulator's default edge tolerance (written to the profile)
FAN = 53  # rays per fan over +-FAN_SPAN beam spacings
FAN_SPAN = 1.3
GH_NODES = 9
MAX_EDGE_FIT = 4000  # edge beams used to fit (evenly spread); all are scored
MIN_EDGE_BEAMS = 100
SQ2PI = math.sqrt(2.0 * math.pi)

_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(GH_NODES)
_GH_W = _GH_W / _GH_W.sum()


@dataclass
class EdgeBeams:
    """Beams within one beam of a simulated depth edge, with their edge geometry."""

    scan: np.ndarray
    zr: np.ndarray  # real range
    zc: np.ndarray  # simulated centre ray (own side)
    zo: np.ndarray  # the other side of the edge, at the edge
    zn: np.ndarray  # near range (>= 0.3 m), scales the edge position error
    d: np.ndarray  # rad from the centre to the simulated edge
    sign: np.ndarray  # -1: the centre is on the near side, +1: on the far side
    tc: np.ndarray  # tan(incidence) of the own / other surface (capped)
    to: np.ndarray
    spacing: float  # beam spacing, rad
    rmax: float

    def take(self, m) -> EdgeBeams:
        kw = {k: (v[m] if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}
        return EdgeBeams(**kw)

    @property
    def size(self) -> int:
        return int(self.zr.size)


def edge_beams(ctx, model, sim: dict) -> EdgeBeams:
    """The beams within one beam of a simulated depth edge, each with a fan of FAN rays over
    +-FAN_SPAN beam spacings cast on the map grid (the nearest depth edge in it); the centre
    ray and the two rays beside the edge are re-cast with the surface refinement of
    :class:`mcl.diagnosis.residuals.MapCaster` (ranges and incidence)."""
    obs, caster = ctx.obs, ctx.caster
    zs = sim["z"]
    spacing = float(abs(np.median(np.diff(obs.bearings)))) if obs.n_beams > 1 else 0.01
    e = edge_distance(zs)
    si, bj = np.nonzero((e <= 1) & np.isfinite(zs) & np.isfinite(obs.z))
    st = model.state()
    scale = max(st.scale, 1e-3)
    off = np.linspace(-FAN_SPAN * spacing, FAN_SPAN * spacing, FAN)
    df = off[1] - off[0]
    org = sim["origin"][si, bj]
    ang = sim["angle"][si, bj]
    max_range = obs.range_max / scale + 1.0
    max_cells = max_range / caster.res
    og = caster.omap.world_to_grid(org)
    raw = cast_rays(caster.blocked, caster.skip, np.ascontiguousarray(np.repeat(og, FAN, axis=0)),
                    np.ascontiguousarray((ang[:, None] + off[None, :] - caster.oyaw).ravel()),
                    float(max_cells)).reshape(-1, FAN)
    fz = np.where(raw < max_cells - 1e-6, raw * caster.res * scale, np.inf)
    a, b = fz[:, :-1], fz[:, 1:]
    with np.errstate(invalid="ignore"):
        # a depth edge between neighbouring fan rays: more than the simulator's rule allows a
        # plane at up to 85 deg (and more than 0.3 m, the diagnosis's depth edge)
        lim = np.maximum(EDGE_JUMP_M, EDGE_TOL_M + 2.0 * np.minimum(a, b) * df
                         * math.tan(math.radians(85.0)))
        disc = np.isfinite(a) & np.isfinite(b) & (np.abs(a - b) > lim)
    mid = 0.5 * (off[:-1] + off[1:])
    dist = np.where(disc, np.abs(mid)[None, :], np.inf)
    k = np.argmin(dist, axis=1) if dist.size else np.zeros(0, np.int64)
    rows = np.arange(k.size)
    ok = np.isfinite(dist[rows, k]) if dist.size else np.zeros(0, bool)
    sel = np.flatnonzero(ok)
    k, d = k[sel], dist[sel, k[sel]]
    # the centre ray and the rays just before / after the edge, refined
    three = np.column_stack([np.zeros(sel.size), off[k], off[k + 1]])
    out = caster.cast(np.repeat(org[sel], 3, axis=0), (ang[sel, None] + three).ravel(),
                      max_range)
    z3 = (st.scale * out["range_m"] + st.offset_m).reshape(-1, 3)
    i3 = np.nan_to_num(out["incidence_rad"], nan=math.radians(85.0)).reshape(-1, 3)
    c_is_a = mid[k] > 0  # the edge lies beyond the centre: the centre is on side a
    zc, ic = z3[:, 0], i3[:, 0]
    zo = np.where(c_is_a, z3[:, 2], z3[:, 1])
    io = np.where(c_is_a, i3[:, 2], i3[:, 1])
    good = np.isfinite(zc) & np.isfinite(zo) & (np.abs(zo - zc) > 0.5 * EDGE_JUMP_M)
    near = zc < zo
    cap = math.radians(85.0)
    g = good
    return EdgeBeams(si[sel][g], obs.z[si[sel], bj[sel]][g], zc[g], zo[g],
                     np.maximum(np.where(near, zc, zo), 0.3)[g], d[g],
                     np.where(near, -1.0, 1.0)[g], np.tan(np.minimum(ic, cap))[g],
                     np.tan(np.minimum(io, cap))[g], spacing, float(obs.range_max))


def mixed_fraction(x: np.ndarray, w: float, n: int = SUB_RAYS) -> np.ndarray:
    """Share of the ``n`` sub-rays over [-w, w] that lie beyond an edge at ``x`` (rad, toward
    the other side; x < 0: the centre itself lies beyond it). w = 0: a thin beam."""
    if w <= 0:
        return (x < 0).astype(np.float64)
    h = 0.5 * (n - 1)
    return np.clip(n - 1 - np.floor((x / w + 1.0) * h), 0, n) / n


def _mp_parts(th: np.ndarray, e: EdgeBeams, w: float):
    beta, log_s, log_sn, log_sg = th[:4]
    s, sn, sg = (math.exp(min(max(v, -20.0), 5.0)) for v in (log_s, log_sn, log_sg))
    deff = e.d + e.sign * beta / e.zn
    sa = s / e.zn
    sc, so = np.hypot(sn, sg * e.tc), np.hypot(sn, sg * e.to)
    return deff, sa, sc, so


def _nodes(th: np.ndarray, e: EdgeBeams, w: float):
    """(deff, sa, sc, so) of :func:`_mp_parts` and the sub-ray share beyond the edge ``q``
    (GH_NODES, beams) at each Gauss-Hermite node of the edge position."""
    deff, sa, sc, so = _mp_parts(th, e, w)
    return deff, sa, sc, so, mixed_fraction(deff[None, :] + sa[None, :] * _GH_X[:, None], w)


def mp_density(th: np.ndarray, e: EdgeBeams, w: float) -> np.ndarray:
    """Per-beam density of the real range (without the outlier term)."""
    _, _, sc, so, q = _nodes(th, e, w)
    z = e.zc + (e.zo - e.zc) * q
    sb = sc + (so - sc) * q
    p = _GH_W[:, None] * np.exp(-0.5 * ((e.zr - z) / sb) ** 2) / (sb * SQ2PI)
    return p.sum(0) if p.shape[1] else np.zeros(e.size)


def mp_expected(th: np.ndarray, e: EdgeBeams, w: float) -> np.ndarray:
    """The expected simulated range of each beam (edge position integrated out)."""
    q = _nodes(th, e, w)[4]
    z = _GH_W[:, None] * (e.zc + (e.zo - e.zc) * q)
    return z.sum(0) if z.shape[1] else np.zeros(e.size)


def mp_between(th: np.ndarray, e: EdgeBeams, w: float) -> np.ndarray:
    """Per beam, the probability that it returns between the two surfaces (0 < q < 1)."""
    q = _nodes(th, e, w)[4]
    p = _GH_W[:, None] * ((q > 0) & (q < 1))
    return p.sum(0) if p.shape[1] else np.zeros(e.size)


def mp_loglik(th: np.ndarray, e: EdgeBeams, w: float, per_beam: bool = False):
    wh = 1.0 / (1.0 + math.exp(-min(max(th[4], -30.0), 30.0)))
    ll = np.log(np.maximum(wh * mp_density(th, e, w) + (1.0 - wh) / e.rmax, 1e-300))
    return ll if per_beam else float(ll.sum())


def fit_mixed(e: EdgeBeams, nominal_sigma: float) -> tuple[np.ndarray, float, np.ndarray]:
    """(nuisance of the model without mixed pixels, beam width, nuisance with it) by maximum
    likelihood on the edge beams ``e``: the nuisance without footprint (Nelder-Mead); the
    profile likelihood over a grid of footprints (beam spacing / 8 .. 10 / 8) with the edge
    position error (beta, s) re-fitted, warm-started along the grid; then all jointly from the
    best grid point (Nelder-Mead never ends worse than it starts)."""
    from scipy.optimize import minimize

    if e.size > MAX_EDGE_FIT:
        e = e.take(np.linspace(0, e.size - 1, MAX_EDGE_FIT).astype(int))
    x0 = np.array([0.02, math.log(0.005), math.log(max(nominal_sigma, 1e-3)),
                   math.log(0.01), 3.0])
    r0 = minimize(lambda th: -mp_loglik(th, e, 0.0), x0, method="Nelder-Mead",
                  options={"xatol": 1e-3, "fatol": 0.05, "maxiter": 800})
    th0 = r0.x
    best = (-np.inf, 0.0, th0)
    edge = th0[:2].copy()
    for w in e.spacing * np.arange(1, 11) / 8.0:
        r = minimize(lambda v, w=w: -mp_loglik(np.r_[v, th0[2:]], e, w), edge,
                     method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 0.1,
                                                    "maxiter": 200})
        edge = r.x
        if -r.fun > best[0]:
            best = (-r.fun, float(w), np.r_[r.x, th0[2:]])
    _, w0, th = best

    def nll(v):
        return 1e18 if v[0] <= 0 else -mp_loglik(v[1:], e, float(v[0]))

    start = np.r_[w0, th]
    simplex = np.vstack([start] + [start + np.eye(start.size)[i] * step for i, step in
                                   enumerate([e.spacing / 16, 0.005, 0.3, 0.2, 0.2, 0.5])])
    r1 = minimize(nll, start, method="Nelder-Mead",
                  options={"xatol": 1e-4, "fatol": 0.05, "maxiter": 1200,
                           "initial_simplex": simplex})
    return th0, float(r1.x[0]), r1.x[1:]


def cv_mixed_pixels(ctx, model, sim: dict):
    """The held-out candidate ``mixed_pixels`` (None: too few depth edges to tell)."""
    e = edge_beams(ctx, model, sim)
    if e.size < MIN_EDGE_BEAMS:
        return None, e
    gains, ws, n_beams = [], [], 0
    for k, test in enumerate(ctx.folds):
        tr = np.isin(e.scan, ctx.train_of(k))
        te = np.isin(e.scan, test)
        n_beams += int(ctx.obs.z[test].size)
        ctx.tick()
        if tr.sum() < MIN_EDGE_BEAMS // 2:
            gains.append(0.0)
            continue
        th0, w, th1 = fit_mixed(e.take(tr), ctx.nominal_sigma)
        et = e.take(te)
        gains.append(mp_loglik(th1, et, w) - mp_loglik(th0, et, 0.0))
        ws.append(w)
    th0, w, th1 = fit_mixed(e, ctx.nominal_sigma)
    ctx.tick()
    params = {"beam_width_rad": w, "sub_rays": SUB_RAYS, "edge_tol_m": EDGE_TOL_M,
              "beam_spacing_rad": e.spacing}
    c = Candidate("mixed_pixels", params, {"beam_width_rad": jackknife_std(ws)}, gains, n_beams,
                       float(sum(gains)) / max(n_beams, 1))
    z0, z1 = mp_expected(th0, e, 0.0), mp_expected(th1, e, w)
    c.residuals_before, c.residuals_after = e.zr - z0, e.zr - z1
    c.rmse_before, c.rmse_after = rmse(e.zr - z0), rmse(e.zr - z1)
    c.loglik_gain = mp_loglik(th1, e, w) - mp_loglik(th0, e, 0.0)
    q = (e.zr - e.zc) / (e.zo - e.zc)
    between, p1 = (q > 0.1) & (q < 0.9), mp_between(th1, e, w)
    c.where = {"frame": "sensor/depth edges", "edge_beams": e.size,
               "edge_beams_per_scan": e.size / max(ctx.obs.n_scans, 1),
               "between_share_real": float(between.mean()),
               "between_share_model": float(p1.mean()),
               "look_at": "beams within one beam of a depth edge (a near object in front of a "
                          "far wall): their ranges lie between the two surfaces"}
    c.plot = {"d": e.d / e.spacing, "between": between, "p0": mp_between(th0, e, 0.0),
              "p1": p1, "w": w / e.spacing}
    return c, e
