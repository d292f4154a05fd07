"""Where the mismatch concentrates: world cells, sensor bearing sectors, time and motion.

Each summary is of |r| (robust: residuals over 0.5 m count as 0.5 m) of the reliable beams,
with the share of beams whose residual exceeds ``3 sigma``; places are reported only when they
stand out from the rest (a person can go and look at them).
"""

from __future__ import annotations

import math

import numpy as np


def _stats(r: np.ndarray, thr: float) -> dict:
    a = np.minimum(np.abs(r[np.isfinite(r)]), 0.5)
    n = int(r.size)
    if n == 0:
        return {"beams": 0}
    bad = (~np.isfinite(r)) | (np.abs(np.nan_to_num(r, nan=1.0)) > thr)
    return {"beams": n, "rmse_m": float(np.sqrt(np.mean(a ** 2))) if a.size else None,
            "mean_m": float(np.mean(np.clip(r[np.isfinite(r)], -0.5, 0.5))) if a.size else None,
            "outlier_share": float(bad.mean())}


def locate(table: dict, sigma: float, cell_m: float = 0.5, n_sectors: int = 12,
           top: int = 5) -> dict:
    """Summaries in three frames from a residual table (see residuals.residual_table) that
    carries a boolean ``reliable`` column."""
    thr = max(3.0 * sigma, 0.03)
    rel = table["reliable"] & ~table["real_no_return"]
    r = table["residual"][rel]
    overall = _stats(r, thr)
    base_share = overall.get("outlier_share", 0.0)
    # world: cells of the real end points
    xy = table["real_xy"][rel]
    key = np.floor(xy / cell_m).astype(np.int64)
    world = []
    if r.size:
        bad = (~np.isfinite(r)) | (np.abs(np.nan_to_num(r, nan=1.0)) > thr)
        uniq, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        inv = inv.reshape(-1)
        nbad = np.bincount(inv, weights=bad.astype(float))
        scans = table["scan"][rel]
        share = nbad / counts
        order = np.argsort(-(nbad * (share - base_share)))
        for i in order[:top]:
            if counts[i] < 30 or share[i] < max(3 * base_share, 0.1):
                continue
            sel = inv == i
            world.append({"cell_min_xy": (uniq[i] * cell_m).tolist(), "cell_size_m": cell_m,
                          "beams": int(counts[i]), "outlier_share": float(share[i]),
                          "scans_seen": int(np.unique(scans[sel]).size),
                          "mean_residual_m": float(np.nanmean(np.clip(r[sel], -0.5, 0.5)))})
    # bearing sectors
    b = table["bearing"][rel]
    edges = np.linspace(-math.pi, math.pi, n_sectors + 1)
    sectors = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (b >= lo) & (b < hi)
        if sel.any():
            sectors.append({"bearing_deg": [round(math.degrees(lo)), round(math.degrees(hi))],
                            **_stats(r[sel], thr)})
    # motion
    w = np.abs(table["turn_rate"][rel])
    v = table["speed"][rel]
    motion = []
    for name, arr, bins in (("turn_rate_rad_s", w, (0.0, 0.05, 0.3, 10.0)),
                            ("speed_m_s", v, (0.0, 0.05, 0.3, 10.0))):
        for lo, hi in zip(bins[:-1], bins[1:]):
            sel = (arr >= lo) & (arr < hi)
            if sel.sum() >= 30:
                motion.append({"quantity": name, "range": [lo, hi], **_stats(r[sel], thr)})
    # range
    zs = table["z_sim"][rel]
    ranges = []
    for lo, hi in ((0, 2), (2, 4), (4, 8), (8, 1e3)):
        sel = (zs >= lo) & (zs < hi)
        if sel.sum() >= 30:
            ranges.append({"sim_range_m": [lo, hi], **_stats(r[sel], thr)})
    inc = np.degrees(np.nan_to_num(table["incidence_rad"], nan=0.0))
    drops = []
    dsel = ~table["sim_no_return"]
    for lo in range(0, 90, 15):
        sel = dsel & (inc >= lo) & (inc < lo + 15)
        if sel.sum() >= 30:
            drops.append({"incidence_deg": [lo, lo + 15], "beams": int(sel.sum()),
                          "real_no_return_share": float(table["real_no_return"][sel].mean())})
    return {"overall": overall, "world_cells": world, "bearing_sectors": sectors,
            "motion": motion, "range": ranges, "no_return_by_incidence": drops,
            "outlier_threshold_m": thr}


def where_for(name: str, loc: dict) -> dict:
    """The places a finding of effect ``name`` shows in."""
    if name in ("latency", "motion_distortion"):
        return {"frame": "time/motion", "motion": loc["motion"],
                "look_at": "scans taken while turning or driving; still scans agree"}
    if name == "mount_offset":
        return {"frame": "sensor", "bearing_sectors": loc["bearing_sectors"],
                "motion": loc["motion"], "look_at": "every scan (rotated/shifted); grows "
                "with range and in turns"}
    if name == "range_bias":
        return {"frame": "sensor range", "range": loc["range"],
                "look_at": "all hit beams; the residual grows linearly with range"}
    if name == "raydrop":
        return {"frame": "world/incidence", "no_return_by_incidence": loc[
            "no_return_by_incidence"], "look_at": "surfaces seen at grazing incidence"}
    return {"frame": "everywhere", "overall": loc["overall"]}
