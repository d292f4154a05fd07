"""The job behind ``mcl diagnose``: read a recording and poses (or localize it first), run the
diagnosis, write ``diagnosis.json``, ``report.md``, figures and ``profile.yaml``.

Output in ``out_dir``: ``diagnosis.json`` {findings, rejected, fit: {before, after}, locate,
notes, ...}; ``report.md``; ``residual_image.png`` (scan x beam), ``residual_hist.png``
(before / after), ``mismatch_map.png`` (with fitted mirror / glass segments), with such a
finding ``specular.png`` (end points before / after); ``profile.yaml`` (``effects:`` for
``mcl simulate --effects``); with self-localization ``localize/`` (the runs of each round).

Without ``--poses`` the recording is localized first. The localizer follows the scans, so it
absorbs a scan latency (its poses lag the robot by it); each round therefore times the
localized poses against the odometry (:func:`localization_lag`) and moves them back by that
lag before the diagnosis, and re-localizes with the fitted latency and mount offset until
they are stable (at most 3 rounds). Noise is not fitted against self-localized poses (their
error is part of the residual spread). A recording without odometry needs ``--poses``; with
them its scans are read alone (``recording.odom_source: none``) and the motion-dependent
effects are skipped.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..diagnosis import figures as fig
from ..diagnosis import report as rep
from ..diagnosis.residuals import make_observations
from ..diagnosis.selection import diagnose_arrays
from ..errors import MapError, RecordingError, TrajectoryError
from ..maps import OccupancyMap, load_map

MAX_ROUNDS = 3


def read_scans(recording, config) -> dict:
    """All scans of a recording as arrays (and whether every scan has odometry).
    ``recording``: a path, or a :class:`mcl.recording.Recording` already open (e.g. one
    with an effect injected, :mod:`mcl.sim.inject`)."""
    from ..io import open_recording
    from ..recording import Recording

    rec = (recording if isinstance(recording, Recording)
           else open_recording(recording, config.recording))
    stamps, ranges, odom, odom_p = [], [], [], []
    first = None
    skipped = 0
    with rec:
        for f in rec.frames():
            s = f.scan
            if first is None:
                first = s
            if s.n_beams != first.n_beams:
                skipped += 1
                continue
            stamps.append(s.stamp)
            ranges.append(np.asarray(s.ranges, dtype=np.float64))
            odom.append(f.odom is not None)
            odom_p.append((f.odom.x, f.odom.y, f.odom.yaw) if f.odom is not None
                          else (np.nan, np.nan, np.nan))
    if first is None or len(stamps) < 10:
        raise RecordingError(f"{recording}: fewer than 10 scans to diagnose")
    m = rec.laser_mount
    has_odom = bool(all(odom)) and rec.has_odometry
    return {"stamps": np.asarray(stamps), "ranges": np.vstack(ranges),
            "odom": np.asarray(odom_p, dtype=np.float64) if has_odom else None,
            "bearings": first.bearings(), "range_min": first.range_min,
            "range_max": first.range_max, "time_increment": first.time_increment,
            "mount": (m.x, m.y, m.yaw), "upside_down": m.upside_down,
            "has_odometry": has_odom, "skipped": skipped,
            "source": rec.source}


def localization_lag(stamps: np.ndarray, odom: np.ndarray, loc_t: np.ndarray,
                     loc_p: np.ndarray, gap_s: float = 3.0) -> tuple[float, float]:
    """(lag s, standard error s) of localized poses behind the odometry's clock.

    A localizer follows the scans, so with a scan latency ``d`` its pose stamped ``t`` is the
    pose at ``t - d``: the latency is absorbed and a diagnosis against these poses cannot see
    it. The odometry is independent of the scans and stamped on the robot's clock, so the
    heading difference ``e(t) = yaw_loc(t) - yaw_odom(t)`` holds ``-lag * w(t)`` (w: turn
    rate) on top of the odometry's heading error. That error is modelled per segment (cut in
    the middle of straight stretches longer than ``gap_s``) as an offset plus terms in the
    rotation and the distance driven (rotation scale error, heading drift per metre); the lag
    is the coefficient of ``-w``, by iteratively re-weighted least squares. (nan, nan) when
    the trajectory has too little turning to tell."""
    oy = np.unwrap(odom[:, 2])
    ly = np.interp(stamps, loc_t, np.unwrap(loc_p[:, 2]))
    e = ly - oy
    e -= np.round(np.median(e) / (2 * np.pi)) * 2 * np.pi
    h = 0.1
    w = (np.interp(stamps + h, stamps, oy) - np.interp(stamps - h, stamps, oy)) / (2 * h)
    if float(np.sum(np.abs(w) > 0.2)) < 5:
        return float("nan"), float("nan")
    rot = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(oy)))])
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(odom[:, 0]),
                                                     np.diff(odom[:, 1])))])
    # segments: cut in the middle of straight stretches longer than gap_s
    turning = np.abs(w) > 0.05
    cuts, k, n = [], 0, stamps.size
    while k < n:
        if not turning[k]:
            j = k
            while j < n and not turning[j]:
                j += 1
            if k > 0 and j < n and stamps[j - 1] - stamps[k] > gap_s:
                cuts.append((k + j) // 2)
            k = j
        else:
            k += 1
    sid = np.zeros(n, dtype=np.int64)
    for c in cuts:
        sid[c:] += 1
    cols = [-w]
    for k in range(int(sid.max()) + 1):
        m = sid == k
        cols += [m * 1.0, m * (rot - rot[m].mean()), m * (dist - dist[m].mean())]
    a = np.column_stack(cols)
    a = a[:, np.abs(a).sum(0) > 1e-9]
    wt = np.ones(n)
    x = np.zeros(a.shape[1])
    for _ in range(5):
        x = np.linalg.lstsq(a * wt[:, None], e * wt, rcond=None)[0]
        r = e - a @ x
        s = max(1.4826 * float(np.median(np.abs(r))), 1e-4)
        wt = (np.abs(r) < 4.0 * s).astype(np.float64)
    r = (e - a @ x)[wt > 0]
    dof = max(int(r.size) - a.shape[1], 1)
    cov = np.linalg.pinv((a * wt[:, None]).T @ (a * wt[:, None])) * float(r @ r) / dof
    return float(x[0]), float(np.sqrt(max(cov[0, 0], 0.0)))


def check_coverage(omap: OccupancyMap, poses: np.ndarray) -> None:
    """MapError when fewer than 90 % of the poses lie on known, unoccupied map cells."""
    g = omap.world_to_grid(poses[:, :2])
    ix, iy = np.floor(g[:, 0]).astype(np.int64), np.floor(g[:, 1]).astype(np.int64)
    inside = (ix >= 0) & (iy >= 0) & (ix < omap.width) & (iy < omap.height)
    ok = np.zeros(len(poses), bool)
    ok[inside] = omap.data[iy[inside], ix[inside]] == 0
    if ok.mean() < 0.9:
        k = int(np.argmax(~ok))
        raise MapError(f"the map does not cover the trajectory: {100 * (1 - ok.mean()):.0f} % "
                       f"of the poses are off the map or not in free space (first at "
                       f"({poses[k, 0]:.2f}, {poses[k, 1]:.2f}))")


def _relocalize(recording, omap, map_path, out: Path, config, initial_pose, delay: float,
                mount_offset: tuple, declared: tuple, progress) -> tuple[np.ndarray, np.ndarray]:
    """Localize again with the latency compensated and the mount corrected."""
    from ..io import open_recording
    from ..io.tum import write_tum
    from ..localizer import Localizer
    from ..recording import compensate_latency
    from ..types import LaserMount
    from .localize import make_stage

    out.mkdir(parents=True, exist_ok=True)
    rec = open_recording(recording, config.recording)
    d = rec.laser_mount
    mount = LaserMount(declared[0] + mount_offset[0], declared[1] + mount_offset[1],
                       declared[2] + mount_offset[2], d.upside_down)
    loc = Localizer(omap, config, mount, make_stage(config, False))
    if initial_pose is not None:
        loc.set_pose(initial_pose)
    else:
        loc.start_global()
    st, ps = [], []
    with rec:
        for k, f in enumerate(compensate_latency(rec.frames(), delay)):
            est = loc.update(f.odom, f.scan)
            st.append(f.scan.stamp)
            ps.append((est.pose.x, est.pose.y, est.pose.yaw))
            if progress is not None:
                progress(k + 1, rec.n_scans_hint)
    st, ps = np.asarray(st), np.asarray(ps).reshape(-1, 3)
    write_tum(out / "trajectory.tum", st, ps)
    return st, ps


def diagnose(recording, map_path, out_dir, poses=None, initial_pose=None, config=None,
             nominal_sigma: float = 0.01, progress=None, pose_interpolation: str = "auto"
             ) -> dict:
    """Diagnose ``recording`` against the map; see the module docstring for the outputs.
    ``poses``: a TUM / radish pose file of the base (any reference); without it the
    recording is localized first (``initial_pose`` or global), and again with the fitted
    latency / mount offset applied until the fit is stable (at most 3 rounds).
    ``pose_interpolation``: how the scans between sparse reference poses get theirs
    (:func:`mcl.diagnosis.poses.scan_poses`: "auto" along the odometry when the reference is
    sparser than the scans, "odometry", "linear")."""
    from ..config import Config
    from ..io.poses import read_poses

    t0 = time.perf_counter()
    config = config or Config()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    omap = load_map(map_path)
    notes = []
    try:
        scans = read_scans(recording, config)
    except RecordingError as e:
        # a scan-only bag: with reference poses nothing needs the odometry, so read the scans
        # alone (recording.odom_source "none") instead of failing
        if config.recording.odom_source != "auto" or "no odometry" not in str(e):
            raise
        if poses is None:
            raise RecordingError(f"{e}; give --poses to diagnose a recording without "
                                 f"odometry") from None
        config = config.replace(recording={"odom_source": "none"})
        scans = read_scans(recording, config)
        notes.append("the recording has no odometry; its scans were read alone "
                     "(recording.odom_source 'none')")
    if not scans["has_odometry"]:
        notes.append("the recording has no odometry: motion-dependent effects (latency, "
                     "motion_distortion) are skipped")
    if scans["upside_down"]:
        notes.append("the laser is mounted upside down; bearings are taken as recorded")
    rounds = []
    if poses is not None:
        from ..diagnosis.poses import scan_poses
        from ..types import LaserMount

        # a radish file holds laser poses: moved to the base with the recording's mount
        ref = read_poses(poses, LaserMount(*scans["mount"], scans["upside_down"]))
        traj_t, traj_p, pnote = scan_poses(ref.stamps, ref.poses, scans["stamps"],
                                           scans["odom"], pose_interpolation)
        if pnote:
            notes.append(pnote)
        poses_source = f"reference {poses}"
    else:
        if not scans["has_odometry"]:
            raise RecordingError(f"{recording}: no odometry to localize with; give --poses")
        from .localize import localize

        res = localize(recording, map_path, out / "localize", config=config,
                       initial_pose=initial_pose, mirror=False, progress=progress, omap=omap)
        traj_t, traj_p = res.stamps, res.poses
        poses_source = f"localized ({out / 'localize' / 'trajectory.tum'})"
    if len(traj_t) < 2:
        raise TrajectoryError("no poses to diagnose with")
    span_ok = (traj_t[-1] >= scans["stamps"][0]) and (traj_t[0] <= scans["stamps"][-1])
    if not span_ok:
        raise TrajectoryError(
            f"the poses ({traj_t[0]:.3f} .. {traj_t[-1]:.3f} s) do not overlap the recording "
            f"({scans['stamps'][0]:.3f} .. {scans['stamps'][-1]:.3f} s) in time")
    check_coverage(omap, traj_p)

    def run(tt, tp):
        obs = make_observations(scans["stamps"], scans["ranges"], scans["bearings"],
                                scans["mount"], scans["range_min"], scans["range_max"], tt, tp,
                                scans["has_odometry"], scans["time_increment"])
        return obs, diagnose_arrays(obs, omap, nominal_sigma, progress=progress,
                                    localized=poses is None)

    def retimed(k, tt, tp):
        """The localized poses moved back by their lag behind the odometry's clock, so that
        the diagnosis sees the scan latency the localizer absorbed (module localization_lag)."""
        lag, se = localization_lag(scans["stamps"], scans["odom"], tt, tp)
        if not np.isfinite(lag):
            notes.append(f"round {k}: too little turning to time the localized poses against "
                         f"the odometry; latency is relative to the localization")
            lag, se = 0.0, float("nan")
        else:
            notes.append(f"round {k}: the localized poses lag the odometry by "
                         f"{1000 * lag:.1f} ± {1000 * se:.1f} ms; they were re-timed by it, so"
                         f" the latency found is against the odometry's clock")
        rounds.append({"round": k, "localization_lag_s": lag, "localization_lag_std_s": se})
        return tt - lag, tp

    if poses is None:
        obs, result = run(*retimed(1, traj_t, traj_p))
        prev = None
        for k in range(2, MAX_ROUNDS + 1):
            g = result["model"].geometric
            delay = g.get("latency", {}).get("delay_s", 0.0)
            mo = g.get("mount_offset", {})
            moff = (mo.get("x_m", 0.0), mo.get("y_m", 0.0), mo.get("yaw_rad", 0.0))
            rounds[-1].update({"delay_s": delay, "mount_offset": list(moff)})
            cur = np.array([delay, *moff])
            if not np.any(np.abs(cur) > [0.003, 0.01, 0.01, 0.002]):
                break
            if prev is not None and np.all(np.abs(cur - prev) < [0.003, 0.005, 0.005, 0.001]):
                break
            prev = cur
            tt, tp = _relocalize(recording, omap, map_path, out / "localize" / f"round{k}",
                                 config, initial_pose, delay, moff, scans["mount"], progress)
            notes.append(f"round {k}: re-localized with latency {1000 * delay:.1f} ms and "
                         f"mount offset ({moff[0]:.3f}, {moff[1]:.3f}, {moff[2]:.4f})")
            # both effects are measured against the declared mount and the odometry's clock,
            # so the findings of every round are totals, not what is left
            obs, result = run(*retimed(k, tt, tp))
        g = result["model"].geometric
        if "delay_s" not in rounds[-1]:
            mo = g.get("mount_offset", {})
            rounds[-1].update({"delay_s": g.get("latency", {}).get("delay_s", 0.0),
                               "mount_offset": [mo.get(k, 0.0) for k in ("x_m", "y_m",
                                                                         "yaw_rad")]})
    else:
        obs, result = run(traj_t, traj_p)
    doc = result["doc"]
    doc["notes"] = notes + doc["notes"]
    figs = fig.figures(out, result["table"], result["r_before"], result["r_after"], omap,
                       doc["locate"], obs.poses_at(obs.stamps), obs.n_scans, obs.n_beams,
                       findings=doc["findings"])
    figs += fig.specular_figure(out, result.get("specular_plot"), omap)
    figs += fig.clutter_figure(out, result.get("clutter_plot"), omap)
    name = str(getattr(recording, "path", None) or recording)  # a path or a Recording
    prof = rep.profile(doc["findings"], name)
    rep.write_profile(prof, out / "profile.yaml")
    doc.update({"recording": name, "map": str(map_path), "poses_source": poses_source,
                "scans": obs.n_scans, "beams_per_scan": obs.n_beams, "rounds": rounds,
                "profile": str(out / "profile.yaml"), "figures": figs,
                "wall_s": time.perf_counter() - t0})
    from ..jsonutil import jsonable

    (out / "diagnosis.json").write_text(json.dumps(jsonable(doc), indent=2, allow_nan=False))
    (out / "report.md").write_text(rep.markdown(doc, figs))
    from ..reports import write_diagnose_html

    write_diagnose_html(out, jsonable(doc), figs)
    doc["wall_s"] = time.perf_counter() - t0
    return doc


__all__ = ["diagnose", "read_scans", "check_coverage", "localization_lag"]
