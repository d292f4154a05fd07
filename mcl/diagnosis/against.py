"""Diagnosis against the user's own simulator recording (``mcl diagnose REAL --sim SIM``).

Design (README, "Against your simulator's recording"): both recordings are diagnosed against
the same map (:func:`mcl.diagnosis.diagnose_arrays`), and the two fits are compared effect by
effect with their uncertainties (:func:`compare_fits`): whatever the map gets wrong (its
cell size, a wall drawn 2 cm off, a missing shelf) is in both fits and cancels; an effect in
both with compatible parameters is no finding; one only the real recording shows, or shows
more of, is what the simulator lacks; one only the simulator shows is reported as such.
The simulated ranges are used directly where the geometry allows, to show the fit improve
(:func:`improvement`): each real scan is paired with a simulator scan (by stamp or by nearest
pose, :func:`pair_scans`), the simulator's scan is moved to the real pose by the map's own
difference between the two poses (beams where that difference exceeds ``GEOMETRY_TOL_M`` are
left out: the geometry does not allow), and the fitted differences are applied to it as the
map's difference with and without them at the real pose (re-cast beams where a return appears
or vanishes). Held out: the geometric parameters are refitted on the other half of the
scans, the nuisance spread on the other half too.

Arrays are (scans, beams); ranges in metres, ``inf`` = no return; map frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometric import fit_geometric
from .model import Context, Model, fit_mixture, rmse
from .pairing import (
    BeamMap,
    Pairing,
)
from .raydrop import drop_probability, fit_raydrop
from .segments import Beams, overlay

#: a beam whose map range differs by more than this between the two poses is not compared
GEOMETRY_TOL_M = 0.10
#: two fits agree when their difference is under this many combined standard deviations ...
AGREE_SIGMAS = 3.0
#: ... or under these practical sizes (what a simulator's user would not change)
PRACTICAL = {"delay_s": 0.003, "x_m": 0.01, "y_m": 0.01, "yaw_rad": math.radians(0.2),
             "scale": 0.002, "offset_m": 0.01, "scan_time_s": 0.01, "incidence_deg": 3.0,
             "beam_width_rad": 0.0015, "transmission": 0.1, "sigma_m": 0.003}
#: a noise difference must also be this large relative to the smaller spread
NOISE_RATIO = 0.2
SEGMENT_TOL_M = 0.15  # two fitted mirror / glass segments are the same surface

GEOMETRIC_KEYS = {"range_bias": ("scale", "offset_m"), "latency": ("delay_s",),
                  "mount_offset": ("x_m", "y_m", "yaw_rad"),
                  "motion_distortion": ("scan_time_s",)}
NEUTRAL = {"scale": 1.0}


# -- comparing the two fits ------------------------------------------------------------------
@dataclass
class Comparison:
    """What the simulator lacks (``findings``: relation missing / differs / simulator_only),
    what both show alike (``matched``), and the models of the differences: ``real_model``
    (effects to add, at the real fit's values) and ``sim_model`` (the simulator's own
    value of each differing effect), both on the map."""

    findings: list
    matched: list
    real_model: Model
    sim_model: Model
    notes: list


def _by_effect(doc: dict, key: str) -> dict:
    return {f["effect"]: f for f in doc.get(key, [])}


def _segments(params: dict, kind: str) -> list:
    segs = params.get("segments", [])
    tr = params.get("transmission", [])
    if not isinstance(tr, (list, tuple)):
        tr = [tr] * len(segs)
    out = []
    for i, s in enumerate(segs):
        d = {"kind": kind, "p1": (float(s[0]), float(s[1])), "p2": (float(s[2]), float(s[3]))}
        if kind == "glass":
            d["transmission"] = float(tr[i]) if i < len(tr) else 0.5
        out.append(d)
    return out


def _seg_dist(a: dict, b: dict) -> float:
    """Distance between two segments: the larger of the endpoint distances, either order."""
    p = [np.asarray(a["p1"]), np.asarray(a["p2"])]
    q = [np.asarray(b["p1"]), np.asarray(b["p2"])]
    d1 = max(np.hypot(*(p[0] - q[0])), np.hypot(*(p[1] - q[1])))
    d2 = max(np.hypot(*(p[0] - q[1])), np.hypot(*(p[1] - q[0])))
    return float(min(d1, d2))


def _unc(f: dict | None, k: str) -> float:
    if f is None:
        return 0.0
    v = f.get("uncertainty", {}).get(k, 0.0)
    try:
        v = float(v)
    except (TypeError, ValueError):
        return 0.0
    return v if math.isfinite(v) else 0.0


def _scalar_keys(name: str, params: dict) -> tuple:
    if name in GEOMETRIC_KEYS:
        return GEOMETRIC_KEYS[name]
    if name == "raydrop":
        return ("incidence_deg",)
    if name == "mixed_pixels":
        return ("beam_width_rad",)
    return ()


def _differs(name: str, fr: dict | None, fs: dict | None, pr: dict, ps: dict) -> tuple:
    """(differs, {key: difference}, {key: combined std}) over the effect's scalar keys."""
    diff, se, out = {}, {}, False
    for k in _scalar_keys(name, pr or ps):
        a = float(pr.get(k, NEUTRAL.get(k, 0.0)))
        b = float(ps.get(k, NEUTRAL.get(k, 0.0)))
        diff[k] = a - b
        se[k] = math.hypot(_unc(fr, k), _unc(fs, k))
        if abs(a - b) > max(AGREE_SIGMAS * se[k], PRACTICAL.get(k, 0.0)):
            out = True
    return out, diff, se


