"""The shared model of the diagnosis: what a candidate effect is scored with.

Beam likelihood (per held-out beam, nats), two independent parts:

- range part, over *reliable* beams (the baseline simulation returns, incidence < 70 deg, at
  least 2 beams from a simulated depth edge) where the real scan returns: a mixture
  ``w N(r; 0, sigma) + (1 - w) / range_max`` of the residual ``r = z_real - z_sim`` (a beam
  the model simulates without return scores the outlier term); ``w`` and ``sigma`` are
  nuisance parameters fitted (EM) on the training scans of every model;
- drop part, over beams the baseline simulation returns within range: Bernoulli of "no real
  return" with probability ``eps`` (baseline) or ``eps + (1 - eps) / (1 + exp(-(inc -
  incidence_deg) / width_deg))`` (raydrop).

Geometric effects are parameters of :class:`mcl.diagnosis.residuals.SimState` (``SLOTS``),
fitted jointly by Gauss-Newton (re-cast after every step, a line search on the range
likelihood, :func:`mcl.diagnosis.geometric.fit_geometric`). Each candidate is scored by
block cross-validation over contiguous trajectory segments (``Context.folds``): fitted on
the other folds, scored on the held-out one, against the model without it fitted on the
same scans (:func:`mcl.diagnosis.geometric.base_fits`). An effect is
accepted (:func:`accept`) when the held-out gain per beam exceeds ``margin``, is positive in
all but at most one fold, and its family finds the fitted value practically significant.
Uncertainties are the jackknife spread of the fold fits (:func:`jackknife`).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import astuple, dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from .residuals import (
    WIDE_SCALE,
    MapCaster,
    Observations,
    SimState,
    beam_offsets,
    cast_range,
    edge_distance,
    rescaled,
    simulate,
)
from .segments import SpecularCaster, apply_to_sim

W0 = 0.9
MAX_FIT_SCANS = 300
SIM_CACHE_BYTES = 384 * 2 ** 20  # memoized simulations of a Context (Context.simulate)

#: parameter slots of each geometric effect in the Gauss-Newton vector
SLOTS = {"range_bias": ("scale", "offset_m"), "latency": ("delay_s",),
         "mount_offset": ("x_m", "y_m", "yaw_rad"), "motion_distortion": ("scan_time_s",)}


@dataclass
class Model:
    """What the simulation is given on top of the map: the geometric effects' parameters (the
    simulation state), the ray drop, mirror / glass segments and the clutter effects, each set
    by its family (:mod:`.geometric`, :mod:`.raydrop`, :mod:`.specular`, :mod:`.clutter`)."""

    geometric: dict = field(default_factory=dict)  # effect -> {param: value}
    stamp_beam: str = "first"
    raydrop: dict | None = None
    specular: list = field(default_factory=list)  # mirror / glass segments {kind, p1, p2, ...}
    clutter: dict = field(default_factory=dict)  # mixed_pixels / unmapped_objects parameters
    #: the map's persistent surface errors (:func:`fit_map_offsets`, family :mod:`.map_error`):
    #: {"offsets": per map cell (flat) the real surface's distance behind the map's along its
    #: normal (m), "lam": the shrinkage sigma^2 / tau^2, ...}; None: the map is taken as exact
    map_error: dict | None = None
    #: geometric parameter slots (effect, parameter) held at their value by every fit (e.g.
    #: a mount offset fitted in yaw alone holds x_m and y_m at 0, :mod:`.geometric`)
    held: frozenset = frozenset()
    #: geometric parameter slots fitted *before* the map's per-cell offsets, on the map as
    #: drawn, the offsets then refitted on top (:func:`mcl.diagnosis.geometric.fit_geometric`;
    #: the mount yaw, which the offsets, fitted with it profiled out, take up cell by cell)
    before_map: frozenset = frozenset()

    def state(self) -> SimState:
        g = self.geometric
        st = SimState(stamp_beam=self.stamp_beam)
        if "range_bias" in g:
            st = st.copy(scale=g["range_bias"]["scale"], offset_m=g["range_bias"]["offset_m"])
        if "latency" in g:
            st = st.copy(delay_s=g["latency"]["delay_s"])
        if "mount_offset" in g:
            m = g["mount_offset"]
            st = st.copy(mount_offset=(m["x_m"], m["y_m"], m["yaw_rad"]))
        if "motion_distortion" in g:
            st = st.copy(scan_time_s=max(g["motion_distortion"]["scan_time_s"], 0.0))
        return st

    def segment_effects(self) -> dict:
        """The model's segments as effects sections {mirror: {segments}, glass: {segments,
        transmission}} (for fit summaries)."""
        out: dict = {}
        for s in self.specular or []:
            sec = out.setdefault(s["kind"], {"segments": []})
            sec["segments"].append([*map(float, s["p1"]), *map(float, s["p2"])])
            if s["kind"] == "glass":
                sec.setdefault("transmission", []).append(float(s["transmission"]))
        return out



class Context:
    """The observations with the fixed beam sets of the likelihood and the folds."""

    def __init__(self, obs: Observations, caster: MapCaster, n_folds: int = 5,
                 nominal_sigma: float = 0.01, margin: float = 0.003, skip_motion: bool = False,
                 progress=None, localized: bool = False) -> None:
        self.obs, self.caster = obs, caster
        # poses from localizing the recording itself: their error (centimetres) is part of
        # the residual spread, so the noise effect cannot be told from it
        self.localized = localized
        self.nominal_sigma = nominal_sigma
        self.margin = margin
        self.skip_motion = skip_motion
        self.progress = progress
        s_n = obs.n_scans
        n_folds = max(2, min(n_folds, s_n // 5))
        self.folds = np.array_split(np.arange(s_n), n_folds)
        self._sims: OrderedDict = OrderedDict()  # (state, scans) -> simulation (.simulate)
        self._sim_bytes = 0
        self.sim_calls = self.sim_hits = 0
        base = simulate(obs, caster, SimState())
        base["gain"] = offset_gain(base["incidence"])
        for v in base.values():  # shared by every simulation of the base (.simulate)
            v.flags.writeable = False
        self.base = base
        zs = base["z"]
        inc = base["incidence"]
        edge = edge_distance(zs)
        self.edge = edge
        self.reliable = (np.isfinite(zs) & (np.nan_to_num(inc, nan=90.0) < math.radians(70.0))
                         & (edge >= 2))
        self.drop_set = np.isfinite(zs) & (zs < obs.range_max - 0.5)
        self.dropped = ~np.isfinite(obs.z)
        self.inc_deg = np.degrees(np.nan_to_num(inc, nan=0.0))
        self.n_calls = 0
        self._segment_caster: SpecularCaster | None = None

    @property
    def segment_caster(self) -> SpecularCaster:
        """The map plus segments caster of this context's map (built once)."""
        sc = self._segment_caster
        if sc is None or sc.caster is not self.caster:
            sc = SpecularCaster(self.caster)
            self._segment_caster = sc
        return sc

    def simulate(self, state: SimState, idx: np.ndarray | None = None) -> dict:
        """:func:`mcl.diagnosis.residuals.simulate` of scans ``idx`` (None: all) under
        ``state``, memoized: every fit and held-out score of the cross-validation asks for
        the same simulations again (the base model on each fold, a candidate's first
        Gauss-Newton step at the base, the fit summaries), and each scan's simulation depends
        on that scan and the state alone. So the simulation of a state on scans already
        simulated together (the base on all of them: ``self.base``) is taken from there, and
        a state's stamp beam matters only with a sweep (``scan_time_s > 0``; without one it
        changes ``jac_sweep`` only, recomputed). A range scale and offset change no ray: the
        states that differ in them alone share one cast of their geometry (scale 1, offset 0,
        cast as far as a scale of WIDE_SCALE needs), rescaled
        (:func:`mcl.diagnosis.residuals.rescaled`). Exact: the arrays are those a new
        simulation would give (cached ones returned read-only), with ``gain`` (the beams'
        :func:`offset_gain`) added."""
        idx = np.arange(self.obs.n_scans) if idx is None else np.asarray(idx)
        self.sim_calls += 1
        sweep = state.scan_time_s > 0
        key = state if sweep else state.copy(stamp_beam="first")
        sim = self._lookup(astuple(key), idx)
        if sim is None:
            if (key.scale, key.offset_m) != (1.0, 0.0) and key.scale >= WIDE_SCALE:
                gk = ("geometry",) + astuple(key.copy(scale=1.0, offset_m=0.0))
                geo = self._lookup(gk, idx)
                if geo is None:
                    geo = simulate(self.obs, self.caster, key.copy(scale=1.0, offset_m=0.0),
                                   idx, max_range=cast_range(self.obs, WIDE_SCALE))
                    self._store(gk, idx, geo)
                sim = rescaled(self.obs, self.caster, geo, key)
            else:
                sim = simulate(self.obs, self.caster, key, idx)
            sim["gain"] = offset_gain(sim["incidence"])
            self._store(astuple(key), idx, sim)
        else:
            self.sim_hits += 1
        if not sweep and state.stamp_beam != "first":
            frac = beam_offsets(self.obs.n_beams, 1.0, state.stamp_beam)
            sim = dict(sim, jac_sweep=-sim["jac_delay"] * frac[None, :])
        return sim

    def _lookup(self, k: tuple, idx: np.ndarray) -> dict | None:
        if k == _BASE_KEY:
            return _rows(np.arange(self.obs.n_scans), self.base, idx)
        for ck in reversed(self._sims):
            if ck[0] == k:
                have, sim, _ = self._sims[ck]
                out = _rows(have, sim, idx)
                if out is not None:
                    self._sims.move_to_end(ck)
                    return out
        return None

    def _store(self, k: tuple, idx: np.ndarray, sim: dict) -> None:
        size = sum(v.nbytes for v in sim.values() if isinstance(v, np.ndarray))
        if size > SIM_CACHE_BYTES // 4:
            return
        for v in sim.values():
            if isinstance(v, np.ndarray):
                v.flags.writeable = False
        ck = (k, idx.tobytes())
        if ck in self._sims:
            self._sim_bytes -= self._sims.pop(ck)[2]
        self._sims[ck] = (idx.copy(), sim, size)
        self._sim_bytes += size
        while self._sim_bytes > SIM_CACHE_BYTES and self._sims:
            _, (_, _, n) = self._sims.popitem(last=False)
            self._sim_bytes -= n

    def train_of(self, k: int) -> np.ndarray:
        return np.concatenate([f for i, f in enumerate(self.folds) if i != k])

    def tick(self) -> None:
        self.n_calls += 1
        if self.progress is not None:
            self.progress(self.n_calls, None)


