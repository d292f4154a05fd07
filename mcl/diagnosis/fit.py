"""Likelihood, fits, block cross-validation and the greedy selection of effects.

Beam likelihood (per held-out beam, nats), two independent parts:

- range part, over *reliable* beams (the baseline simulation returns, incidence < 70 deg, at
  least 2 beams from a simulated depth edge) where the real scan returns: a mixture
  ``w N(r; 0, sigma) + (1 - w) / range_max`` of the residual ``r = z_real - z_sim`` (a beam
  the model simulates without return scores the outlier term); ``w`` and ``sigma`` are
  nuisance parameters fitted (EM) on the training scans of every model;
- drop part, over beams the baseline simulation returns within range: Bernoulli of "no real
  return" with probability ``eps`` (baseline) or ``eps + (1 - eps) / (1 + exp(-(inc -
  incidence_deg) / width_deg))`` (raydrop).

Geometric effects are fitted jointly by Gauss-Newton (robust weights, re-cast after every
step). Each candidate is scored by block cross-validation over contiguous trajectory
segments (``folds``): fitted on the other folds, scored on the held-out one, against the
model without it fitted on the same scans. An effect is accepted when the held-out gain per
beam exceeds ``margin``, is positive in all but at most one fold, and the fitted value is
practically significant; accepted effects are combined greedily, largest gain first.
Uncertainties are the jackknife spread of the fold fits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import effects as fx
from .residuals import MapCaster, Observations, SimState, edge_distance, simulate

W0 = 0.9
MAX_FIT_SCANS = 300
GN_ITERS = 5


@dataclass
class Model:
    geometric: dict = field(default_factory=dict)  # effect -> {param: value}
    stamp_beam: str = "first"
    raydrop: dict | None = None
    specular: list = field(default_factory=list)  # mirror / glass segments (.specular)
    clutter: dict = field(default_factory=dict)  # mixed_pixels / unmapped_objects (.clutter)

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

    def with_geometric(self, name: str, params: dict, stamp_beam: str | None = None) -> Model:
        g = {k: dict(v) for k, v in self.geometric.items()}
        g[name] = dict(params)
        return Model(g, stamp_beam or self.stamp_beam, self.raydrop)


def _default_params(name: str) -> dict:
    return {"range_bias": {"scale": 1.0, "offset_m": 0.0}, "latency": {"delay_s": 0.0},
            "mount_offset": {"x_m": 0.0, "y_m": 0.0, "yaw_rad": 0.0},
            "motion_distortion": {"scan_time_s": 0.0}}[name]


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
        base = simulate(obs, caster, SimState())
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

    def train_of(self, k: int) -> np.ndarray:
        return np.concatenate([f for i, f in enumerate(self.folds) if i != k])

    def tick(self) -> None:
        self.n_calls += 1
        if self.progress is not None:
            self.progress(self.n_calls, None)


# -- range part ------------------------------------------------------------------------------
def _residuals(ctx: Context, model: Model, idx: np.ndarray, sim: dict | None = None
               ) -> tuple[np.ndarray, np.ndarray, dict]:
    """(r over reliable real-hit beams (nan: model without return), mask (S', B), sim)."""
    if sim is None:
        sim = simulate(ctx.obs, ctx.caster, model.state(), idx)
        ctx.tick()
        if model.specular:
            from .specular import apply_to_sim

            sim = apply_to_sim(ctx, model, sim, idx)
    zr = ctx.obs.z[idx]
    mask = ctx.reliable[idx] & np.isfinite(zr)
    r = np.where(np.isfinite(sim["z"]), zr - np.where(np.isfinite(sim["z"]), sim["z"], 0), np.nan)
    return r, mask, sim


def fit_mixture(r: np.ndarray, rmax: float) -> tuple[float, float]:
    """(w, sigma) of w N(0, sigma) + (1 - w) U(0, rmax) by EM; r may hold nan (outliers)."""
    fin = r[np.isfinite(r)]
    if fin.size < 10:
        return W0, 0.05
    sigma = max(1.4826 * float(np.median(np.abs(fin))), 1e-3)
    w = W0
    u = 1.0 / rmax
    n_all = r.size
    for _ in range(8):
        g = w * np.exp(-0.5 * (fin / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))
        resp = g / (g + (1 - w) * u)
        sigma = max(math.sqrt(float((resp * fin ** 2).sum() / max(resp.sum(), 1e-9))), 1e-3)
        w = float(np.clip(resp.sum() / n_all, 0.05, 0.999))
    return w, sigma


def range_loglik(r: np.ndarray, w: float, sigma: float, rmax: float) -> float:
    u = (1 - w) / rmax
    fin = np.isfinite(r)
    g = w * np.exp(-0.5 * (r[fin] / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))
    return float(np.log(g + u).sum() + (~fin).sum() * math.log(u))


def fit_geometric(ctx: Context, model: Model, free: list[str], idx: np.ndarray,
                  stamp_beam: str | None = None) -> Model:
    """Gauss-Newton over the parameters of the ``free`` geometric effects on scans ``idx``
    (at most MAX_FIT_SCANS of them, evenly spread), starting from ``model``."""
    if idx.size > MAX_FIT_SCANS:
        idx = idx[np.linspace(0, idx.size - 1, MAX_FIT_SCANS).astype(int)]
    m = Model({k: dict(v) for k, v in model.geometric.items()},
              stamp_beam or model.stamp_beam, model.raydrop)
    for name in free:
        m.geometric.setdefault(name, _default_params(name))
    slots = [(name, p) for name in free for p in fx.SLOTS[name]]
    for _ in range(GN_ITERS):
        r, mask, sim = _residuals(ctx, m, idx)
        use = mask & np.isfinite(r)
        if use.sum() < 50:
            break
        rr = r[use]
        s_rob = max(1.4826 * float(np.median(np.abs(rr - np.median(rr)))), 0.003)
        wts = (np.abs(rr - np.median(rr)) < 3.0 * s_rob).astype(np.float64)
        st = m.state()
        cols = []
        for name, p in slots:
            if name == "range_bias":
                cols.append(sim["z_geom"][use] if p == "scale" else np.ones(rr.size))
            elif name == "latency":
                cols.append(st.scale * sim["jac_delay"][use])
            elif name == "mount_offset":
                cols.append(st.scale * sim["jac_mount"][..., ("x_m", "y_m", "yaw_rad"
                                                              ).index(p)][use])
            else:
                cols.append(st.scale * sim["jac_sweep"][use])
        jac = np.column_stack(cols)
        jw = jac * wts[:, None]
        hess = jw.T @ jac
        hess += np.eye(len(slots)) * 1e-9 * max(np.trace(hess), 1e-12)
        try:
            step = np.linalg.solve(hess, jw.T @ rr)
        except np.linalg.LinAlgError:
            break
        for (name, p), d in zip(slots, step):
            if not np.isfinite(d):
                continue
            lim = {"delay_s": 0.05, "scan_time_s": 0.05, "x_m": 0.1, "y_m": 0.1,
                   "yaw_rad": 0.05, "offset_m": 0.2, "scale": 0.05}[p]
            m.geometric[name][p] += float(np.clip(d, -lim, lim))
        if "motion_distortion" in m.geometric:
            md = m.geometric["motion_distortion"]
            md["scan_time_s"] = float(np.clip(md["scan_time_s"], 0.0, 0.5))
        if np.all(np.abs(step) < 1e-6):
            break
    return m


def fit_sigma(ctx: Context, model: Model, idx: np.ndarray) -> tuple[float, float]:
    if idx.size > MAX_FIT_SCANS:
        idx = idx[np.linspace(0, idx.size - 1, MAX_FIT_SCANS).astype(int)]
    r, mask, _ = _residuals(ctx, model, idx)
    return fit_mixture(r[mask], ctx.obs.range_max)


def heldout_range(ctx: Context, model: Model, wsig: tuple, idx: np.ndarray,
                  sigma_override: float | None = None) -> tuple[float, np.ndarray]:
    r, mask, _ = _residuals(ctx, model, idx)
    w, s = wsig
    return range_loglik(r[mask], w, sigma_override or s, ctx.obs.range_max), r[mask]


# -- drop part --------------------------------------------------------------------------------
def _drop_p(inc_deg: np.ndarray, eps: float, i0: float | None, width: float | None
            ) -> np.ndarray:
    if i0 is None:
        p = np.full(inc_deg.shape, eps)
    else:
        with np.errstate(over="ignore"):
            p = eps + (1 - eps) / (1 + np.exp(-(inc_deg - i0) / max(width, 0.05)))
    return np.clip(p, 1e-6, 1 - 1e-6)


def drop_loglik(y: np.ndarray, p: np.ndarray) -> float:
    return float(np.where(y, np.log(p), np.log1p(-p)).sum())


def _drop_data(ctx: Context, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sel = ctx.drop_set[idx]
    return ctx.dropped[idx][sel], ctx.inc_deg[idx][sel]


def fit_raydrop(ctx: Context, idx: np.ndarray) -> tuple[float, dict]:
    """(baseline eps, raydrop params incl. eps) by maximum likelihood on scans ``idx``."""
    from scipy.optimize import minimize

    y, inc = _drop_data(ctx, idx)
    if y.size > 150_000:
        k = np.linspace(0, y.size - 1, 150_000).astype(int)
        y, inc = y[k], inc[k]
    eps0 = float(np.clip(y.mean() if y.size else 1e-3, 1e-5, 0.5))

    def nll(v):
        eps = 1 / (1 + math.exp(-v[0]))
        return -drop_loglik(y, _drop_p(inc, eps, v[1], math.exp(v[2])))

    best = None
    for i0 in (60.0, 75.0, 85.0):
        res = minimize(nll, [math.log(eps0 / (1 - eps0)) - 1.0, i0, math.log(3.0)],
                       method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-3,
                                                       "maxiter": 400})
        if best is None or res.fun < best.fun:
            best = res
    v = best.x
    return eps0, {"eps": float(1 / (1 + math.exp(-v[0]))), "incidence_deg": float(v[1]),
                  "width_deg": float(math.exp(v[2])), "segments": []}


# -- cross-validation and selection -----------------------------------------------------------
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


def _rmse(r: np.ndarray) -> float:
    fin = r[np.isfinite(r) & (np.abs(r) < 0.5)] if r.size else r
    return float(np.sqrt(np.mean(fin ** 2))) if fin.size else float("nan")


def _jackknife(values: list[dict], keys) -> dict:
    k = len(values)
    out = {}
    for key in keys:
        v = np.array([d[key] for d in values], dtype=np.float64)
        out[key] = float(math.sqrt((k - 1) / k * ((v - v.mean()) ** 2).sum())) if k > 1 else 0.0
    return out


def _cv_geometric(ctx: Context, base: Model, base_fits: list, name: str,
                  stamp_beam: str | None = None) -> Candidate:
    gains, fold_params, n_beams = [], [], 0
    free = list(base.geometric) + [name]
    for k, test in enumerate(ctx.folds):
        train = ctx.train_of(k)
        m = fit_geometric(ctx, base, free, train, stamp_beam)
        ws = fit_sigma(ctx, m, train)
        ll_new, _ = heldout_range(ctx, m, ws, test)
        bm, bws = base_fits[k]
        ll_old, _ = heldout_range(ctx, bm, bws, test)
        gains.append(ll_new - ll_old)
        fold_params.append(m.geometric[name])
        n_beams += int(ctx.obs.z[test].size)
    allidx = np.arange(ctx.obs.n_scans)
    full = fit_geometric(ctx, base, free, allidx, stamp_beam)
    params = dict(full.geometric[name])
    unc = _jackknife(fold_params, fx.SLOTS[name])
    if name == "motion_distortion":
        params["stamp_beam"] = full.stamp_beam
    return Candidate(name, params, unc, gains, n_beams, float(sum(gains)) / max(n_beams, 1),
                     model=full)


def _base_fits(ctx: Context, base: Model) -> list:
    out = []
    for k in range(len(ctx.folds)):
        train = ctx.train_of(k)
        if base.geometric:
            m = fit_geometric(ctx, base, list(base.geometric), train)
        else:
            m = base
        out.append((m, fit_sigma(ctx, m, train)))
    return out


def _accept(ctx: Context, c: Candidate) -> None:
    n_pos = sum(g > 0 for g in c.gains)
    sig = fx.practically_significant(c.name, c.params, ctx.nominal_sigma)
    if c.gain_per_beam <= ctx.margin:
        c.reason = (f"held-out gain {c.gain_per_beam:.4f} nats/beam is below the margin "
                    f"{ctx.margin}")
    elif n_pos < len(c.gains) - 1:
        c.reason = f"improves only {n_pos} of {len(c.gains)} held-out folds"
    elif not sig:
        c.reason = "the fitted value is too small to matter"
    else:
        c.accepted = True


def select(ctx: Context) -> tuple[Model, list[Candidate], list[Candidate], list[str]]:
    """Greedy selection. Returns (final model, accepted candidates in order, rejected, notes)."""
    notes: list[str] = []
    geo = list(fx.GEOMETRIC)
    if ctx.skip_motion:
        geo = [g for g in geo if g not in fx.MOTION]
        notes.append("latency and motion_distortion were not fitted: the recording has no "
                     "odometry, so scan-to-motion timing cannot be checked")
    model = Model()
    accepted: list[Candidate] = []
    last: dict[str, Candidate] = {}
    for _ in range(len(geo)):
        remaining = [g for g in geo if g not in model.geometric]
        if not remaining:
            break
        bf = _base_fits(ctx, model)
        cands = []
        for name in remaining:
            if name == "motion_distortion":
                best = None
                for sb in ("first", "middle", "last"):
                    c = _cv_geometric(ctx, model, bf, name, sb)
                    if best is None or c.gain_per_beam > best.gain_per_beam:
                        best = c
                c = best
            else:
                c = _cv_geometric(ctx, model, bf, name)
            _accept(ctx, c)
            cands.append(c)
            last[name] = c
        good = [c for c in cands if c.accepted]
        if not good:
            break
        best = max(good, key=lambda c: c.gain_per_beam)
        newm = best.model
        allidx = np.arange(ctx.obs.n_scans)
        ws_old = fit_sigma(ctx, model, allidx)
        ws_new = fit_sigma(ctx, newm, allidx)
        _, r_old = heldout_range(ctx, model, ws_old, allidx)
        _, r_new = heldout_range(ctx, newm, ws_new, allidx)
        best.residuals_before, best.residuals_after = r_old, r_new
        best.rmse_before, best.rmse_after = _rmse(r_old), _rmse(r_new)
        accepted.append(best)
        last.pop(best.name)
        model = Model({k: dict(v) for k, v in newm.geometric.items()}, newm.stamp_beam)
    # final geometric parameters, jointly refitted
    if model.geometric:
        model = fit_geometric(ctx, model, list(model.geometric), np.arange(ctx.obs.n_scans))
        for c in accepted:
            c.params.update({k: v for k, v in model.geometric[c.name].items()})
    rejected = list(last.values())
    # mirror and glass segments the map lacks, on top of the geometric model (.specular)
    from .specular import select_specular

    sp_accepted, sp_rejected = select_specular(ctx, model)
    accepted += sp_accepted
    rejected += sp_rejected
    # mixed pixels and unmapped objects, on top of that model (.clutter)
    from .clutter import select_clutter

    cl_accepted, cl_rejected = select_clutter(ctx, model, accepted)
    accepted += cl_accepted
    rejected += cl_rejected
    # noise: fitted sigma vs the nominal one, held out
    bf = _base_fits(ctx, model)
    gains, sig_f, n_beams = [], [], 0
    for k, test in enumerate(ctx.folds):
        m, ws = bf[k]
        ll_fit, _ = heldout_range(ctx, m, ws, test)
        ll_nom, _ = heldout_range(ctx, m, ws, test, sigma_override=ctx.nominal_sigma)
        gains.append(ll_fit - ll_nom)
        sig_f.append({"sigma_m": ws[1]})
        n_beams += int(ctx.obs.z[test].size)
    allidx = np.arange(ctx.obs.n_scans)
    w_all, s_all = fit_sigma(ctx, model, allidx)
    c = Candidate("noise", {"sigma_m": s_all, "nominal_sigma_m": ctx.nominal_sigma},
                  _jackknife(sig_f, ["sigma_m"]), gains, n_beams,
                  float(sum(gains)) / max(n_beams, 1))
    _, r_all = heldout_range(ctx, model, (w_all, s_all), allidx)
    c.rmse_before = c.rmse_after = _rmse(r_all)
    c.residuals_before = c.residuals_after = r_all
    _accept(ctx, c)
    if ctx.localized and c.accepted:
        c.accepted = False
        c.reason = (f"the residual spread {1000 * s_all:.1f} mm holds the error of the "
                    f"self-localized poses; give reference poses (--poses) to fit noise")
    (accepted if c.accepted else rejected).append(c)
    # raydrop
    gains, fold_p, n_beams = [], [], 0
    for k, test in enumerate(ctx.folds):
        eps0, p = fit_raydrop(ctx, ctx.train_of(k))
        y, inc = _drop_data(ctx, test)
        gains.append(drop_loglik(y, _drop_p(inc, p["eps"], p["incidence_deg"], p["width_deg"]))
                     - drop_loglik(y, _drop_p(inc, eps0, None, None)))
        fold_p.append(p)
        n_beams += int(ctx.obs.z[test].size)
        ctx.tick()
    eps0, p = fit_raydrop(ctx, allidx)
    c = Candidate("raydrop", p, _jackknife(fold_p, ["incidence_deg", "width_deg"]), gains,
                  n_beams, float(sum(gains)) / max(n_beams, 1))
    y, inc = _drop_data(ctx, allidx)
    b0 = float(np.mean((y - eps0) ** 2)) if y.size else 0.0
    b1 = float(np.mean((y - _drop_p(inc, p["eps"], p["incidence_deg"], p["width_deg"])) ** 2)
               ) if y.size else 0.0
    c.rmse_before, c.rmse_after = math.sqrt(b0), math.sqrt(b1)  # of the drop indicator
    c.explained_share = (b0 - b1) / b0 if b0 > 0 else 0.0
    _accept(ctx, c)
    if c.accepted:
        model.raydrop = p
        accepted.append(c)
    else:
        rejected.append(c)
    for c in accepted:
        if c.name not in ("raydrop", "mirror", "glass") and c.rmse_before > 0:
            if c.name == "noise":
                c.explained_share = 0.0
            else:
                c.explained_share = float(max(0.0, 1 - (c.rmse_after / c.rmse_before) ** 2))
    accepted.sort(key=lambda c: -c.gain_per_beam)
    return model, accepted, rejected, notes


def fit_summary(ctx: Context, model: Model) -> dict:
    """Held-out-free summary of a model on all scans: rmse, sigma, w, loglik per beam."""
    allidx = np.arange(ctx.obs.n_scans)
    w, s = fit_sigma(ctx, model, allidx)
    ll, r = heldout_range(ctx, model, (w, s), allidx)
    y, inc = _drop_data(ctx, allidx)
    if model.raydrop:
        p = _drop_p(inc, model.raydrop["eps"], model.raydrop["incidence_deg"],
                    model.raydrop["width_deg"])
    else:
        p = _drop_p(inc, float(np.clip(y.mean(), 1e-5, 0.5)) if y.size else 1e-3, None, None)
    lld = drop_loglik(y, p)
    n = int(ctx.obs.z.size)
    ll += sum(v["loglik_gain"] for v in model.clutter.values())  # their beams (.clutter)
    from .specular import summary as specular_summary

    return {"residual_rmse_m": _rmse(r), "sigma_m": s, "hit_weight": w,
            "loglik_per_beam": (ll + lld) / max(n, 1), "range_beams": int(r.size),
            "drop_beams": int(y.size), "real_no_return_share": float(y.mean()) if y.size else 0.0,
            "effects": {**model.geometric, **({"raydrop": model.raydrop} if model.raydrop
                                               else {}),
                        **{k: {q: v for q, v in c.items() if q != "loglik_gain"}
                           for k, c in model.clutter.items()},
                        **specular_summary(model)}}
