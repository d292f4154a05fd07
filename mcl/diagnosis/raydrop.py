"""The ``raydrop`` effect: a logistic model of the no-return indicator in the incidence angle.

The drop part of the beam likelihood, over the beams the baseline simulation returns within
range: Bernoulli of "no real return" with probability ``eps`` (baseline) or ``eps + (1 - eps)
/ (1 + exp(-(inc - incidence_deg) / width_deg))`` (raydrop), fitted by maximum likelihood
(Nelder-Mead) on the training scans and scored on the held-out ones."""

from __future__ import annotations

import math

import numpy as np

from .model import Candidate, Context, Model, accept, jackknife

INCIDENCE_MAX_DEG = 88.0  # a drop edge beyond this is no effect


def drop_probability(inc_deg: np.ndarray, eps: float, i0: float | None, width: float | None
            ) -> np.ndarray:
    if i0 is None:
        p = np.full(inc_deg.shape, eps)
    else:
        with np.errstate(over="ignore"):
            p = eps + (1 - eps) / (1 + np.exp(-(inc_deg - i0) / max(width, 0.05)))
    return np.clip(p, 1e-6, 1 - 1e-6)


def drop_loglik(y: np.ndarray, p: np.ndarray) -> float:
    """Sum of log p over the dropped beams ``y`` and log(1 - p) over the others."""
    ll = np.log1p(-p)
    ll[y] = np.log(p[y])
    return float(ll.sum())


def drop_data(ctx: Context, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sel = ctx.drop_set[idx]
    return ctx.dropped[idx][sel], ctx.inc_deg[idx][sel]


def fit_raydrop(ctx: Context, idx: np.ndarray) -> tuple[float, dict]:
    """(baseline eps, raydrop params incl. eps) by maximum likelihood on scans ``idx``."""
    from scipy.optimize import minimize

    y, inc = drop_data(ctx, idx)
    if y.size > 150_000:
        k = np.linspace(0, y.size - 1, 150_000).astype(int)
        y, inc = y[k], inc[k]
    eps0 = float(np.clip(y.mean() if y.size else 1e-3, 1e-5, 0.5))

    def nll(v):
        eps = 1 / (1 + math.exp(-v[0]))
        return -drop_loglik(y, drop_probability(inc, eps, v[1], math.exp(v[2])))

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


class RayDrop:
    """The family object of ``raydrop``."""

    effects = ("raydrop",)

    def significant(self, name: str, params: dict, nominal_sigma: float) -> bool:
        return params["incidence_deg"] < INCIDENCE_MAX_DEG

    def explain(self, name: str, p: dict) -> str:
        return (f"Beams hitting surfaces beyond about {p['incidence_deg']:.0f} deg incidence "
                f"return nothing (width {p['width_deg']:.1f} deg): too little light is "
                f"scattered back at grazing incidence.")

    def profile(self, name: str, p: dict, unc: dict) -> dict:
        out = {k: p[k] for k in ("incidence_deg", "width_deg", "segments")}
        for k, v in unc.items():
            out[f"{k}_std"] = v
        return out

    def fit(self, ctx: Context, model: Model, found: list) -> tuple[Model, list, list, list]:
        """Held-out drop likelihood of the logistic against a constant drop rate; sets
        ``model.raydrop`` when accepted."""
        gains, fold_p, n_beams = [], [], 0
        for k, test in enumerate(ctx.folds):
            eps0, p = fit_raydrop(ctx, ctx.train_of(k))
            y, inc = drop_data(ctx, test)
            gains.append(drop_loglik(y, drop_probability(inc, p["eps"], p["incidence_deg"],
                                                         p["width_deg"]))
                         - drop_loglik(y, drop_probability(inc, eps0, None, None)))
            fold_p.append(p)
            n_beams += int(ctx.obs.z[test].size)
            ctx.tick()
        allidx = np.arange(ctx.obs.n_scans)
        eps0, p = fit_raydrop(ctx, allidx)
        c = Candidate("raydrop", p, jackknife(fold_p, ["incidence_deg", "width_deg"]), gains,
                      n_beams, float(sum(gains)) / max(n_beams, 1))
        y, inc = drop_data(ctx, allidx)
        b0 = float(np.mean((y - eps0) ** 2)) if y.size else 0.0
        b1 = float(np.mean((y - drop_probability(inc, p["eps"], p["incidence_deg"],
                                                 p["width_deg"])) ** 2)) if y.size else 0.0
        c.rmse_before, c.rmse_after = math.sqrt(b0), math.sqrt(b1)  # of the drop indicator
        c.explained_share = (b0 - b1) / b0 if b0 > 0 else 0.0
        accept(ctx, c, self.significant(c.name, c.params, ctx.nominal_sigma))
        if c.accepted:
            model.raydrop = p
            return model, [c], [], []
        return model, [], [c], []


RAYDROP = RayDrop()
