"""Mixed pixels at depth edges and objects the map lacks (effects ``mixed_pixels`` and
``unmapped_objects`` of :mod:`mcl.simulate`): fitted at the current model (its geometric
effects and mirror / glass segments held) and scored on held-out scans like every effect.

The two likelihood terms are over disjoint beam sets: mixed pixels over the beams within one
beam of a simulated depth edge (which the range part of :mod:`.fit` leaves out), unmapped
objects over the beams at least two beams from one. So the greedy combination reduces to
accepting each on its own held-out gain; accepted ones are listed largest gain first.

Mixed pixels
------------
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

Unmapped objects
----------------
Over the beams at least two beams from a simulated depth edge where the simulation returns at
incidence below 70 deg and the real scan returns, and all where the simulation returns
nothing, a beam-model mixture (Probabilistic Robotics 6.3), fitted by EM::

    p(z) = pi_b g_b(z) + (1 - pi_b) [wh h(z) + ws Exp(z; rate | range_min <= z < z_sim)
                                     + wu / range_max]

``h`` is ``N(z - z_sim; 0, sigma)``, or, for a beam simulated without return, the indicator of
"no return"; ``ws`` and ``rate`` are the simulator's ``short_weight`` (reported with the draws
below range_min, which return nothing, added back) and ``short_rate``: short readings anywhere.
``pi_b`` is the blocking probability of the first *region* the simulated ray enters before its
surface (0 for none): a region of a moving object has ``g_b`` uniform over the ray's chord
through it (+-``PAD_M``); a persistent one has a surface patch (the ``FINE_M`` cells where its
end points outnumber ``PATCH_RATIO`` of the rays passing through), cast with the grid caster,
and ``g_b = N(z; patch range + FINE_M / 2, sigma_p)`` for a ray that meets it. Regions are
oriented boxes (principal axes, padded by ``PAD_M``) around clusters of short-return end
points (real range below the simulated one by ``max(5 sigma, 0.1 m)``; ``CELL_M`` cells with
5 end points from 3 scans, joined when neighbours; at least ``MIN_BEAMS`` end points from
``MIN_SCANS`` scans); one contributing less than ``MIN_REGION_GAIN`` nats on the training
scans is dropped. Fits use at most ``fit.MAX_FIT_SCANS`` training scans (evenly spread). The
model without the effect is the same mixture without short component and regions.

Persistent or not (the same world place shows the object through the recording: the map
changed; or it moves, comes and goes: people): per ``FINE_M`` cell holding the region's
short-return end points, the end points against the real rays that traverse the cell and end
at least ``PASS_M`` beyond it; summed over the region, ``pass_ratio`` = end points / (end
points + passes). A moving object leaves its places free most of the time (a few per cent)
and is hit by runs of neighbouring beams (``contiguous_share``: the share of its returns whose
neighbouring beam returns from the region too); a standing one lets rays pass only the free
parts of the cells around its outline. Moving: ``pass_ratio < PERSISTENT_RATIO`` and
``contiguous_share >= CONTIGUOUS``; a static surface that lets most beams through returns
isolated beams (its contiguous share is about its blocking probability) and counts as
persistent. A moving region's speed is the median speed of the per-scan centroid of its end
points.

Glass (:mod:`.specular`) competes for the same returns; :func:`select_clutter` takes a glass
finding back when its panes lie in a moving region, or in persistent ones that gain more alone
or let no more than ``OPAQUE_T`` of the beams through (an opaque object's faces).

Profile (``mcl simulate --effects``; the simulator's unmapped objects are circles): persistent
regions become circles (a least-squares circle through their end points), moving ones people
walking the region's long axis back and forth at the measured speed (radius: the region's half
width less the padding, 0.1 .. 0.5 m). When all regions are persistent: ``{persistent: true,
where: [[x, y, r], ...]}``; otherwise ``persistent: false`` with the persistent ones as standing
people (``position``) and the moving ones as walking people (``path``). ``short_weight`` and
``short_rate`` are written as fitted (no ``short_rate`` when the weight is 0).

Finding fields: ``parameters.where`` lists the regions (centre, half sizes, yaw, corners,
``persistent``, ``pass_ratio``, ``contiguous_share``, ``block_probability``, ``circle``, beams
and scans seen, ``speed_m_s`` or ``surface_sigma_m``); ``parameters.persistent`` is true when
there are regions and all are persistent. Residual RMSE (clipped at 1 m) over the beams scored:
before against the map (range_max where it has no surface), after against the nearest surface
the model puts on the beam (the patch or the chord of a region for a beam it gives to an
object). Mixed pixels: over the depth-edge beams, against the expected range of each model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import fit as _fit
from .residuals import EDGE_JUMP_M, edge_distance

# mixed pixels
SUB_RAYS = 9  # the simulator's default footprint sampling (written to the profile)
EDGE_TOL_M = 0.1  # the simulator's default edge tolerance (written to the profile)
FAN = 53  # rays per fan over +-FAN_SPAN beam spacings
FAN_SPAN = 1.3
GH_NODES = 9
MAX_EDGE_FIT = 4000  # edge beams used to fit (evenly spread); all are scored
MIN_EDGE_BEAMS = 100
# unmapped objects
CELL_M = 0.25
FINE_M = 0.05
PASS_M = 0.2
PATCH_RATIO = 0.25
MIN_BEAMS = 30
MIN_SCANS = 5
MIN_REGION_GAIN = 20.0  # nats (training scans)
MAX_REGIONS = 8
PAD_M = 0.1
PERSISTENT_RATIO = 0.1
OPAQUE_T = 0.1  # a "glass pane" passing fewer beams than this is an opaque surface
CONTIGUOUS = 0.5  # a moving object: more of its returns than this have a returning neighbour
EM_ITERS = 30
INC_MAX_DEG = 70.0
SQ2PI = math.sqrt(2.0 * math.pi)

_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(GH_NODES)
_GH_W = _GH_W / _GH_W.sum()


def _full_sim(ctx, model) -> dict:
    """The simulation of all scans at the model (geometric effects and specular segments)."""
    _, _, sim = _fit._residuals(ctx, model, np.arange(ctx.obs.n_scans))
    return sim


def _jk(values) -> float:
    v = np.asarray(values, dtype=np.float64)
    k = v.size
    return float(math.sqrt((k - 1) / k * ((v - v.mean()) ** 2).sum())) if k > 1 else 0.0


# -- mixed pixels ------------------------------------------------------------------------------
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
    from ..kernels.sensor import cast_rays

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


def mp_density(th: np.ndarray, e: EdgeBeams, w: float) -> np.ndarray:
    """Per-beam density of the real range (without the outlier term)."""
    deff, sa, sc, so = _mp_parts(th, e, w)
    p = np.zeros(e.size)
    for g, om in zip(_GH_X, _GH_W):
        q = mixed_fraction(deff + sa * g, w)
        z = e.zc + (e.zo - e.zc) * q
        sb = sc + (so - sc) * q
        p += om * np.exp(-0.5 * ((e.zr - z) / sb) ** 2) / (sb * SQ2PI)
    return p


def mp_expected(th: np.ndarray, e: EdgeBeams, w: float) -> np.ndarray:
    """The expected simulated range of each beam (edge position integrated out)."""
    deff, sa, _, _ = _mp_parts(th, e, w)
    z = np.zeros(e.size)
    for g, om in zip(_GH_X, _GH_W):
        z += om * (e.zc + (e.zo - e.zc) * mixed_fraction(deff + sa * g, w))
    return z


def mp_between(th: np.ndarray, e: EdgeBeams, w: float) -> np.ndarray:
    """Per beam, the probability that it returns between the two surfaces (0 < q < 1)."""
    deff, sa, _, _ = _mp_parts(th, e, w)
    p = np.zeros(e.size)
    for g, om in zip(_GH_X, _GH_W):
        q = mixed_fraction(deff + sa * g, w)
        p += om * ((q > 0) & (q < 1))
    return p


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
    c = _fit.Candidate("mixed_pixels", params, {"beam_width_rad": _jk(ws)}, gains, n_beams,
                       float(sum(gains)) / max(n_beams, 1))
    z0, z1 = mp_expected(th0, e, 0.0), mp_expected(th1, e, w)
    c.residuals_before, c.residuals_after = e.zr - z0, e.zr - z1
    c.rmse_before, c.rmse_after = _fit._rmse(e.zr - z0), _fit._rmse(e.zr - z1)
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


# -- unmapped objects -------------------------------------------------------------------------
@dataclass
class ShortBeams:
    """Non-edge beams for the short-reading mixture (flat): those the real scan returns where
    the simulation returns (incidence below INC_MAX_DEG), and all where it does not."""

    scan: np.ndarray
    beam: np.ndarray
    zr: np.ndarray  # real range, inf: no return
    cap: np.ndarray  # simulated range, range_max without a simulated return
    r: np.ndarray  # zr - z_sim where both return, else nan
    sim_ret: np.ndarray  # the simulation returns
    origin: np.ndarray  # (N, 2)
    dirs: np.ndarray  # (N, 2)
    rmax: float
    rmin: float  # shorter readings are no return (the sensor's range_min)

    def take(self, m) -> ShortBeams:
        kw = {k: (v[m] if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}
        return ShortBeams(**kw)

    @property
    def size(self) -> int:
        return int(self.zr.size)

    @property
    def ret(self) -> np.ndarray:
        return np.isfinite(self.zr)

    @property
    def end(self) -> np.ndarray:
        return self.origin + self.dirs * np.where(self.ret, self.zr, 0.0)[:, None]


def short_beams(ctx, sim: dict) -> ShortBeams:
    obs = ctx.obs
    zs, inc = sim["z"], sim["incidence"]
    e = edge_distance(zs)
    sret = np.isfinite(zs)
    use = (e >= 2) & ((sret & np.isfinite(obs.z)
                       & (np.nan_to_num(inc, nan=math.pi) < math.radians(INC_MAX_DEG)))
                      | ~sret)
    flat = np.flatnonzero(use.ravel())
    zr = obs.z.reshape(-1)[flat]
    z = zs.reshape(-1)[flat]
    ang = sim["angle"].reshape(-1)[flat]
    both = np.isfinite(z) & np.isfinite(zr)
    r = np.where(both, np.where(both, zr, 0.0) - np.where(both, z, 0.0), np.nan)
    return ShortBeams(np.repeat(np.arange(obs.n_scans), obs.n_beams)[flat],
                      np.tile(np.arange(obs.n_beams), obs.n_scans)[flat], zr,
                      np.where(np.isfinite(z), z, obs.range_max), r, np.isfinite(z),
                      sim["origin"].reshape(-1, 2)[flat],
                      np.column_stack([np.cos(ang), np.sin(ang)]), float(obs.range_max),
                      float(obs.range_min))


def _is_short(b: ShortBeams, sigma: float) -> np.ndarray:
    return b.ret & (np.where(b.ret, b.zr, np.inf) < b.cap - max(5.0 * sigma, 0.1))


def propose_regions(b: ShortBeams, sigma: float) -> list[dict]:
    """Oriented boxes around the clusters of short-return end points."""
    from scipy import ndimage

    sh = _is_short(b, sigma)
    if sh.sum() < MIN_BEAMS:
        return []
    pts, scans = b.end[sh], b.scan[sh]
    cell = np.floor(pts / CELL_M).astype(np.int64)
    ij = cell - cell.min(0)
    shape = (int(ij[:, 1].max()) + 1, int(ij[:, 0].max()) + 1)  # rows y, columns x
    counts = np.zeros(shape, np.int64)
    np.add.at(counts, (ij[:, 1], ij[:, 0]), 1)
    key = ij[:, 1] * shape[1] + ij[:, 0]
    pair = np.unique(np.column_stack([key, scans]), axis=0)
    n_scans = np.bincount(pair[:, 0], minlength=counts.size).reshape(shape)
    keep = (counts >= 5) & (n_scans >= 3)
    if not keep.any():
        return []
    lab, n = ndimage.label(ndimage.binary_dilation(keep, np.ones((3, 3), bool)),
                           np.ones((3, 3), bool))
    pl = np.where(keep, lab, 0)[ij[:, 1], ij[:, 0]]
    regions = []
    for k in range(1, n + 1):
        m = pl == k
        if m.sum() < MIN_BEAMS or np.unique(scans[m]).size < MIN_SCANS:
            continue
        regions.append(_box(pts[m]) | {"n": int(m.sum())})
    regions.sort(key=lambda r: -r["n"])
    return regions[:MAX_REGIONS]


def _box(pts: np.ndarray) -> dict:
    """The oriented box (principal axes, 1-99 % extent, padded by PAD_M) of points."""
    c0 = pts.mean(0)
    _, vecs = np.linalg.eigh(np.cov((pts - c0).T))
    u = vecs[:, 1]
    v = np.array([-u[1], u[0]])
    lu, hu = np.percentile((pts - c0) @ u, [1, 99])
    lv, hv = np.percentile((pts - c0) @ v, [1, 99])
    c = c0 + u * 0.5 * (lu + hu) + v * 0.5 * (lv + hv)
    return {"center": c, "u": u, "half": np.array([0.5 * (hu - lu) + PAD_M,
                                                   0.5 * (hv - lv) + PAD_M])}


def ray_box(origin: np.ndarray, dirs: np.ndarray, box: dict) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit distances of rays (origins (N, 2), unit directions (N, 2)) into an
    oriented box {center, u (unit long axis), half (2,)}; (inf, inf) where a ray misses it or
    starts inside it (an object cannot hold the sensor)."""
    u = box["u"]
    v = np.array([-u[1], u[0]])
    p = origin - box["center"]
    t0 = np.full(len(p), -np.inf)
    t1 = np.full(len(p), np.inf)
    inside = np.ones(len(p), bool)
    for q, dq, h in ((p @ u, dirs @ u, box["half"][0]), (p @ v, dirs @ v, box["half"][1])):
        inside &= np.abs(q) < h
        par = np.abs(dq) < 1e-12
        dq = np.where(par, 1.0, dq)
        a, c = (-h - q) / dq, (h - q) / dq
        within = np.abs(q) <= h
        lo = np.where(par, np.where(within, -np.inf, np.inf), np.minimum(a, c))
        hi = np.where(par, np.where(within, np.inf, -np.inf), np.maximum(a, c))
        t0, t1 = np.maximum(t0, lo), np.minimum(t1, hi)
    miss = (t1 < t0) | (t0 <= 0) | inside
    return np.where(miss, np.inf, t0), np.where(miss, np.inf, t1)


