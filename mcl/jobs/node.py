"""``mcl node``: load the map, warm the kernels, then run the ROS 2 node until stopped.

With ``record`` the run writes what ``mcl localize`` writes for a replay, through the same
:class:`mcl.recorder.RunRecorder`: trajectory.tum and health.csv (one line per processed scan,
streamed), summary.json, mirrors.json (when the mirror stage tracked any), config.yaml (the
effective config), run.mcap (unless ``mcap`` is False; mcl.io.rosbag.runfile) and, with
``viz="rerun"``, run.rrd (mcl.io.rerun_run); no trajectory.png (plotting at exit would not fit the 2 s stop).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..config import Config, dump_config
from ..errors import ConfigError
from ..maps import OccupancyMap, load_map
from ..types import Estimate, LaserMount, Pose2D, Scan


def synthetic_scan(omap: OccupancyMap, pose: Pose2D, n: int = 360, range_max: float = 12.0,
                   stamp: float = 0.0) -> Scan:
    """A scan of the map from ``pose`` (ray marching at half a cell), for warming up."""
    ang = -math.pi + (2.0 * math.pi / n) * np.arange(n)
    steps = np.arange(1, int(range_max / (0.5 * omap.resolution))) * 0.5 * omap.resolution
    dirs = np.stack([np.cos(ang + pose.yaw), np.sin(ang + pose.yaw)], axis=-1)
    pts = np.array([pose.x, pose.y]) + steps[None, :, None] * dirs[:, None, :]
    g = np.floor(omap.world_to_grid(pts)).astype(np.int64)
    inside = (g[..., 0] >= 0) & (g[..., 0] < omap.width) & (g[..., 1] >= 0) \
        & (g[..., 1] < omap.height)
    occ = np.zeros(inside.shape, dtype=bool)
    occ[inside] = omap.occupied[g[..., 1][inside], g[..., 0][inside]]
    first = np.where(occ.any(axis=1), occ.argmax(axis=1), -1)
    ranges = np.where(first >= 0, steps[np.maximum(first, 0)], np.inf).astype(np.float32)
    return Scan(stamp, ranges, float(ang[0]), 2.0 * math.pi / n, 0.05, range_max)


def warm_up(omap: OccupancyMap, config: Config, field_, stage_factory) -> float:
    """Run the filter's code paths once on a throwaway localizer (shared likelihood field) so
    numba compiles (or loads from its cache) before the first real scan. Returns seconds."""
    from ..localizer import Localizer

    t0 = time.perf_counter()
    free = omap.free_cell_centres()
    if len(free) == 0:
        return 0.0
    xy = free[len(free) // 2]
    pose = Pose2D(float(xy[0]), float(xy[1]), 0.3)
    loc = Localizer(omap, config, LaserMount(), stage_factory(), field=field_)
    loc.set_pose(pose)
    odom = Pose2D(0.0, 0.0, 0.0)
    for k in range(4):
        odom = Pose2D(0.3 * k, 0.0, 0.1 * k)
        est = loc.update(odom, synthetic_scan(omap, loc.pose_at(odom) if k else pose,
                                              stamp=0.1 * k))
    loc.update(odom, synthetic_scan(omap, est.pose, stamp=0.5))  # coasting
    loc.start_global()
    loc.update(odom, synthetic_scan(omap, pose, stamp=0.6))
    return time.perf_counter() - t0


def _room_map(resolution: float) -> OccupancyMap:
    """A 10 m x 8 m walled room with a pillar (for warming up without a map)."""
    w, h = int(10.0 / resolution), int(8.0 / resolution)
    data = np.zeros((h, w), dtype=np.int8)
    data[:2, :] = data[-2:, :] = data[:, :2] = data[:, -2:] = 100
    data[h // 3: h // 3 + 6, w // 4: w // 4 + 6] = 100
    return OccupancyMap(data, resolution, (0.0, 0.0, 0.0), source="warm-up room")


def run_node(config: Config, options, map_path: str | None = None, mirror: bool = True,
             domain_id: int = 0, record: str | None = None,
             stop: Callable[[], bool] = lambda: False,
             log: Callable[[str, str], None] = lambda level, text: None,
             on_ready: Callable[[dict], None] = lambda info: None,
             params_report: dict | None = None, mcap: bool = True,
             viz: str | None = None) -> dict:
    """Load, warm up, announce ready, spin until ``stop()``; returns the run summary.
    ``viz`` "rerun" (with ``record``): also ``run.rrd`` (:mod:`mcl.io.rerun_run`;
    ConfigError before any work when rerun-sdk is absent)."""
    from ..likelihood import LikelihoodField
    from ..ros2.dds_node import RosNode
    from ..ros2.node import NodeCore
    from .localize import make_stage

    if viz == "rerun":
        from ..io.rerun_run import require_rerun

        require_rerun()  # before the map and the warm-up: a clear error without rerun-sdk
    elif viz is not None:
        raise ConfigError(f"unknown viz '{viz}' (choices: rerun)")
    t0 = time.perf_counter()
    omap = load_map(map_path) if map_path else None
    t_map = time.perf_counter()

    def stage_factory():
        return make_stage(config, mirror)

    if omap is not None:
        field_ = LikelihoodField(omap, config.laser)
        warm_s = warm_up(omap, config, field_, stage_factory)
    else:  # the kernels compile per type, not per map: warm them on a small room
        room = _room_map(min(0.05, 0.5 * config.laser.laser_likelihood_max_dist))
        warm_s = warm_up(room, config, LikelihoodField(room, config.laser), stage_factory)
    recorder = None
    if record:
        from ..recorder import RunRecorder

        # no trajectory.png: matplotlib at exit would break the 2 s stop of SIGINT / SIGTERM
        recorder = RunRecorder(record, omap, title="mcl node", plot=False, mcap=mcap, viz=viz,
                               frames={"map": options.global_frame_id,
                                       "odom": options.odom_frame_id,
                                       "base": options.base_frame_id})
        dump_config(config, Path(record) / "config.yaml")

    def on_estimate(scan: Scan, est: Estimate) -> None:
        if recorder is not None:
            # run.mcap: the odometry pose from the map -> odom the node just computed
            mo = core.last_map_odom
            recorder.omap = recorder.omap or core.map
            recorder.stage = core.stage
            recorder.add(scan.stamp, est, n_beams=scan.n_beams, scan=scan,
                         odom=mo.inverse().compose(est.pose) if mo is not None else None,
                         mount=core.mount,
                         particles=core.loc.particles if core.loc is not None else None)

    core = NodeCore(config, options, None, stage_factory, log, on_estimate=on_estimate)
    if omap is not None:
        core.map, core.field = omap, field_
    if params_report:
        for key in params_report.get("unknown", []):
            core.warn("unknown_params", f"unknown nav2 amcl parameter '{key}' ignored")
    ros = RosNode(core, domain_id)
    t_ready = time.perf_counter()
    info = {"map_load_s": t_map - t0, "warm_up_s": warm_s, "ready_s": t_ready - t0,
            "domain_id": domain_id, "map": map_path or f"topic /{options.map_topic}"}
    on_ready(info)
    error = None
    try:
        ros.spin(stop)
    except BaseException as e:  # record what was done, then let it go on up
        error = e
        raise
    finally:
        ros.close()
        if recorder is not None:
            recorder.omap = recorder.omap or core.map
            recorder.stage = core.stage
            recorder.close(error=error, interrupted=error is not None, extra=_summary(
                core, info, map_path, domain_id, record, params_report))
    return _summary(core, info, map_path, domain_id, record, params_report)


def _summary(core, info: dict, map_path, domain_id: int, record, params_report) -> dict:
    """The node's part of summary.json (the recorder adds the trajectory's)."""
    return {"map": map_path, "source": f"dds domain {domain_id}",
               "preprocessing": getattr(core.stage, "name", None) if core.stage else None,
               "laser_mount": (None if core.mount is None else
                               {"x": core.mount.x, "y": core.mount.y, "yaw": core.mount.yaw,
                                "upside_down": core.mount.upside_down}),
               "config_path": str(Path(record) / "config.yaml") if record else None,
               "counts": {"scans_processed": core.n_processed,
                          "scans_dropped": core.n_dropped},
               "input_issues": {k: {"count": v.count, "last": v.message}
                                for k, v in core.issues.items()},
               "timing": {"map_load_s": info["map_load_s"], "warm_up_s": info["warm_up_s"],
                          "startup_s": info["ready_s"]},
               "params": params_report or {}}
