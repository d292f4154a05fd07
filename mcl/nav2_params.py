"""nav2_amcl parameter files as they are, for ``mcl node --params``.

A nav2 params file (``amcl: ros__parameters: {...}``, or a whole nav2 bringup file with an
``amcl`` entry) is read with nav2's defaults for every key it leaves out, so a node started from
it behaves as nav2_amcl with that file, not as mcl's own defaults. Every nav2_amcl parameter
(nav2 main, amcl_node.cpp ``initParameters``) is in :data:`NAV2_KEYS`: honoured (mapped onto a
config field or a node option) or ignored with the reason. Keys nav2 does not know but mcl
does (a field of one of our config sections, e.g. ``update_min_scan_change``) are honoured too;
anything else is reported as unknown (the node logs it and goes on, as ROS ignores undeclared
parameters).

mcl's extras that change results are off with a nav2 file unless it sets them:
``update_min_scan_change`` 0, ``slip_ratio`` 0, the health monitor's ``recovery`` (the
assessment is still made and published); the beam combination is nav2's own.
"""

from __future__ import annotations

import math
import secrets
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .config import SECTIONS, Config, from_dict
from .errors import ConfigError

# nav2 key -> (default, where): "pf"/"motion"/"laser"/"recording" a config section (same
# name), "node" a node option, or "ignored: <reason>".
NAV2_KEYS: dict[str, tuple[Any, str]] = {
    "alpha1": (0.2, "motion"), "alpha2": (0.2, "motion"), "alpha3": (0.2, "motion"),
    "alpha4": (0.2, "motion"), "alpha5": (0.2, "motion"),
    "robot_model_type": ("nav2_amcl::DifferentialMotionModel", "motion"),
    "base_frame_id": ("base_footprint", "node"),
    "odom_frame_id": ("odom", "node"),
    "global_frame_id": ("map", "node"),
    "beam_skip_distance": (0.5, "laser"), "beam_skip_error_threshold": (0.9, "laser"),
    "beam_skip_threshold": (0.3, "laser"), "do_beamskip": (False, "laser"),
    "lambda_short": (0.1, "laser"), "laser_likelihood_max_dist": (2.0, "laser"),
    "laser_max_range": (100.0, "laser"), "laser_min_range": (-1.0, "laser"),
    "laser_model_type": ("likelihood_field", "laser"),
    "max_beams": (60, "laser"), "sigma_hit": (0.2, "laser"),
    "z_hit": (0.5, "laser"), "z_max": (0.05, "laser"), "z_rand": (0.5, "laser"),
    "z_short": (0.05, "laser"),
    "max_particles": (2000, "pf"), "min_particles": (500, "pf"), "pf_err": (0.05, "pf"),
    "pf_z": (0.99, "pf"), "recovery_alpha_fast": (0.0, "pf"),
    "recovery_alpha_slow": (0.0, "pf"), "resample_interval": (1, "pf"),
    "update_min_a": (0.2, "pf"), "update_min_d": (0.25, "pf"),
    "random_seed": (-1, "pf"),
    "set_initial_pose": (False, "node"), "initial_pose.x": (0.0, "node"),
    "initial_pose.y": (0.0, "node"), "initial_pose.z": (0.0, "node"),
    "initial_pose.yaw": (0.0, "node"),
    "save_pose_rate": (0.5, "node"), "initialize_at_saved_pose": (False, "node"),
    "saved_pose_filepath": ("/tmp/amcl_saved_pose", "node"),
    "tf_broadcast": (True, "node"), "transform_tolerance": (1.0, "node"),
    "first_map_only": (False, "node"), "scan_topic": ("scan", "node"),
    "map_topic": ("map", "node"),
    "always_reset_initial_pose": (False, "ignored: it chooses the pose after a lifecycle "
                                  "reset; the node has no lifecycle (it starts active and "
                                  "initialises once, from the sources listed in docs/node.md)"),
    "freespace_downsampling": (False, "ignored: uniform draws (global localization, random "
                               "particles) always use every free cell; nav2 offers it to "
                               "save memory on huge maps, mcl's free-cell index is 4 bytes a "
                               "cell"),
    "use_sim_time": (False, "ignored: the node runs on message stamps only (no ROS clock)"),
    "bond_heartbeat_period": (0.1, "ignored: no nav2 lifecycle manager bond"),
    "allow_parameter_qos_overrides": (True, "ignored: QoS is nav2's fixed profiles"),
    "introspection_mode": ("disabled", "ignored: no service introspection"),
    "service_introspection_mode": ("disabled", "ignored: no service introspection"),
    # ROS 1 amcl keys still found in migrated files
    "use_map_topic": (True, "ignored (ROS 1): the map comes from --map or the map topic"),
    "gui_publish_rate": (-1.0, "ignored (ROS 1): /particle_cloud goes out at every filter "
                         "update, as in nav2"),
    "restore_defaults": (False, "ignored (ROS 1 dynamic_reconfigure)"),
    "laser_model_type_compat": ("", "ignored (ROS 1)"),
}
SECTION_OF = {"pf": "particle_filter", "motion": "motion", "laser": "laser"}
NODE_RENAMES = {"initial_pose.x": "x", "initial_pose.y": "y", "initial_pose.z": "z",
                "initial_pose.yaw": "yaw"}