_BASE_KEY = astuple(SimState())


def _rows(have: np.ndarray, sim: dict, idx: np.ndarray) -> dict | None:
    """``sim`` (the simulation of scans ``have``) restricted to scans ``idx``; None unless
    every scan of ``idx`` is in ``have``."""
    if have.size == idx.size and np.array_equal(have, idx):
        return sim
    if idx.size > have.size or have.size == 0:
        return None
    pos = np.searchsorted(have, idx)
    if idx.size and (pos.max() >= have.size or not np.array_equal(have[pos], idx)):
        return None
    return {k: v[pos] if isinstance(v, np.ndarray) and v.shape[:1] == have.shape else v
            for k, v in sim.items()}


def fit_scans(idx: np.ndarray) -> np.ndarray:
    """At most MAX_FIT_SCANS of the scans ``idx``, evenly spread (what fits run on)."""
    if idx.size > MAX_FIT_SCANS:
        idx = idx[np.linspace(0, idx.size - 1, MAX_FIT_SCANS).astype(int)]
    return idx


# -- range part ------------------------------------------------------------------------------
def residuals(ctx: Context, model: Model, idx: np.ndarray, sim: dict | None = None
               ) -> tuple[np.ndarray, np.ndarray, dict]:
    """(r over reliable real-hit beams (nan: model without return), mask (S', B), sim)."""
    if sim is None:
        sim = ctx.simulate(model.state(), idx)
        ctx.tick()
        if model.specular:
            sim = apply_to_sim(ctx, model, sim, idx)
    zr = ctx.obs.z[idx]
    mask = ctx.reliable[idx] & np.isfinite(zr)
    r = np.where(np.isfinite(sim["z"]), zr - np.where(np.isfinite(sim["z"]), sim["z"], 0), np.nan)
    if model.map_error is not None:
        r = r - map_shift(model.map_error["offsets"], sim)
    return r, mask, sim


