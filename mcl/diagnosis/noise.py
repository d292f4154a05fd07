"""The ``noise`` effect: the range spread of the hit mixture fitted on the training scans
against the nominal one (``sensor.noise_sigma``), held out. With a ``map_error`` finding
(:mod:`.map_error`) the map's per-cell surface offsets are in the model, so the spread is the
sensor's alone (what changes from scan to scan). The reference poses' own error (a SLAM
estimate is off by centimetres, differently in every scan) moves all beams of a scan
together, rigidly: it is taken out per scan (a small pose correction of each scan, 3 degrees
of freedom out of hundreds of beams, fitted by least squares on the scan's inliers) before the
spread is fitted, so the ``noise`` finding is the sensor's per-beam noise, the one the
simulator replays. Not fitted against self-localized poses (their error is part of the
spread)."""

from __future__ import annotations

import math

import numpy as np

from .geometric import base_fits
from .model import (
    Candidate,
    Context,
    Model,
    accept,
    fit_mixture,
    fit_scans,
    jackknife,
    range_loglik,
    residuals,
    rmse,
)

RATIO = 0.3  # a fitted sigma this far off the nominal one matters


MIN_SCAN_BEAMS = 30  # fewer inliers than this: the scan's pose is not corrected


def scan_corrected(ctx: Context, model: Model, idx: np.ndarray) -> tuple[np.ndarray, dict]:
    """The model's residuals over the reliable real-hit beams of scans ``idx`` with each
    scan's rigid pose error taken out: per scan, the least-squares laser pose correction (x, y,
    yaw; the range derivatives of the simulation) over its inliers (within 3.5 robust
    sigma). Returns (residuals, {translation_rms_m, yaw_rms_rad, dof}: the corrections' RMS
    and how many parameters were fitted)."""
    r, mask, sim = residuals(ctx, model, idx)
    jac = sim["jac_mount"]
    out, dx, dyaw, dof = [], [], [], 0
    fin_all = r[mask & np.isfinite(r)]
    s_rob = max(1.4826 * float(np.median(np.abs(fin_all))), 1e-3) if fin_all.size else 1.0
    for i in range(r.shape[0]):
        ri = r[i][mask[i]]
        ji = jac[i][mask[i]]
        ok = np.isfinite(ri) & (np.abs(np.nan_to_num(ri, nan=1e9)) < 3.5 * s_rob)
        if ok.sum() >= MIN_SCAN_BEAMS:
            a = ji[ok]
            delta, *_ = np.linalg.lstsq(a, ri[ok], rcond=None)
            ri = ri - ji @ delta
            dx.append(math.hypot(delta[0], delta[1]))
            dyaw.append(delta[2])
            dof += 3
        out.append(ri)
    rr = np.concatenate(out) if out else np.zeros(0)
    info = {"translation_rms_m": float(np.sqrt(np.mean(np.square(dx)))) if dx else 0.0,
            "yaw_rms_rad": float(np.sqrt(np.mean(np.square(dyaw)))) if dyaw else 0.0,
            "dof": dof}
    return rr, info


def sensor_sigma(ctx: Context, model: Model, idx: np.ndarray) -> tuple[float, float, dict]:
    """(w, sigma, info) of the hit mixture of the per-scan corrected residuals on scans
    ``idx`` (at most MAX_FIT_SCANS), sigma corrected for the fitted pose parameters."""
    rr, info = scan_corrected(ctx, model, fit_scans(idx))
    w, s = fit_mixture(rr, ctx.obs.range_max)
    n_in = max(w * rr.size, 1.0)
    s *= math.sqrt(n_in / max(n_in - info["dof"], 1.0))
    return w, s, info


class Noise:
    """The family object of ``noise``."""

    effects = ("noise",)

    def significant(self, name: str, params: dict, nominal_sigma: float) -> bool:
        return abs(params["sigma_m"] / nominal_sigma - 1.0) > RATIO

    def explain(self, name: str, p: dict) -> str:
        noisier = "noisier" if p["sigma_m"] > p["nominal_sigma_m"] else "less noisy"
        return (f"The sensor's range noise is {1000 * p['sigma_m']:.1f} mm, not the nominal "
                f"{1000 * p['nominal_sigma_m']:.1f} mm (the part that changes from scan to "
                f"scan; a map error, the same in every scan, is not in it): the scanner is "
                f"{noisier} (or the surfaces rougher) than simulated.")

    def profile(self, name: str, p: dict, unc: dict) -> dict:
        out = {"sigma_m": p["sigma_m"]}
        for k, v in unc.items():
            out[f"{k}_std"] = v
        return out

    def fit(self, ctx: Context, model: Model, found: list) -> tuple[Model, list, list, list]:
        """The sensor's fitted sigma against the nominal one, held out, at ``model`` (the
        reference poses' per-scan error taken out of both)."""
        bf = base_fits(ctx, model)
        gains, sig_f, n_beams = [], [], 0
        rmax = ctx.obs.range_max
        for k, test in enumerate(ctx.folds):
            m, _ = bf[k]
            w, s, _ = sensor_sigma(ctx, m, ctx.train_of(k))
            rt, _ = scan_corrected(ctx, m, test)
            gains.append(range_loglik(rt, w, s, rmax) - range_loglik(rt, w, ctx.nominal_sigma,
                                                                     rmax))
            sig_f.append({"sigma_m": s})
            n_beams += int(ctx.obs.z[test].size)
        allidx = np.arange(ctx.obs.n_scans)
        w_all, s_all, info = sensor_sigma(ctx, model, allidx)
        c = Candidate("noise", {"sigma_m": s_all, "nominal_sigma_m": ctx.nominal_sigma,
                                "pose_translation_rms_m": info["translation_rms_m"],
                                "pose_yaw_rms_rad": info["yaw_rms_rad"]},
                      jackknife(sig_f, ["sigma_m"]), gains, n_beams,
                      float(sum(gains)) / max(n_beams, 1))
        r_all, _ = scan_corrected(ctx, model, allidx)
        c.rmse_before = c.rmse_after = rmse(r_all)
        c.residuals_before = c.residuals_after = r_all
        accept(ctx, c, self.significant(c.name, c.params, ctx.nominal_sigma))
        if ctx.localized and c.accepted:
            c.accepted = False
            c.reason = (f"the residual spread {1000 * s_all:.1f} mm holds the error of the "
                        f"self-localized poses; give reference poses (--poses) to fit noise")
        notes = []
        if info["translation_rms_m"] > 0.01 or info["yaw_rms_rad"] > math.radians(0.3):
            notes.append(f"the reference poses scatter by {1000 * info['translation_rms_m']:.1f}"
                         f" mm and {math.degrees(info['yaw_rms_rad']):.2f} deg RMS from scan to "
                         f"scan (per-scan pose corrections; taken out of the sensor's noise)")
        return model, ([c] if c.accepted else []), ([] if c.accepted else [c]), notes


NOISE = Noise()
