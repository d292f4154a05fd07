"""``mcl localize``: replay a recording through the localizer and write its results.

Output of ``localize`` in ``out_dir`` (the CLI contract):
``trajectory.tum`` (one line per processed scan, base pose in the map frame, streamed so a run
that stops keeps what it wrote), ``summary.json``, ``config.yaml`` (the effective config),
``trajectory.png``; with a stage that reports mirrors, ``mirrors.json``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import Config, dump_config
from ..errors import ConfigError, MclError, RecordingError
from ..jsonutil import jsonable
from ..localizer import Localizer
from ..maps import OccupancyMap, load_map
from ..recording import compensate_latency
from ..types import Pose2D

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
    from ..preprocess import NoPreprocessing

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
    from ..io import open_recording
    from ..io.poses import pose_file_kind, read_poses
    from ..io.tum import write_tum_line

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
        "seed_used": loc.config.particle_filter.random_seed,  # resolved (negative: entropy)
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
        from ..evaluation import evaluate
        from ..trajectory import Trajectory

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
        from ..plotting import plot_trajectory

        ref_xy = reference.poses if reference is not None else None
        plot_trajectory(omap, ps, out / "trajectory.png", reference=ref_xy,
                        title=f"{Path(str(recording)).name}: {n_frames} scans")
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2,
                                                 allow_nan=False))
    return LocalizeResult(summary, st, ps, error)