def compare_fits(real_doc: dict, sim_doc: dict, nominal_sigma: float = 0.01) -> Comparison:
    """The real recording's diagnosis against the simulator recording's, effect by effect
    (both against the same map, so the map's own error is in both and cancels)."""
    fr_all, fs_all = _by_effect(real_doc, "findings"), _by_effect(sim_doc, "findings")
    rr_all, rs_all = _by_effect(real_doc, "rejected"), _by_effect(sim_doc, "rejected")
    findings, matched, notes = [], [], []
    real_m, sim_m = Model(), Model()
    for name in [*fr_all, *[n for n in fs_all if n not in fr_all]]:
        fr, fs = fr_all.get(name), fs_all.get(name)
        if name == "noise":
            continue  # below, from both spreads
        if name in ("mirror", "glass"):
            _compare_segments(name, fr, fs, findings, matched, real_m, sim_m)
            continue
        if name == "unmapped_objects":
            _compare_presence(name, fr, fs, findings, matched)
            continue
        pr = (fr or {}).get("parameters") or (rr_all.get(name) or {}).get("parameters") or {}
        ps = (fs or {}).get("parameters") or (rs_all.get(name) or {}).get("parameters") or {}
        if fr is not None and fs is None and name in GEOMETRIC_KEYS:
            ps = (rs_all.get(name) or {}).get("parameters") or {}
            # the simulator's own fitted value where it fell below the acceptance margin
        if fs is not None and fr is None and name in GEOMETRIC_KEYS:
            pr = (rr_all.get(name) or {}).get("parameters") or {}
        differs, diff, se = _differs(name, fr, fs, pr, ps)
        if fr is not None and fs is not None and not differs:
            matched.append({"effect": name, "real": fr["parameters"],
                            "simulator": fs["parameters"], "difference": diff,
                            "difference_std": se})
            continue
        if fr is None or fs is None:
            # found on one side only: still the same effect when the other side's (rejected)
            # fit agrees with it within the uncertainties
            other = ps if fr is not None else pr
            if other and _scalar_keys(name, other) and not differs:
                matched.append({"effect": name, "real": pr, "simulator": ps,
                                "difference": diff, "difference_std": se,
                                "note": "accepted on one side only; the other side's fit "
                                        "agrees within the uncertainties"})
                continue
        relation = ("missing" if fs is None else "simulator_only" if fr is None
                    else "differs")
        findings.append(_finding(name, relation, fr, fs, pr if fr is not None else {},
                                 ps if fs is not None else {}, diff, se))
        if name in GEOMETRIC_KEYS:
            if fr is not None:
                real_m.geometric[name] = {k: float(v) for k, v in pr.items()
                                          if k in GEOMETRIC_KEYS[name]}
            if fs is not None:
                sim_m.geometric[name] = {k: float(v) for k, v in ps.items()
                                         if k in GEOMETRIC_KEYS[name]}
            if name == "motion_distortion":
                real_m.stamp_beam = (pr or ps).get("stamp_beam", "first")
        elif name == "raydrop":
            if fr is not None:
                real_m.raydrop = dict(pr, eps=1e-3)
            if fs is not None:
                sim_m.raydrop = dict(ps, eps=1e-3)
    _fold_opaque_panes(findings, notes)
    localized = str(real_doc.get("poses_source", "")).startswith("localized")
    nf = None if localized else _compare_noise(real_doc, sim_doc, fr_all.get("noise"),
                                               fs_all.get("noise"), nominal_sigma)
    if localized:
        notes.append("noise was not compared: the real recording was localized by the "
                     "diagnosis, so its spread holds the localization error (give --poses)")
    if nf is not None:
        (findings if nf.get("relation") else matched).append(nf)
    return Comparison(findings, matched, real_m, sim_m, notes)