# -- the map's persistent surface errors ---------------------------------------------------------
MAP_MAX_INC_DEG = 70.0  # as the reliable set: 1 / cos(incidence) at most ~2.9


def offset_gain(inc: np.ndarray) -> np.ndarray:
    """d range / d (surface moved along its normal) = 1 / cos(incidence)."""
    inc = np.nan_to_num(np.asarray(inc, dtype=np.float64), nan=0.0)
    return 1.0 / np.cos(np.minimum(inc, math.radians(MAP_MAX_INC_DEG)))


def map_shift(offsets: np.ndarray, sim: dict) -> np.ndarray:
    """The range change (S', B) of the simulated beams when each map cell's surface moves by
    ``offsets`` (flat, per cell) along its normal (0 where the beam hits no cell)."""
    face = sim["face"]
    ok = face >= 0
    d = np.zeros(face.shape)
    d[ok] = offsets[face[ok]]
    return d * (sim["gain"] if "gain" in sim else offset_gain(sim["incidence"]))


def project_cells(v: np.ndarray, cell: np.ndarray, g: np.ndarray, w: np.ndarray,
                  lam: float) -> np.ndarray:
    """``v`` minus, per cell, its (weighted, ridge ``lam``) least-squares fit by ``g`` times a
    constant: what a free per-cell surface offset cannot explain."""
    n = int(cell.max()) + 1 if cell.size else 0
    a = np.bincount(cell, w * g * g, minlength=n) + lam
    b = np.bincount(cell, w * g * v, minlength=n)
    return v - g * (b / a)[cell]


