"""``mcl map build``: an occupancy map from a recording along known poses."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..config import Config
from ..errors import ConfigError, RecordingError
from .localize import Progress


def build_map(recording: str | Path, poses_path: str | Path, out_yaml: str | Path,
              config: Config | None = None, resolution: float = 0.05,
              max_dt: float | None = None, progress: Progress | None = None,
              mirrors: str | Path | None = None, **mapping) -> dict:
    """``mcl map build``: occupancy map of ``recording`` along known poses (a TUM file or a
    radish reference-pose file), written as map_server YAML + PGM. Two passes over the
    recording: matching and bounds, then integration. Scans without a pose within ``max_dt``
    are skipped (default: 5 ms for TUM files; radish reference stamps equal the scan stamps
    exactly)."""
    from ..beams import base_bearings
    from ..io import open_recording
    from ..io.poses import pose_file_kind, read_poses
    from ..mapping import GridMapper, MappingConfig, match_poses, nearest_indices, scan_bounds
    from ..maps import save_map
    from ..mirror_maps import add_scan

    config = config or Config()
    mcfg = MappingConfig(resolution=resolution, **mapping)
    if max_dt is None:
        max_dt = 1e-6 if pose_file_kind(poses_path) == "radish" else 0.005
    fold = None
    if mirrors is not None:
        from ..mirror_maps import MirrorFold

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