def _finding(name, relation, fr, fs, pr, ps, diff, se) -> dict:
    src = fr if fr is not None else fs
    params = _to_add(name, relation, pr, ps)
    return {"effect": name, "relation": relation, "parameters": params,
            "uncertainty": {k: v for k, v in se.items()} or dict(src.get("uncertainty", {})),
            "real": pr, "simulator": ps, "difference": diff,
            "where": src.get("where", {}),
            "heldout_gain_per_beam": float(src.get("heldout_gain_per_beam", 0.0)),
            "heldout_gain_per_fold": list(src.get("heldout_gain_per_fold", [])),
            "residual_rmse_before_m": src.get("residual_rmse_before_m", float("nan")),
            "residual_rmse_after_m": src.get("residual_rmse_after_m", float("nan")),
            "explained_share": src.get("explained_share", 0.0),
            "fitted_in": "real" if fr is not None else "simulator"}


def _to_add(name: str, relation: str, pr: dict, ps: dict) -> dict:
    """The parameters the simulator needs (geometric: what to add to what it does)."""
    if relation == "simulator_only":
        return {}
    if name in GEOMETRIC_KEYS and relation == "differs":
        out = dict(pr)
        for k in GEOMETRIC_KEYS[name]:
            if k == "scale":
                out[k] = float(pr.get(k, 1.0)) / max(float(ps.get(k, 1.0)), 1e-9)
            else:
                out[k] = float(pr.get(k, 0.0)) - float(ps.get(k, 0.0))
        return out
    return dict(pr)


def _compare_segments(name, fr, fs, findings, matched, real_m, sim_m) -> None:
    sr = _segments(fr["parameters"], name) if fr else []
    ss = _segments(fs["parameters"], name) if fs else []
    only_r, only_s, both = [], list(range(len(ss))), []
    for a in sr:
        j = next((j for j in only_s if _seg_dist(a, ss[j]) < SEGMENT_TOL_M), None)
        if j is None:
            only_r.append(a)
            continue
        only_s.remove(j)
        b = ss[j]
        if name == "glass" and abs(a["transmission"] - b["transmission"]) > max(
                PRACTICAL["transmission"], 3 * math.hypot(_unc(fr, "transmission"),
                                                          _unc(fs, "transmission"))):
            only_r.append(a)  # the same pane, another transmission: the real one to render
            sim_m.specular.append(b)
            continue
        both.append((a, b))
    for a, b in both:
        matched.append({"effect": name, "real": a, "simulator": b})
    if only_r:
        p = {"segments": [[*a["p1"], *a["p2"]] for a in only_r]}
        if name == "glass":
            p["transmission"] = [a["transmission"] for a in only_r]
        findings.append(_finding(name, "missing", fr, None, p, {}, {}, {}))
        real_m.specular += only_r
    if only_s:
        p = {"segments": [[*ss[j]["p1"], *ss[j]["p2"]] for j in only_s]}
        if name == "glass":
            p["transmission"] = [ss[j]["transmission"] for j in only_s]
        findings.append(_finding(name, "simulator_only", None, fs, {}, p, {}, {}))
        sim_m.specular += [ss[j] for j in only_s]