SCAN_MIN_BEAMS = 30  # a scan with fewer inliers gets no pose correction


def scan_part(y: np.ndarray, scan: np.ndarray, jac: np.ndarray, w: np.ndarray, n: int
              ) -> tuple[np.ndarray, int]:
    """Per beam, the part of ``y`` a rigid pose correction of its scan explains: per scan the
    weighted least-squares (x, y, yaw) of the laser, ``jac`` (beams, 3) the range derivatives
    (the simulation's ``jac_mount``), ``scan`` the beams' scan (0..n-1). Returns (that part,
    how many scans were corrected)."""
    return ScanPart(scan, jac, n)(y, w)


class ScanPart:
    """:func:`scan_part` of beams ``scan`` / ``jac`` for many ``y``: the per-scan normal
    equations are formed once per weights ``w`` (the same arithmetic as one call each)."""

    def __init__(self, scan: np.ndarray, jac: np.ndarray, n: int) -> None:
        self.scan, self.jac, self.n = scan, jac, n
        self.cols = [np.ascontiguousarray(jac[:, i]) for i in range(3)]
        self._w = None
        self._eq = None

    def _normal(self, w: np.ndarray) -> tuple:
        """(w * jac per column, the corrected scans' matrices with their ridge, the mask of
        the corrected scans) for weights ``w``."""
        if self._w is not None and (self._w is w or np.array_equal(self._w, w)):
            return self._eq
        scan, n = self.scan, self.n
        wj = [w * c for c in self.cols]
        a = np.empty((n, 3, 3))
        for i in range(3):
            for j in range(i, 3):
                a[:, i, j] = a[:, j, i] = np.bincount(scan, wj[i] * self.cols[j], minlength=n)
        ok = np.bincount(scan, w, minlength=n) >= SCAN_MIN_BEAMS
        aa = None
        if ok.any():
            aa = a[ok] + np.eye(3)[None] * 1e-9 * np.maximum(np.trace(a[ok], axis1=1, axis2=2),
                                                               1e-12)[:, None, None]
        self._w, self._eq = np.array(w, copy=True), (wj, aa, ok)
        return self._eq

    def __call__(self, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, int]:
        wj, aa, ok = self._normal(w)
        n = self.n
        b = np.empty((n, 3))
        for i in range(3):
            b[:, i] = np.bincount(self.scan, wj[i] * y, minlength=n)
        delta = np.zeros((n, 3))
        if aa is not None:
            delta[ok] = np.linalg.solve(aa, b[ok][..., None])[..., 0]
        c, sc = self.cols, self.scan  # (jac * delta[scan]).sum(1), column by column
        dt = delta.T.copy()
        return c[0] * dt[0][sc] + c[1] * dt[1][sc] + c[2] * dt[2][sc], int(ok.sum())


