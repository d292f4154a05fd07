"""Objects the map lacks (effect ``unmapped_objects`` of :mod:`mcl.sim`): people walking,
furniture standing, random short readings.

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

from ...kernels.edt import distance_transform
from ...kernels.mapping import count_beams
from ...kernels.sensor import cast_rays
from ..model import Candidate, fit_scans, jackknife_std, rmse
from ..residuals import edge_distance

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
CONTIGUOUS = 0.5  # a moving object: more of its returns than this have a returning neighbour
EM_ITERS = 30
INC_MAX_DEG = 70.0
SQ2PI = math.sqrt(2.0 * math.pi)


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


def is_short(b: ShortBeams, sigma: float) -> np.ndarray:
    return b.ret & (np.where(b.ret, b.zr, np.inf) < b.cap - max(5.0 * sigma, 0.1))


def propose_regions(b: ShortBeams, sigma: float) -> list[dict]:
    """Oriented boxes around the clusters of short-return end points."""
    from scipy import ndimage

    sh = is_short(b, sigma)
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


def crossing(b: ShortBeams, regions: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per beam: the first region the simulated ray enters before its surface (-1: none) and
    where: a moving region's chord (t_in, t_out); a persistent one's (t_in, the distance to
    its surface patch, inf when the ray misses the patch)."""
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
    cross = cross if cross is not None else crossing(b, m.regions)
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
    cross = crossing(b, regions)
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
    sh = is_short(b, base.sigma)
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


def responsibility(b: ShortBeams, m: ShortModel, cross) -> np.ndarray:
    pi_b, gr, rest, *_ = _components(b, m, cross)
    return pi_b * gr / np.maximum(pi_b * gr + (1 - pi_b) * rest, 1e-300)


def describe_regions(ctx, b: ShortBeams, m: ShortModel, cross) -> list[dict]:
    resp = responsibility(b, m, cross)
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


def cv_unmapped(ctx, sim: dict):
    b = short_beams(ctx, sim)
    gains, wss, rates, n_beams = [], [], [], 0
    for k, test in enumerate(ctx.folds):
        train = fit_scans(ctx.train_of(k))
        n_beams += int(ctx.obs.z[test].size)
        ctx.tick()
        base, m = fit_short(ctx, sim, b.take(np.isin(b.scan, train)), train)
        bt = b.take(np.isin(b.scan, test))
        gains.append(short_loglik(bt, m) - short_loglik(bt, base))
        wss.append(m.ws)
        rates.append(m.rate)
    allidx = fit_scans(np.arange(ctx.obs.n_scans))
    base, m = fit_short(ctx, sim, b.take(np.isin(b.scan, allidx)), allidx)
    ctx.tick()
    cross = crossing(b, m.regions)
    regions = describe_regions(ctx, b, m, cross)
    # the simulator's short_weight counts the draws below range_min (no return) too
    shorts = m.ws >= 1e-4
    params = {"short_weight": float(min(m.ws * math.exp(m.rate * b.rmin), 1.0)) if shorts
              else 0.0, "short_rate": m.rate if shorts else None, "where": regions,
              "persistent": bool(regions) and all(r["persistent"] for r in regions)}
    c = Candidate("unmapped_objects", params,
                  {"short_weight": jackknife_std(wss), "short_rate": jackknife_std(rates)},
                  gains, n_beams, float(sum(gains)) / max(n_beams, 1))
    c.loglik_gain = short_loglik(b, m, cross) - short_loglik(b, base)
    # residuals of the returning beams, clipped at 1 m: before against the map (range_max
    # where it has no surface), after against the nearest surface the model puts on the beam
    # (a persistent region's patch, a moving region's chord) for a beam it gives to an object
    resp = responsibility(b, m, cross)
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
    c.rmse_before, c.rmse_after = rmse(before, np.inf), rmse(after, np.inf)
    c.residuals_before, c.residuals_after = before, after
    sh = is_short(b, base.sigma)
    c.where = {"frame": "world", "regions": regions, "short_beams": int(sh.sum()),
               "short_share": float(sh[ret].mean()) if ret.any() else 0.0,
               "look_at": "; ".join(
                   f"{'a persistent' if r['persistent'] else 'a moving'} object around "
                   f"({r['center_xy'][0]:.2f}, {r['center_xy'][1]:.2f})" for r in regions)
               or "short readings spread over the scans (no one place)"}
    c.plot = {"short_xy": b.end[sh], "regions": regions}
    return c