def _point_segment(p, s) -> float:
    a, b = np.asarray(s[:2], float), np.asarray(s[2:], float)
    e = b - a
    t = float(np.clip(np.dot(np.asarray(p, float) - a, e) / max(float(e @ e), 1e-12), 0, 1))
    return float(np.hypot(*(np.asarray(p, float) - (a + t * e))))


def _fold_opaque_panes(findings: list, notes: list) -> None:
    """A simulator that renders a real glass pane as an opaque surface the map lacks shows, in
    its own fit, a persistent unmapped object on the pane: that is the glass finding ("renders
    it as opaque"), not a separate object the simulator adds."""
    glass = next((f for f in findings if f["effect"] == "glass"
                  and f["relation"] == "missing"), None)
    uo = next((f for f in findings if f["effect"] == "unmapped_objects"
               and f["relation"] == "simulator_only"), None)
    if glass is None or uo is None:
        return
    panes = glass["parameters"]["segments"]
    regions = (uo.get("simulator", {}).get("where") or [])
    on_pane = [r for r in regions if r.get("persistent") and min(
        _point_segment(r["center_xy"], s) for s in panes) < 0.3]
    rest = [r for r in regions if r not in on_pane]
    if not on_pane:
        return
    glass["simulator"] = {"renders": "opaque", "regions": on_pane}
    notes.append(f"your simulator's own fit shows {len(on_pane)} opaque surface(s) the map "
                 f"lacks on the real glass pane(s): read as the pane rendered opaque")
    short = float(uo.get("simulator", {}).get("short_weight") or 0.0)
    if rest or short > 0.01:
        uo["simulator"] = dict(uo["simulator"], where=rest)
    else:
        findings.remove(uo)


def _compare_presence(name, fr, fs, findings, matched) -> None:
    if fr is not None and fs is not None:
        matched.append({"effect": name, "real": fr["parameters"], "simulator": fs["parameters"]})
    elif fr is not None:
        findings.append(_finding(name, "missing", fr, None, fr["parameters"], {}, {}, {}))
    elif fs is not None:
        findings.append(_finding(name, "simulator_only", None, fs, {}, fs["parameters"], {}, {}))


def _compare_noise(real_doc, sim_doc, fr, fs, nominal_sigma) -> dict | None:
    """Noise from both fitted spreads (after each side's effects): the map's error is in both
    in quadrature, so the simulator needs sqrt(sigma_real^2 - sigma_sim^2) more (or less)."""
    try:
        sr = float(fr["parameters"]["sigma_m"]) if fr else float(
            real_doc["fit"]["after"]["sigma_m"])
        ss = float(fs["parameters"]["sigma_m"]) if fs else float(
            sim_doc["fit"]["after"]["sigma_m"])
    except (KeyError, TypeError):
        return None
    se = math.hypot(_unc(fr, "sigma_m"), _unc(fs, "sigma_m"))
    d = sr - ss
    big = abs(d) > max(AGREE_SIGMAS * se, PRACTICAL["sigma_m"], NOISE_RATIO * min(sr, ss))
    entry = {"effect": "noise", "real": {"sigma_m": sr}, "simulator": {"sigma_m": ss},
             "difference": {"sigma_m": d}, "difference_std": {"sigma_m": se}}
    if not big:
        return entry
    relation = "missing" if d > 0 else "simulator_only"
    quad = math.sqrt(abs(sr * sr - ss * ss))
    src = fr if d > 0 else fs
    src = src or {}
    f = _finding("noise", relation, fr, fs, {"sigma_m": sr}, {"sigma_m": ss},
                 {"sigma_m": d}, {"sigma_m": se}) if (fr or fs) else {
        "effect": "noise", "relation": relation, "real": {"sigma_m": sr},
        "simulator": {"sigma_m": ss}, "difference": {"sigma_m": d},
        "uncertainty": {"sigma_m": se}, "where": {}, "heldout_gain_per_beam": 0.0,
        "heldout_gain_per_fold": [], "residual_rmse_before_m": float("nan"),
        "residual_rmse_after_m": float("nan"), "explained_share": 0.0,
        "fitted_in": "both"}
    f["relation"] = relation
    f["uncertainty"] = {"sigma_m": se}
    # what the simulator's noise should change by, in quadrature (the map error cancels)
    f["parameters"] = {"sigma_m": sr, "sigma_change_quadrature_m": math.copysign(quad, d)}
    return f


