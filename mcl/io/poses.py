"""Pose files for mapping and scoring: TUM trajectories and the radish reference-pose files.

``read_poses`` returns the poses of the robot *base* in the map frame. The radish reference
files (``*_reference_poses.txt``) hold GMapping-corrected *laser* poses (their raw-odometry
columns equal the FLASER laser pose field), so they are moved to the base with the recording's
laser mount: ``T_map_base = T_map_laser * T_base_laser^-1``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import TrajectoryError
from ..trajectory import Trajectory
from ..types import LaserMount


def pose_file_kind(path: str | Path) -> str:
    """"radish" (9 numeric columns) or "tum" (8), from the first data line."""
    path = Path(path)
    if not path.exists():
        raise TrajectoryError(f"poses file {path} does not exist")
    with open(path, errors="replace") as fh:
        for line in fh:
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            n = len(s.split())
            if n == 9:
                return "radish"
            if n == 8:
                return "tum"
            raise TrajectoryError(f"{path}: first data line has {n} columns; expected a TUM "
                                  f"trajectory (8) or a radish reference-pose file (9)")
    raise TrajectoryError(f"poses file {path} holds no poses")


def laser_to_base(poses: np.ndarray, mount: LaserMount) -> np.ndarray:
    """Laser poses (n, 3) in the map frame -> base poses, for a planar mount."""
    p = np.asarray(poses, dtype=np.float64)
    yaw_b = p[:, 2] - mount.yaw
    c, s = np.cos(yaw_b), np.sin(yaw_b)
    out = np.empty_like(p)
    out[:, 0] = p[:, 0] - (c * mount.x - s * mount.y)
    out[:, 1] = p[:, 1] - (s * mount.x + c * mount.y)
    out[:, 2] = (yaw_b + math.pi) % (2 * math.pi) - math.pi
    return out


def read_poses(path: str | Path, mount: LaserMount | None = None) -> Trajectory:
    """Base poses in the map frame from a TUM file or a radish reference-pose file."""
    from .carmen import read_reference_poses
    from .tum import read_tum

    kind = pose_file_kind(path)
    if kind == "tum":
        return read_tum(path)
    ref = read_reference_poses(path)
    poses = laser_to_base(ref.poses, mount or LaserMount())
    order = np.argsort(ref.stamps, kind="stable")
    st, ps = ref.stamps[order], poses[order]
    keep = np.concatenate([[True], np.diff(st) > 0])
    return Trajectory(st[keep], ps[keep], source=str(path))
