"""``mcl ab``: the same recording localized with and without the mirror stage, side by side.

    run_ab(recording, map_path, out_dir, gt=None, initial_pose=None, config_path=None)

Both runs use the same config and seed; the only difference is the preprocessing stage
(``mcl.jobs.localize.localize(..., mirror=True / False)``). They run in parallel, in two
processes of a ``ProcessPoolExecutor`` with the ``spawn`` context (numba and OpenBLAS are
not fork-safe), each with half the cores for numba. Output in ``out_dir``:

* ``with_mirror/`` and ``without_mirror/``: what ``mcl localize`` writes (trajectory.tum,
  health.csv, summary.json, config.yaml, trajectory.png, run.mcap unless ``mcap=False``;
  mirrors.json in the first): open both run.mcap files in Foxglove to compare the runs;
* ``ab.json``: ``{"with_mirror": {...}, "without_mirror": {...}, "difference": {...}}``, each
  run with ``ate_m``, ``ate_deg``, ``fail_share`` (null without ground truth),
  ``update_ms_median``, ``mirror_beam_share``, ``lost_share`` (health), the counts and the
  mirror summary;
* ``mirrors_map.png`` (the map, the mirror estimates with their 2-sigma ellipses and both
  paths), ``mirror_scan.png`` (the scan with the most mirror-image beams, those coloured
  apart), ``errors.png`` (with ground truth), and ``report.md`` showing them side by side;
  ``report.html``: the same on one self-contained page with a scan scrubber (mcl.reports.ab).

Without ground truth the difference section still gives the distance between the two
trajectories (mean / max), a cheap check that the stage did no harm on mirror-free data.
"""

from __future__ import annotations

import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ..errors import MclError
from ..jsonutil import jsonable

RUNS = {"with_mirror": True, "without_mirror": False}
METRICS = ("ate_m", "ate_deg", "fail_share", "update_ms_median", "mirror_beam_share",
           "lost_share")


def _init_worker(threads: int) -> None:
    # Cap the worker's numba threads through mcl's own variable: changing NUMBA_NUM_THREADS
    # here is fatal once numba has read it (a kernel compiled later reloads the config and
    # raises "Cannot set NUMBA_NUM_THREADS to a different value ...").
    os.environ.setdefault("MCL_MAX_THREADS", str(max(1, threads)))
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


class _spawnable_main:
    """spawn re-imports the parent's __main__ in each worker from its __file__; a main that
    has no file (a script piped to python, some embedding hosts) would break the pool. Hide
    such a __file__ while the pool starts (the jobs need nothing from __main__)."""

    def __enter__(self):
        import sys

        self.main = sys.modules.get("__main__")
        self.file = getattr(self.main, "__file__", None)
        self.hidden = (self.main is not None and self.file is not None
                       and getattr(self.main, "__spec__", None) is None
                       and not Path(str(self.file)).is_file())
        if self.hidden:
            del self.main.__file__
        return self

    def __exit__(self, *exc) -> None:
        if self.hidden:
            self.main.__file__ = self.file


def _localize_job(recording: str, map_path: str, out_dir: str, config_doc: dict | None,
                  config_path: str | None, initial_pose, gt: str | None, mirror: bool,
                  global_localization: bool, mcap: bool = True) -> dict:
    """One run in a worker process: returns {"summary": ..., "error": str | None}."""
    from ..config import from_dict, load_config
    from ..types import Pose2D
    from .localize import localize

    try:
        config = from_dict(config_doc) if config_doc is not None else load_config(config_path)
        pose = Pose2D(*initial_pose) if initial_pose is not None else None
        res = localize(recording, map_path, out_dir, config=config, initial_pose=pose,
                       global_localization=global_localization, gt=gt, mirror=mirror,
                       config_path=config_path, mcap=mcap)
        return {"summary": res.summary, "error": str(res.error) if res.error else None,
                "kind": type(res.error).__name__ if res.error else None}
    except MclError as e:
        return {"summary": None, "error": str(e), "kind": type(e).__name__}
    except ValueError as e:  # MirrorConfigError from the mirror section
        return {"summary": None, "error": str(e), "kind": "ConfigError"}