def fit_map_offsets(ctx: Context, model: Model, idx: np.ndarray) -> dict:
    """The map's per-cell surface offsets on scans ``idx`` (at most MAX_FIT_SCANS) at the
    model's geometry: a variance-components model of the residual of beam i, which hits cell
    c(i) at incidence a_i, ``r_i = d_c / cos(a_i) + e_i`` with the map's error ``d_c ~ N(0,
    tau^2)`` (the same in every scan that sees the cell) and the sensor's ``e_i ~ N(0,
    sigma^2)`` (new in every scan); sigma, tau and the d_c (posterior means) by EM over the
    inliers of a robust fit. Returns {offsets (flat per cell), lam = sigma^2 / tau^2, tau_m,
    sigma_m (the sensor's, corrected for the offsets' degrees of freedom), mean_m, n_cells,
    cell_n (beams per cell), cells (the seen faces: 2 * flat cell index + side), post (the
    offsets' posterior variances, per seen face), dof, n_in}. A cell's two sides (a thin
    wall seen from both) have an offset each. The reference poses' own error, the same for
    all beams of a scan, is a third component: a rigid pose correction per scan
    (:func:`scan_part`), so that it is not taken for the map's."""
    idx = fit_scans(idx)
    bare = Model({k: dict(v) for k, v in model.geometric.items()}, model.stamp_beam,
                 model.raydrop, list(model.specular), dict(model.clutter))
    r, mask, sim = residuals(ctx, bare, idx)
    use = mask & np.isfinite(r) & (sim["face"] >= 0)
    rr, cell = r[use], sim["face"][use]
    g = (sim["gain"] if "gain" in sim else offset_gain(sim["incidence"]))[use]
    si = np.nonzero(use)[0]  # each beam's scan (row of idx)
    jac = sim["jac_mount"][use]
    size = 2 * int(ctx.caster.blocked.size)  # per cell and side of its wall line
    empty = {"offsets": np.zeros(size), "lam": 1e12, "tau_m": 0.0, "sigma_m": float("nan"),
             "mean_m": 0.0, "n_cells": 0, "cells": np.zeros(0, np.int64),
             "cell_n": np.zeros(0), "post": np.zeros(0), "n_beams": int(rr.size), "dof": 0.0,
             "n_in": float(rr.size)}
    if rr.size < 50:
        return empty
    uc, ci = np.unique(cell, return_inverse=True)
    k = uc.size
    sig = max(1.4826 * float(np.median(np.abs(rr - np.median(rr)))), 1e-3)
    tau2 = sig ** 2
    d = np.zeros(k)
    inl = np.ones(rr.size)
    pose = np.zeros(rr.size)  # the reference poses' own per-scan error, a third component
    n_s = int(r.shape[0])
    part = ScanPart(si, jac, n_s)
    for it in range(12):
        e = rr - d[ci] * g - pose
        if it < 4:  # robust inlier set (outliers: clutter, people, glass ...)
            s_rob = max(1.4826 * float(np.median(np.abs(e))), 1e-3)
            inl = (np.abs(e) < 3.5 * s_rob).astype(np.float64)
        lam = sig ** 2 / max(tau2, 1e-10)
        a = np.bincount(ci, inl * g * g, minlength=k)
        d = np.bincount(ci, inl * g * (rr - pose), minlength=k) / (a + lam)
        post = sig ** 2 / (a + lam)  # posterior variance of each d_c
        pose, n_corr = part(rr - d[ci] * g, inl)
        e = rr - d[ci] * g - pose
        dof = float((a / (a + lam)).sum()) + 3.0 * n_corr
        n_in = float(inl.sum())
        sig = max(math.sqrt(float((inl * e * e).sum()) / max(n_in - dof, 1.0)), 1e-4)
        seen = a > 0
        tau2 = float(np.mean(d[seen] ** 2 + post[seen])) if seen.any() else 0.0
    offsets = np.zeros(size)
    offsets[uc] = d
    cnt = np.bincount(ci, inl, minlength=k)
    wsum = max(float(cnt.sum()), 1.0)
    return {"offsets": offsets, "lam": float(sig ** 2 / max(tau2, 1e-10)),
            "tau_m": math.sqrt(max(tau2, 0.0)), "sigma_m": sig,
            "mean_m": float((cnt * d).sum() / wsum), "n_cells": int(k), "cells": uc,
            "cell_n": cnt, "post": post, "n_beams": int(rr.size), "dof": dof, "n_in": n_in}