# -- showing the fit improve -----------------------------------------------------------------
def _cast(ctx: Context, model: Model, idx: np.ndarray) -> dict:
    """(z, za, zb, pa, incidence) of the real scans ``idx`` under ``model`` on the map: ``za``
    / ``zb`` the two components of beams meeting a glass pane (``pa``: probability of
    ``za``), both ``z`` elsewhere."""
    sim = ctx.simulate(model.state(), idx)
    z = sim["z"]
    za, zb, pa = z.ravel().copy(), z.ravel().copy(), np.ones(z.size)
    if model.specular:
        s_n, b_n = z.shape
        st = model.state()
        b = Beams(np.repeat(idx, b_n), np.arange(s_n * b_n), sim["origin"].reshape(-1, 2),
                  sim["angle"].reshape(-1), ctx.obs.z[idx].reshape(-1), z.reshape(-1),
                  sim["z_geom"].reshape(-1), sim["hit_xy"].reshape(-1, 2), None,
                  float(st.scale), float(st.offset_m), float(ctx.obs.range_max))
        za, zb, pa, _ = overlay(ctx.segment_caster, model.specular, b)
    sh = z.shape
    return {"za": za.reshape(sh), "zb": zb.reshape(sh), "pa": pa.reshape(sh),
            "incidence": sim["incidence"]}


def _beam_ll(zr, za, zb, pa, pdrop, w, sigma, q, rmax) -> np.ndarray:
    """Per-beam log-likelihood of the real ranges ``zr`` under a prediction: with
    probability ``pa`` range ``za`` else ``zb`` (inf: no return), a predicted return lost with
    probability ``pdrop``, a return where none is predicted with probability ``q``; returns
    scored by w N(r; 0, sigma) + (1 - w) / rmax."""
    real_hit = np.isfinite(zr)
    out = np.empty(zr.shape)

    def g(z):
        r = np.where(np.isfinite(z) & real_hit, zr - np.where(np.isfinite(z), z, 0), np.nan)
        v = w * np.exp(-0.5 * (r / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))
        return np.where(np.isfinite(r), v, 0.0)

    u = (1 - w) / rmax
    pred_a, pred_b = np.isfinite(za), np.isfinite(zb)
    # P(return) and the range density given a return, per component
    ret_a = np.where(pred_a, 1 - pdrop, q)
    ret_b = np.where(pred_b, 1 - pdrop, q)
    dens_a = np.where(pred_a, g(za) + u, 1.0 / rmax)
    dens_b = np.where(pred_b, g(zb) + u, 1.0 / rmax)
    hit_l = pa * ret_a * dens_a + (1 - pa) * ret_b * dens_b
    miss_l = pa * (1 - ret_a) + (1 - pa) * (1 - ret_b)
    out = np.where(real_hit, hit_l, miss_l)
    return np.log(np.maximum(out, 1e-300))


def _nearest(zr, za, zb):
    da = np.where(np.isfinite(za) & np.isfinite(zr), np.abs(zr - np.where(np.isfinite(za), za,
                                                                          0)), np.inf)
    db = np.where(np.isfinite(zb) & np.isfinite(zr), np.abs(zr - np.where(np.isfinite(zb), zb,
                                                                          0)), np.inf)
    return np.where(da <= db, za, zb)