def _crossing(b: ShortBeams, regions: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per beam: the first region the simulated ray enters before its surface (-1: none) and
    where: a moving region's chord (t_in, t_out); a persistent one's (t_in, the distance to
    its surface patch, inf when the ray misses the patch)."""
    from ..kernels.sensor import cast_rays

    reg = np.full(b.size, -1, np.int64)
    tin = np.full(b.size, np.inf)
    tout = np.full(b.size, np.inf)
    for k, box in enumerate(regions):
        t0, t1 = ray_box(b.origin, b.dirs, box)
        better = (t0 < b.cap) & (t0 < tin)
        reg[better] = k
        tin[better] = t0[better]
        if box.get("blocked") is None:
            tout[better] = np.minimum(t1, b.cap)[better]
            continue
        idx = np.flatnonzero(better)
        start = b.origin[idx] + b.dirs[idx] * (t0[idx, None] + 1e-6)
        blocked = box["blocked"]
        max_cells = float(np.hypot(*blocked.shape)) + 2.0
        th = cast_rays(blocked, box["skip"], np.ascontiguousarray((start - box["lo"]) / FINE_M),
                       np.ascontiguousarray(np.arctan2(b.dirs[idx, 1], b.dirs[idx, 0])),
                       max_cells)
        tp = t0[idx] + th * FINE_M
        tout[idx] = np.where((th < max_cells - 1e-9) & (tp < b.cap[idx]), tp, np.inf)
    return reg, tin, tout


@dataclass
class ShortModel:
    """Mixture weights of the hit (a simulated surface: Gaussian; none: no return), short
    (truncated exponential) and uniform components; per region a blocking probability; the
    spread of returns from a persistent region's surface patch."""

    regions: list
    pi: np.ndarray
    wh: float
    ws: float
    wu: float
    sigma: float
    rate: float
    sigma_p: float = 0.02


def _components(b: ShortBeams, m: ShortModel, cross) -> tuple:
    reg, tin, tout = cross
    ret = b.ret
    zr = np.where(ret, b.zr, 0.0)
    fin = np.isfinite(b.r)
    rr = np.where(fin, b.r, 0.0)
    gh = np.where(b.sim_ret, np.where(fin, np.exp(-0.5 * (rr / m.sigma) ** 2)
                                      / (m.sigma * SQ2PI), 0.0), (~ret).astype(np.float64))
    lam = m.rate
    # short readings below range_min return nothing: the density of those that return
    span = np.maximum(b.cap - b.rmin, 1e-3)
    gs = np.where(ret & (zr < b.cap), lam * np.exp(-lam * (zr - b.rmin)) / -np.expm1(-lam * span),
                  0.0)
    gu = np.where(ret, 1.0 / b.rmax, 0.0)
    has = reg >= 0
    gr = np.zeros(b.size)
    pi_b = np.zeros(b.size)
    applies = np.zeros(b.size, bool)
    if m.regions:
        kind = np.array([r.get("blocked") is not None for r in m.regions])
        pers = has & kind[np.maximum(reg, 0)]
        pad = PAD_M + 2.0 * m.sigma
        t_in, t_out = np.where(has, tin, 0.0), np.where(has & np.isfinite(tout), tout, 0.0)
        # moving: uniform over the chord; persistent: at its surface patch (the ray enters the
        # first occupied cell there; the surface lies on average half a cell inside)
        chord = has & ~pers & ret & (zr >= t_in - pad) & (zr <= t_out + pad)
        gr = np.where(chord, 1.0 / (t_out - t_in + 2.0 * pad), 0.0)
        onp = pers & np.isfinite(tout)
        sp = m.sigma_p
        gr = np.where(onp & ret, np.exp(-0.5 * ((zr - t_out - 0.5 * FINE_M) / sp) ** 2)
                      / (sp * SQ2PI), gr)
        applies = (has & ~pers) | onp
        pi_b = np.where(applies, m.pi[np.maximum(reg, 0)], 0.0)
    rest = m.wh * gh + m.ws * gs + m.wu * gu
    return pi_b, gr, rest, gh, gs, gu, applies


def short_loglik(b: ShortBeams, m: ShortModel, cross=None, per_beam: bool = False):
    cross = cross if cross is not None else _crossing(b, m.regions)
    pi_b, gr, rest, *_ = _components(b, m, cross)
    ll = np.log(np.maximum(pi_b * gr + (1.0 - pi_b) * rest, 1e-300))
    return ll if per_beam else float(ll.sum())


def _rate_mle(z: np.ndarray, c: np.ndarray, wts: np.ndarray, lam: float) -> float:
    """Weighted MLE of the rate of an exponential truncated to [0, c], in [0.01, 50] /m
    (bisection in log around the previous value ``lam``)."""
    if wts.sum() < 1e-6:
        return lam

    def score(lg):
        la = math.exp(lg)
        t = c * np.exp(-la * c) / -np.expm1(-la * c)
        return float((wts * (1.0 / la - z - t)).sum())

    lo, hi = math.log(lam) - 0.7, math.log(lam) + 0.7
    while score(lo) < 0 and lo > math.log(0.01):
        lo -= 1.4
    while score(hi) > 0 and hi < math.log(50.0):
        hi += 1.4
    lo, hi = max(lo, math.log(0.01)), min(hi, math.log(50.0))
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        if score(mid) > 0:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


def em_short(b: ShortBeams, regions: list, shorts: bool = True, iters: int = EM_ITERS
             ) -> tuple[ShortModel, tuple]:
    """EM of the mixture on beams ``b``; ``shorts=False``: without the short component and
    regions (the model without the effect)."""
    cross = _crossing(b, regions)
    reg, _, tout = cross
    fin = np.isfinite(b.r)
    s0 = max(1.4826 * float(np.median(np.abs(b.r[fin]))), 1e-3) if fin.any() else 0.05
    m = ShortModel(regions, np.full(len(regions), 0.3), 0.95, 0.01 if shorts else 0.0,
                   0.04 if shorts else 0.05, s0, 0.5)
    ret = b.ret
    zr = np.where(ret, b.zr, 0.0)
    for _ in range(iters):
        prev = np.r_[m.wh, m.ws, m.sigma, m.rate, m.sigma_p, m.pi]
        pi_b, gr, rest, gh, gs, gu, applies = _components(b, m, cross)
        p = np.maximum(pi_b * gr + (1.0 - pi_b) * rest, 1e-300)
        q = (1.0 - pi_b) / p
        rh, rs, ru = q * m.wh * gh, q * m.ws * gs, q * m.wu * gu
        if regions:
            rr_ = pi_b * gr / p
            a = applies & (reg >= 0)
            n_r = np.bincount(reg[a], minlength=len(regions)).astype(np.float64)
            m.pi = np.clip(np.bincount(reg[a], weights=rr_[a], minlength=len(regions))
                           / np.maximum(n_r, 1.0), 1e-4, 0.999)
            kind = np.array([r.get("blocked") is not None for r in regions])
            onp = a & kind[np.maximum(reg, 0)] & ret
            if rr_[onp].sum() > 1.0:
                d = zr[onp] - tout[onp] - 0.5 * FINE_M
                m.sigma_p = float(np.clip(math.sqrt((rr_[onp] * d ** 2).sum() / rr_[onp].sum()),
                                          0.005, 0.2))
        tot = max(rh.sum() + rs.sum() + ru.sum(), 1e-12)
        m.wh = float(np.clip(rh.sum() / tot, 1e-3, 1.0 - 1e-6))
        m.ws = float(np.clip(rs.sum() / tot, 1e-6, 1.0)) if shorts else 0.0
        m.wu = float(max(1.0 - m.wh - m.ws, 1e-6))
        m.sigma = float(max(math.sqrt((rh[fin] * b.r[fin] ** 2).sum()
                                      / max(rh[fin].sum(), 1e-9)), 1e-3))
        if shorts:
            use = rs > 1e-4
            m.rate = _rate_mle(b.zr[use] - b.rmin, np.maximum(b.cap[use] - b.rmin, 1e-3),
                               rs[use], m.rate)
        now = np.r_[m.wh, m.ws, m.sigma, m.rate, m.sigma_p, m.pi]
        if np.all(np.abs(now - prev) <= 1e-4 * np.maximum(np.abs(prev), 1e-2)):
            break
    return m, cross


def _in_box(pts: np.ndarray, box: dict) -> np.ndarray:
    u = box["u"]
    p = pts - box["center"]
    return ((np.abs(p @ u) <= box["half"][0])
            & (np.abs(p @ np.array([-u[1], u[0]])) <= box["half"][1]))


def _patch_counts(ctx, sim: dict, scans: np.ndarray, pts: np.ndarray, box: dict) -> tuple:
    """(hits, passes, lo) in FINE_M cells around a region box: hits are the short-return end
    points ``pts``; passes count the real rays of ``scans`` that traverse a cell and end at
    least PASS_M beyond it."""
    from ..kernels.mapping import count_beams

    obs = ctx.obs
    u = box["u"]
    corners = box["center"] + np.array([[sx * box["half"][0], sy * box["half"][1]]
                                        for sx in (-1, 1) for sy in (-1, 1)]) @ np.array(
        [u, [-u[1], u[0]]])
    lo = corners.min(0) - 0.2
    w = int(math.ceil((corners.max(0)[0] + 0.2 - lo[0]) / FINE_M))
    h = int(math.ceil((corners.max(0)[1] + 0.2 - lo[1]) / FINE_M))
    hits = np.zeros((h, w), np.int32)
    passes = np.zeros((h, w), np.int32)
    dummy = np.zeros((h, w), np.int32)
    ij = np.floor((pts - lo) / FINE_M).astype(np.int64)
    inb = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    np.add.at(hits, (ij[inb, 1], ij[inb, 0]), 1)
    ang, org = sim["angle"], sim["origin"]
    no_hit = np.zeros(obs.n_beams, bool)
    for k in scans:
        zr = obs.z[k]
        ln = np.maximum(np.where(np.isfinite(zr), zr - PASS_M, obs.range_max), 0.0)
        o = org[k, 0]
        ends = (o + np.column_stack([np.cos(ang[k]), np.sin(ang[k])]) * ln[:, None] - lo
                ) / FINE_M
        oc = (o - lo) / FINE_M
        count_beams(dummy, passes, float(oc[0]), float(oc[1]), np.ascontiguousarray(ends),
                    no_hit)
    return hits, passes, lo


def classify_region(ctx, sim: dict, scans: np.ndarray, b: ShortBeams, sh: np.ndarray,
                    box: dict) -> None:
    """Sets ``persistent`` and ``pass_ratio`` of a region (module docstring) and, when
    persistent, its surface patch (``blocked``, ``skip``, ``lo``): the FINE_M cells whose
    end points outnumber PATCH_RATIO of the rays passing through."""
    from ..kernels.edt import distance_transform

    pts = b.end[sh]
    inb = _in_box(pts, box)
    pts = pts[inb]
    hits, passes, lo = _patch_counts(ctx, sim, scans, pts, box)
    m = hits > 0
    n_h = float(hits[m].sum())
    box["pass_ratio"] = n_h / max(n_h + float(passes[m].sum()), 1.0)
    # share of those returns whose neighbouring beam of the same scan returns there too: a
    # solid object is hit by runs of beams, a pane passing a share t of them by single ones
    key = np.unique(b.scan[sh][inb] * (int(b.beam.max()) + 2) + b.beam[sh][inb])
    box["contiguous"] = float(np.mean(np.isin(key + 1, key) | np.isin(key - 1, key))
                              ) if key.size else 0.0
    box["persistent"] = bool(box["pass_ratio"] >= PERSISTENT_RATIO
                             or box["contiguous"] < CONTIGUOUS)
    box["blocked"] = None
    if box["persistent"]:
        occ = (hits >= 2) & (hits >= PATCH_RATIO * (hits + passes))
        if occ.any():
            box["blocked"] = occ.astype(np.uint8)
            box["skip"] = np.minimum(distance_transform(occ), 1e6).astype(np.float32)
            box["lo"] = lo


def fit_short(ctx, sim: dict, b: ShortBeams, scans: np.ndarray
              ) -> tuple[ShortModel, ShortModel]:
    """(the model without the effect, the fitted short-reading model) on the beams ``b`` of
    ``scans``; regions proposed from them and pruned by their likelihood contribution."""
    base, _ = em_short(b, [], shorts=False)
    regions = propose_regions(b, base.sigma)
    sh = _is_short(b, base.sigma)
    for box in regions:
        classify_region(ctx, sim, scans, b, sh, box)
    m, cross = em_short(b, regions)
    for _ in range(MAX_REGIONS):
        if not m.regions:
            break
        ll = short_loglik(b, m, cross, per_beam=True)
        contrib = []
        for k in range(len(m.regions)):
            m0 = ShortModel(m.regions, np.where(np.arange(len(m.regions)) == k, 0.0, m.pi),
                            m.wh, m.ws, m.wu, m.sigma, m.rate, m.sigma_p)
            contrib.append(float((ll - short_loglik(b, m0, cross, per_beam=True)).sum()))
        worst = int(np.argmin(contrib))
        if contrib[worst] >= MIN_REGION_GAIN:
            break
        m, cross = em_short(b, [r for i, r in enumerate(m.regions) if i != worst])
    return base, m


def _circle(pts: np.ndarray, box: dict) -> list:
    """[x, y, r]: the least-squares (Kasa) circle through the end points, or the box's own
    circle when that fit is not plausible (too few points, a straight face)."""
    c, half = box["center"], box["half"]
    fallback = [float(c[0]), float(c[1]), float(max(half.max() - PAD_M, 0.05))]
    if len(pts) < 10:
        return fallback
    a = np.column_stack([2 * pts, np.ones(len(pts))])
    sol, *_ = np.linalg.lstsq(a, (pts ** 2).sum(1), rcond=None)
    cx, cy = sol[:2]
    r2 = sol[2] + cx ** 2 + cy ** 2
    if r2 <= 0:
        return fallback
    r = math.sqrt(r2)
    if r > 2.0 * half.max() or math.hypot(cx - c[0], cy - c[1]) > 2.0 * half.max():
        return fallback
    return [float(cx), float(cy), float(r)]


def _speed(stamps: np.ndarray, scans: np.ndarray, pts: np.ndarray) -> float:
    """Median speed (m/s) of the per-scan centroid of the end points, over neighbouring scans
    that both see the region."""
    us = np.unique(scans)
    if us.size < 3:
        return 0.0
    cen = np.array([pts[scans == s].mean(0) for s in us])
    dt = np.diff(stamps[us])
    ok = (dt > 0) & (dt < 0.5)
    if not ok.any():
        return 0.0
    return float(np.median(np.hypot(*np.diff(cen, axis=0)[ok].T) / dt[ok]))


def _responsibility(b: ShortBeams, m: ShortModel, cross) -> np.ndarray:
    pi_b, gr, rest, *_ = _components(b, m, cross)
    return pi_b * gr / np.maximum(pi_b * gr + (1 - pi_b) * rest, 1e-300)


def describe_regions(ctx, b: ShortBeams, m: ShortModel, cross) -> list[dict]:
    resp = _responsibility(b, m, cross)
    reg = cross[0]
    out = []
    t0 = float(ctx.obs.stamps[0])
    for k, box in enumerate(m.regions):
        sel = (reg == k) & (resp > 0.5)
        pts, scans = b.end[sel], b.scan[sel]
        u = box["u"]
        v = np.array([-u[1], u[0]])
        hf = box["half"]
        corners = [[float(x) for x in box["center"] + sx * hf[0] * u + sy * hf[1] * v]
                   for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        n_sc = int(np.unique(scans).size)
        spread = float(np.sqrt(np.mean(((pts - pts.mean(0)) ** 2).sum(1)))) if len(pts) else 0.0
        d = {"center_xy": [float(box["center"][0]), float(box["center"][1])],
             "center_std_m": spread / math.sqrt(max(n_sc, 1)),
             "half_size_m": [float(hf[0]), float(hf[1])],
             "yaw_rad": float(math.atan2(u[1], u[0])), "corners": corners,
             "persistent": bool(box["persistent"]), "pass_ratio": float(box["pass_ratio"]),
             "contiguous_share": float(box["contiguous"]),
             "block_probability": float(m.pi[k]), "beams": int(sel.sum()), "scans_seen": n_sc,
             "seen_s": ([float(ctx.obs.stamps[scans.min()] - t0),
                         float(ctx.obs.stamps[scans.max()] - t0)] if len(scans) else []),
             "circle": _circle(pts, box)}
        if box["persistent"]:
            d["surface_sigma_m"] = float(m.sigma_p)
        else:
            d["speed_m_s"] = _speed(ctx.obs.stamps, scans, pts)
        out.append(d)
    return out


def _fit_scans(idx: np.ndarray) -> np.ndarray:
    if idx.size > _fit.MAX_FIT_SCANS:
        idx = idx[np.linspace(0, idx.size - 1, _fit.MAX_FIT_SCANS).astype(int)]
    return idx


def cv_unmapped(ctx, sim: dict):
    b = short_beams(ctx, sim)
    gains, wss, rates, n_beams = [], [], [], 0
    for k, test in enumerate(ctx.folds):
        train = _fit_scans(ctx.train_of(k))
        n_beams += int(ctx.obs.z[test].size)
        ctx.tick()
        base, m = fit_short(ctx, sim, b.take(np.isin(b.scan, train)), train)
        bt = b.take(np.isin(b.scan, test))
        gains.append(short_loglik(bt, m) - short_loglik(bt, base))
        wss.append(m.ws)
        rates.append(m.rate)
    allidx = _fit_scans(np.arange(ctx.obs.n_scans))
    base, m = fit_short(ctx, sim, b.take(np.isin(b.scan, allidx)), allidx)
    ctx.tick()
    cross = _crossing(b, m.regions)
    regions = describe_regions(ctx, b, m, cross)
    # the simulator's short_weight counts the draws below range_min (no return) too
    shorts = m.ws >= 1e-4
    params = {"short_weight": float(min(m.ws * math.exp(m.rate * b.rmin), 1.0)) if shorts
              else 0.0, "short_rate": m.rate if shorts else None, "where": regions,
              "persistent": bool(regions) and all(r["persistent"] for r in regions)}
    c = _fit.Candidate("unmapped_objects", params,
                       {"short_weight": _jk(wss), "short_rate": _jk(rates)}, gains, n_beams,
                       float(sum(gains)) / max(n_beams, 1))
    c.loglik_gain = short_loglik(b, m, cross) - short_loglik(b, base)
    # residuals of the returning beams, clipped at 1 m: before against the map (range_max
    # where it has no surface), after against the nearest surface the model puts on the beam
    # (a persistent region's patch, a moving region's chord) for a beam it gives to an object
    resp = _responsibility(b, m, cross)
    ret = b.ret
    reg, tin, tout = cross
    zr = np.where(ret, b.zr, 0.0)
    before = zr - b.cap
    kind = np.array([r.get("blocked") is not None for r in m.regions] or [False])
    pers = (reg >= 0) & kind[np.maximum(reg, 0)]
    with np.errstate(invalid="ignore"):
        to_chord = np.where(zr < tin, zr - tin, np.where(zr > tout, zr - tout, 0.0))
        to_patch = zr - tout - 0.5 * FINE_M
    after = np.where((reg >= 0) & (resp > 0.5), np.where(pers, to_patch, to_chord), before)
    before, after = np.clip(before[ret], -1.0, 1.0), np.clip(after[ret], -1.0, 1.0)
    c.rmse_before = float(np.sqrt(np.mean(before ** 2))) if before.size else float("nan")
    c.rmse_after = float(np.sqrt(np.mean(after ** 2))) if after.size else float("nan")
    c.residuals_before, c.residuals_after = before, after
    sh = _is_short(b, base.sigma)
    c.where = {"frame": "world", "regions": regions, "short_beams": int(sh.sum()),
               "short_share": float(sh[ret].mean()) if ret.any() else 0.0,
               "look_at": "; ".join(
                   f"{'a persistent' if r['persistent'] else 'a moving'} object around "
                   f"({r['center_xy'][0]:.2f}, {r['center_xy'][1]:.2f})" for r in regions)
               or "short readings spread over the scans (no one place)"}
    c.plot = {"short_xy": b.end[sh], "regions": regions}
    return c


def practically_significant(name: str, p: dict) -> bool:
    if name == "mixed_pixels":  # a footprint of at least a tenth of the beam spacing
        return p["beam_width_rad"] >= max(0.1 * p.get("beam_spacing_rad", 0.0), 5e-4)
    return bool(p["where"]) or p["short_weight"] >= 0.005


def _inside(seg, regions: list, margin: float = 0.2) -> bool:
    """Both end points of segment [x1, y1, x2, y2] within ``margin`` of one region's box."""
    for r in regions:
        u = np.array([math.cos(r["yaw_rad"]), math.sin(r["yaw_rad"])])
        v = np.array([-u[1], u[0]])
        p = np.array([seg[0:2], seg[2:4]], dtype=np.float64) - np.asarray(r["center_xy"])
        if (np.all(np.abs(p @ u) <= r["half_size_m"][0] + margin)
                and np.all(np.abs(p @ v) <= r["half_size_m"][1] + margin)):
            return True
    return False


def select_clutter(ctx, model, found: list | None = None) -> tuple[list, list]:
    """Fit, score and accept ``mixed_pixels`` and ``unmapped_objects`` on top of ``model``;
    sets ``model.clutter`` ({effect: parameters, with ``loglik_gain``: in-sample nats over the
    model without it}) and returns (accepted candidates, rejected ones).

    ``found``: the findings accepted so far, edited in place. Glass and an unmapped object
    both explain returns shorter than the map; an object's faces fit as glass panes that let
    (almost) nothing through. So when a glass finding has been accepted, unmapped objects are
    also fitted without it; when every pane lies in one of their regions, in a moving one or
    in a persistent one that either lets through less than OPAQUE_T of the beams (is there a
    return from behind? no) or whose objects alone gain more on held-out scans than the glass
    with unmapped objects on top, the glass finding is taken back (rejected, its panes out of
    ``model.specular``). A glass finding with panes elsewhere is kept whole."""
    sim = _full_sim(ctx, model)
    accepted, rejected = [], []
    cm, _ = cv_mixed_pixels(ctx, model, sim)
    if cm is None:
        cm = _fit.Candidate("mixed_pixels", {"beam_width_rad": 0.0}, {}, [], 0, 0.0)
        cm.reason = f"fewer than {MIN_EDGE_BEAMS} beams next to a depth edge"
    else:
        _fit._accept(ctx, cm)
    cu = cv_unmapped(ctx, sim)
    _fit._accept(ctx, cu)
    glass = [f for f in (found if found is not None else []) if f.name == "glass"]
    if glass:
        m0 = _fit.Model({k: dict(v) for k, v in model.geometric.items()}, model.stamp_beam,
                        model.raydrop, specular=[dict(s) for s in model.specular
                                                 if s.get("kind") != "glass"])
        ca = cv_unmapped(ctx, _full_sim(ctx, m0))
        _fit._accept(ctx, ca)
        g_glass = sum(g.gain_per_beam for g in glass)
        g_top = cu.gain_per_beam if cu.accepted else 0.0
        regs = ca.params["where"]
        pers = [r for r in regs if r["persistent"]]
        moving = [r for r in regs if not r["persistent"]]
        better = ca.gain_per_beam > g_glass + g_top
        why = []  # per pane: why it is an object's (None: it may be glass)
        for g in glass:
            segs = g.params.get("segments", [])
            ts = np.broadcast_to(np.atleast_1d(g.params.get("transmission", 1.0)), (len(segs),))
            for sg, t in zip(segs, ts):
                if _inside(sg, moving):
                    why.append("a moving object's returns (runs of neighbouring beams that "
                               "leave the place free most of the time)")
                elif _inside(sg, pers) and (t < OPAQUE_T or better):
                    why.append(f"an opaque object's face (transmission {t:.2f})" if t < OPAQUE_T
                               else "a persistent object's face")
                else:
                    why.append(None)
        if ca.accepted and why and all(w is not None for w in why):
            for g in glass:
                found.remove(g)
                g.accepted = False
                g.reason = (f"its panes are unmapped objects the map lacks, not glass: "
                            f"{'; '.join(sorted(set(why)))} (held-out gain of the unmapped "
                            f"objects alone {ca.gain_per_beam:.4f} nats/beam, glass with "
                            f"unmapped objects on top {g_glass + g_top:.4f})")
                rejected.append(g)
            model.specular = m0.specular
            cu = ca
    clutter = {}
    for c in (cm, cu):
        if c.accepted:
            accepted.append(c)
            clutter[c.name] = {**c.params, "loglik_gain": c.loglik_gain}
        else:
            rejected.append(c)
    accepted.sort(key=lambda c: -c.gain_per_beam)
    model.clutter = clutter
    return accepted, rejected


# -- report ------------------------------------------------------------------------------------
def explanation(name: str, p: dict) -> str:
    if name == "mixed_pixels":
        w = p["beam_width_rad"]
        sp = p.get("beam_spacing_rad") or float("nan")
        return (f"At depth edges the beam's footprint (half-width {1000 * w:.1f} mrad, "
                f"{w / sp:.2f} of the beam spacing) straddles the near and the far surface and "
                f"the scanner returns a range between the two: mixed pixels from the beam's "
                f"divergence.")
    regs = p.get("where", [])
    parts = []
    for r in regs:
        x, y = r["center_xy"]
        if r["persistent"]:
            see = (f", but lets {1 - r['block_probability']:.0%} of the beams crossing it "
                   f"through: partly see-through, e.g. glass" if r["block_probability"] < 0.5
                   else "")
            parts.append(f"an object the map lacks stands at ({x:.2f}, {y:.2f}) through the "
                         f"recording (the map changed{see})")
        else:
            parts.append(f"something moves around ({x:.2f}, {y:.2f}) at about "
                         f"{r.get('speed_m_s', 0.0):.1f} m/s and leaves the place free most of "
                         f"the time (people)")
    if p.get("short_weight", 0.0) >= 0.005:
        parts.append(f"{100 * p['short_weight']:.1f} % of all beams return a random short "
                     f"reading (rate {p['short_rate']:.2f} /m)")
    return ("Real ranges are shorter than the map allows: " + "; ".join(parts or ["-"])
            + ": unmapped objects block the beam before the mapped surface.")


def profile_section(name: str, p: dict, unc: dict) -> dict:
    if name == "mixed_pixels":
        out = {"beam_width_rad": float(p["beam_width_rad"]), "sub_rays": int(p["sub_rays"]),
               "edge_tol_m": float(p["edge_tol_m"])}
        if "beam_width_rad" in unc:
            out["beam_width_rad_std"] = float(unc["beam_width_rad"])
        return out
    regs = p.get("where", [])
    out = {"short_weight": float(p["short_weight"])}
    if p.get("short_rate"):
        out["short_rate"] = float(p["short_rate"])
    for k in out.copy():
        if k in unc:
            out[f"{k}_std"] = float(unc[k])
    if regs and all(r["persistent"] for r in regs):
        out.update(persistent=True, where=[[round(v, 4) for v in r["circle"]] for r in regs])
        return out
    people = []
    for r in regs:
        if r["persistent"]:
            cx, cy, rad = r["circle"]
            people.append({"position": [round(cx, 4), round(cy, 4)], "radius": round(rad, 4)})
            continue
        c = np.asarray(r["center_xy"])
        rad = float(np.clip(r["half_size_m"][1] - PAD_M, 0.1, 0.5))
        u = np.array([math.cos(r["yaw_rad"]), math.sin(r["yaw_rad"])])
        reach = max(r["half_size_m"][0] - PAD_M - rad, 0.05)
        path = [[round(float(v), 4) for v in c - reach * u],
                [round(float(v), 4) for v in c + reach * u]]
        people.append({"path": path, "radius": round(rad, 4),
                       "speed": round(max(r.get("speed_m_s", 0.0), 0.05), 4)})
    out.update(persistent=False, people=people)
    return out


def plot_data(accepted: list) -> dict | None:
    """What :func:`figure` draws, from the accepted candidates."""
    data = {c.name: c.plot for c in accepted if getattr(c, "plot", None) is not None
            and c.name in ("mixed_pixels", "unmapped_objects")}
    return data or None


def figure(out, data: dict | None, omap) -> list[str]:
    """``clutter.png``: where the real range of the beams next to a depth edge lies between the
    two surfaces, against the beam's distance to the edge, with what a thin beam (before) and
    the fitted footprint (after) predict; and the short-return end points with the fitted
    unmapped-object regions on the map."""
    if not data:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plotting import map_rgb

    n = len(data)
    fig, axes = plt.subplots(1, n, figsize=(6 * n, 4.5), squeeze=False)
    axes = axes[0]
    i = 0
    if "mixed_pixels" in data:
        ax = axes[i]
        i += 1
        d = data["mixed_pixels"]
        bins = np.linspace(0.0, FAN_SPAN, 14)
        mid = 0.5 * (bins[:-1] + bins[1:])
        k = np.digitize(d["d"], bins) - 1
        for key, style, lab in (("between", "ko-", "real"), ("p0", "b--", "thin beam (before)"),
                                ("p1", "r-", f"footprint +-{d['w']:.2f} spacings (after)")):
            v = np.asarray(d[key], dtype=np.float64)
            m = [np.mean(v[k == j]) if np.any(k == j) else np.nan for j in range(mid.size)]
            ax.plot(mid, m, style, lw=1.5, label=lab)
        ax.set_xlabel("beam to the simulated depth edge (beam spacings)")
        ax.set_ylabel("share of beams returning between the two surfaces")
        ax.set_title("mixed pixels")
        ax.legend(fontsize=8)
    if "unmapped_objects" in data:
        ax = axes[i]
        d = data["unmapped_objects"]
        x0, x1, y0, y1 = omap.extent()
        ax.imshow(map_rgb(omap.data), origin="lower", extent=(x0, x1, y0, y1))
        pts = d["short_xy"]
        if len(pts) > 20000:
            pts = pts[np.linspace(0, len(pts) - 1, 20000).astype(int)]
        ax.plot(pts[:, 0], pts[:, 1], "r.", ms=1, alpha=0.3, label="short returns")
        _draw_regions(ax, d["regions"])
        if d["regions"]:
            cs = np.array([c for r in d["regions"] for c in r["corners"]])
            lo, hi = np.minimum(cs.min(0), pts.min(0) if len(pts) else cs.min(0)) - 1.0, \
                np.maximum(cs.max(0), pts.max(0) if len(pts) else cs.max(0)) + 1.0
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title("unmapped objects: persistent (orange), moving (purple)")
    fig.tight_layout()
    fig.savefig(out / "clutter.png", dpi=90)
    plt.close(fig)
    return ["clutter.png"]


def _draw_regions(ax, regions: list) -> None:
    from matplotlib.patches import Polygon

    for r in regions:
        col = "tab:orange" if r["persistent"] else "tab:purple"
        ax.add_patch(Polygon(r["corners"], closed=True, fill=False, ec=col, lw=2,
                             ls="-" if r["persistent"] else "--"))


def draw_regions(ax, findings: list) -> None:
    """The fitted unmapped-object regions on a map axis."""
    for f in findings:
        if f["effect"] == "unmapped_objects":
            _draw_regions(ax, f["parameters"].get("where", []))