def full_simulation(ctx: Context, model: Model) -> dict:
    """The simulation of all scans at the model (geometric effects and specular segments)."""
    _, _, sim = residuals(ctx, model, np.arange(ctx.obs.n_scans))
    return sim


def fit_mixture(r: np.ndarray, rmax: float) -> tuple[float, float]:
    """(w, sigma) of w N(0, sigma) + (1 - w) U(0, rmax) by EM; r may hold nan (outliers)."""
    fin = r[np.isfinite(r)]
    if fin.size < 10:
        return W0, 0.05
    sigma = max(1.4826 * float(np.median(np.abs(fin))), 1e-3)
    w = W0
    u = 1.0 / rmax
    n_all = r.size
    fin2 = fin ** 2
    g = np.empty(fin.size)
    den = np.empty(fin.size)
    for _ in range(8):  # in place: g = w exp(-(fin / sigma)^2 / 2) / (sigma sqrt(2 pi))
        np.divide(fin, sigma, out=g)
        np.square(g, out=g)
        g *= -0.5
        np.exp(g, out=g)
        g *= w
        g /= sigma * math.sqrt(2 * math.pi)
        np.add(g, (1 - w) * u, out=den)
        resp = np.divide(g, den, out=den)
        rsum = resp.sum()
        sigma = max(math.sqrt(float((resp * fin2).sum() / max(rsum, 1e-9))), 1e-3)
        w = float(np.clip(rsum / n_all, 0.05, 0.999))
    return w, sigma


def range_loglik(r: np.ndarray, w: float, sigma: float, rmax: float) -> float:
    u = (1 - w) / rmax
    fin = np.isfinite(r)
    g = w * np.exp(-0.5 * (r[fin] / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))
    return float(np.log(g + u).sum() + (~fin).sum() * math.log(u))