def _nuisance(zr, z_pred, predicted_ret):
    """(w, sigma, eps, q) on training beams: hit mixture, drop rate of predicted returns and
    return rate of predicted no-returns."""
    r = zr - z_pred
    both = np.isfinite(zr) & np.isfinite(z_pred)
    w, s = fit_mixture(np.where(np.abs(r[both]) < 1.0, r[both], np.nan), 12.0)
    pr = predicted_ret
    eps = float(np.clip(np.mean(~np.isfinite(zr[pr])) if pr.any() else 1e-3, 1e-4, 0.5))
    q = float(np.clip(np.mean(np.isfinite(zr[~pr])) if (~pr).any() else 1e-3, 1e-4, 0.99))
    return w, s, eps, q


def improvement(ctx_real: Context, ctx_sim: Context, pairing: Pairing, beams: BeamMap,
                cmp: Comparison, n_folds: int = 2) -> dict:
    """:func:`_improvement` (inf - inf of beams without a return is nan there, by design)."""
    with np.errstate(invalid="ignore", over="ignore"):
        return _improvement(ctx_real, ctx_sim, pairing, beams, cmp, n_folds)


def _improvement(ctx_real: Context, ctx_sim: Context, pairing: Pairing, beams: BeamMap,
                 cmp: Comparison, n_folds: int = 2) -> dict:
    """Held out, per beam: how much closer the simulator's scans get to the real ones with
    the fitted differences applied. The pairs are cut into ``n_folds`` contiguous blocks; on
    each held-out block the geometric differences (refitted on the other blocks of the real
    recording, the simulator's own values kept) and the nuisance spread (fitted on the other
    blocks' pairs) are used. Returns {before, after, per_fold, figure data}."""
    ri, si = pairing.real, pairing.sim
    zr = ctx_real.obs.z[ri]
    zs_all = ctx_sim.obs.z[si][:, beams.sim_index]
    base_r = ctx_real.base["z"][ri]
    base_s = ctx_sim.base["z"][si][:, beams.sim_index]
    # the simulator's scan moved to the real pose by the map's difference between the poses
    corr = base_r - base_s
    both_fin = np.isfinite(base_r) & np.isfinite(base_s)
    allowed = beams.valid[None, :] & ((both_fin & (np.abs(np.where(both_fin, corr, 0)) <=
                                                   GEOMETRY_TOL_M))
                                      | (~np.isfinite(base_r) & ~np.isfinite(base_s)))
    z_before = np.where(both_fin, zs_all + np.where(both_fin, corr, 0.0), zs_all)
    rmax = ctx_real.obs.range_max
    n_p = ri.size
    folds = np.array_split(np.arange(n_p), max(2, min(n_folds, n_p // 5)))
    per_fold, ll_b_all, ll_a_all, rb_all, ra_all, scan_rmse = [], [], [], [], [], []
    predictions = {}
    b = _cast(ctx_real, cmp.sim_model, ri)
    # a simulator-only ray drop is undone by re-casting the beams the simulator dropped
    recast_drops = cmp.sim_model.raydrop is not None
    for k, test in enumerate(folds):
        train = np.concatenate([f for i, f in enumerate(folds) if i != k])
        rm = _refit(ctx_real, cmp.real_model, ri[train])
        a = _cast(ctx_real, rm, ri)
        # the differences as the map's difference with and without them, added to the
        # simulator's ranges; where a return appears or vanishes, the re-cast beam itself
        fin = (np.isfinite(a["za"]) & np.isfinite(b["za"]) & np.isfinite(z_before)
               & (a["pa"] == 1.0))
        za = np.where(fin, z_before + (a["za"] - b["za"]), a["za"])
        zb = np.where(fin, z_before + (a["zb"] - b["zb"]), a["zb"])
        same = (a["za"] == b["za"]) & (a["zb"] == b["zb"]) & (a["pa"] == 1.0)
        keep = same & ~(recast_drops & np.isfinite(b["za"]) & ~np.isfinite(z_before))
        za = np.where(keep, z_before, za)
        zb = np.where(keep, z_before, zb)
        pa = a["pa"]
        rd = None
        if cmp.real_model.raydrop:  # refitted on the training scans of the real recording
            _, rd = fit_raydrop(ctx_real, ri[train])
        predictions[k] = (za, zb, pa)
        m_tr = allowed[train]
        nb = _nuisance(zr[train][m_tr], z_before[train][m_tr], np.isfinite(z_before[train])
                       [m_tr])
        zn = _nearest(zr, za, zb)
        na = _nuisance(zr[train][m_tr], zn[train][m_tr], np.isfinite(zn[train])[m_tr])
        m_te = allowed[test]
        ll_b = _beam_ll(zr[test], z_before[test], z_before[test], np.ones_like(zr[test]),
                        nb[2], nb[0], nb[1], nb[3], rmax)[m_te]
        if rd is not None:
            inc_deg = np.degrees(np.nan_to_num(a["incidence"][test], nan=0.0))
            pd = drop_probability(inc_deg, rd["eps"], rd["incidence_deg"], rd["width_deg"])
        else:
            pd = np.clip(np.full(zr[test].shape, na[2]), 1e-6, 1 - 1e-6)
        ll_a = _beam_ll(zr[test], za[test], zb[test], pa[test], pd, na[0], na[1], na[3],
                        rmax)[m_te]
        rb = (zr[test] - z_before[test])[m_te]
        ra = (zr[test] - zn[test])[m_te]
        per_fold.append({"fold": k, "pairs": int(test.size), "beams": int(m_te.sum()),
                         "loglik_before": float(ll_b.mean()), "loglik_after":
                         float(ll_a.mean()), "rmse_before_m": rmse(rb), "rmse_after_m":
                         rmse(ra), "geometric_refit": rm.geometric,
                         "raydrop_refit": rd})
        ll_b_all.append(ll_b)
        ll_a_all.append(ll_a)
        rb_all.append(rb)
        ra_all.append(ra)
        for t in test:
            mt = allowed[t]
            scan_rmse.append((int(t), rmse((zr[t] - z_before[t])[mt]),
                              rmse((zr[t] - zn[t])[mt])))
    llb, lla = np.concatenate(ll_b_all), np.concatenate(ll_a_all)
    rb, ra = np.concatenate(rb_all), np.concatenate(ra_all)
    n_cmp = int(allowed.sum())
    out = {
        "before": {"residual_rmse_m": rmse(rb), "residual_rmse_all_m": rmse(rb, np.inf),
                   "loglik_per_beam": float(llb.mean()), "beams": int(llb.size)},
        "after": {"residual_rmse_m": rmse(ra), "residual_rmse_all_m": rmse(ra, np.inf),
                  "loglik_per_beam": float(lla.mean()), "beams": int(lla.size)},
        "gain_per_beam": float(lla.mean() - llb.mean()),
        "per_fold": per_fold, "folds": len(folds),
        "compared_beams": n_cmp, "paired_beams": int(zr.size),
        "left_out_geometry": int(beams.valid.sum() * n_p - n_cmp),
        "spread": _spread(rb, ra),
        "plot": {"r_before": rb, "r_after": ra, "scan_rmse": np.asarray(scan_rmse),
                 "stamps": ctx_real.obs.stamps[ri]},
    }
    return out


def _spread(rb: np.ndarray, ra: np.ndarray) -> dict:
    def robust(r):
        r = r[np.isfinite(r) & (np.abs(r) < 0.5)]
        return float(1.4826 * np.median(np.abs(r - np.median(r)))) if r.size else float("nan")

    return {"pair_residual_sigma_before_m": robust(rb), "pair_residual_sigma_after_m":
            robust(ra)}


def _refit(ctx: Context, model: Model, idx: np.ndarray) -> Model:
    """The model's geometric effects refitted on the real scans ``idx`` (held out)."""
    if not model.geometric:
        return model
    m = fit_geometric(ctx, model, list(model.geometric), idx)
    m.specular, m.raydrop = list(model.specular), model.raydrop
    return m
