"""The top of the diagnosis: the greedy selection of effects over the families of the
registry (:mod:`.effects`), the fit summaries, and the whole diagnosis of observations
against a map in memory (:func:`diagnose_arrays`; the job with files is
:func:`mcl.jobs.diagnose.diagnose`)."""

from __future__ import annotations

import numpy as np

from ..maps import OccupancyMap
from .clutter import CLUTTER
from .effects import FAMILIES
from .geometric import GEOMETRIC
from .locate import locate
from .map_error import MAP_ERROR
from .model import Context, Model, fit_sigma, heldout_range, rmse
from .raydrop import RAYDROP, drop_data, drop_loglik, drop_probability
from .report import finding_dict, rejected_dict
from .residuals import MapCaster, Observations, residual_table
from .specular import SPECULAR

#: effects whose explained share is their own (not the residual RMSE ratio)
OWN_SHARE = RAYDROP.effects + SPECULAR.effects


def select(ctx: Context) -> tuple[Model, list, list, list[str]]:
    """Greedy selection, family by family in the registry's order, each on top of the model
    the ones before built. Returns (final model, accepted candidates largest held-out gain
    first, rejected, notes)."""
    model = Model()
    accepted: list = []
    rejected: list = []
    notes: list[str] = []
    for family in FAMILIES:
        model, acc, rej, nts = family.fit(ctx, model, accepted)
        if family is GEOMETRIC and acc:  # is the map error still the map's on top of them?
            model, taken_back = MAP_ERROR.recheck(ctx, model, accepted, rejected)
            if taken_back:  # then the accepted geometry is refitted with the map taken as exact
                model = GEOMETRIC.refit(ctx, model, acc, rej)
        accepted += acc
        rejected += rej
        notes += nts
    for c in accepted:
        if c.name == "map_error":  # its parameters at the final model
            MAP_ERROR.finalize(ctx, model, c)
        if c.name not in OWN_SHARE and c.rmse_before > 0:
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
    y, inc = drop_data(ctx, allidx)
    if model.raydrop:
        p = drop_probability(inc, model.raydrop["eps"], model.raydrop["incidence_deg"],
                             model.raydrop["width_deg"])
    else:
        p = drop_probability(inc, float(np.clip(y.mean(), 1e-5, 0.5)) if y.size else 1e-3,
                             None, None)
    lld = drop_loglik(y, p)
    n = int(ctx.obs.z.size)
    ll += sum(v["loglik_gain"] for v in model.clutter.values())  # their beams (.clutter)
    return {"residual_rmse_m": rmse(r), "sigma_m": s, "hit_weight": w,
            "loglik_per_beam": (ll + lld) / max(n, 1), "range_beams": int(r.size),
            "drop_beams": int(y.size), "real_no_return_share": float(y.mean()) if y.size else 0.0,
            "effects": {**model.geometric, **({"raydrop": model.raydrop} if model.raydrop
                                               else {}),
                        **{k: {q: v for q, v in c.items() if q != "loglik_gain"}
                           for k, c in model.clutter.items()},
                        **model.segment_effects()}}


def diagnose_arrays(obs: Observations, omap: OccupancyMap, nominal_sigma: float = 0.01,
                    n_folds: int = 5, margin: float = 0.003, progress=None,
                    localized: bool = False) -> dict:
    """The diagnosis of observations against a map, in memory. Returns {"doc": the
    diagnosis.json content (without file names), "table", "r_before", "r_after", "model"}.
    ``localized``: the poses come from localizing these scans (noise is then not fitted)."""
    caster = MapCaster(omap)
    ctx = Context(obs, caster, n_folds, nominal_sigma, margin,
                  skip_motion=not obs.has_odometry, progress=progress, localized=localized)
    model, accepted, rejected, notes = select(ctx)
    table = residual_table(obs, ctx.base)
    table["reliable"] = ctx.reliable.ravel()
    allidx = np.arange(obs.n_scans)
    w, s = fit_sigma(ctx, Model(), allidx)
    loc = locate(table, s)
    _, r_before = heldout_range(ctx, Model(), (w, s), allidx)
    ws = fit_sigma(ctx, model, allidx)
    _, r_after = heldout_range(ctx, model, ws, allidx)
    findings = [finding_dict(c, loc) for c in accepted]
    doc = {"findings": findings, "rejected": [rejected_dict(c) for c in rejected],
           "fit": {"before": fit_summary(ctx, Model()), "after": fit_summary(ctx, model)},
           "locate": loc, "notes": list(obs.notes) + notes,
           "folds": len(ctx.folds), "nominal_sigma_m": nominal_sigma, "margin": margin}
    return {"doc": doc, "table": table, "r_before": r_before, "r_after": r_after,
            "model": model, "specular_plot": SPECULAR.plot_data(ctx, model),
            "clutter_plot": CLUTTER.plot_data(accepted)}