# mcl's extras that change results: off with a nav2 file unless it sets them
NAV2_OFF = {("particle_filter", "update_min_scan_change"): 0.0, ("motion", "slip_ratio"): 0.0,
            ("health", "recovery"): False}  # (the health assessment itself stays on)


@dataclass
class Nav2Params:
    config: Config
    node: dict  # node option values by nav2 name (frames, topics, initial pose, ...)
    honoured: list[str] = field(default_factory=list)  # keys the file set that are used
    ignored: dict[str, str] = field(default_factory=dict)  # keys the file set -> why not
    unknown: list[str] = field(default_factory=list)
    seed_from_entropy: bool = False

    @property
    def initial_pose(self) -> tuple[float, float, float] | None:
        """(x, y, yaw) when set_initial_pose is true."""
        n = self.node
        if not n.get("set_initial_pose"):
            return None
        return (float(n["initial_pose.x"]), float(n["initial_pose.y"]),
                float(n["initial_pose.yaw"]))


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def amcl_section(doc: Any) -> dict:
    """The flat ``ros__parameters`` of amcl in a nav2 params document."""
    if not isinstance(doc, dict):
        raise ConfigError("nav2 params: the file must be a YAML mapping")
    params = doc
    if "amcl" in params:
        params = params["amcl"]
    elif "/**" in params and isinstance(params["/**"], dict) and "amcl" not in params:
        params = params["/**"]
    if isinstance(params, dict) and "ros__parameters" in params:
        params = params["ros__parameters"]
    if not isinstance(params, dict):
        raise ConfigError("nav2 params: 'amcl: ros__parameters:' must be a mapping")
    return _flatten(params)


def from_nav2_params(doc: dict) -> Nav2Params:
    """Read a nav2 params document (see the module doc)."""
    params = amcl_section(doc)
    owner = {f.name: name for name, cls in SECTIONS.items() for f in fields(cls)}
    sections: dict[str, dict] = {name: {} for name in SECTIONS}
    node: dict = {}
    honoured, ignored, unknown = [], {}, []
    for key, (default, where) in NAV2_KEYS.items():
        if where.startswith("ignored"):
            continue
        value = params.get(key, default)
        if where == "node":
            node[key] = value
        else:
            sections[SECTION_OF[where]][key] = value
    for key, value in params.items():
        if key in NAV2_KEYS:
            where = NAV2_KEYS[key][1]
            if where.startswith("ignored"):
                ignored[key] = where.split(": ", 1)[1]
            else:
                honoured.append(key)
        elif key in owner and key not in ("scan_topic", "odom_frame_id", "base_frame_id"):
            sections[owner[key]][key] = value
            honoured.append(key)
        else:
            unknown.append(key)
    for (sec, key), off in NAV2_OFF.items():
        if sec in sections:
            sections[sec].setdefault(key, off)
    sections["laser"].setdefault("combination", "nav2")
    seed = sections["particle_filter"].get("random_seed", -1)
    entropy = isinstance(seed, int) and not isinstance(seed, bool) and seed < 0
    if entropy:
        sections["particle_filter"]["random_seed"] = secrets.randbits(31)
    _check_node(node)
    return Nav2Params(from_dict(sections), node, sorted(honoured), ignored, sorted(unknown),
                      entropy)


def _check_node(node: dict) -> None:
    def num(k: str, lo: float | None = None) -> None:
        v = node[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or (lo is not None and v < lo):
            raise ConfigError(f"nav2 params: {k} must be a finite number"
                              f"{f' >= {lo}' if lo is not None else ''}, got {v!r}")

    for k in ("initial_pose.x", "initial_pose.y", "initial_pose.z", "initial_pose.yaw"):
        num(k)
    num("transform_tolerance", 0.0)
    num("save_pose_rate")
    for k in ("set_initial_pose", "initialize_at_saved_pose", "tf_broadcast",
              "first_map_only"):
        if not isinstance(node[k], bool):
            raise ConfigError(f"nav2 params: {k} must be true or false, got {node[k]!r}")
    for k in ("global_frame_id", "odom_frame_id", "base_frame_id", "scan_topic", "map_topic",
              "saved_pose_filepath"):
        if not isinstance(node[k], str) or (not node[k] and k != "saved_pose_filepath"):
            raise ConfigError(f"nav2 params: {k} must be a non-empty string, got {node[k]!r}")


def load_nav2_params(path: str | Path) -> Nav2Params:
    import yaml

    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except OSError as e:
        raise ConfigError(f"cannot read nav2 params {path}: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"nav2 params {path} is not valid YAML: "
                          f"{str(e).splitlines()[0]}") from None
    return from_nav2_params(doc)


def parameter_table() -> list[tuple[str, str, str]]:
    """(key, nav2 default, what mcl does with it) for docs/node.md."""
    rows = []
    for key, (default, where) in NAV2_KEYS.items():
        if where.startswith("ignored"):
            what = where
        elif where == "node":
            what = "honoured (node)"
        else:
            what = f"honoured ({SECTION_OF[where]}.{key})"
        rows.append((key, repr(default), what))
    return rows
