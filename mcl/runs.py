"""Jobs the command line and notebooks run: replay a recording through the localizer and write
its results; simulate a scene into a recording. Each returns a JSON-ready summary dict.

Output of ``localize`` in ``out_dir`` (the CLI contract):
``trajectory.tum`` (one line per processed scan, base pose in the map frame, streamed so a run
that stops keeps what it wrote), ``summary.json``, ``config.yaml`` (the effective config),
``trajectory.png``; with a stage that reports mirrors, ``mirrors.json``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Config, dump_config
from .errors import ConfigError, MclError, RecordingError
from .localizer import Localizer
from .maps import OccupancyMap, load_map
from .recording import compensate_latency
from .types import Pose2D

Progress = Callable[[int, int | None], None]


@dataclass
class LocalizeResult:
    summary: dict
    stamps: np.ndarray
    poses: np.ndarray  # (n, 3) map-frame base poses
    error: MclError | None = None  # set when the recording broke off mid-way


def make_stage(config: Config, enabled: bool):
    """The preprocessing stage for a run: the mirror stage when enabled and available,
    else the null stage."""
    from .preprocess import NoPreprocessing

    if not enabled:
        return NoPreprocessing()
    try:
        from mirror_pre import make_stage as make_mirror_stage
    except ImportError:
        return NoPreprocessing()
    try:
        return make_mirror_stage(config.mirror)
    except ValueError as e:
        raise ConfigError(f"mirror section: {e}") from None


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def _pose_dict(p: Pose2D) -> dict:
    return {"x": p.x, "y": p.y, "yaw": p.yaw}


def localize(recording: str | Path, map_path: str | Path, out_dir: str | Path,
             config: Config | None = None, initial_pose: Pose2D | None = None,
             global_localization: bool = False, gt: str | Path | None = None,
             mirror: bool = True, config_path: str | None = None,
             progress: Progress | None = None, omap: OccupancyMap | None = None
             ) -> LocalizeResult:
    """Replay ``recording`` against the map and write the results into ``out_dir``.

    Initialisation: ``initial_pose`` (map frame) if given, else global localization (also
    when ``global_localization`` is set). Raises MclError subclasses on bad input; when the
    recording breaks off mid-way the results so far are written first and the error is
    returned in ``LocalizeResult.error`` (the CLI exits non-zero).
    """
    from .io import open_recording
    from .io.poses import pose_file_kind, read_poses
    from .io.tum import write_tum_line

    t_start = time.perf_counter()
    config = config or Config()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    omap = omap or load_map(map_path)
    if gt is not None:
        pose_file_kind(gt)  # fail early on a missing or malformed reference
    stage = make_stage(config, mirror)
    t_map = time.perf_counter()
    rec = open_recording(recording, config.recording)
    # A TUM reference is of the base; a radish reference is of the laser (moved to the base).
    reference = read_poses(gt, rec.laser_mount) if gt is not None else None
    loc = Localizer(omap, config, rec.laser_mount, stage)
    t_ready = time.perf_counter()
    if initial_pose is not None and not global_localization:
        loc.set_pose(initial_pose)
        init = "pose"
    else:
        loc.start_global()
        init = "global"
    dump_config(config, out / "config.yaml")

    stamps: list[float] = []
    poses: list[tuple[float, float, float]] = []
    update_ms: list[float] = []
    stage_ms: dict[str, list[float]] = {}
    mirror_beams = beams_total = 0
    n_frames = n_updates = 0
    error: MclError | None = None
    est = None
    total = rec.n_scans_hint
    t_loop = time.perf_counter()
    with open(out / "trajectory.tum", "w") as fh, rec:
        try:
            for frame in compensate_latency(rec.frames(), config.recording.scan_latency):
                est = loc.update(frame.odom, frame.scan)
                write_tum_line(fh, frame.scan.stamp, est.pose.x, est.pose.y, est.pose.yaw)
                stamps.append(frame.scan.stamp)
                poses.append((est.pose.x, est.pose.y, est.pose.yaw))
                n_frames += 1
                if est.updated:
                    n_updates += 1
                    update_ms.append(est.timing_ms.get("total", 0.0))
                    for k, v in est.timing_ms.items():
                        stage_ms.setdefault(k, []).append(v)
                    mirror_beams += int(est.preprocess.get("mirror_beams", 0))
                    beams_total += frame.scan.n_beams
                if progress is not None:
                    progress(n_frames, total)
        except RecordingError as e:
            error = e
    t_end = time.perf_counter()
    loop_s = t_end - t_loop

    summary: dict = {
        "recording": str(recording),
        "source": rec.source,
        "scan_topic": rec.scan_topic,
        "laser_mount": {"x": rec.laser_mount.x, "y": rec.laser_mount.y,
                        "yaw": rec.laser_mount.yaw, "upside_down": rec.laser_mount.upside_down},
        "map": str(map_path),
        "config_path": str(out / "config.yaml"),
        "config_source": config_path,
        "init": init,
        "preprocessing": getattr(stage, "name", type(stage).__name__),
        "counts": {"frames": n_frames, "updates": n_updates, **rec.stats.to_dict()},
        "timing": {
            "update_ms_median": _percentile(update_ms, 50),
            "update_ms_p99": _percentile(update_ms, 99),
            "update_ms_mean": float(np.mean(update_ms)) if update_ms else None,
            "stage_ms_median": {k: _percentile(v, 50) for k, v in stage_ms.items()},
            "map_load_s": t_map - t_start,
            "startup_s": t_ready - t_start,
            "replay_s": loop_s,
            "scans_per_s": n_frames / loop_s if loop_s > 0 else None,
            "wall_s": t_end - t_start,
        },
        "mirror_beam_share": mirror_beams / beams_total if beams_total else 0.0,
    }
    if est is not None:
        summary["final"] = {
            "stamp": est.stamp, "pose": _pose_dict(est.pose),
            "covariance": est.covariance.tolist(), "converged": est.converged,
            "ess": est.ess, "n_particles": est.n_particles,
            "cluster_weight": est.cluster_weight, "n_clusters": est.n_clusters,
        }
    if stamps:
        summary["duration_s"] = stamps[-1] - stamps[0]
        summary["realtime_factor"] = (summary["duration_s"] / loop_s) if loop_s > 0 else None
    st = np.asarray(stamps)
    ps = np.asarray(poses).reshape(-1, 3)
    if reference is not None and len(st) > 0:
        from .evaluation import evaluate
        from .trajectory import Trajectory

        try:
            summary["ate"] = evaluate(Trajectory(st, ps), reference)
            summary["ate_m"] = summary["ate"]["ate_m"]
            summary["ate_deg"] = summary["ate"]["ate_deg"]
            summary["fail_share"] = summary["ate"]["fail_share"]
        except MclError as e:
            summary["ate_error"] = str(e)
    if hasattr(stage, "summary"):
        extra = stage.summary()
        if extra:
            summary["mirror"] = {k: v for k, v in extra.items() if k != "mirrors"}
            if "mirrors" in extra:
                (out / "mirrors.json").write_text(json.dumps(extra["mirrors"], indent=2))
    if error is not None:
        summary["error"] = str(error)
    if len(ps) > 0:
        from .plotting import plot_trajectory

        ref_xy = reference.poses if reference is not None else None
        plot_trajectory(omap, ps, out / "trajectory.png", reference=ref_xy,
                        title=f"{Path(str(recording)).name}: {n_frames} scans")
    (out / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2,
                                                 allow_nan=False))
    return LocalizeResult(summary, st, ps, error)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


def simulate(scene_path: str | Path, out_dir: str | Path, fmt: str = "mcap",
             progress: Progress | None = None, overwrite: bool = False,
             seed: int | None = None, effects: str | Path | dict | None = None) -> dict:
    """Simulate a scene (configs/scenes/*.yaml) into ``out_dir``: the recording
    (``recording.bag`` for ros1, else the bag folder ``recording``), ``truth.tum`` (ground
    truth of the base at the scan stamps, map frame), ``truth.json`` and the scene's map path.

    ``seed`` overrides the scene's seed; ``effects`` (an effects profile: YAML path or
    mapping) is laid over the scene's effects. A scene without a map file gets its rasterized
    map written as ``map.yaml`` + ``map.pgm`` in ``out_dir``. truth.json holds the summary
    below plus the world (segments with materials, mirrors and glass as {p1, p2}), the effects
    with their parameters, the sensor, the declared (``laser_mount``, /tf_static) and the true
    laser mount and the seed (:func:`mcl.simulate.describe_run`). ``beams.npz``: the per-beam
    ground truth, arrays (scans, beams) ``range_true`` (m, before bias/noise/drops),
    ``incidence`` (rad), ``bounces``, ``first_material``, ``first_segment`` (index into
    truth.json's world.segments, -1 grid/object/none), ``final_material``, ``dropped``,
    ``short``, with ``stamps``, ``measure_times`` and ``measure_poses`` per scan.
    """
    from dataclasses import replace

    from .io import write_rosbag
    from .io.tum import write_tum
    from .maps import save_map
    from .simulate import apply_effects, describe_run, load_scene, scene_map
    from .simulate import simulate as run_scene

    scene = load_scene(scene_path)
    if seed is not None:
        scene = replace(scene, seed=int(seed))
    if effects is not None:
        scene = apply_effects(scene, effects)
    omap = scene_map(scene)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    bag = out / ("recording.bag" if fmt == "ros1" else "recording")
    if bag.exists() and not overwrite:
        raise RecordingError(f"{bag} already exists; choose another --out or pass "
                             f"--overwrite")
    run = run_scene(scene, omap, progress=progress)
    if bag.exists():
        import shutil

        shutil.rmtree(bag) if bag.is_dir() else bag.unlink()
    map_path = scene.map_path()
    if map_path is None:
        map_path = save_map(omap, out / "map.yaml")
    write_rosbag(bag, run.scans, run.odom, run.mount, fmt=fmt)
    write_tum(out / "truth.tum", run.truth_stamps, run.truth_poses)
    np.savez_compressed(out / "beams.npz", stamps=run.truth_stamps,
                        measure_times=run.measure_times, measure_poses=run.measure_poses,
                        **run.beams)
    info = {
        "scene": str(scene_path), "map": str(map_path), "recording": str(bag),
        "format": fmt, "scans": len(run.scans), "odometry": len(run.odom),
        "duration_s": float(run.truth_stamps[-1] - run.truth_stamps[0]),
        "initial_pose": run.truth_poses[0].tolist(),
        "laser_mount": [run.mount.x, run.mount.y, run.mount.yaw],
        "sensor": scene.sensor.__dict__, "odometry_noise": scene.odometry.__dict__,
        "seed": scene.seed, "effects": {}, "beams": str(out / "beams.npz"),
    }
    info.update(describe_run(run))
    (out / "truth.json").write_text(json.dumps(_jsonable(info), indent=2))
    return info


def build_map(recording: str | Path, poses_path: str | Path, out_yaml: str | Path,
              config: Config | None = None, resolution: float = 0.05,
              max_dt: float | None = None, progress: Progress | None = None,
              mirrors: str | Path | None = None, **mapping) -> dict:
    """``mcl map build``: occupancy map of ``recording`` along known poses (a TUM file or a
    radish reference-pose file), written as map_server YAML + PGM. Two passes over the
    recording: matching and bounds, then integration. Scans without a pose within ``max_dt``
    are skipped (default: 5 ms for TUM files; radish reference stamps equal the scan stamps
    exactly)."""
    from .beams import base_bearings
    from .io import open_recording
    from .io.poses import pose_file_kind, read_poses
    from .mapping import GridMapper, MappingConfig, match_poses, nearest_indices, scan_bounds
    from .maps import save_map
    from .mirror_maps import add_scan

    config = config or Config()
    mcfg = MappingConfig(resolution=resolution, **mapping)
    if max_dt is None:
        max_dt = 1e-6 if pose_file_kind(poses_path) == "radish" else 0.005
    fold = None
    if mirrors is not None:
        from .mirror_maps import MirrorFold

        try:
            fold = MirrorFold(mirrors)
        except ValueError as e:
            raise ConfigError(f"--mirrors: {e}") from None

    # Pass 1: match every scan to a pose and grow the bounds over the matched ones.
    stamps: list[float] = []
    idx: list[int] = []
    bounds = [math.inf, -math.inf, math.inf, -math.inf]
    with open_recording(recording, config.recording) as rec:
        traj = read_poses(poses_path, rec.laser_mount)
        mount = rec.laser_mount
        laser_xy = np.array([mount.x, mount.y])
        for f in rec.frames():
            scan = f.scan
            k = int(nearest_indices(scan.stamp, traj.stamps, max_dt)[0])
            stamps.append(scan.stamp)
            idx.append(k)
            if k < 0:
                continue
            pose = traj.poses[k]
            bearings = base_bearings(scan, mount)
            r = fold(scan.ranges, bearings, laser_xy, pose) if fold else scan.ranges
            b = scan_bounds(r, bearings, laser_xy, pose, scan.range_min, scan.range_max, mcfg)
            bounds = [min(bounds[0], b[0]), max(bounds[1], b[1]), min(bounds[2], b[2]),
                      max(bounds[3], b[3])]
    if not stamps:
        raise RecordingError(f"{recording}: no scans to map")
    match_poses(np.array(stamps), traj.stamps, max_dt, what=f"poses {poses_path}")
    matched = sum(k >= 0 for k in idx)

    def posed_scans():
        with open_recording(recording, config.recording) as rec2:
            for k, f in enumerate(rec2.frames()):
                if k < len(idx) and idx[k] >= 0:
                    yield f.scan, traj.poses[idx[k]]

    if fold is not None:
        fold.folded = 0  # count the integration pass only
    mapper = GridMapper(tuple(bounds), mcfg)
    for k, (scan, pose) in enumerate(posed_scans()):
        add_scan(mapper, scan.ranges, base_bearings(scan, mount), laser_xy, pose,
                 scan.range_min, scan.range_max, fold)
        if progress is not None:
            progress(k + 1, matched)
    omap = mapper.to_map(source=str(out_yaml))
    out_yaml = Path(out_yaml)
    out_yaml.parent.mkdir(parents=True, exist_ok=True)
    save_map(omap, out_yaml)
    return {"map": str(out_yaml), "scans_used": mapper.n_scans, "scans": len(stamps),
            "poses": len(traj), "width": omap.width, "height": omap.height,
            "resolution": resolution, "origin": list(omap.origin),
            "mirror_beams_folded": fold.folded if fold else 0,
            "mapping": mcfg.__dict__}
