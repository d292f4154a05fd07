"""``mcl simulate``: a scene (configs/scenes/*.yaml) rendered into a recording with its ground
truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..jsonutil import jsonable
from .localize import Progress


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
    laser mount and the seed (:func:`mcl.sim.describe_run`). ``beams.npz``: the per-beam
    ground truth, arrays (scans, beams) ``range_true`` (m, before bias/noise/drops),
    ``incidence`` (rad), ``bounces``, ``first_material``, ``first_segment`` (index into
    truth.json's world.segments, -1 grid/object/none), ``final_material``, ``dropped``,
    ``short``, with ``stamps``, ``measure_times`` and ``measure_poses`` per scan.
    """
    from dataclasses import replace

    from ..io import write_rosbag
    from ..io.tum import write_tum
    from ..maps import save_map
    from ..sim import apply_effects, describe_run, load_scene, scene_map
    from ..sim import simulate as run_scene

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
    (out / "truth.json").write_text(json.dumps(jsonable(info), indent=2))
    return info
