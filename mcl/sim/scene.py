"""A scene (configs/scenes/*.yaml, schema in :mod:`mcl.sim`): sensor, odometry, route and
world specifications, and their parsing (:func:`load_scene`, :func:`scene_from_dict`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..config import seed_value
from ..errors import ConfigError
from ..types import LaserMount
from .effects import EFFECT_TYPES, EffectsSpec, parse_effects
from .schema import make_spec, numbers, point, section, tuples

MATERIALS = {-1: "none", 0: "grid", 1: "wall", 2: "mirror", 3: "glass", 4: "object"}
MATERIAL_CODES = {v: k for k, v in MATERIALS.items()}
SEGMENT_MATERIALS = ("wall", "mirror", "glass")


@dataclass(frozen=True)
class SensorSpec:
    n_beams: int = 360
    angle_min: float = -math.pi
    angle_max: float = math.pi - 2.0 * math.pi / 360  # last beam's bearing
    range_min: float = 0.1
    range_max: float = 12.0
    noise_sigma: float = 0.01  # m, Gaussian range noise
    rate_hz: float = 10.0
    mount: tuple = (0.15, 0.0, 0.0)  # laser x, y, yaw in base
    dropout_prob: float = 0.0  # share of beams randomly returning nothing
    time_increment: float = 0.0  # s between beams in the LaserScan (0: from the effects)

    def __post_init__(self) -> None:
        if self.n_beams < 2:
            raise ConfigError("sensor.n_beams must be >= 2")
        if not 0 < self.range_min < self.range_max:
            raise ConfigError("sensor: need 0 < range_min < range_max")
        if self.noise_sigma < 0 or self.rate_hz <= 0:
            raise ConfigError("sensor: noise_sigma must be >= 0 and rate_hz > 0")
        if not 0 <= self.dropout_prob < 1:
            raise ConfigError("sensor.dropout_prob must be in [0, 1)")
        if self.time_increment < 0:
            raise ConfigError("sensor.time_increment must be >= 0")
        if len(self.mount) != 3:
            raise ConfigError("sensor.mount must be [x, y, yaw]")

    @property
    def angle_increment(self) -> float:
        return (self.angle_max - self.angle_min) / (self.n_beams - 1)

    @property
    def laser_mount(self) -> LaserMount:
        x, y, yaw = self.mount
        return LaserMount(float(x), float(y), float(yaw))

    def bearings(self) -> np.ndarray:
        return self.angle_min + self.angle_increment * np.arange(self.n_beams)


@dataclass(frozen=True)
class OdometrySpec:
    alpha1: float = 0.02  # rot noise from rot   (variance factors, PR Table 5.6)
    alpha2: float = 0.005  # rot noise from trans
    alpha3: float = 0.02  # trans noise from trans
    alpha4: float = 0.005  # trans noise from rot
    scale: float = 1.01  # systematic: odometry reports scale * true distance
    yaw_drift_per_m: float = 0.005  # systematic heading drift, rad per metre driven
    rate_hz: float = 50.0

    def __post_init__(self) -> None:
        for n in ("alpha1", "alpha2", "alpha3", "alpha4"):
            if getattr(self, n) < 0:
                raise ConfigError(f"odometry.{n} must be >= 0")
        if self.rate_hz <= 0 or self.scale <= 0:
            raise ConfigError("odometry: rate_hz and scale must be > 0")


@dataclass(frozen=True)
class RouteSpec:
    waypoints: tuple = ()  # ((x, y), ...) in the map frame
    start_yaw: float | None = None  # default: facing the second waypoint
    speed: float = 0.5  # m/s on straight legs
    turn_rate: float = 0.8  # rad/s when turning in place (max angular rate on arcs)
    pause_s: float = 1.0  # standing still at the start
    corner_radius: float = 0.0  # > 0: arcs instead of turns in place at the waypoints

    def __post_init__(self) -> None:
        if len(self.waypoints) < 2:
            raise ConfigError("route.waypoints needs at least two [x, y] points")
        if self.speed <= 0 or self.turn_rate <= 0:
            raise ConfigError("route: speed and turn_rate must be > 0")
        if self.corner_radius < 0 or self.pause_s < 0:
            raise ConfigError("route: corner_radius and pause_s must be >= 0")


@dataclass(frozen=True)
class Segment:
    p1: tuple
    p2: tuple
    material: str = "wall"
    transmission: float = 0.0  # glass: probability that a beam passes

    def __post_init__(self) -> None:
        if self.material not in SEGMENT_MATERIALS:
            raise ConfigError(f"unknown segment material '{self.material}' "
                              f"(choices: {', '.join(SEGMENT_MATERIALS)})")
        if not 0.0 <= self.transmission <= 1.0:
            raise ConfigError("glass transmission must be in [0, 1]")
        if math.dist(self.p1, self.p2) < 1e-9:
            raise ConfigError(f"segment {list(self.p1)}-{list(self.p2)} has zero length")

    def as_dict(self) -> dict:
        d = {"p1": list(self.p1), "p2": list(self.p2), "material": self.material}
        if self.material == "glass":
            d["transmission"] = self.transmission
        return d


@dataclass(frozen=True)
class WorldSpec:
    segments: tuple = ()  # Segment, in scene order: walls, boxes, mirrors, glass, segments
    normal_return_deg: float = 2.0
    max_bounces: int = 3
    cast_grid: bool | None = None  # None: only when no wall segments exist
    carve_m: float = 0.1
    resolution: float = 0.05
    margin_m: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.normal_return_deg < 90.0:
            raise ConfigError("world.normal_return_deg must be in [0, 90)")
        if self.max_bounces < 0:
            raise ConfigError("world.max_bounces must be >= 0")
        if self.resolution <= 0 or self.margin_m < 0 or self.carve_m < 0:
            raise ConfigError("world: resolution must be > 0, margin_m and carve_m >= 0")

    def of(self, material: str) -> list[Segment]:
        return [s for s in self.segments if s.material == material]

    @property
    def has_walls(self) -> bool:
        return any(s.material == "wall" for s in self.segments)

    @property
    def uses_grid(self) -> bool:
        return (not self.has_walls) if self.cast_grid is None else bool(self.cast_grid)


@dataclass(frozen=True)
class Scene:
    map: str  # map_server YAML path ("" : rasterized from world segments)
    route: RouteSpec
    sensor: SensorSpec = field(default_factory=SensorSpec)
    odometry: OdometrySpec = field(default_factory=OdometrySpec)
    seed: int = 0
    base_dir: str = "."
    world: WorldSpec = field(default_factory=WorldSpec)
    effects: EffectsSpec = field(default_factory=EffectsSpec)

    def map_path(self) -> Path | None:
        if not self.map:
            return None
        p = Path(self.map)
        return p if p.is_absolute() else Path(self.base_dir) / p

    @property
    def true_mount(self) -> LaserMount:
        """The laser pose the scans are cast from (declared mount + mount_offset)."""
        m = self.sensor.laser_mount
        o = self.effects.mount_offset
        if o is None:
            return m
        return LaserMount(m.x + o.x_m, m.y + o.y_m, m.yaw + o.yaw_rad)


# -- parsing --------------------------------------------------------------------------------
def _segment(item, material: str, transmission: float, where: str) -> Segment:
    if isinstance(item, dict):
        bad = sorted(set(item) - {"p1", "p2", "material", "transmission"})
        if bad:
            raise ConfigError(f"unknown key(s) {', '.join(bad)} in {where} (valid: material, "
                              f"p1, p2, transmission)")
        if "p1" not in item or "p2" not in item:
            raise ConfigError(f"{where}: a segment needs p1 and p2")
        mat = str(item.get("material", material))
        tr = float(item.get("transmission", transmission if mat == "glass" else 0.0))
        return Segment(point(item["p1"], where), point(item["p2"], where), mat, tr)
    c = numbers(item, where)
    if len(c) != 4:
        raise ConfigError(f"{where}: a segment is [x1, y1, x2, y2], got {item!r}")
    return Segment((c[0], c[1]), (c[2], c[3]), material, transmission)


def _parse_world(vals: dict) -> WorldSpec:
    geometry = {"walls", "boxes", "mirrors", "glass", "segments", "glass_transmission"}
    scalars = set(WorldSpec.__dataclass_fields__) - {"segments"}
    bad = sorted(set(vals) - geometry - scalars)
    if bad:
        raise ConfigError(f"unknown key(s) {', '.join(bad)} in scene section 'world' "
                          f"(valid: {', '.join(sorted(geometry | scalars))})")
    glass_t = float(vals.get("glass_transmission", 0.7))
    segs: list[Segment] = []
    for i, line in enumerate(vals.get("walls") or []):
        c = numbers(line, f"world.walls[{i}]")
        if len(c) < 4 or len(c) % 2:
            raise ConfigError(f"world.walls[{i}]: a polyline is [x1, y1, x2, y2, ...]")
        pts = list(zip(c[0::2], c[1::2]))
        segs += [Segment(a, b, "wall") for a, b in zip(pts[:-1], pts[1:])]
    for i, box in enumerate(vals.get("boxes") or []):
        c = numbers(box, f"world.boxes[{i}]")
        if len(c) != 4:
            raise ConfigError(f"world.boxes[{i}]: a box is [x0, y0, x1, y1]")
        x0, y0, x1, y1 = c
        pts = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]
        segs += [Segment(a, b, "wall") for a, b in zip(pts[:-1], pts[1:])]
    for i, m in enumerate(vals.get("mirrors") or []):
        segs.append(_segment(m, "mirror", 0.0, f"world.mirrors[{i}]"))
    for i, g in enumerate(vals.get("glass") or []):
        segs.append(_segment(g, "glass", glass_t, f"world.glass[{i}]"))
    for i, s in enumerate(vals.get("segments") or []):
        if not isinstance(s, dict):
            raise ConfigError(f"world.segments[{i}]: {{p1, p2, material}} mapping expected")
        segs.append(_segment(s, "wall", glass_t, f"world.segments[{i}]"))
    kw = {k: vals[k] for k in scalars if k in vals}
    return make_spec(WorldSpec, {"segments": tuple(segs), **kw}, "scene section 'world'")


def apply_effects(scene: Scene, profile: dict | str | Path) -> Scene:
    """The scene with an effects profile laid over its effects (per effect, the profile wins).
    ``profile``: a mapping, or a YAML file, with an ``effects:`` section or the effect sections
    at its top level."""
    if not isinstance(profile, dict):
        from ..textfiles import load_yaml

        profile = load_yaml(profile, "effects profile", ConfigError) or {}
    if isinstance(profile, dict) and "effects" in profile:
        profile = profile["effects"]  # other keys (provenance, fit statistics) are ignored
    profile = profile or {}
    new = parse_effects(profile)
    merged = {k: getattr(new, k) if k in profile else getattr(scene.effects, k)
              for k in EFFECT_TYPES}
    return replace(scene, effects=EffectsSpec(**merged))


def _parse_sensor(vals: dict) -> SensorSpec:
    vals = dict(vals)
    if "fov_deg" in vals:
        if "angle_min" in vals or "angle_max" in vals:
            raise ConfigError("sensor: give fov_deg or angle_min/angle_max, not both")
        fov = math.radians(float(vals.pop("fov_deg")))
        n = int(vals.get("n_beams", SensorSpec.n_beams))
        if not 0 < fov <= 2.0 * math.pi + 1e-9:
            raise ConfigError("sensor.fov_deg must be in (0, 360]")
        if abs(fov - 2.0 * math.pi) < 1e-9:
            vals["angle_min"], vals["angle_max"] = -math.pi, math.pi - 2.0 * math.pi / n
        else:
            vals["angle_min"], vals["angle_max"] = -fov / 2.0, fov / 2.0
    vals = {k: tuples(v) for k, v in vals.items()}
    return make_spec(SensorSpec, vals, "scene section 'sensor'", ("fov_deg",))


def scene_from_dict(doc: dict, base_dir: str | Path = ".") -> Scene:
    if not isinstance(doc, dict) or "route" not in doc:
        raise ConfigError("a scene needs at least 'map' and 'route' sections")
    allowed = {"map", "route", "sensor", "odometry", "seed", "world", "effects"}
    unknown = sorted(set(doc) - allowed)
    if unknown:
        raise ConfigError(f"unknown scene key(s) {', '.join(unknown)} "
                          f"(valid: {', '.join(sorted(allowed))})")
    world = _parse_world(section(doc, "world"))
    if "map" not in doc and not world.has_walls:
        raise ConfigError("a scene needs at least 'map' and 'route' sections (or world "
                          "walls to rasterize its map from)")
    route_vals = {k: tuples(v) for k, v in section(doc, "route").items()}
    route = make_spec(RouteSpec, route_vals, "scene section 'route'")
    odom = make_spec(OdometrySpec, section(doc, "odometry"), "scene section 'odometry'")
    effects = parse_effects(doc.get("effects"))
    return Scene(str(doc.get("map") or ""), route, _parse_sensor(section(doc, "sensor")),
                 odom, seed_value(doc.get("seed", 0)), str(base_dir), world, effects)


def load_scene(path: str | Path) -> Scene:
    from ..textfiles import load_yaml

    path = Path(path)
    doc = load_yaml(path, "scene", ConfigError)
    return scene_from_dict(doc, path.parent)
