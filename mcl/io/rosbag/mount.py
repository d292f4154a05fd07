"""The laser mount (the laser's pose in the base frame) of a bag: from the config, from
/tf_static, or from the first /tf transforms, with the checks that the scan is planar."""

from __future__ import annotations

import math

from ...config import RecordingConfig
from ...errors import RecordingError
from ...types import LaserMount, wrap_angle
from .tf import TfGraph, evaluate_chain, planar, tf_chain, z_axis_z


def laser_mount(cfg: RecordingConfig, base: str, laser: str, static: TfGraph,
                dynamic: TfGraph, mount_steps, path: str) -> tuple[LaserMount, str, list[str]]:
    """(mount, source, notes): ``source`` is "config", "identity", "/tf_static" or "/tf".

    ``cfg.laser_pose`` wins; a scan frame equal to the base frame (or none) is the identity;
    otherwise the chain base -> laser in /tf_static, else in the first /tf transforms
    (``mount_steps``). A laser tilted more than 60 degrees from the base plane is an error,
    more than 5 degrees a note (projected to the plane); upside down when its z axis points
    down, unless ``cfg.laser_upside_down`` says otherwise.
    """
    flip = cfg.laser_upside_down
    notes: list[str] = []
    if cfg.laser_pose is not None:
        x, y, yaw = cfg.laser_pose
        return LaserMount(x, y, wrap_angle(yaw), bool(flip)), "config", notes
    if laser in ("", base):
        if laser == "":
            notes.append("the scans have no frame_id: laser mount taken as the base frame")
        return LaserMount(0.0, 0.0, 0.0, bool(flip)), "identity", notes
    static_parents = {c: p for c, (p, _) in static.edges.items()}
    steps = tf_chain(static_parents, base, laser)
    values = {c: tf for c, (_p, tf) in static.edges.items()}
    source = "/tf_static"
    if steps is None and mount_steps is not None:
        steps = mount_steps
        values.update({c: tf for c, (_p, tf) in dynamic.edges.items()})
        source = "/tf"
        notes.append(f"laser mount {base}->{laser} taken from /tf (first transforms), not "
                     f"/tf_static")
    if steps is None:
        raise RecordingError(
            f"{path}: no transform from the base frame '{base}' to the laser frame "
            f"'{laser}' in /tf_static or /tf (/tf_static edges: "
            f"{static.describe()}); set the recording.laser_pose config key "
            f"([x, y, yaw] of the laser in the base frame) or pass --laser-pose x,y,yaw "
            f"(or fix recording.base_frame_id)")
    tf = evaluate_chain(steps, values)
    zz = z_axis_z(tf)
    if abs(zz) < 0.5:
        raise RecordingError(
            f"{path}: the laser frame '{laser}' is tilted more than 60 degrees from "
            f"the base frame '{base}' plane: not a planar scan; set recording.laser_pose "
            f"(--laser-pose) if the transform is wrong")
    if abs(zz) < math.cos(math.radians(5.0)):
        notes.append(f"laser frame '{laser}' is tilted "
                     f"{math.degrees(math.acos(min(1.0, abs(zz)))):.1f} deg; projected to the "
                     f"base plane")
    p = planar(tf)
    upside = zz < 0.0 if flip is None else bool(flip)
    return LaserMount(p.x, p.y, p.yaw, upside), source, notes
