"""diagnosis.json content, report.md, figures and the replayable profile.yaml."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import effects as fx
from .locate import where_for


def finding_dict(c, loc: dict) -> dict:
    params = {k: v for k, v in c.params.items() if k not in ("eps", "nominal_sigma_m")}
    return {"effect": c.name, "parameters": params, "uncertainty": c.uncertainty,
            "where": getattr(c, "where", None) or where_for(c.name, loc),
            "heldout_gain_per_beam": c.gain_per_beam,
            "heldout_gain_per_fold": list(c.gains),
            "residual_rmse_before_m": c.rmse_before, "residual_rmse_after_m": c.rmse_after,
            "explained_share": c.explained_share,
            "explanation": fx.explanation(c.name, c.params)}


def rejected_dict(c) -> dict:
    params = {k: v for k, v in c.params.items() if k != "eps"}
    return {"effect": c.name, "parameters": params, "heldout_gain_per_beam": c.gain_per_beam,
            "heldout_gain_per_fold": list(c.gains), "reason": c.reason}


def profile(findings: list, source: str) -> dict:
    eff = {}
    for f in findings:
        p = dict(f["parameters"])
        eff[f["effect"]] = fx.profile_section(f["effect"], p, f["uncertainty"])
    return {"note": f"effects found by mcl diagnose in {source}", "effects": eff}


def write_profile(doc: dict, path: Path) -> None:
    import yaml

    def plain(v):
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, (np.floating, float)):
            return float(v)
        if isinstance(v, np.integer):
            return int(v)
        return v

    path.write_text(yaml.safe_dump(plain(doc), sort_keys=False))


def figures(out: Path, table: dict, r_before: np.ndarray, r_after: np.ndarray, omap, loc: dict,
            poses: np.ndarray, n_scans: int, n_beams: int, findings: list = ()) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plotting import map_rgb

    names = []
    img = np.clip(table["residual"].reshape(n_scans, n_beams), -0.3, 0.3)
    fig, ax = plt.subplots(figsize=(8, 5))
    im = ax.imshow(img, aspect="auto", cmap="coolwarm", vmin=-0.3, vmax=0.3,
                   interpolation="nearest")
    ax.set_xlabel("beam")
    ax.set_ylabel("scan index")
    ax.set_title("residual z_real - z_sim (m), before")
    fig.colorbar(im, ax=ax)
    fig.savefig(out / "residual_image.png", dpi=90)
    plt.close(fig)
    names.append("residual_image.png")
    fig, ax = plt.subplots(figsize=(6, 4))
    bins = np.linspace(-0.15, 0.15, 121)
    for r, lab in ((r_before, "before"), (r_after, "after")):
        fin = r[np.isfinite(r)]
        if fin.size:
            ax.hist(np.clip(fin, -0.15, 0.15), bins=bins, histtype="step", label=lab,
                    density=True)
    ax.set_xlabel("residual (m)")
    ax.legend()
    fig.savefig(out / "residual_hist.png", dpi=90)
    plt.close(fig)
    names.append("residual_hist.png")
    fig, ax = plt.subplots(figsize=(8, 6))
    x0, x1, y0, y1 = omap.extent()
    ax.imshow(map_rgb(omap.data), origin="lower", extent=(x0, x1, y0, y1))
    ax.plot(poses[:, 0], poses[:, 1], "b-", lw=0.8)
    rel = table["reliable"] & ~table["real_no_return"]
    r = table["residual"][rel]
    xy = table["real_xy"][rel]
    bad = (~np.isfinite(r)) | (np.abs(np.nan_to_num(r, nan=1.0)) > loc["outlier_threshold_m"])
    sel = np.flatnonzero(bad)
    if sel.size > 20000:
        sel = sel[np.linspace(0, sel.size - 1, 20000).astype(int)]
    ax.plot(xy[sel, 0], xy[sel, 1], "r.", ms=1, alpha=0.3)
    for c in loc["world_cells"]:
        cx, cy = c["cell_min_xy"]
        s = c["cell_size_m"]
        ax.add_patch(matplotlib.patches.Rectangle((cx, cy), s, s, fill=False, ec="m", lw=1.5))
    from .specular import draw_segments

    draw_segments(ax, findings)  # fitted mirror (cyan) and glass (green) segments
    from .clutter import draw_regions

    draw_regions(ax, findings)  # unmapped-object regions (orange: persistent, purple: moving)
    ax.set_title("real end points that disagree (red), worst cells (magenta)")
    ax.set_aspect("equal")
    fig.savefig(out / "mismatch_map.png", dpi=90)
    plt.close(fig)
    names.append("mismatch_map.png")
    return names


def markdown(doc: dict, figs: list[str]) -> str:
    lines = ["# Sim-vs-real diagnosis", "", f"Recording: `{doc['recording']}`  ",
             f"Map: `{doc['map']}`  ", f"Poses: {doc['poses_source']}  ",
             f"Scans: {doc['scans']}, beams per scan: {doc['beams_per_scan']}", ""]
    fb, fa = doc["fit"]["before"], doc["fit"]["after"]
    lines += ["## Fit", "", "| | before | after |", "|---|---|---|",
              f"| residual RMSE (m) | {fb['residual_rmse_m']:.4f} | {fa['residual_rmse_m']:.4f} |",
              f"| log-likelihood per beam | {fb['loglik_per_beam']:.4f} | "
              f"{fa['loglik_per_beam']:.4f} |", ""]
    lines += ["## Findings", ""]
    if not doc["findings"]:
        lines.append("Nothing significant is missing from the simulation.")
    for f in doc["findings"]:
        ps = ", ".join(f"{k} = {_fmt(v)} ± {_fmt(f['uncertainty'].get(k, float('nan')))}"
                       if k in f["uncertainty"] else f"{k} = {_fmt(v)}"
                       for k, v in f["parameters"].items()
                       if k != "where")  # unmapped-object regions: see where / the figures
        lines += [f"### {f['effect']}", "", f["explanation"], "", f"- parameters: {ps}",
                  f"- held-out gain: {f['heldout_gain_per_beam']:.4f} nats/beam",
                  f"- residual RMSE {f['residual_rmse_before_m']:.4f} -> "
                  f"{f['residual_rmse_after_m']:.4f} m, explained share "
                  f"{f['explained_share']:.0%}", f"- where: {f['where'].get('look_at', '')}", ""]
    lines += ["## Rejected candidates", ""]
    for r in doc["rejected"]:
        lines.append(f"- {r['effect']}: {r['reason']}")
    lines += ["", "## Notes", ""] + [f"- {n}" for n in doc["notes"]] + [""]
    lines += ["## Figures", ""] + [f"![{n}]({n})" for n in figs] + [""]
    lines += [f"Replay: `mcl simulate SCENE --effects {doc['profile']}`", ""]
    return "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.5g}"
    return str(v)