def _metrics(summary: dict) -> dict:
    t = summary.get("timing", {})
    out = {"ate_m": summary.get("ate_m"), "ate_deg": summary.get("ate_deg"),
           "fail_share": summary.get("fail_share"),
           "update_ms_median": t.get("update_ms_median"),
           "mirror_beam_share": summary.get("mirror_beam_share", 0.0),
           "preprocess_ms_median": (t.get("stage_ms_median") or {}).get("preprocess"),
           "weigh_ms_median": (t.get("stage_ms_median") or {}).get("weigh"),
           "frames": summary.get("counts", {}).get("frames"),
           "updates": summary.get("counts", {}).get("updates"),
           "preprocessing": summary.get("preprocessing"),
           "lost_share": (summary.get("health") or {}).get("lost_share")}
    if "ate" in summary:
        out["ate_max_m"] = summary["ate"].get("ate_max_m")
        out["time_to_converge_s"] = summary["ate"].get("time_to_converge_s")
    if "final" in summary:
        out["final_converged"] = summary["final"].get("converged")
    if "mirror" in summary:
        m = summary["mirror"]
        out["mirrors_tracked"] = m.get("n_tracks")
        out["mirrors_confirmed"] = m.get("n_confirmed")
        out["stage_ms_median"] = m.get("stage_ms_median")
    return out


