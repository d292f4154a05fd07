"""PNG plots of trajectories over an occupancy map, and of pose errors over time.

matplotlib is imported inside the functions only, and figures are drawn with
``matplotlib.figure.Figure`` on a ``FigureCanvasAgg``: no pyplot, no backend switch, no change
of rcParams, so this is safe in headless runs and alongside other matplotlib users.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .errors import TrajectoryError
from .maps import FREE, OCCUPIED, OccupancyMap
from .trajectory import Trajectory

__all__ = ["plot_trajectory", "plot_errors", "map_rgb"]

DPI = 150
_FREE_RGB = (255, 255, 255)
_OCC_RGB = (0, 0, 0)
_UNKNOWN_RGB = (205, 205, 205)  # map_server's unknown grey
_EXTRA_COLOURS = ("tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
                  "tab:cyan", "tab:red", "tab:gray")


def map_rgb(data: np.ndarray) -> np.ndarray:
    """RGB image (h, w, 3) uint8 of an int8 occupancy grid: free white, occupied black, anything
    else (unknown, intermediate values) grey. Row 0 stays row 0 (the bottom of the map)."""
    data = np.asarray(data)
    img = np.empty(data.shape + (3,), dtype=np.uint8)
    img[...] = _UNKNOWN_RGB
    img[data == FREE] = _FREE_RGB
    img[data == OCCUPIED] = _OCC_RGB
    return img


def _as_xy(obj, name: str) -> np.ndarray:
    """(n, 2) float positions of a Trajectory or an (n, 2) / (n, 3) array (NaN rows allowed)."""
    if isinstance(obj, Trajectory):
        return np.asarray(obj.poses[:, :2], dtype=np.float64)
    try:
        a = np.asarray(obj, dtype=np.float64)
    except (TypeError, ValueError):
        raise TrajectoryError(f"plot: {name} must be a numeric (n, 2) or (n, 3) array") from None
    if a.size == 0:
        return np.zeros((0, 2))
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise TrajectoryError(
            f"plot: {name} must have shape (n, 2) or (n, 3), got {a.shape}"
        )
    return a[:, :2]


def _bbox(points: list[np.ndarray]) -> tuple[float, float, float, float] | None:
    finite = [p[np.isfinite(p).all(axis=1)] for p in points if p.size]
    finite = [p for p in finite if p.size]
    if not finite:
        return None
    allp = np.concatenate(finite)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def _map_bbox(omap: OccupancyMap) -> tuple[float, float, float, float]:
    """Axis-aligned map-frame bbox of the (possibly rotated) grid."""
    corners = omap.grid_to_world(np.array([[0.0, 0.0], [omap.width, 0.0],
                                           [0.0, omap.height], [omap.width, omap.height]]))
    return (float(corners[:, 0].min()), float(corners[:, 0].max()),
            float(corners[:, 1].min()), float(corners[:, 1].max()))


def _view_limits(map_box, path_box, margin_m: float | None = None, crop_ratio: float = 1.5):
    """Axis limits (xmin, xmax, ymin, ymax) and whether they crop the map.

    The view is the paths' bbox plus a margin (10 % of its size, at least 1 m) when the map is
    more than ``crop_ratio`` times wider or taller than that; otherwise the whole map (grown to
    include paths that leave it)."""
    if path_box is None:
        return map_box, False
    w, h = path_box[1] - path_box[0], path_box[3] - path_box[2]
    m = max(1.0, 0.1 * max(w, h)) if margin_m is None else float(margin_m)
    crop = (path_box[0] - m, path_box[1] + m, path_box[2] - m, path_box[3] + m)
    mw, mh = map_box[1] - map_box[0], map_box[3] - map_box[2]
    cw, ch = crop[1] - crop[0], crop[3] - crop[2]
    if mw > crop_ratio * cw or mh > crop_ratio * ch:
        return crop, True
    pad = 0.02 * max(mw, mh)
    view = (min(map_box[0], path_box[0] - pad), max(map_box[1], path_box[1] + pad),
            min(map_box[2], path_box[2] - pad), max(map_box[3], path_box[3] + pad))
    return view, False


def _prepare_path(path: str | os.PathLike) -> Path:
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise TrajectoryError(f"cannot create the folder for plot {path}: {e.strerror or e}"
                              ) from None
    return path


def _save(fig, path: Path) -> Path:
    try:
        fig.savefig(path, dpi=DPI, format="png")
    except OSError as e:
        raise TrajectoryError(f"cannot write plot {path}: {e.strerror or e}") from None
    return path


def _new_figure(width_in: float, height_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_trajectory(omap: OccupancyMap, estimate, path: str | os.PathLike, reference=None,
                    title: str = "", extra_paths: dict | None = None,
                    status=None) -> Path:
    """Draw ``estimate`` (and ``reference``, and any ``extra_paths``) over ``omap``; save a PNG.

    ``estimate``/``reference``/``extra_paths`` values: a Trajectory or an (n, 2) / (n, 3) array
    of map-frame positions (yaw ignored; NaN rows break the line). The map is drawn in metres at
    its true extent (``omap.extent()``, rotated by the origin yaw when that is not 0): free
    white, occupied black, unknown grey, equal aspect. The estimate's first and last poses are
    marked. When the map is much larger than the paths the view is cropped to their bbox plus a
    margin. ``status``: per estimate pose its health status (ok | uncertain | lost, as
    ``Estimate.health.status``); given, the estimate is drawn coloured by it. Returns the PNG
    path (parent folders are created).
    """
    if not isinstance(omap, OccupancyMap):
        raise TrajectoryError("plot_trajectory: omap must be an mcl.maps.OccupancyMap")
    est = _as_xy(estimate, "estimate")
    ref = None if reference is None else _as_xy(reference, "reference")
    extras = {str(k): _as_xy(v, f"extra path '{k}'") for k, v in (extra_paths or {}).items()}
    path = _prepare_path(path)

    from matplotlib.transforms import Affine2D

    map_box = _map_bbox(omap)
    path_box = _bbox([est] + ([ref] if ref is not None else []) + list(extras.values()))
    view, cropped = _view_limits(map_box, path_box)

    vw, vh = view[1] - view[0], view[3] - view[2]
    aspect = vh / vw if vw > 0 and vh > 0 else 1.0
    width_in = 8.0
    fig = _new_figure(width_in, min(max(width_in * aspect, 3.0), 12.0) + 0.8)
    ax = fig.add_subplot()

    ox, oy, oyaw = omap.origin
    res = omap.resolution
    if abs(oyaw) < 1e-12:
        data = omap.data
        ix0, iy0 = 0, 0
        if cropped:  # draw only the cells in view: keeps big maps fast
            ix0 = max(0, int(math.floor((view[0] - ox) / res)))
            ix1 = min(omap.width, int(math.ceil((view[1] - ox) / res)))
            iy0 = max(0, int(math.floor((view[2] - oy) / res)))
            iy1 = min(omap.height, int(math.ceil((view[3] - oy) / res)))
            data = data[iy0:iy1, ix0:ix1] if ix1 > ix0 and iy1 > iy0 else data[:0, :0]
        if data.size:
            h, w = data.shape
            ext = (ox + ix0 * res, ox + (ix0 + w) * res, oy + iy0 * res, oy + (iy0 + h) * res)
            ax.imshow(map_rgb(data), origin="lower", extent=ext, interpolation="nearest",
                      zorder=0)
    else:
        im = ax.imshow(map_rgb(omap.data), origin="lower", extent=omap.extent(),
                       interpolation="nearest", zorder=0)
        im.set_transform(Affine2D().rotate_around(ox, oy, oyaw) + ax.transData)

    if ref is not None and ref.shape[0]:
        ax.plot(ref[:, 0], ref[:, 1], color="tab:green", lw=1.6, label="reference", zorder=2)
    for (name, xy), colour in zip(extras.items(), _cycle(_EXTRA_COLOURS, len(extras)),
                                  strict=True):
        if xy.shape[0]:
            ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.0, label=name, zorder=3)
    if est.shape[0] and status is not None and len(status) == est.shape[0]:
        _status_path(ax, est, status)
    elif est.shape[0]:
        ax.plot(est[:, 0], est[:, 1], color="tab:blue", lw=1.2, label="estimate", zorder=4)
    if est.shape[0]:
        ok = np.isfinite(est).all(axis=1)
        if ok.any():
            first, last = est[np.argmax(ok)], est[len(ok) - 1 - np.argmax(ok[::-1])]
            ax.plot(*first, marker="o", ms=11, mfc="none", mec="tab:blue", mew=2.0,
                    ls="none", label="start", zorder=5)
            ax.plot(*last, marker="X", ms=9, color="tab:red", mec="white", ls="none",
                    label="end", zorder=5)

    ax.set_xlim(view[0], view[1])
    ax.set_ylim(view[2], view[3])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title)
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(len(handles), 5),
                   fontsize="small", frameon=False)
    return _save(fig, path)


STATUS_COLOURS = {"ok": "tab:blue", "uncertain": "tab:orange", "lost": "tab:red"}


def _status_path(ax, est: np.ndarray, status) -> None:
    """The estimate as line pieces coloured by health status (one legend entry per status)."""
    from matplotlib.collections import LineCollection

    status = np.asarray(status, dtype=object)
    seg = np.stack([est[:-1], est[1:]], axis=1)
    ok = np.isfinite(seg).all(axis=(1, 2))
    for name, colour in STATUS_COLOURS.items():
        sel = ok & (status[1:] == name)
        if not sel.any() and not (status == name).any():
            continue
        label = f"estimate: {name} ({np.count_nonzero(status == name) / len(status):.1%})"
        ax.add_collection(LineCollection(seg[sel], colors=colour, linewidths=1.2 if name ==
                                         "ok" else 1.8, zorder=4, label=label))


def _cycle(colours, n: int) -> list[str]:
    return [colours[i % len(colours)] for i in range(n)]


def plot_errors(stamps, trans_err_m, yaw_err_deg, path: str | os.PathLike,
                fail_m: float = 0.5, fail_deg: float = 10.0, title: str = "") -> Path:
    """Two stacked time series, translation error [m] and heading error [deg], against time
    since the first stamp, with the failure thresholds ``fail_m``/``fail_deg`` drawn as dashed
    lines (also at -fail_deg when the heading errors are signed). Returns the PNG path."""
    try:
        t = np.asarray(stamps, dtype=np.float64).ravel()
        e = np.asarray(trans_err_m, dtype=np.float64).ravel()
        y = np.asarray(yaw_err_deg, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise TrajectoryError("plot_errors: stamps and errors must be numeric arrays") from None
    if not (t.shape == e.shape == y.shape):
        raise TrajectoryError(
            f"plot_errors: stamps, trans_err_m and yaw_err_deg need equal lengths, got "
            f"{t.size}, {e.size} and {y.size}"
        )
    path = _prepare_path(path)
    finite_t = t[np.isfinite(t)]
    t0 = float(finite_t[0]) if finite_t.size else 0.0

    fig = _new_figure(8.0, 5.0)
    ax_t, ax_y = fig.subplots(2, 1, sharex=True)
    rel = t - t0
    ax_t.plot(rel, e, color="tab:blue", lw=1.0)
    ax_t.axhline(fail_m, color="tab:red", ls="--", lw=1.0, label=f"failure {fail_m:g} m")
    ax_t.set_ylabel("translation error [m]")
    ax_t.set_ylim(bottom=0.0)
    ax_t.legend(loc="upper right", fontsize="small")
    ax_y.plot(rel, y, color="tab:purple", lw=1.0)
    ax_y.axhline(fail_deg, color="tab:red", ls="--", lw=1.0, label=f"failure {fail_deg:g} deg")
    if y.size and np.nanmin(y) < 0.0:
        ax_y.axhline(-fail_deg, color="tab:red", ls="--", lw=1.0)
        ax_y.axhline(0.0, color="0.5", lw=0.6)
    else:
        ax_y.set_ylim(bottom=0.0)
    ax_y.set_ylabel("heading error [deg]")
    ax_y.set_xlabel(f"time since first pose [s] (t0 = {t0:.3f})")
    ax_y.legend(loc="upper right", fontsize="small")
    for ax in (ax_t, ax_y):
        ax.grid(True, lw=0.4, alpha=0.5)
    if title:
        fig.suptitle(title)
    return _save(fig, path)
