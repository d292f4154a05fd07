"""Every figure of the diagnosis: the residual image and histogram and the mismatch map
(:func:`figures`), the specular end points before / after (:func:`specular_figure`), mixed
pixels and unmapped objects (:func:`clutter_figure`). Matplotlib is imported inside the
functions (the Agg backend), so the library imports without it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plotting import map_rgb
from .clutter.mixed_pixels import FAN_SPAN
from .segments import MAT


def figures(out: Path, table: dict, r_before: np.ndarray, r_after: np.ndarray, omap, loc: dict,
            poses: np.ndarray, n_scans: int, n_beams: int, findings: list = ()) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    draw_segments(ax, findings)  # fitted mirror (cyan) and glass (green) segments
    draw_regions(ax, findings)  # unmapped-object regions (orange: persistent, purple: moving)
    ax.set_title("real end points that disagree (red), worst cells (magenta)")
    ax.set_aspect("equal")
    fig.savefig(out / "mismatch_map.png", dpi=90)
    plt.close(fig)
    names.append("mismatch_map.png")
    return names


def specular_figure(out, data: dict | None, omap) -> list[str]:
    """``specular.png``: real end points and simulated ones without (left) and with (right)
    the fitted mirror / glass segments, which are drawn (unfolded: a reflected beam's end
    point lies on the line of its whole path, behind the mirror)."""
    if not data:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = np.vstack([data["real"], *[np.array([s["p1"], s["p2"]]) for s in data["segments"]]])
    lo, hi = pts.min(0) - 0.5, pts.max(0) + 0.5
    x0, x1, y0, y1 = omap.extent()
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), sharex=True, sharey=True)
    for ax, key, title in ((axes[0], "before", "before: simulated in the map"),
                           (axes[1], "after", "after: with the fitted segments")):
        ax.imshow(map_rgb(omap.data), origin="lower", extent=(x0, x1, y0, y1))
        for s in data["segments"]:
            col = "c" if s["kind"] == "mirror" else "g"
            ax.plot([s["p1"][0], s["p2"][0]], [s["p1"][1], s["p2"][1]], "-", color=col, lw=2.5,
                    alpha=0.8, zorder=5, label=f"fitted {s['kind']}")
        ax.plot(data["real"][:, 0], data["real"][:, 1], "k.", ms=3, alpha=0.3, zorder=3,
                label="real end points")
        ax.plot(data[key][:, 0], data[key][:, 1], "r." if key == "before" else "b.", ms=1.5,
                alpha=0.5, zorder=4, label="simulated end points")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(title)
    handles, labels = axes[1].get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    axes[1].legend(uniq.values(), uniq.keys(), loc="best", fontsize=8, markerscale=6)
    fig.tight_layout()
    fig.savefig(out / "specular.png", dpi=90)
    plt.close(fig)
    return ["specular.png"]


def clutter_figure(out, data: dict | None, omap) -> list[str]:
    """``clutter.png``: where the real range of the beams next to a depth edge lies between the
    two surfaces, against the beam's distance to the edge, with what a thin beam (before) and
    the fitted footprint (after) predict; and the short-return end points with the fitted
    unmapped-object regions on the map."""
    if not data:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(data)
    fig, axes = plt.subplots(1, n, figsize=(6 * n, 4.5), squeeze=False)
    axes = axes[0]
    i = 0
    if "mixed_pixels" in data:
        ax = axes[i]
        i += 1
        d = data["mixed_pixels"]
        bins = np.linspace(0.0, FAN_SPAN, 14)
        mid = 0.5 * (bins[:-1] + bins[1:])
        k = np.digitize(d["d"], bins) - 1
        for key, style, lab in (("between", "ko-", "real"), ("p0", "b--", "thin beam (before)"),
                                ("p1", "r-", f"footprint +-{d['w']:.2f} spacings (after)")):
            v = np.asarray(d[key], dtype=np.float64)
            m = [np.mean(v[k == j]) if np.any(k == j) else np.nan for j in range(mid.size)]
            ax.plot(mid, m, style, lw=1.5, label=lab)
        ax.set_xlabel("beam to the simulated depth edge (beam spacings)")
        ax.set_ylabel("share of beams returning between the two surfaces")
        ax.set_title("mixed pixels")
        ax.legend(fontsize=8)
    if "unmapped_objects" in data:
        ax = axes[i]
        d = data["unmapped_objects"]
        x0, x1, y0, y1 = omap.extent()
        ax.imshow(map_rgb(omap.data), origin="lower", extent=(x0, x1, y0, y1))
        pts = d["short_xy"]
        if len(pts) > 20000:
            pts = pts[np.linspace(0, len(pts) - 1, 20000).astype(int)]
        ax.plot(pts[:, 0], pts[:, 1], "r.", ms=1, alpha=0.3, label="short returns")
        _draw_regions(ax, d["regions"])
        if d["regions"]:
            cs = np.array([c for r in d["regions"] for c in r["corners"]])
            lo, hi = np.minimum(cs.min(0), pts.min(0) if len(pts) else cs.min(0)) - 1.0, \
                np.maximum(cs.max(0), pts.max(0) if len(pts) else cs.max(0)) + 1.0
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title("unmapped objects: persistent (orange), moving (purple)")
    fig.tight_layout()
    fig.savefig(out / "clutter.png", dpi=90)
    plt.close(fig)
    return ["clutter.png"]


def draw_segments(ax, findings: list) -> None:
    """The fitted mirror (cyan) and glass (green) segments on a map axis."""
    for f in findings:
        if f["effect"] not in MAT:
            continue
        col = "c" if f["effect"] == "mirror" else "g"
        for s in f["parameters"]["segments"]:
            ax.plot([s[0], s[2]], [s[1], s[3]], "-", color=col, lw=2.5)


def _draw_regions(ax, regions: list) -> None:
    from matplotlib.patches import Polygon

    for r in regions:
        col = "tab:orange" if r["persistent"] else "tab:purple"
        ax.add_patch(Polygon(r["corners"], closed=True, fill=False, ec=col, lw=2,
                             ls="-" if r["persistent"] else "--"))


def draw_regions(ax, findings: list) -> None:
    """The fitted unmapped-object regions on a map axis."""
    for f in findings:
        if f["effect"] == "unmapped_objects":
            _draw_regions(ax, f["parameters"].get("where", []))
