"""The ``noise`` effect: the range spread of the hit mixture fitted on the training scans
against the nominal one (``sensor.noise_sigma``), held out. Not fitted against self-localized
poses (their error is part of the spread)."""

from __future__ import annotations

import numpy as np

from .model import (
    Candidate,
    Context,
    Model,
    accept,
    base_fits,
    fit_sigma,
    heldout_range,
    jackknife,
    rmse,
)

RATIO = 0.3  # a fitted sigma this far off the nominal one matters


class Noise:
    """The family object of ``noise``."""

    effects = ("noise",)

    def significant(self, name: str, params: dict, nominal_sigma: float) -> bool:
        return abs(params["sigma_m"] / nominal_sigma - 1.0) > RATIO

    def explain(self, name: str, p: dict) -> str:
        return (f"The range noise is {1000 * p['sigma_m']:.1f} mm, not the nominal "
                f"{1000 * p['nominal_sigma_m']:.1f} mm: the scanner is noisier (or the "
                f"surfaces rougher) than simulated.")

    def profile(self, name: str, p: dict, unc: dict) -> dict:
        out = {"sigma_m": p["sigma_m"]}
        for k, v in unc.items():
            out[f"{k}_std"] = v
        return out

    def fit(self, ctx: Context, model: Model, found: list) -> tuple[Model, list, list, list]:
        """The fitted sigma against the nominal one, held out, at ``model``."""
        bf = base_fits(ctx, model)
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
                      jackknife(sig_f, ["sigma_m"]), gains, n_beams,
                      float(sum(gains)) / max(n_beams, 1))
        _, r_all = heldout_range(ctx, model, (w_all, s_all), allidx)
        c.rmse_before = c.rmse_after = rmse(r_all)
        c.residuals_before = c.residuals_after = r_all
        accept(ctx, c, self.significant(c.name, c.params, ctx.nominal_sigma))
        if ctx.localized and c.accepted:
            c.accepted = False
            c.reason = (f"the residual spread {1000 * s_all:.1f} mm holds the error of the "
                        f"self-localized poses; give reference poses (--poses) to fit noise")
        return model, ([c] if c.accepted else []), ([] if c.accepted else [c]), []


NOISE = Noise()
