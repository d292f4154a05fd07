"""The ``map_error`` finding: where the map puts its surfaces, told apart from the sensor's noise.

A map's error is persistent: the same surface gives the same residual in every scan that sees
it (rasterisation, wall thickness, a wall drawn half a cell off). The sensor's is not. So the
residual of beam i, hitting map cell c at incidence a, is modelled as ``r_i = d_c / cos(a) +
e_i`` (variance components: the map's ``d_c ~ N(0, tau^2)`` per occupied cell, along the
surface normal; the sensor's ``e_i ~ N(0, sigma^2)`` per beam;
:func:`mcl.diagnosis.model.fit_map_offsets`). The offsets are fitted on the training folds and
scored on the held-out ones like every other effect. An accepted map error stays in the model
as a nuisance: the geometric effects are then fitted on what a per-cell surface offset cannot
explain (a range offset runs along the ray, not the normal: it is told from the map by the
spread of incidence angles at which a cell is seen), and the ``noise`` finding is the sensor's
sigma ``e``. It is a property of the map, not of the simulator: it has no profile section
(fix the map, or simulate in the scene's own geometry).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .model import (
    Candidate,
    Context,
    Model,
    accept,
    fit_map_offsets,
    fit_sigma,
    heldout_range,
    jackknife,
    offset_gain,
    residuals,
    rmse,
    scan_part,
)

#: a map error under this RMS (m) does not matter (a tenth of a 5 cm cell)
PRACTICAL_M = 0.005
#: cells off by more than this (m) are grouped into the places the finding names
PLACE_M = 0.01
TOP_PLACES = 6


BAND_MAX_CELLS = 6
#: a band profile whose deep bands (3+ cells) sit this far (m, along the normal) behind its
#: one-cell walls says the map draws surfaces as bands (a map built from scans)
BAND_STEP_M = 0.01
BAND_MIN_BEAMS = 200


def band_depth(caster, sim: dict, use: np.ndarray) -> np.ndarray:
    """Per beam of ``use`` (a mask over the simulation ``sim``'s beams, each hitting a cell):
    how many occupied cells in a row the map has from the hit cell on along the surface
    normal, into the wall (1 .. BAND_MAX_CELLS). A drawn wall is as deep as it is thick; a map
    built from scans draws a surface as a band as deep as the scans' end points scatter."""
    blk = caster.blocked
    h, w = blk.shape
    c = sim["cell"][use]
    iy, ix = c // w, c % w
    n = sim["normal"][use]
    co, so = math.cos(-caster.oyaw), math.sin(-caster.oyaw)
    ngx, ngy = co * n[:, 0] - so * n[:, 1], so * n[:, 0] + co * n[:, 1]
    cnt = np.ones(c.size, dtype=np.int64)
    alive = np.ones(c.size, dtype=bool)
    for k in range(1, BAND_MAX_CELLS):
        px = np.floor(ix + 0.5 + k * ngx).astype(np.int64)
        py = np.floor(iy + 0.5 + k * ngy).astype(np.int64)
        inside = (px >= 0) & (px < w) & (py >= 0) & (py < h)
        occ = np.zeros(c.size, dtype=bool)
        occ[inside] = blk[py[inside], px[inside]] > 0
        alive &= occ
        cnt += alive
    return cnt


def band_profile(ctx: Context, model: Model, idx: np.ndarray) -> dict:
    """The model's residuals on scans ``idx`` (inliers within 0.3 m, along the surface normal:
    r cos(incidence)) by the depth of the band of occupied cells each beam meets
    (:func:`band_depth`): {cells: (median m, beams)} for depths with BAND_MIN_BEAMS beams."""
    r, mask, sim = residuals(ctx, model, idx)
    use = mask & np.isfinite(r) & (sim["cell"] >= 0) & (np.abs(np.nan_to_num(r, nan=1.0)) < 0.3)
    if use.sum() < BAND_MIN_BEAMS:
        return {}
    cnt = band_depth(ctx.caster, sim, use)
    rn = r[use] / offset_gain(sim["incidence"][use])
    out = {}
    for k in range(1, BAND_MAX_CELLS + 1):
        sel = cnt == k
        if sel.sum() >= BAND_MIN_BEAMS:
            out[k] = (float(np.median(rn[sel])), int(sel.sum()))
    return out


def drawn_as_bands(prof: dict) -> bool:
    """Whether a band profile (:func:`band_profile`) says the map draws its surfaces as bands:
    the residual of bands 3 cells deep or deeper sits BAND_STEP_M or more behind that of
    one-cell walls."""
    deep = [v for k, v in prof.items() if k >= 3]
    if 1 not in prof or not deep:
        return False
    rd = sum(m * n for m, n in deep) / sum(n for _, n in deep)
    return rd - prof[1][0] >= BAND_STEP_M


def band_note(ctx: Context, model: Model, idx: np.ndarray) -> str | None:
    """A note when the residual grows with the depth of the map's bands of occupied cells (by
    BAND_STEP_M or more from one-cell walls to bands of 3 cells or deeper): then the map draws
    its surfaces as bands, as one built from scans does, and where the surface lies in its
    band (the mapper's convention) is in a constant range offset against it; None otherwise."""
    prof = band_profile(ctx, model, idx)
    if not drawn_as_bands(prof):
        return None
    cells = ", ".join(f"{1000 * m:+.0f} mm at {k}" for k, (m, _) in sorted(prof.items()))
    return (f"range offset and the map: against this map the residual along the surface normal "
            f"grows with the depth of the band of occupied cells a beam meets ({cells} cells "
            f"deep, medians): the map draws its surfaces as bands a few cells deep, as a map "
            f"built from scans does, and where a surface lies in its band is the mapper's "
            f"convention, not the sensor's; a constant range offset against such a map is "
            f"not the sensor's alone (a map built from the same sensor's scans carries its "
            f"offset)")


def places(ctx: Context, me: dict, top: int = TOP_PLACES) -> list[dict]:
    """Connected groups of seen map cells whose surface is off by more than PLACE_M in the same
    direction, largest first: {min_xy, max_xy (map frame, m), cells, mean_offset_m}."""
    from scipy.ndimage import label

    omap = ctx.caster.omap
    h, w = ctx.caster.blocked.shape
    faces = np.zeros(2 * h * w, bool)
    faces[me["cells"]] = True
    n_side = faces.reshape(-1, 2).sum(1)
    d = (me["offsets"].reshape(-1, 2).sum(1) / np.maximum(n_side, 1)).reshape(h, w)
    seen = (n_side > 0).reshape(h, w)
    out = []
    for sign in (1.0, -1.0):
        lab, n = label(seen & (sign * d > PLACE_M), structure=np.ones((3, 3)))
        if n == 0:
            continue
        sizes = np.bincount(lab.ravel())[1:]
        for k in np.argsort(-sizes)[:top]:
            iy, ix = np.nonzero(lab == k + 1)
            if iy.size < 3:
                continue
            xy = omap.grid_to_world(np.column_stack([ix + 0.5, iy + 0.5]).astype(np.float64))
            out.append({"min_xy": [float(v) for v in xy.min(0)],
                        "max_xy": [float(v) for v in xy.max(0)], "cells": int(iy.size),
                        "mean_offset_m": float(d[iy, ix].mean())})
    out.sort(key=lambda p: -p["cells"] * abs(p["mean_offset_m"]))
    return out[:top]


def predictive_loglik(ctx: Context, model: Model, wsig: tuple, idx: np.ndarray,
                      me: dict | None = None) -> float:
    """Log-likelihood of the range part on scans ``idx`` (held out), each scan's rigid pose
    error taken out (:func:`mcl.diagnosis.model.scan_part`). With map offsets
    ``me`` fitted on other scans, each beam's spread is the predictive one: the sensor's sigma
    (inflated for the offsets' degrees of freedom) plus the offset's own uncertainty, its
    posterior variance on a seen face, tau^2 on a face the fit did not see."""
    r, mask, sim = residuals(ctx, model, idx)
    rr = r[mask]
    w, s = wsig
    # the reference poses' per-scan error out of both (a rigid correction per held-out scan)
    fin0 = np.isfinite(rr)
    y = np.where(fin0, rr, 0.0)
    inl = (fin0 & (np.abs(y) < 3.5 * s)).astype(np.float64)
    pose, _ = scan_part(y, np.nonzero(mask)[0], sim["jac_mount"][mask], inl, int(r.shape[0]))
    rr = rr - pose
    var = np.full(rr.shape, s * s)
    if me is not None:
        s2 = s * s * me["n_in"] / max(me["n_in"] - me["dof"], 1.0)
        face = sim["face"][mask]
        v = np.full(int(me["offsets"].size), me["tau_m"] ** 2)
        v[me["cells"]] = me["post"]
        g = offset_gain(sim["incidence"][mask])
        var = s2 + np.where(face >= 0, g * g * v[np.maximum(face, 0)], 0.0)
    u = (1 - w) / ctx.obs.range_max
    fin = np.isfinite(rr)
    sd = np.sqrt(var[fin])
    dens = w * np.exp(-0.5 * (rr[fin] / sd) ** 2) / (sd * math.sqrt(2 * math.pi))
    return float(np.log(dens + u).sum() + (~fin).sum() * math.log(u))


def summary(ctx: Context, me: dict) -> dict:
    """The finding's parameters from a fit of the offsets."""
    n = me["cell_n"]
    d = me["offsets"][me["cells"]] if me["cells"].size else np.zeros(0)
    wsum = max(float(n.sum()), 1.0)
    return {"rms_m": float(me["tau_m"]),
            "beam_rms_m": float(math.sqrt((n * d * d).sum() / wsum)) if d.size else 0.0,
            "mean_m": float(me["mean_m"]), "sensor_sigma_m": float(me["sigma_m"]),
            "cells": int(me["n_cells"]),
            "share_off_1cm": float(n[np.abs(d) > PLACE_M].sum() / wsum) if d.size else 0.0,
            "resolution_m": float(ctx.caster.res)}


class MapErrorFamily:
    """The family object of ``map_error`` (fitted first: the geometric effects are fitted on
    top of it)."""

    effects = ("map_error",)

    def significant(self, name: str, params: dict, nominal_sigma: float) -> bool:
        return params["rms_m"] > PRACTICAL_M

    def explain(self, name: str, p: dict) -> str:
        side = "behind" if p["mean_m"] > 0 else "in front of"
        return (f"The map's surfaces are off by {1000 * p['rms_m']:.1f} mm RMS (on average "
                f"{1000 * abs(p['mean_m']):.1f} mm {side} where the map draws them, "
                f"{100 * p['share_off_1cm']:.0f} % of the beams on surfaces off by more than "
                f"1 cm), the same in every scan: where the {1000 * p['resolution_m']:.0f} mm "
                f"grid puts its walls (rasterisation, wall thickness), not the sensor; the "
                f"sensor's own noise is {1000 * p['sensor_sigma_m']:.1f} mm.")

    def profile(self, name: str, p: dict, unc: dict) -> dict | None:
        """None: a property of the map, which the simulator does not replay."""
        return None

    def finalize(self, ctx: Context, model: Model, c: Candidate) -> None:
        """The finding's parameters and places at the final model (offsets refitted with the
        geometric effects in)."""
        if model.map_error is None:
            return
        c.params = summary(ctx, model.map_error)
        c.where = {"frame": "world (map cells)", "places": places(ctx, model.map_error),
                   "look_at": "the walls listed in places: the map draws them off the surfaces "
                              "the scans see, the same in every scan"}

    def recheck(self, ctx: Context, model: Model, accepted: list, rejected: list
                ) -> tuple[Model, bool]:
        """After the geometric effects: is the map error still there on top of them? Per-cell
        offsets fitted against the map alone also take up what a range bias or a mount offset
        does to each surface; scored again at the geometric model, a map error that is not
        the map's is taken back (rejected). Returns (model, whether it was taken back: the
        caller then refits the accepted geometric effects without it)."""
        found = [c for c in accepted if c.name == "map_error"]
        if not found or model.map_error is None:
            return model, False
        old = found[0]
        c, new = self._cv(ctx, replace(model, map_error=None))
        if c.accepted:
            c.where = old.where
            accepted[accepted.index(old)] = c
            return new, False
        accepted.remove(old)
        c.reason = (f"on top of the geometric effects ({', '.join(model.geometric)}) the map's "
                    f"surfaces are off by {1000 * c.params['rms_m']:.1f} mm RMS: "
                    + (c.reason or "not significant"))
        rejected.append(c)
        return model, True

    def fit(self, ctx: Context, model: Model, found: list) -> tuple[Model, list, list, list]:
        """Per-cell surface offsets against the map as it is, held out. Not against
        self-localized poses: they were fitted to this very map, its surface errors are
        partly in them."""
        if ctx.localized:
            return model, [], [], ["map_error was not fitted: the poses were localized in this "
                                   "map, so its surface errors are partly in them; give "
                                   "reference poses (--poses)"]
        c, new = self._cv(ctx, model)
        if not c.accepted:
            return model, [], [c], []
        return new, [c], [], []

    def _cv(self, ctx: Context, model: Model) -> tuple[Candidate, Model]:
        gains, fold_p, n_beams = [], [], 0
        for k, test in enumerate(ctx.folds):
            train = ctx.train_of(k)
            ll0 = predictive_loglik(ctx, model, fit_sigma(ctx, model, train), test)
            m1 = replace(model, map_error=fit_map_offsets(ctx, model, train))
            ll1 = predictive_loglik(ctx, m1, fit_sigma(ctx, m1, train), test, m1.map_error)
            gains.append(ll1 - ll0)
            fold_p.append(summary(ctx, m1.map_error))
            n_beams += int(ctx.obs.z[test].size)
            ctx.tick()
        allidx = np.arange(ctx.obs.n_scans)
        me = fit_map_offsets(ctx, model, allidx)
        new = replace(model, map_error=me)
        c = Candidate("map_error", summary(ctx, me),
                      jackknife(fold_p, ["rms_m", "mean_m", "sensor_sigma_m"]), gains, n_beams,
                      float(sum(gains)) / max(n_beams, 1), model=new)
        _, r0 = heldout_range(ctx, model, fit_sigma(ctx, model, allidx), allidx)
        _, r1 = heldout_range(ctx, new, fit_sigma(ctx, new, allidx), allidx)
        c.residuals_before, c.residuals_after = r0, r1
        c.rmse_before, c.rmse_after = rmse(r0), rmse(r1)
        accept(ctx, c, self.significant(c.name, c.params, ctx.nominal_sigma))
        if c.accepted:
            c.where = {"frame": "world (map cells)", "places": places(ctx, me)}
        return c, new


MAP_ERROR = MapErrorFamily()
