"""Figures of the mirror stage (matplotlib imported lazily, Figure + Agg canvas: no pyplot).

* :func:`plot_mirror_map`: the map with the mirror estimates, their 2-sigma ellipses and the
  path (like Fig. 6 of the paper);
* :func:`plot_scan`: one scan with the mirror-image beams coloured apart from the rest (like
  its Fig. 7.2), the tracked mirrors and, for the folded beams, where the stage put them.

The map comes as plain arrays (an RGB image with row 0 at the bottom and its extent), so this
module does not need the localizer.

Ellipses: a mirror's (alpha, rho) covariance says how far the line may lie across itself; at
each endpoint the 2-sigma ellipse has that across-line extent (sqrt(s^2 P_aa - 2 s P_ar +
P_rr) at the endpoint's coordinate s along the line) and, along the line, the endpoint's own
spread (``end_sigma``, default 2 cm: the endpoints are not in the EKF state).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

DPI = 150
TRUE_COLOUR = "tab:green"
EST_COLOUR = "tab:red"
MIRROR_BEAM_COLOUR = "tab:red"
OTHER_BEAM_COLOUR = "tab:blue"


def figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _cov(m) -> np.ndarray | None:
    c = m.get("cov")
    if c is None:
        return None
    c = np.asarray(c, dtype=float)
    return c if c.shape == (2, 2) and np.all(np.isfinite(c)) else None


def end_ellipse(m: dict, end: str, n_sigma: float = 2.0, end_sigma: float = 0.02):
    """(centre (2,), width, height, angle_deg) of the n-sigma ellipse at endpoint ``end``."""
    p = np.asarray(m[end], dtype=float)
    q = np.asarray(m["p2" if end == "p1" else "p1"], dtype=float)
    a = float(m.get("alpha", math.atan2(*(q - p)[::-1]) + math.pi / 2))
    cov = _cov(m)
    t = np.array([-math.sin(a), math.cos(a)])
    s = float(p @ t)
    if cov is None:
        across = 0.0
    else:
        across = math.sqrt(max(s * s * cov[0, 0] - 2 * s * cov[0, 1] + cov[1, 1], 0.0))
    ang = math.degrees(math.atan2(t[1], t[0]))
    return p, 2 * n_sigma * end_sigma, 2 * n_sigma * across, ang


def draw_mirrors(ax, mirrors: list, truth: list | None = None, ellipses: bool = True,
                 label: str = "mirror estimate", unconfirmed: bool = True) -> None:
    """Draw mirror estimates (dicts with p1, p2, cov, confirmed) and the true mirrors."""
    from matplotlib.patches import Ellipse

    if truth:
        for k, m in enumerate(truth):
            p1, p2 = np.asarray(m["p1"], float), np.asarray(m["p2"], float)
            ax.plot([p1[0], p2[0]], [p1[1], p2[1]], color=TRUE_COLOUR, lw=5, alpha=0.45,
                    solid_capstyle="butt", label="true mirror" if k == 0 else None, zorder=3)
    first = True
    for m in mirrors:
        conf = bool(m.get("confirmed", True))
        if not conf and not unconfirmed:
            continue
        p1, p2 = np.asarray(m["p1"], float), np.asarray(m["p2"], float)
        ax.plot([p1[0], p2[0]], [p1[1], p2[1]], color=EST_COLOUR, lw=1.6,
                ls="-" if conf else ":", label=label if first else None, zorder=4)
        ax.plot([p1[0], p2[0]], [p1[1], p2[1]], "o", color=EST_COLOUR, ms=2.5, zorder=4)
        first = False
        if ellipses and _cov(m) is not None:
            for end in ("p1", "p2"):
                c, w, h, ang = end_ellipse(m, end)
                ax.add_patch(Ellipse(c, w, h, angle=ang, fill=False, ec=EST_COLOUR, lw=0.8,
                                     zorder=5))


def plot_mirror_map(path, image: np.ndarray, extent, mirrors: list, trajectory=None,
                    truth_mirrors: list | None = None, reference=None, title: str = "",
                    ax=None):
    """The map (RGB image (h, w, 3), row 0 at the bottom; extent (xmin, xmax, ymin, ymax))
    with the mirror estimates and their 2-sigma ellipses, the true mirrors (if given) and the
    path (n, 2+); saved as PNG at ``path`` (or drawn into ``ax``, then ``path`` is unused)."""
    own = ax is None
    if own:
        fig = figure(7.0, 5.5)
        ax = fig.add_subplot(1, 1, 1)
    ax.imshow(image, origin="lower", extent=extent, interpolation="nearest")
    if reference is not None and len(reference):
        ref = np.asarray(reference, float)
        ax.plot(ref[:, 0], ref[:, 1], color="0.5", lw=1.0, ls="--", label="ground truth")
    if trajectory is not None and len(trajectory):
        tr = np.asarray(trajectory, float)
        ax.plot(tr[:, 0], tr[:, 1], color="tab:blue", lw=1.0, label="path")
    draw_mirrors(ax, mirrors, truth_mirrors)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(loc="best", fontsize=7)
    if own:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=DPI)
        return Path(path)
    return ax


def plot_scan(path, ranges, ranges_out, bearings, laser_xy, pose, mirrors: list | None = None,
              mirror_truth: np.ndarray | None = None, image=None, extent=None, title: str = "",
              ax=None):
    """One scan in the map frame: beams the stage folded (or, with ``mirror_truth`` (n,)
    bool, the true mirror-image beams) in red, the rest in blue, the folded returns where the
    stage put them (black crosses), the robot and the mirrors."""
    r = np.asarray(ranges, float)
    ro = np.asarray(ranges_out, float)
    b = np.asarray(bearings, float)
    pose = np.asarray(pose, float)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    lx = pose[0] + c * laser_xy[0] - s * laser_xy[1]
    ly = pose[1] + s * laser_xy[0] + c * laser_xy[1]
    ang = pose[2] + b
    ok = np.isfinite(r) & (r > 0)
    px, py = lx + r * np.cos(ang), ly + r * np.sin(ang)
    changed = ~((ro == r) | (np.isnan(ro) & np.isnan(r)))
    mirror = changed if mirror_truth is None else np.asarray(mirror_truth, bool)
    own = ax is None
    if own:
        fig = figure(6.0, 5.5)
        ax = fig.add_subplot(1, 1, 1)
    if image is not None and extent is not None:
        ax.imshow(image, origin="lower", extent=extent, interpolation="nearest", alpha=0.6)
    for sel, col, lab in ((ok & ~mirror, OTHER_BEAM_COLOUR, "returns"),
                          (ok & mirror, MIRROR_BEAM_COLOUR, "mirror-image returns")):
        if sel.any():
            ax.plot(px[sel], py[sel], ".", ms=3, color=col, label=f"{lab} ({int(sel.sum())})")
    okf = changed & np.isfinite(ro)
    if okf.any():
        ax.plot(lx + ro[okf] * np.cos(ang[okf]), ly + ro[okf] * np.sin(ang[okf]), "x",
                ms=3, color="k", lw=0.6, label=f"folded ({int(changed.sum())})")
    ax.plot([lx], [ly], "^", color="tab:orange", ms=7, label="laser")
    if mirrors:
        draw_mirrors(ax, mirrors, None, ellipses=False, label="tracked mirror")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(loc="best", fontsize=7)
    if own:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=DPI)
        return Path(path)
    return ax