def run_ab(recording, map_path, out_dir, gt=None, initial_pose=None, config_path=None,
           config=None, global_localization: bool = False, workers: int = 2,
           progress=None, mcap: bool = True) -> dict:
    """Run both variants (see the module docstring) and write the A/B outputs. ``config``: a
    Config (else ``config_path`` is loaded, else the defaults). ``mcap``: each run also
    writes its ``run.mcap``, as ``mcl localize`` does (``mcl ab --no-mcap``: not). Returns
    the ab.json content.
    Raises MclError when either run cannot start."""
    from ..config import Config, load_config

    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if config is None:
        config = load_config(config_path) if config_path else Config()
    config_doc = config.to_dict()
    # fail early (here, not in a worker) on a bad mirror section
    from ..errors import ConfigError
    from .localize import make_stage

    try:
        make_stage(config, True)
    except ValueError as e:  # MirrorConfigError: a bad mirror section or mirrors file
        raise ConfigError(f"mirror section: {e}") from None
    pose = tuple(float(v) for v in initial_pose) if initial_pose is not None else None
    cores = os.cpu_count() or 2
    threads = max(1, cores // max(1, workers))
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    args = {name: (str(recording), str(map_path), str(out / name), config_doc,
                   str(config_path) if config_path else None, pose,
                   str(gt) if gt is not None else None, mirror, global_localization, mcap)
            for name, mirror in RUNS.items()}
    results: dict[str, dict] = {}
    if workers <= 1:
        for name, a in args.items():
            results[name] = _localize_job(*a)
    else:
        with _spawnable_main(), ProcessPoolExecutor(
                max_workers=min(workers, 2), mp_context=ctx, initializer=_init_worker,
                initargs=(threads,)) as ex:
            futs = {name: ex.submit(_localize_job, *a) for name, a in args.items()}
            for name, f in futs.items():
                results[name] = f.result()
    for name, res in results.items():
        if res["summary"] is None:
            from .. import errors

            cls = getattr(errors, res.get("kind") or "", None)
            cls = cls if isinstance(cls, type) and issubclass(cls, MclError) else MclError
            raise cls(f"{name.replace('_', ' ')} run: {res['error']}")
    ab: dict = {name: _metrics(res["summary"]) for name, res in results.items()}
    for name, res in results.items():
        if res["error"]:
            ab[name]["error"] = res["error"]
    ab["difference"] = _difference(out, ab)
    ab["recording"] = str(recording)
    ab["map"] = str(map_path)
    ab["gt"] = str(gt) if gt is not None else None
    ab["config"] = config_doc
    scrub: dict = {}  # the replayed scans, for report.html's scan scrubber
    figures = _figures(out, recording, map_path, gt, config, ab, scrub)
    ab["figures"] = figures
    ab["wall_s"] = time.perf_counter() - t0
    (out / "ab.json").write_text(json.dumps(jsonable(ab), indent=2, allow_nan=False))
    (out / "report.md").write_text(_report(ab, figures))
    from ..reports import write_ab_html

    write_ab_html(out, jsonable(ab), figures, scrub)
    return jsonable(ab)


def _difference(out: Path, ab: dict) -> dict:
    from ..io.tum import read_tum
    from ..trajectory import associate

    d: dict = {}
    w, wo = ab["with_mirror"], ab["without_mirror"]
    for k in ("ate_m", "ate_deg", "fail_share"):
        if w.get(k) is not None and wo.get(k) is not None:
            d[k] = w[k] - wo[k]
            if k == "ate_m" and wo[k] > 0:
                d["ate_ratio"] = w[k] / wo[k]
    try:
        a = read_tum(out / "with_mirror" / "trajectory.tum")
        b = read_tum(out / "without_mirror" / "trajectory.tum")
        ia, ib = associate(a, b, 1e-3)
        if len(ia):
            e = np.hypot(*(a.poses[ia, :2] - b.poses[ib, :2]).T)
            dy = (a.poses[ia, 2] - b.poses[ib, 2] + math.pi) % (2 * math.pi) - math.pi
            d["trajectory_distance_mean_m"] = float(e.mean())
            d["trajectory_distance_max_m"] = float(e.max())
            d["trajectory_heading_diff_rms_deg"] = float(np.degrees(np.sqrt(np.mean(dy ** 2))))
    except MclError:
        pass
    return d


def _figures(out: Path, recording, map_path, gt, config, ab, scrub: dict | None = None) -> dict:
    """The A/B figures; a figure that cannot be made is left out (with the reason).
    ``scrub``: filled with the replayed scans (see _scan_figure)."""
    from ..io.tum import read_tum
    from ..maps import load_map
    from ..plotting import map_rgb

    figs: dict = {}
    omap = load_map(map_path)
    img = map_rgb(omap.data)
    ext = list(omap.extent())
    mirrors = []
    mfile = out / "with_mirror" / "mirrors.json"
    if mfile.is_file():
        mirrors = json.loads(mfile.read_text())
    paths = {}
    for name in RUNS:
        try:
            paths[name] = read_tum(out / name / "trajectory.tum")
        except MclError:
            pass
    ref = None
    if gt is not None:
        try:
            ref = read_tum(gt)
        except MclError:
            ref = None
    from mirror_pre.plotting import draw_mirrors, figure

    fig = figure(11.0, 5.0)
    axes = fig.subplots(1, 2, sharex=True, sharey=True)
    for ax, name in zip(axes, RUNS):
        ax.imshow(img, origin="lower", extent=ext, interpolation="nearest")
        if ref is not None:
            ax.plot(ref.poses[:, 0], ref.poses[:, 1], color="0.45", lw=1.0, ls="--",
                    label="ground truth")
        if name in paths:
            p = paths[name].poses
            ax.plot(p[:, 0], p[:, 1], color="tab:blue", lw=1.0, label="estimate")
        if name == "with_mirror":
            draw_mirrors(ax, mirrors, None)
        m = ab[name]
        t = name.replace("_", " ")
        if m.get("ate_m") is not None:
            t += f": ATE {m['ate_m']:.3f} m / {m['ate_deg']:.2f} deg, fail {m['fail_share']:.1%}"
        ax.set_title(t, fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.legend(loc="best", fontsize=7)
    axes[0].set_ylabel("y [m]")
    _zoom_to(axes[0], [p.poses for p in paths.values()] + ([ref.poses] if ref else []),
             mirrors, ext)
    fig.savefig(out / "mirrors_map.png", dpi=150)
    figs["mirrors_map"] = "mirrors_map.png"
    try:
        if _scan_figure(out, recording, map_path, config, paths.get("with_mirror"), mirrors,
                        img, ext, scrub):
            figs["mirror_scan"] = "mirror_scan.png"
    except (MclError, ValueError) as e:
        figs["mirror_scan_error"] = str(e)
    if ref is not None and paths:
        figs.update(_error_figure(out, paths, ref))
    return figs


def _zoom_to(ax, paths, mirrors, ext) -> None:
    pts = [np.asarray(p)[:, :2] for p in paths if len(p)]
    pts += [np.array([m["p1"], m["p2"]]) for m in mirrors]
    if not pts:
        return
    a = np.concatenate(pts)
    a = a[np.all(np.isfinite(a), axis=1)]
    if not len(a):
        return
    lo, hi = a.min(axis=0), a.max(axis=0)
    m = max(1.0, 0.1 * float(max(hi - lo)))
    ax.set_xlim(max(ext[0], lo[0] - m), min(ext[1], hi[0] + m))
    ax.set_ylim(max(ext[2], lo[1] - m), min(ext[3], hi[1] + m))


def _scan_figure(out: Path, recording, map_path, config, traj, mirrors, img, ext,
                 scrub: dict | None = None) -> bool:
    """Replay the scans at the with-mirror trajectory through a mirror stage primed with the
    run's mirrors; draw the scan whose folded beams are most. ``scrub``: gets ``bearings``,
    ``laser_xy`` and ``scans`` [(stamp, pose, ranges, ranges out)] of every replayed scan
    (also without a confirmed mirror: then nothing is folded)."""
    if traj is None or len(traj) == 0:
        return False
    from mirror_pre import make_stage
    from mirror_pre.plotting import plot_scan

    from ..beams import base_bearings
    from ..io import open_recording
    from ..likelihood import LikelihoodField
    from ..maps import load_map

    confirmed = [m for m in mirrors if m.get("confirmed")]
    if not confirmed and scrub is None:
        return False
    opts = dict(config.mirror)
    opts.pop("known_mirrors", None)
    prior = out / "with_mirror" / "mirrors.json"
    stage = make_stage({**opts, "known_mirrors": str(prior)}) if confirmed else None
    field = LikelihoodField(load_map(map_path), config.laser) if confirmed else None
    idx = {round(float(t), 6): k for k, t in enumerate(traj.stamps)}
    cov = np.diag([0.02 ** 2, 0.02 ** 2, math.radians(0.5) ** 2])
    best = None
    with open_recording(recording, config.recording) as rec:
        lxy = np.array([rec.laser_mount.x, rec.laser_mount.y])
        for k, f in enumerate(rec.frames()):
            j = idx.get(round(float(f.scan.stamp), 6))
            if j is None or k % 3:
                continue
            r = f.scan.ranges.astype(np.float64)
            b = base_bearings(f.scan, rec.laser_mount)
            pose = traj.poses[j]
            if stage is None:
                ro, rep = r, {"mirror_beams": 0}
            else:
                ro, rep = stage.process(r, b, lxy, pose, cov, field.score_points, f.scan.stamp)
            if scrub is not None:
                scrub.setdefault("bearings", np.asarray(b, np.float64))
                scrub.setdefault("laser_xy", lxy)
                scrub.setdefault("scans", []).append((float(f.scan.stamp), pose.copy(), r,
                                                      np.array(ro, np.float64)))
            if best is None or rep["mirror_beams"] > best[0]:
                best = (rep["mirror_beams"], r, ro, b, pose.copy(), f.scan.stamp)
    if best is None or best[0] == 0:
        return False
    n, r, ro, b, pose, stamp = best
    plot_scan(out / "mirror_scan.png", r, ro, b, lxy, pose, confirmed, image=img, extent=ext,
              title=f"scan at {stamp:.2f} s: {n} mirror-image beams folded (red) "
                    f"onto the mirror (x)")
    return True


def _error_figure(out: Path, paths: dict, ref) -> dict:
    from mirror_pre.plotting import figure

    from ..evaluation import pose_errors

    fig = figure(8.0, 4.5)
    ax_t, ax_y = fig.subplots(2, 1, sharex=True)
    t0 = None
    for name, colour in zip(RUNS, ("tab:red", "tab:blue")):
        if name not in paths:
            continue
        try:
            st, et, ey = pose_errors(paths[name], ref)
        except MclError:
            continue
        t0 = st[0] if t0 is None else t0
        ax_t.plot(st - t0, et, color=colour, lw=0.9, label=name.replace("_", " "))
        ax_y.plot(st - t0, np.degrees(np.abs(ey)), color=colour, lw=0.9)
    ax_t.set_ylabel("translation error [m]")
    ax_y.set_ylabel("|heading error| [deg]")
    ax_y.set_xlabel("time [s]")
    ax_t.legend(fontsize=7)
    for ax in (ax_t, ax_y):
        ax.grid(True, lw=0.4, alpha=0.5)
    fig.savefig(out / "errors.png", dpi=150)
    return {"errors": "errors.png"}


def _fmt(v, spec: str) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v)
    try:
        return format(v, spec)
    except (TypeError, ValueError):
        return str(v)


def _report(ab: dict, figs: dict) -> str:
    w, wo, d = ab["with_mirror"], ab["without_mirror"], ab["difference"]
    rows = [("ATE [m]", "ate_m", ".4f"), ("ATE [deg]", "ate_deg", ".3f"),
            ("failure share", "fail_share", ".1%"), ("lost share", "lost_share", ".1%"),
            ("update median [ms]",
                                                      "update_ms_median", ".2f"),
            ("preprocess median [ms]", "preprocess_ms_median", ".3f"),
            ("weigh median [ms]", "weigh_ms_median", ".3f"),
            ("mirror-beam share", "mirror_beam_share", ".2%"),
            ("mirrors confirmed", "mirrors_confirmed", "d"), ("updates", "updates", "d")]
    lines = ["# A/B: the mirror stage on and off", "",
             f"Recording `{ab['recording']}`, map `{ab['map']}`"
             + (f", ground truth `{ab['gt']}`" if ab.get("gt") else ", no ground truth")
             + ". Same config and seed; only the preprocessing stage differs.", "",
             "| | with mirror stage | without |", "|---|---|---|"]
    for label, key, spec in rows:
        lines.append(f"| {label} | {_fmt(w.get(key), spec)} | {_fmt(wo.get(key), spec)} |")
    lines.append("")
    if "ate_ratio" in d:
        lines.append(f"Translation ATE with / without: **{d['ate_ratio']:.2f}**.")
    if "trajectory_distance_mean_m" in d:
        lines.append(f"The two trajectories are {d['trajectory_distance_mean_m']:.3f} m apart "
                     f"on average (max {d['trajectory_distance_max_m']:.3f} m).")
    lines += ["", "| map, mirror estimates (2-sigma ellipses) and paths | mirror-image beams |",
              "|---|---|"]
    a = f"![map]({figs['mirrors_map']})" if "mirrors_map" in figs else "-"
    b = f"![scan]({figs['mirror_scan']})" if "mirror_scan" in figs else \
        "(no scan with folded beams)"
    lines.append(f"| {a} | {b} |")
    if "errors" in figs:
        lines += ["", "![errors](errors.png)"]
    lines += ["", "Per run: `with_mirror/` and `without_mirror/` (what `mcl localize` writes; "
              "the tracked mirrors in `with_mirror/mirrors.json`; each run's `run.mcap` for "
              "Foxglove / RViz / evo unless `--no-mcap`).", ""]
    return "\n".join(lines)