def fit_sigma(ctx: Context, model: Model, idx: np.ndarray) -> tuple[float, float]:
    """(w, sigma) of the hit mixture of the model's residuals on scans ``idx``."""
    idx = fit_scans(idx)
    r, mask, _ = residuals(ctx, model, idx)
    return fit_mixture(r[mask], ctx.obs.range_max)


def heldout_range(ctx: Context, model: Model, wsig: tuple, idx: np.ndarray,
                  sigma_override: float | None = None) -> tuple[float, np.ndarray]:
    r, mask, _ = residuals(ctx, model, idx)
    w, s = wsig
    return range_loglik(r[mask], w, sigma_override or s, ctx.obs.range_max), r[mask]


# -- candidates, acceptance, uncertainty -------------------------------------------------------
@dataclass
class Candidate:
    name: str
    params: dict
    uncertainty: dict
    gains: list  # per fold, nats
    n_beams: int
    gain_per_beam: float
    accepted: bool = False
    reason: str = ""
    model: Model | None = None
    rmse_before: float = float("nan")
    rmse_after: float = float("nan")
    explained_share: float = 0.0
    residuals_before: np.ndarray | None = None
    residuals_after: np.ndarray | None = None


def rmse(r: np.ndarray, within_m: float = 0.5) -> float:
    """Root mean square of the finite residuals ``r`` under ``within_m`` in magnitude (nan
    when there are none); ``within_m=inf``: of all finite ones."""
    fin = r[np.isfinite(r) & (np.abs(r) < within_m)] if r.size else r
    return float(np.sqrt(np.mean(fin ** 2))) if fin.size else float("nan")


def jackknife_std(values) -> float | np.ndarray:
    """Jackknife spread of fold estimates (K,) or (K, ...): sqrt((K - 1) / K * sum of squared
    deviations from their mean), along the first axis; 0 for fewer than two folds."""
    v = np.asarray(values, dtype=np.float64)
    k = v.shape[0] if v.ndim else 0
    if k < 2:
        return 0.0 if v.ndim <= 1 else np.zeros(v.shape[1:])
    s = np.sqrt((k - 1) / k * ((v - v.mean(0)) ** 2).sum(0))
    return float(s) if v.ndim == 1 else s


def jackknife(values: list[dict], keys) -> dict:
    """{key: jackknife spread of the fold estimates values[i][key]}."""
    return {key: jackknife_std([d[key] for d in values]) for key in keys}


def accept(ctx: Context, c: Candidate, significant: bool) -> None:
    """The acceptance rule: held-out gain per beam above ``ctx.margin``, positive in all but
    at most one fold, and the fitted value practically significant (the family's judgement,
    ``significant``). Sets ``c.accepted`` or ``c.reason``."""
    n_pos = sum(g > 0 for g in c.gains)
    if c.gain_per_beam <= ctx.margin:
        c.reason = (f"held-out gain {c.gain_per_beam:.4f} nats/beam is below the margin "
                    f"{ctx.margin}")
    elif n_pos < len(c.gains) - 1:
        c.reason = f"improves only {n_pos} of {len(c.gains)} held-out folds"
    elif not significant:
        c.reason = "the fitted value is too small to matter"
    else:
        c.accepted = True


@runtime_checkable
class EffectFamily(Protocol):
    """What each family module exports one of (:mod:`.effects` registers them): the effect
    names it owns, their fit on top of a model, and per effect the sentence, the profile
    section and the practical-significance judgement."""

    effects: tuple[str, ...]

    def fit(self, ctx: Context, model: Model, found: list
            ) -> tuple[Model, list[Candidate], list[Candidate], list[str]]:
        """(the model with the family's accepted effects in, accepted, rejected, notes);
        ``found``: the findings accepted so far (a family may take one back)."""
        ...

    def explain(self, name: str, p: dict) -> str: ...

    def profile(self, name: str, p: dict, unc: dict) -> dict: ...

    def significant(self, name: str, params: dict, nominal_sigma: float) -> bool: ...
