"""Lidar simulator: a map and a route become laser scans, noisy odometry and ground truth.

Geometry is an occupancy grid and/or vector segments with materials (wall, mirror, glass), plus
unmapped circles; one numba kernel (:mod:`mcl.kernels.segments`) casts each beam against all of
them (nearest hit wins), reflecting at mirrors and passing glass with a probability. The robot
drives straight legs between waypoints with turns in place (optionally rounded corners);
odometry increments get Probabilistic-Robotics noise (Table 5.6, alpha1..alpha4) and a
systematic scale / heading drift. Effects real sensors have and simple simulators leave out are
switchable (all off by default), so that the sim-vs-real diagnosis can replay what it found.
Writing a bag is the I/O layer's job (:func:`mcl.jobs.simulate.simulate`).

Scene YAML (configs/scenes/*.yaml; metres, radians unless a name says ``_deg``; map frame)::

    map: ../../maps/office.yaml   # map_server YAML the scene runs in / a user localizes in;
                                  # optional when world.walls/boxes define the walls (then the
                                  # map is rasterized from the segments, see rasterize_world)
    seed: 7                       # one seed for everything (odometry, noise, glass, effects)
    route:
      waypoints: [[x, y], ...]    # >= 2; straight legs, turns in place at the waypoints
      start_yaw: null             # default: facing the second waypoint
      speed: 0.5                  # m/s on straight legs
      turn_rate: 0.8              # rad/s turning in place; the max angular rate on arcs
      pause_s: 1.0                # standing still at the start
      corner_radius: 0.0          # > 0: round corners with arcs of this radius (shrunk to fit
                                  # half the shorter leg; turns over 150 deg stay in place)
    sensor:
      n_beams: 360
      angle_min: -3.14159         # first beam's bearing in the laser frame
      angle_max: 3.12414          # last beam's bearing
      fov_deg: 270                # alternative to angle_min/max: centred field of view
                                  # (360: the full circle without a duplicate beam)
      range_min: 0.1
      range_max: 12.0             # limits the total path (mirror bounces included)
      noise_sigma: 0.01           # m, Gaussian range noise
      rate_hz: 10.0
      mount: [0.15, 0.0, 0.0]     # declared laser pose in base (x, y, yaw): /tf_static
      dropout_prob: 0.0           # share of beams randomly returning nothing
      time_increment: 0.0         # s between beams as written in the LaserScan; 0: that of
                                  # motion_distortion if on, else 0
    odometry: {alpha1: 0.02, alpha2: 0.005, alpha3: 0.02, alpha4: 0.005, scale: 1.01,
               yaw_drift_per_m: 0.005, rate_hz: 50.0}
    world:
      walls: [[x1, y1, x2, y2, ...], ...]   # polylines (>= 2 points each) of wall segments
      boxes: [[x0, y0, x1, y1], ...]        # axis-aligned rectangles of walls (furniture)
      mirrors: [[x1, y1, x2, y2], ...]      # or [{p1: [x, y], p2: [x, y]}, ...]
      glass: [[x1, y1, x2, y2], ...]        # or [{p1, p2, transmission}, ...]
      segments: [{p1: [x, y], p2: [x, y], material: wall|mirror|glass, transmission: 0.7}]
      glass_transmission: 0.7     # default transmission probability of a glass pane
      normal_return_deg: 2.0      # a mirror returns its own surface below this incidence
      max_bounces: 3              # reflections before a ray is lost (no return)
      cast_grid: null             # cast against the map's occupied cells too; default: only
                                  # when the scene has no wall segments (walls from the map)
      carve_m: 0.1                # when casting the grid: occupied cells within this of a
                                  # mirror/glass segment are cleared (the segment replaces them)
      resolution: 0.05            # rasterized map (no map file): cell size, m
      margin_m: 1.0               # rasterized map: border around the segments
    effects:                      # each effect is on when its section is present
      range_bias: {scale: 1.0, offset_m: 0.0}
      mount_offset: {x_m: 0.0, y_m: 0.0, yaw_rad: 0.0}
      latency: {delay_s: 0.0}
      motion_distortion: {scan_time_s: 0.1, stamp_beam: first}   # first | last | middle
      raydrop: {incidence_deg: 75.0, width_deg: 5.0, segments: [[x1, y1, x2, y2], ...],
                tolerance_m: 0.05}
      mixed_pixels: {beam_width_rad: 0.005, sub_rays: 9, edge_tol_m: 0.1}
      unmapped_objects: {short_weight: 0.0, short_rate: 0.5, persistent: true,
                         where: [[x, y, radius], ...],
                         people: [{path: [[x, y], ...], radius: 0.25, speed: 1.0},
                                  {position: [x, y], radius: 0.25}],
                         wander_m: 1.0, speed: 0.8}
      noise: {sigma_m: 0.02}
      mirror: {segments: [[x1, y1, x2, y2], ...]}
      glass: {segments: [[x1, y1, x2, y2], ...], transmission: 0.7}   # or one per segment

Inside an effect section ``enabled: false`` switches it off, and ``note`` and keys ending in
``_std`` or ``_stderr`` (uncertainties a fit may write) are ignored; other unknown keys are an
error. An effects profile (a YAML file with an ``effects:`` section, or the effect sections at
its top level) can be laid over a scene with :func:`apply_effects` (``mcl simulate
--effects``).

What each effect does, exactly (z_true: the range the geometry gives, path length through
mirrors included; the order of application is the order of this list):

- ``mount_offset``: the scans are cast from the TRUE laser pose ``sensor.mount + (x_m, y_m,
  yaw_rad)`` (component-wise, in base); /tf_static declares ``sensor.mount``.
- ``motion_distortion``: beam j is measured at ``t_scan + (j - j_ref) * scan_time_s /
  n_beams`` and cast from the (true) pose at that time; j_ref = 0 (first), n - 1 (last) or
  (n - 1) / 2 (middle) is the beam the stamp refers to. The LaserScan's time_increment is
  ``scan_time_s / n_beams`` unless sensor.time_increment says otherwise.
- ``latency``: header stamp = measurement time (of beam j_ref) + delay_s; the geometry is at
  the measurement time. Ground truth (truth.tum) is the true pose at the header stamps.
- ``mixed_pixels``: ``sub_rays`` rays over [bearing - beam_width_rad, bearing +
  beam_width_rad]; if the footprint holds a depth edge (see
  :func:`mcl.kernels.segments.cast_world_rays`) the beam returns the mean range of the sub-rays
  that return (between foreground and background), otherwise the centre ray's range.
- ``raydrop``: a beam that returns is dropped with probability
  ``1 / (1 + exp(-(incidence_deg_final - incidence_deg) / width_deg))`` (incidence at the
  surface that returned it), and always when that surface point lies within tolerance_m of one
  of ``segments`` (dark surfaces that return nothing).
- ``unmapped_objects``: circles the rays hit (not in the map). ``where`` circles stay where
  they are when ``persistent``, else each moves on a circle of radius wander_m around its place
  at ``speed`` (random phase); people with a ``path`` walk it back and forth at their speed
  (default ``speed``), people with a ``position`` stand; ``persistent: true`` freezes people at
  their first point too. Circles move per scan. ``short_weight``: additionally each beam
  returns, with that probability, a short reading drawn from Exp(short_rate) truncated to
  [0, z_true] (or [0, range_max] for a beam without return): the beam model's z_short.
- ``range_bias``: z = scale * z + offset_m (before noise); a biased range >= range_max is no
  return.
- ``noise``: Gaussian range noise sigma_m instead of sensor.noise_sigma.
- ``mirror`` / ``glass``: surfaces the scene lacks (what ``mcl diagnose`` fits), added to the
  world as mirror / glass segments (:func:`effective_world`); wall segments nearly parallel to
  one and within world.carve_m of it are cut there (grid cells are carved as for the scene's
  own mirrors), so a mirror fitted onto a mapped wall replaces that part of the wall.

Everything is recorded (with all parameters) in :func:`describe_run` -> truth.json.

API: ``load_scene(path)`` / ``scene_from_dict(doc, base_dir)`` -> :class:`Scene`;
``scene_map(scene)`` -> the OccupancyMap (its file, or ``rasterize_world``);
``simulate(scene, omap, t0, progress)`` -> :class:`SimulatedRun` (scans with header stamps,
odometry, ground truth at the stamps, declared and true mount, per-beam diagnostics ``beams``:
arrays (scans, beams) range_true, incidence, bounces, first_material, first_segment,
final_material, dropped, short); ``apply_effects(scene, profile)``; ``describe_run(run)`` ->
truth.json content. :class:`SimWorld` (``build_world(scene, omap)``) casts arbitrary rays in
the map frame with the same physics and per-beam outputs (``SimWorld.cast``), for the
diagnosis. ``plan_route``, ``check_route_free``, ``noisy_odometry``, ``simulate_scan`` (the
plain grid scan) and ``interpolate_poses`` are the building blocks.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .config import seed_value
from .errors import ConfigError
from .kernels.edt import distance_transform
from .kernels.segments import cast_world_rays, cast_world_rays_parallel
from .kernels.sensor import cast_rays
from .maps import FREE, OCCUPIED, UNKNOWN, OccupancyMap, load_map
from .types import LaserMount, OdomSample, Pose2D, Scan, wrap_angle

#: material codes of the per-beam diagnostics (mcl.kernels.segments)
MATERIALS = {-1: "none", 0: "grid", 1: "wall", 2: "mirror", 3: "glass", 4: "object"}
MATERIAL_CODES = {v: k for k, v in MATERIALS.items()}
SEGMENT_MATERIALS = ("wall", "mirror", "glass")
PARALLEL_RAYS = 20_000  # ray batches from this size on are cast on all threads
GLASS_DRAWS = 4  # uniforms per beam for glass panes (the k-th pane met uses the k-th, cycling)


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


# -- world ----------------------------------------------------------------------------------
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


# -- effects --------------------------------------------------------------------------------
@dataclass(frozen=True)
class RangeBias:
    scale: float = 1.0
    offset_m: float = 0.0

    def __post_init__(self) -> None:
        if not self.scale > 0:
            raise ConfigError("effects.range_bias.scale must be > 0")


@dataclass(frozen=True)
class MountOffset:
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class Latency:
    delay_s: float = 0.0


@dataclass(frozen=True)
class MotionDistortion:
    scan_time_s: float | None = None  # None: 1 / sensor.rate_hz
    stamp_beam: str = "first"

    def __post_init__(self) -> None:
        if self.stamp_beam not in ("first", "last", "middle"):
            raise ConfigError("effects.motion_distortion.stamp_beam must be first, last or "
                              "middle")
        if self.scan_time_s is not None and not self.scan_time_s > 0:
            raise ConfigError("effects.motion_distortion.scan_time_s must be > 0")


@dataclass(frozen=True)
class RayDrop:
    incidence_deg: float = 75.0
    width_deg: float = 5.0
    segments: tuple = ()  # ((x1, y1, x2, y2), ...) surfaces that return nothing
    tolerance_m: float = 0.05

    def __post_init__(self) -> None:
        if not self.width_deg > 0 or self.tolerance_m < 0:
            raise ConfigError("effects.raydrop: width_deg must be > 0, tolerance_m >= 0")
        if any(len(s) != 4 for s in self.segments):
            raise ConfigError("effects.raydrop.segments: each is [x1, y1, x2, y2]")

    def drop_probability(self, incidence_rad: np.ndarray) -> np.ndarray:
        """P(no return) at the incidence (rad) of the returning surface; NaN -> 0."""
        x = (np.degrees(np.asarray(incidence_rad, dtype=np.float64)) - self.incidence_deg)
        with np.errstate(over="ignore", invalid="ignore"):
            p = 1.0 / (1.0 + np.exp(-x / self.width_deg))
        return np.nan_to_num(p, nan=0.0)


@dataclass(frozen=True)
class MixedPixels:
    beam_width_rad: float = 0.005
    sub_rays: int = 9
    edge_tol_m: float = 0.1

    def __post_init__(self) -> None:
        if not self.beam_width_rad > 0 or self.sub_rays < 3 or self.edge_tol_m < 0:
            raise ConfigError("effects.mixed_pixels: beam_width_rad > 0, sub_rays >= 3, "
                              "edge_tol_m >= 0")


@dataclass(frozen=True)
class Person:
    path: tuple = ()  # ((x, y), ...): walked back and forth
    position: tuple | None = None  # standing
    radius: float = 0.25
    speed: float | None = None  # default: unmapped_objects.speed

    def __post_init__(self) -> None:
        if (len(self.path) >= 2) == (self.position is not None):
            raise ConfigError("effects.unmapped_objects.people: each needs either a path "
                              "(>= 2 points) or a position")
        if not self.radius > 0:
            raise ConfigError("effects.unmapped_objects.people: radius must be > 0")


@dataclass(frozen=True)
class UnmappedObjects:
    short_weight: float = 0.0
    short_rate: float = 0.5  # 1/m
    where: tuple = ()  # ((x, y, radius), ...)
    people: tuple = ()  # Person
    persistent: bool = True
    wander_m: float = 1.0
    speed: float = 0.8

    def __post_init__(self) -> None:
        if not 0.0 <= self.short_weight <= 1.0 or not self.short_rate > 0:
            raise ConfigError("effects.unmapped_objects: short_weight in [0, 1], "
                              "short_rate > 0")
        if any(len(w) != 3 or not w[2] > 0 for w in self.where):
            raise ConfigError("effects.unmapped_objects.where: each is [x, y, radius > 0]")
        if self.wander_m < 0 or self.speed < 0:
            raise ConfigError("effects.unmapped_objects: wander_m and speed must be >= 0")


@dataclass(frozen=True)
class MirrorEffect:
    """Mirror segments the scene lacks (``effects.mirror``), added to the world as mirrors."""

    segments: tuple = ()  # ((x1, y1, x2, y2), ...) map frame

    def __post_init__(self) -> None:
        if any(len(s) != 4 for s in self.segments):
            raise ConfigError("effects.mirror.segments: each is [x1, y1, x2, y2]")


@dataclass(frozen=True)
class GlassEffect:
    """Glass panes the scene lacks (``effects.glass``); ``transmission``: one probability
    for all panes or one per pane."""

    segments: tuple = ()  # ((x1, y1, x2, y2), ...) map frame
    transmission: tuple | float = 0.7

    def __post_init__(self) -> None:
        if any(len(s) != 4 for s in self.segments):
            raise ConfigError("effects.glass.segments: each is [x1, y1, x2, y2]")
        t = self.transmissions()
        if len(t) != len(self.segments) or not all(0.0 <= v <= 1.0 for v in t):
            raise ConfigError("effects.glass.transmission: a number in [0, 1] or one per "
                              "segment")

    def transmissions(self) -> tuple:
        t = self.transmission
        if isinstance(t, (int, float)) and not isinstance(t, bool):
            return (float(t),) * len(self.segments)
        try:
            return tuple(float(v) for v in t)
        except (TypeError, ValueError):
            raise ConfigError(f"effects.glass.transmission: expected a number or a list of "
                              f"numbers, got {t!r}") from None


@dataclass(frozen=True)
class Noise:
    sigma_m: float = 0.01

    def __post_init__(self) -> None:
        if self.sigma_m < 0:
            raise ConfigError("effects.noise.sigma_m must be >= 0")


EFFECT_TYPES = {"range_bias": RangeBias, "mount_offset": MountOffset, "latency": Latency,
                "motion_distortion": MotionDistortion, "raydrop": RayDrop,
                "mixed_pixels": MixedPixels, "unmapped_objects": UnmappedObjects,
                "noise": Noise, "mirror": MirrorEffect, "glass": GlassEffect}


@dataclass(frozen=True)
class EffectsSpec:
    """Switchable sensor effects; None = off (see the module docstring for the models)."""

    range_bias: RangeBias | None = None
    mount_offset: MountOffset | None = None
    latency: Latency | None = None
    motion_distortion: MotionDistortion | None = None
    raydrop: RayDrop | None = None
    mixed_pixels: MixedPixels | None = None
    unmapped_objects: UnmappedObjects | None = None
    noise: Noise | None = None
    mirror: MirrorEffect | None = None
    glass: GlassEffect | None = None

    def enabled(self) -> dict:
        """{effect name: its parameters} of the effects that are on (JSON-ready)."""
        out = {}
        for name in EFFECT_TYPES:
            v = getattr(self, name)
            if v is not None:
                out[name] = _plain(asdict(v))
        return out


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
def _plain(v):
    """Tuples to lists, recursively (JSON / YAML friendly)."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _tuples(v):
    if isinstance(v, list):
        return tuple(_tuples(x) for x in v)
    return v


def _section(doc: dict, name: str) -> dict:
    vals = doc.get(name) or {}
    if not isinstance(vals, dict):
        raise ConfigError(f"scene section '{name}' must be a mapping")
    return vals


def _coerce(name: str, kind: str, v, where: str):
    """Numbers must be YAML numbers (ints where the field is an int), flags booleans."""
    if v is None and kind.endswith("| None"):
        return v
    base = kind.split("|")[0].strip()
    if base in ("float", "int"):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"{where}: {name} must be a number, got {v!r}")
        if base == "int":
            if not float(v).is_integer():
                raise ConfigError(f"{where}: {name} must be an integer, got {v!r}")
            return int(v)
        return float(v)
    if base == "bool" and not isinstance(v, bool):
        raise ConfigError(f"{where}: {name} must be true or false, got {v!r}")
    return v


def _make(cls, vals: dict, where: str, also_valid: tuple = ()):
    fields = cls.__dataclass_fields__
    bad = sorted(set(vals) - set(fields))
    if bad:
        raise ConfigError(f"unknown key(s) {', '.join(bad)} in {where} "
                          f"(valid: {', '.join(sorted([*fields, *also_valid]))})")
    vals = {k: _coerce(k, str(fields[k].type), v, where) for k, v in vals.items()}
    try:
        return cls(**vals)
    except TypeError as e:
        raise ConfigError(f"{where}: {e}") from None


def _point(v, where: str) -> tuple:
    try:
        x, y = (float(c) for c in v)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: a point is [x, y], got {v!r}") from None
    return (x, y)


def _numbers(v, where: str) -> list[float]:
    try:
        return [float(c) for c in v]
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected a list of numbers, got {v!r}") from None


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
        return Segment(_point(item["p1"], where), _point(item["p2"], where), mat, tr)
    c = _numbers(item, where)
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
        c = _numbers(line, f"world.walls[{i}]")
        if len(c) < 4 or len(c) % 2:
            raise ConfigError(f"world.walls[{i}]: a polyline is [x1, y1, x2, y2, ...]")
        pts = list(zip(c[0::2], c[1::2]))
        segs += [Segment(a, b, "wall") for a, b in zip(pts[:-1], pts[1:])]
    for i, box in enumerate(vals.get("boxes") or []):
        c = _numbers(box, f"world.boxes[{i}]")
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
    return _make(WorldSpec, {"segments": tuple(segs), **kw}, "scene section 'world'")


def _parse_effect(name: str, vals) -> object | None:
    if vals is None:
        vals = {}
    if not isinstance(vals, dict):
        raise ConfigError(f"effects.{name} must be a mapping of its parameters")
    vals = {k: v for k, v in vals.items()
            if k != "note" and not str(k).endswith(("_std", "_stderr"))}
    if not vals.pop("enabled", True):
        return None
    vals = {k: _tuples(v) for k, v in vals.items()}
    if name == "unmapped_objects" and "people" in vals:
        people = []
        for i, p in enumerate(vals["people"]):
            if not isinstance(p, dict):
                raise ConfigError(f"effects.unmapped_objects.people[{i}]: a mapping with "
                                  f"path or position, radius")
            people.append(_make(Person, p, f"effects.unmapped_objects.people[{i}]"))
        vals["people"] = tuple(people)
    return _make(EFFECT_TYPES[name], vals, f"effects.{name}")


def parse_effects(doc: dict | None) -> EffectsSpec:
    """EffectsSpec from an ``effects:`` mapping {name: {parameters}}; unknown names are an
    error that lists the choices."""
    doc = doc or {}
    if not isinstance(doc, dict):
        raise ConfigError("effects must be a mapping {effect name: parameters}")
    bad = sorted(set(doc) - set(EFFECT_TYPES))
    if bad:
        raise ConfigError(f"unknown effect(s) {', '.join(bad)} "
                          f"(choices: {', '.join(EFFECT_TYPES)})")
    return EffectsSpec(**{k: _parse_effect(k, v) for k, v in doc.items()})


def apply_effects(scene: Scene, profile: dict | str | Path) -> Scene:
    """The scene with an effects profile laid over its effects (per effect, the profile wins).
    ``profile``: a mapping, or a YAML file, with an ``effects:`` section or the effect sections
    at its top level."""
    if not isinstance(profile, dict):
        from .textfiles import load_yaml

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
    vals = {k: _tuples(v) for k, v in vals.items()}
    return _make(SensorSpec, vals, "scene section 'sensor'", ("fov_deg",))


def scene_from_dict(doc: dict, base_dir: str | Path = ".") -> Scene:
    if not isinstance(doc, dict) or "route" not in doc:
        raise ConfigError("a scene needs at least 'map' and 'route' sections")
    allowed = {"map", "route", "sensor", "odometry", "seed", "world", "effects"}
    unknown = sorted(set(doc) - allowed)
    if unknown:
        raise ConfigError(f"unknown scene key(s) {', '.join(unknown)} "
                          f"(valid: {', '.join(sorted(allowed))})")
    world = _parse_world(_section(doc, "world"))
    if "map" not in doc and not world.has_walls:
        raise ConfigError("a scene needs at least 'map' and 'route' sections (or world "
                          "walls to rasterize its map from)")
    route_vals = {k: _tuples(v) for k, v in _section(doc, "route").items()}
    route = _make(RouteSpec, route_vals, "scene section 'route'")
    odom = _make(OdometrySpec, _section(doc, "odometry"), "scene section 'odometry'")
    effects = parse_effects(doc.get("effects"))
    return Scene(str(doc.get("map") or ""), route, _parse_sensor(_section(doc, "sensor")),
                 odom, seed_value(doc.get("seed", 0)), str(base_dir), world, effects)


def load_scene(path: str | Path) -> Scene:
    from .textfiles import load_yaml

    path = Path(path)
    doc = load_yaml(path, "scene", ConfigError)
    return scene_from_dict(doc, path.parent)


# -- maps -----------------------------------------------------------------------------------
def _segment_distance(px: np.ndarray, py: np.ndarray, a, b) -> tuple[np.ndarray, np.ndarray]:
    """Distance of points to segment a-b and the projection parameter (clipped to [0, 1])."""
    ex, ey = b[0] - a[0], b[1] - a[1]
    u = ((px - a[0]) * ex + (py - a[1]) * ey) / (ex * ex + ey * ey)
    uc = np.clip(u, 0.0, 1.0)
    return np.hypot(px - (a[0] + uc * ex), py - (a[1] + uc * ey)), u


def _mark_segment(mask: np.ndarray, omap_origin, res: float, a, b, radius: float,
                  interior_only: bool = False) -> None:
    """Set mask cells whose centre lies within ``radius`` of segment a-b."""
    h, w = mask.shape
    ox, oy = omap_origin
    lo_x = int(math.floor((min(a[0], b[0]) - radius - ox) / res)) - 1
    hi_x = int(math.ceil((max(a[0], b[0]) + radius - ox) / res)) + 1
    lo_y = int(math.floor((min(a[1], b[1]) - radius - oy) / res)) - 1
    hi_y = int(math.ceil((max(a[1], b[1]) + radius - oy) / res)) + 1
    ix = np.arange(max(lo_x, 0), min(hi_x, w))
    iy = np.arange(max(lo_y, 0), min(hi_y, h))
    if ix.size == 0 or iy.size == 0:
        return
    cx = ox + (ix + 0.5) * res
    cy = oy + (iy + 0.5) * res
    gx, gy = np.meshgrid(cx, cy)
    d, u = _segment_distance(gx, gy, a, b)
    sel = d <= radius
    if interior_only:
        sel &= (u >= 0.0) & (u <= 1.0)
    sub = mask[iy[0]:iy[-1] + 1, ix[0]:ix[-1] + 1]
    sub |= sel


def rasterize_world(world: WorldSpec, free_seeds=(), resolution: float | None = None,
                    margin_m: float | None = None) -> OccupancyMap:
    """The architectural map of a segment world: every segment (walls, mirrors and glass)
    marks the cells whose centre lies within 0.75 cells of it as occupied (a one-cell line,
    4-connected on diagonals, so no ray slips through). The origin puts cell centres on
    multiples of the resolution, so axis-aligned walls at such coordinates lie on cell centres.
    Cells reachable from ``free_seeds`` (map points, e.g. the waypoints) are free, the other
    cells unknown (nothing behind mirrors); without seeds all non-occupied cells are free."""
    from scipy.ndimage import label

    res = float(resolution or world.resolution)
    margin = float(world.margin_m if margin_m is None else margin_m)
    if not world.segments:
        raise ConfigError("world has no segments to rasterize a map from")
    pts = np.array([p for s in world.segments for p in (s.p1, s.p2)], dtype=np.float64)
    lo = pts.min(axis=0) - margin
    hi = pts.max(axis=0) + margin
    origin = np.floor(lo / res) * res - res / 2.0
    w = int(math.ceil((hi[0] - origin[0]) / res)) + 1
    h = int(math.ceil((hi[1] - origin[1]) / res)) + 1
    occ = np.zeros((h, w), dtype=bool)
    for s in world.segments:
        _mark_segment(occ, origin, res, s.p1, s.p2, 0.75 * res)
    data = np.full((h, w), FREE, dtype=np.int8)
    if len(free_seeds):
        labels, _ = label(~occ)
        keep = set()
        for x, y in free_seeds:
            ix = int(math.floor((x - origin[0]) / res))
            iy = int(math.floor((y - origin[1]) / res))
            if 0 <= ix < w and 0 <= iy < h and labels[iy, ix] > 0:
                keep.add(int(labels[iy, ix]))
        data[~np.isin(labels, sorted(keep))] = UNKNOWN
    data[occ] = OCCUPIED
    return OccupancyMap(data, res, (float(origin[0]), float(origin[1]), 0.0),
                        source="rasterized scene segments")


def scene_map(scene: Scene) -> OccupancyMap:
    """The scene's map: its map file, else the rasterized world (free from the waypoints)."""
    p = scene.map_path()
    if p is not None:
        return load_map(p)
    return rasterize_world(scene.world, scene.route.waypoints)


class SimWorld:
    """A world compiled for the ray kernel, in the grid frame of ``omap``.

    ``cast`` is the public entry (map frame in, metres out); the diagnosis reuses it to get
    per-beam bounces, materials, incidence and segment ids at given poses.
    """

    def __init__(self, world: WorldSpec, omap: OccupancyMap) -> None:
        self.spec = world
        self.omap = omap
        res = omap.resolution
        segs = world.segments
        self.segments_m = np.array([[*s.p1, *s.p2] for s in segs], dtype=np.float64
                                   ).reshape(-1, 4)
        self.materials = np.array([MATERIAL_CODES[s.material] for s in segs], dtype=np.int64)
        cells = np.empty((len(segs), 6), dtype=np.float64)
        if len(segs):
            cells[:, 0:2] = omap.world_to_grid(self.segments_m[:, 0:2])
            cells[:, 2:4] = omap.world_to_grid(self.segments_m[:, 2:4])
            cells[:, 4] = self.materials
            cells[:, 5] = [s.transmission for s in segs]
        self.seg_cells = cells
        self.has_glass = bool((self.materials == MATERIAL_CODES["glass"]).any())
        if world.uses_grid:
            occ = omap.occupied.copy()
            carve = np.zeros_like(occ)
            for s in segs:
                if s.material in ("mirror", "glass") and world.carve_m > 0:
                    _mark_segment(carve, omap.origin[:2], res, s.p1, s.p2, world.carve_m,
                                  interior_only=True)
            if abs(omap.origin[2]) > 1e-12 and carve.any():
                raise ConfigError("carving mirror/glass cells needs a map with origin yaw 0")
            occ &= ~carve
            self.blocked = occ.astype(np.uint8)
            self.skip = (np.minimum(distance_transform(occ), 1e6).astype(np.float32)
                         if occ.any() else np.full(occ.shape, 1e6, np.float32))
        else:
            self.blocked = np.zeros((1, 1), dtype=np.uint8)
            self.skip = np.full((1, 1), 1e6, dtype=np.float32)

    def params(self, mixed: MixedPixels | None = None) -> np.ndarray:
        p = np.array([math.radians(self.spec.normal_return_deg), self.spec.max_bounces,
                      0.0, 1.0, 0.0])
        if mixed is not None:
            p[2:5] = mixed.beam_width_rad, mixed.sub_rays, mixed.edge_tol_m / self.omap.resolution
        return p

    def circles_to_cells(self, circles_m: np.ndarray | None) -> np.ndarray:
        if circles_m is None or len(circles_m) == 0:
            return np.zeros((0, 3), dtype=np.float64)
        c = np.asarray(circles_m, dtype=np.float64).reshape(-1, 3)
        out = np.empty_like(c)
        out[:, :2] = self.omap.world_to_grid(c[:, :2])
        out[:, 2] = c[:, 2] / self.omap.resolution
        return out

    def cast_cells(self, origins: np.ndarray, angles: np.ndarray, max_cells: float,
                   uniforms: np.ndarray, circles: np.ndarray, params: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        n = origins.shape[0]
        out_f = np.empty((n, 4), dtype=np.float64)
        out_i = np.empty((n, 4), dtype=np.int64)
        kernel = cast_world_rays_parallel if n >= PARALLEL_RAYS else cast_world_rays
        kernel(np.ascontiguousarray(origins, dtype=np.float64),
               np.ascontiguousarray(angles, dtype=np.float64), float(max_cells),
               self.seg_cells, circles, self.blocked, self.skip, params,
               np.ascontiguousarray(uniforms, dtype=np.float64), out_f, out_i)
        return out_f, out_i

    def cast(self, origins_xy: np.ndarray, angles: np.ndarray, max_range: float,
             uniforms: np.ndarray | None = None, circles_m: np.ndarray | None = None,
             mixed: MixedPixels | None = None) -> dict:
        """Cast rays from map points ``origins_xy`` (R, 2) along map-frame ``angles`` (R,).

        ``uniforms`` (R, K) in [0, 1) decide glass (None: a seeded draw would be the caller's
        job, so glass is then opaque); ``circles_m`` (C, 3) unmapped circles x, y, radius.
        Returns arrays (R,): range_m (inf = no return), incidence_rad (last surface met),
        hit_xy (R, 2) true map point of the return, bounces, first_material, first_segment
        (index into ``segments_m``, -1 grid/object/none), final_material.
        """
        origins_xy = np.atleast_2d(np.asarray(origins_xy, dtype=np.float64))
        angles = np.asarray(angles, dtype=np.float64).reshape(-1)
        if origins_xy.shape[0] == 1 and angles.size > 1:
            origins_xy = np.repeat(origins_xy, angles.size, axis=0)
        res = self.omap.resolution
        if uniforms is None:
            uniforms = np.zeros((angles.size, 0))
        out_f, out_i = self.cast_cells(self.omap.world_to_grid(origins_xy),
                                       angles - self.omap.origin[2], max_range / res,
                                       uniforms, self.circles_to_cells(circles_m),
                                       self.params(mixed))
        return {"range_m": out_f[:, 0] * res, "incidence_rad": out_f[:, 1],
                "hit_xy": self.omap.grid_to_world(out_f[:, 2:4]), "bounces": out_i[:, 0],
                "first_material": out_i[:, 1], "first_segment": out_i[:, 2],
                "final_material": out_i[:, 3]}


def _carve_wall(wall: Segment, seg: tuple, carve_m: float, max_angle_deg: float = 20.0
                ) -> list[Segment]:
    """The parts of ``wall`` farther than ``carve_m`` from the interior of ``seg`` (x1, y1,
    x2, y2) when the two are nearly parallel (the added surface replaces the wall there, as
    carving does on the grid); a wall crossing it at a larger angle is kept whole."""
    a, b = np.asarray(wall.p1, float), np.asarray(wall.p2, float)
    s1, e = np.asarray(seg[0:2], float), np.asarray(seg[2:4], float) - np.asarray(seg[0:2],
                                                                                  float)
    d = b - a
    le, ld = float(np.linalg.norm(e)), float(np.linalg.norm(d))
    if abs(float(d @ e)) / (le * ld) < math.cos(math.radians(max_angle_deg)):
        return [wall]
    n = np.array([-e[1], e[0]]) / le
    # wall point a + u d is carved when 0 <= v(u) <= 1 (projection on seg) and |h(u)| <= c
    lo, hi = 0.0, 1.0
    for c0, c1, vmin, vmax in ((float((a - s1) @ e) / le ** 2, float(d @ e) / le ** 2, 0.0, 1.0),
                               (float((a - s1) @ n), float(d @ n), -carve_m, carve_m)):
        if abs(c1) < 1e-15:
            if not vmin <= c0 <= vmax:
                return [wall]
            continue
        u1, u2 = sorted(((vmin - c0) / c1, (vmax - c0) / c1))
        lo, hi = max(lo, u1), min(hi, u2)
    if hi - lo <= 1e-12:
        return [wall]
    out = []
    for u_a, u_b in ((0.0, lo), (hi, 1.0)):
        if (u_b - u_a) * ld > 1e-6:
            pa, pb = a + u_a * d, a + u_b * d
            out.append(Segment((float(pa[0]), float(pa[1])), (float(pb[0]), float(pb[1])),
                               wall.material, wall.transmission))
    return out


def effective_world(scene: Scene) -> WorldSpec:
    """The scene's world with the ``mirror`` and ``glass`` effects' segments added (after the
    scene's own). Wall segments nearly parallel to an added segment and within
    ``world.carve_m`` of it are cut there, as the grid cells are carved, so an added mirror
    hung on a wall replaces the wall instead of hiding behind it."""
    fx = scene.effects
    extra: list[Segment] = []
    if fx.mirror is not None:
        extra += [Segment(_point(s[0:2], "effects.mirror"), _point(s[2:4], "effects.mirror"),
                          "mirror") for s in fx.mirror.segments]
    if fx.glass is not None:
        extra += [Segment(_point(s[0:2], "effects.glass"), _point(s[2:4], "effects.glass"),
                          "glass", t)
                  for s, t in zip(fx.glass.segments, fx.glass.transmissions())]
    if not extra:
        return scene.world
    segs = list(scene.world.segments)
    if scene.world.carve_m > 0:
        for x in extra:
            seg = (*x.p1, *x.p2)
            segs = [piece for w in segs for piece in
                    (_carve_wall(w, seg, scene.world.carve_m) if w.material == "wall"
                     else [w])]
    return replace(scene.world, segments=tuple(segs + extra))


def build_world(scene: Scene, omap: OccupancyMap) -> SimWorld:
    return SimWorld(effective_world(scene), omap)


# -- trajectory -----------------------------------------------------------------------------
def _corner_keys(route: RouteSpec, wps: np.ndarray, yaw0: float) -> tuple[list, list]:
    """Keyframes for a route with arcs of corner_radius at the interior waypoints."""
    legs = wps[1:] - wps[:-1]
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    heads = np.arctan2(legs[:, 1], legs[:, 0])
    n = len(wps)
    cut = np.zeros(n)  # tangent distance of the arc at each waypoint
    radius = np.zeros(n)
    phis = np.zeros(n)
    for i in range(1, n - 1):
        phi = wrap_angle(heads[i] - heads[i - 1])
        phis[i] = phi
        if abs(phi) < 1e-9 or abs(phi) > math.radians(150.0):
            continue
        half = math.tan(abs(phi) / 2.0)
        cut_i = min(route.corner_radius * half, 0.5 * lengths[i - 1], 0.5 * lengths[i])
        if cut_i > 1e-6:
            cut[i] = cut_i
            radius[i] = cut_i / half
    keys_t, keys_p = [0.0], [(wps[0, 0], wps[0, 1], yaw0)]
    t, yaw = route.pause_s, yaw0
    keys_t.append(t)
    keys_p.append((wps[0, 0], wps[0, 1], yaw))
    turn = wrap_angle(heads[0] - yaw)
    if abs(turn) > 1e-9:
        t += abs(turn) / route.turn_rate
        yaw += turn
        keys_t.append(t)
        keys_p.append((wps[0, 0], wps[0, 1], yaw))
    for i in range(n - 1):
        u = legs[i] / max(lengths[i], 1e-12)
        start = wps[i] + cut[i] * u
        end = wps[i + 1] - cut[i + 1] * u
        t += float(np.hypot(*(end - start))) / route.speed
        keys_t.append(t)
        keys_p.append((end[0], end[1], yaw))
        if i + 1 == n - 1:
            break
        phi = phis[i + 1]
        if radius[i + 1] > 0:
            r = radius[i + 1]
            side = 1.0 if phi > 0 else -1.0
            centre = end + side * r * np.array([-u[1], u[0]])
            rel = end - centre
            v = min(route.speed, route.turn_rate * r)
            dur = r * abs(phi) / v
            m = max(2, int(math.ceil(abs(phi) / math.radians(1.0))))
            for k in range(1, m + 1):
                th = phi * k / m
                c, s = math.cos(th), math.sin(th)
                p = centre + np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]])
                keys_t.append(t + dur * k / m)
                keys_p.append((p[0], p[1], yaw + th))
            t += dur
            yaw += phi
        elif abs(phi) > 1e-9:
            t += abs(phi) / route.turn_rate
            yaw += phi
            keys_t.append(t)
            keys_p.append((wps[i + 1, 0], wps[i + 1, 1], yaw))
    return keys_t, keys_p


def plan_route(route: RouteSpec, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth base poses (K, 3) at times (K,) every ``dt``: pause, then for each leg a
    turn in place towards the next waypoint and a straight drive at constant speed (with
    ``corner_radius`` > 0: arcs at the interior waypoints, at most turn_rate rad/s)."""
    wps = np.asarray(route.waypoints, dtype=np.float64)
    yaw0 = route.start_yaw
    if yaw0 is None:
        d = wps[1] - wps[0]
        yaw0 = math.atan2(d[1], d[0])
    if route.corner_radius > 0:
        keys_t, keys_p = _corner_keys(route, wps, yaw0)
    else:
        keys_t, keys_p = [0.0], [(wps[0, 0], wps[0, 1], yaw0)]
        t, yaw = route.pause_s, yaw0
        keys_t.append(t)
        keys_p.append((wps[0, 0], wps[0, 1], yaw))
        for a, b in zip(wps[:-1], wps[1:]):
            d = b - a
            heading = math.atan2(d[1], d[0])
            turn = wrap_angle(heading - yaw)
            if abs(turn) > 1e-9:
                t += abs(turn) / route.turn_rate
                yaw = yaw + turn  # unwrapped, interpolated linearly
                keys_t.append(t)
                keys_p.append((a[0], a[1], yaw))
            t += float(np.hypot(*d)) / route.speed
            keys_t.append(t)
            keys_p.append((b[0], b[1], yaw))
    kt = np.array(keys_t)
    kp = np.array(keys_p)
    times = np.arange(0.0, kt[-1] + 1e-9, dt)
    poses = np.column_stack([np.interp(times, kt, kp[:, i]) for i in range(3)])
    poses[:, 2] = (poses[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    return times, poses


def interpolate_poses(times: np.ndarray, poses: np.ndarray, t) -> np.ndarray:
    """Poses (3,) or (n, 3) at time(s) ``t``: linear in x, y and unwrapped yaw, clamped to the
    ends (the robot stands still before the start and after the end)."""
    t = np.asarray(t, dtype=np.float64)
    tt = np.atleast_1d(t)
    out = np.column_stack([np.interp(tt, times, poses[:, 0]),
                           np.interp(tt, times, poses[:, 1]),
                           np.interp(tt, times, np.unwrap(poses[:, 2]))])
    out[:, 2] = (out[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    return out if t.ndim else out[0]


def check_route_free(omap: OccupancyMap, poses: np.ndarray, clearance: float = 0.2) -> None:
    """ConfigError naming the first pose of the route that is off the map or too close to an
    obstacle."""
    g = omap.world_to_grid(poses[:, :2])
    ix = np.floor(g[:, 0]).astype(np.int64)
    iy = np.floor(g[:, 1]).astype(np.int64)
    off = (ix < 0) | (iy < 0) | (ix >= omap.width) | (iy >= omap.height)
    if off.any():
        k = int(np.argmax(off))
        raise ConfigError(f"route leaves the map at ({poses[k, 0]:.2f}, {poses[k, 1]:.2f})")
    dist = distance_transform(omap.occupied) * omap.resolution if omap.occupied.any() else None
    if dist is not None:
        bad = dist[iy, ix] < clearance
        if bad.any():
            k = int(np.argmax(bad))
            raise ConfigError(f"route passes within {clearance} m of an obstacle at "
                              f"({poses[k, 0]:.2f}, {poses[k, 1]:.2f})")


def noisy_odometry(poses: np.ndarray, spec: OdometrySpec, rng: np.random.Generator
                   ) -> np.ndarray:
    """Integrate true increments with PR Table 5.6 noise and systematic drift; the odom frame
    starts at the first true pose."""
    out = np.empty_like(poses)
    out[0] = poses[0]
    for k in range(1, len(poses)):
        p0, p1 = poses[k - 1], poses[k]
        dx, dy = p1[0] - p0[0], p1[1] - p0[1]
        trans = math.hypot(dx, dy)
        rot1 = wrap_angle(math.atan2(dy, dx) - p0[2]) if trans > 1e-6 else 0.0
        if abs(rot1) > math.pi / 2:  # driving backwards
            rot1 = wrap_angle(rot1 - math.pi)
            trans = -trans
        rot2 = wrap_angle(p1[2] - p0[2] - rot1)
        s1 = math.sqrt(spec.alpha1 * rot1 ** 2 + spec.alpha2 * trans ** 2)
        st = math.sqrt(spec.alpha3 * trans ** 2 + spec.alpha4 * (rot1 ** 2 + rot2 ** 2))
        s2 = math.sqrt(spec.alpha1 * rot2 ** 2 + spec.alpha2 * trans ** 2)
        n = rng.standard_normal(3)
        r1 = rot1 + s1 * n[0]
        tr = spec.scale * trans + st * n[1]
        r2 = rot2 + s2 * n[2] + spec.yaw_drift_per_m * abs(trans)
        th = out[k - 1, 2]
        out[k, 0] = out[k - 1, 0] + tr * math.cos(th + r1)
        out[k, 1] = out[k - 1, 1] + tr * math.sin(th + r1)
        out[k, 2] = wrap_angle(th + r1 + r2)
    return out


# -- unmapped objects -----------------------------------------------------------------------
def _ping_pong(path: np.ndarray, s: float) -> np.ndarray:
    seg = np.hypot(*np.diff(path, axis=0).T)
    total = float(seg.sum())
    if total <= 0:
        return path[0]
    s = s % (2.0 * total)
    if s > total:
        s = 2.0 * total - s
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    return np.array([np.interp(s, cum, path[:, 0]), np.interp(s, cum, path[:, 1])])


class ObjectMotion:
    """Positions of the unmapped circles over time (map frame, metres)."""

    def __init__(self, spec: UnmappedObjects, rng: np.random.Generator) -> None:
        self.spec = spec
        self.where = np.asarray(spec.where, dtype=np.float64).reshape(-1, 3)
        self.phase = rng.uniform(0.0, 2.0 * math.pi, len(self.where)) \
            if not spec.persistent and len(self.where) else np.zeros(len(self.where))

    def circles(self, t: float) -> np.ndarray:
        spec = self.spec
        out = self.where.copy()
        if not spec.persistent and spec.wander_m > 0 and len(out):
            a = self.phase + spec.speed * t / spec.wander_m
            out[:, 0] += spec.wander_m * np.cos(a)
            out[:, 1] += spec.wander_m * np.sin(a)
        rows = [out]
        for p in spec.people:
            if p.position is not None:
                xy = np.asarray(p.position, dtype=np.float64)
            else:
                path = np.asarray(p.path, dtype=np.float64)
                speed = spec.speed if p.speed is None else p.speed
                xy = path[0] if spec.persistent else _ping_pong(path, speed * t)
            rows.append(np.array([[xy[0], xy[1], p.radius]]))
        return np.concatenate(rows, axis=0)


# -- scans ----------------------------------------------------------------------------------
def simulate_scan(omap: OccupancyMap, blocked: np.ndarray, skip: np.ndarray, pose: np.ndarray,
                  sensor: SensorSpec, rng: np.random.Generator, stamp: float) -> Scan:
    """One scan from the true base pose (3,) against the occupancy grid only (no segments,
    no effects: the plain grid simulation)."""
    mount = sensor.laser_mount
    c, s = math.cos(pose[2]), math.sin(pose[2])
    lx = pose[0] + c * mount.x - s * mount.y
    ly = pose[1] + s * mount.x + c * mount.y
    g = omap.world_to_grid(np.array([lx, ly]))
    bearings = sensor.angle_min + sensor.angle_increment * np.arange(sensor.n_beams)
    angles = pose[2] + mount.yaw + bearings - omap.origin[2]
    origins = np.repeat(g[None, :], sensor.n_beams, axis=0)
    max_cells = sensor.range_max / omap.resolution
    r = cast_rays(blocked, skip, origins, angles, max_cells) * omap.resolution
    hit = r < sensor.range_max - 1e-9
    r = r + rng.normal(0.0, sensor.noise_sigma, size=r.shape) if sensor.noise_sigma > 0 else r
    if sensor.dropout_prob > 0:
        hit &= rng.random(r.shape) >= sensor.dropout_prob
    ranges = np.where(hit & (r >= sensor.range_min), r, np.inf).astype(np.float32)
    return Scan(stamp, ranges, sensor.angle_min, sensor.angle_increment, sensor.range_min,
                sensor.range_max, 0.0, 1.0 / sensor.rate_hz, sensor.angle_max)


def beam_timing(scene: Scene) -> tuple[np.ndarray, float, float]:
    """(offsets (n,) of each beam's measurement time from the stamped beam's, s; the
    time_increment written in the LaserScan; the stamp delay, s)."""
    n = scene.sensor.n_beams
    md = scene.effects.motion_distortion
    offsets = np.zeros(n)
    inc = 0.0
    if md is not None:
        sweep = md.scan_time_s if md.scan_time_s is not None else 1.0 / scene.sensor.rate_hz
        inc = sweep / n
        ref = {"first": 0.0, "last": n - 1.0, "middle": (n - 1) / 2.0}[md.stamp_beam]
        offsets = (np.arange(n) - ref) * inc
    reported = scene.sensor.time_increment if scene.sensor.time_increment > 0 else inc
    lat = scene.effects.latency
    return offsets, reported, (lat.delay_s if lat is not None else 0.0)


def laser_rays(omap: OccupancyMap, poses: np.ndarray, mount: LaserMount, bearings: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Grid-frame ray origins (n, 2) cells and angles (n,) for base poses (3,) (one pose for
    all beams) or (n, 3) (one per beam)."""
    if poses.ndim == 1:  # the exact arithmetic of simulate_scan
        c, s = math.cos(poses[2]), math.sin(poses[2])
        lx = poses[0] + c * mount.x - s * mount.y
        ly = poses[1] + s * mount.x + c * mount.y
        g = omap.world_to_grid(np.array([lx, ly]))
        angles = poses[2] + mount.yaw + bearings - omap.origin[2]
        return np.repeat(g[None, :], bearings.size, axis=0), angles
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    lx = poses[:, 0] + c * mount.x - s * mount.y
    ly = poses[:, 1] + s * mount.x + c * mount.y
    g = omap.world_to_grid(np.column_stack([lx, ly]))
    return g, poses[:, 2] + mount.yaw + bearings - omap.origin[2]


def _dark_mask(hit_xy: np.ndarray, raydrop: RayDrop) -> np.ndarray:
    out = np.zeros(hit_xy.shape[0], dtype=bool)
    for x1, y1, x2, y2 in raydrop.segments:
        d, _ = _segment_distance(hit_xy[:, 0], hit_xy[:, 1], (x1, y1), (x2, y2))
        out |= d <= raydrop.tolerance_m
    return out


@dataclass
class SimulatedRun:
    scans: list
    odom: list  # OdomSample (base in odom frame)
    truth_stamps: np.ndarray  # at the scan stamps
    truth_poses: np.ndarray  # (n, 3) base in the map frame
    mount: LaserMount  # declared (/tf_static)
    scene: Scene
    true_mount: LaserMount | None = None  # the mount the scans were cast from
    measure_times: np.ndarray | None = None  # (n,) measurement time of the stamped beam
    measure_poses: np.ndarray | None = None  # (n, 3) true base pose at measure_times
    beams: dict | None = None  # per-beam diagnostics, arrays (n_scans, n_beams)
    objects: list | None = None  # per scan (C, 3) unmapped circles (map frame)
    world: SimWorld | None = None
    time_increment: float = 0.0


def simulate(scene: Scene, omap: OccupancyMap, t0: float = 1_700_000_000.0,
             progress=None) -> SimulatedRun:
    """Run a scene: ground truth, noisy odometry at odometry.rate_hz, scans at sensor.rate_hz.
    ``progress(done, total)`` is called per scan if given.

    Random streams: ``default_rng(seed)`` draws odometry noise, range noise and dropout (as
    the plain simulator did); ``default_rng([seed, 1])`` draws glass, raydrop, short returns
    and object phases, so switching effects on leaves the other draws unchanged.
    """
    rng = np.random.default_rng(scene.seed)
    erng = np.random.default_rng([scene.seed, 1])
    sensor, fx = scene.sensor, scene.effects
    dt = 1.0 / scene.odometry.rate_hz
    times, truth = plan_route(scene.route, dt)
    check_route_free(omap, truth)
    odom = noisy_odometry(truth, scene.odometry, rng)
    world = build_world(scene, omap)
    res = omap.resolution
    n = sensor.n_beams
    bearings = sensor.bearings()
    mount = scene.true_mount
    offsets, time_inc, delay = beam_timing(scene)
    distort = fx.motion_distortion is not None
    scan_dt = 1.0 / sensor.rate_hz
    scan_times = np.arange(0.0, times[-1] + 1e-9, scan_dt)
    meas = interpolate_poses(times, truth, scan_times).reshape(-1, 3)
    truth_at_stamps = interpolate_poses(times, truth, scan_times + delay).reshape(-1, 3) \
        if delay else meas
    params = world.params(fx.mixed_pixels)
    max_cells = sensor.range_max / res
    sigma = fx.noise.sigma_m if fx.noise is not None else sensor.noise_sigma
    motion = ObjectMotion(fx.unmapped_objects, erng) if fx.unmapped_objects else None
    no_uniforms = np.zeros((n, 0))
    m = len(scan_times)
    beams = {"range_true": np.empty((m, n), np.float64), "incidence": np.empty((m, n), np.float32),
             "bounces": np.empty((m, n), np.int8), "first_material": np.empty((m, n), np.int8),
             "first_segment": np.empty((m, n), np.int32),
             "final_material": np.empty((m, n), np.int8), "dropped": np.zeros((m, n), bool),
             "short": np.zeros((m, n), bool)}
    scans, objects = [], []
    for k, ts in enumerate(scan_times):
        poses = interpolate_poses(times, truth, ts + offsets) if distort else meas[k]
        origins, angles = laser_rays(omap, poses, mount, bearings)
        circles = motion.circles(float(ts)) if motion is not None else np.zeros((0, 3))
        objects.append(circles)
        uniforms = erng.random((n, GLASS_DRAWS)) if world.has_glass else no_uniforms
        out_f, out_i = world.cast_cells(origins, angles, max_cells, uniforms,
                                        world.circles_to_cells(circles), params)
        r = out_f[:, 0] * res
        hit = r < sensor.range_max - 1e-9
        beams["range_true"][k] = r
        beams["incidence"][k] = out_f[:, 1]
        beams["bounces"][k] = out_i[:, 0]
        beams["first_material"][k] = out_i[:, 1]
        beams["first_segment"][k] = out_i[:, 2]
        beams["final_material"][k] = out_i[:, 3]
        if fx.raydrop is not None:
            drop = hit & (erng.random(n) < fx.raydrop.drop_probability(out_f[:, 1]))
            if fx.raydrop.segments:
                drop |= hit & _dark_mask(omap.grid_to_world(out_f[:, 2:4]), fx.raydrop)
            beams["dropped"][k] = drop
            hit &= ~drop
        uo = fx.unmapped_objects
        if uo is not None and uo.short_weight > 0:
            sel = erng.random(n) < uo.short_weight
            u2 = erng.random(n)
            cap = np.where(hit, r, sensor.range_max)
            z = -np.log1p(-u2 * -np.expm1(-uo.short_rate * cap)) / uo.short_rate
            r = np.where(sel, z, r)
            hit |= sel
            beams["short"][k] = sel
        if fx.range_bias is not None:
            r = fx.range_bias.scale * r + fx.range_bias.offset_m
            hit &= r < sensor.range_max
        r = r + rng.normal(0.0, sigma, size=r.shape) if sigma > 0 else r
        if sensor.dropout_prob > 0:
            hit &= rng.random(r.shape) >= sensor.dropout_prob
        ranges = np.where(hit & (r >= sensor.range_min), r, np.inf).astype(np.float32)
        scans.append(Scan(t0 + (ts + delay), ranges, sensor.angle_min, sensor.angle_increment,
                          sensor.range_min, sensor.range_max, time_inc, 1.0 / sensor.rate_hz,
                          sensor.angle_max))
        if progress is not None:
            progress(k + 1, m)
    odom_samples = [OdomSample(float(t0 + t), Pose2D(*map(float, p))) for t, p in zip(times, odom)]
    return SimulatedRun(scans, odom_samples, t0 + (scan_times + delay), truth_at_stamps,
                        sensor.laser_mount, scene, true_mount=mount,
                        measure_times=t0 + scan_times, measure_poses=meas, beams=beams,
                        objects=objects if motion is not None else None, world=world,
                        time_increment=time_inc)


def describe_run(run: SimulatedRun) -> dict:
    """The world and the effects with their parameters, JSON-ready (truth.json)."""
    scene = run.scene
    w = run.world.spec if run.world is not None else scene.world  # effect segments included
    segs = [{"id": i, **s.as_dict()} for i, s in enumerate(w.segments)]
    dm, tm = run.mount, run.true_mount or run.mount
    sensor = _plain(asdict(scene.sensor))
    sensor.update(angle_increment=scene.sensor.angle_increment,
                  time_increment_written=run.time_increment)
    out = {
        "world": {"segments": segs, "cast_grid": w.uses_grid,
                  "normal_return_deg": w.normal_return_deg, "max_bounces": w.max_bounces,
                  "carve_m": w.carve_m, "materials": {str(k): v for k, v in MATERIALS.items()}},
        "mirrors": [{"p1": list(s.p1), "p2": list(s.p2)} for s in w.of("mirror")],
        "glass": [{"p1": list(s.p1), "p2": list(s.p2), "transmission": s.transmission}
                  for s in w.of("glass")],
        "effects": scene.effects.enabled(),
        "sensor": sensor,
        "laser_mount_declared": [dm.x, dm.y, dm.yaw],
        "laser_mount_true": [tm.x, tm.y, tm.yaw],
        "route": _plain(asdict(scene.route)),
        "seed": scene.seed,
    }
    if run.objects is not None:  # unmapped circles per scan (they may move)
        out["objects_per_scan"] = [np.round(c, 6).tolist() for c in run.objects]
    if run.measure_times is not None:
        out["stamp_delay_s"] = float(run.truth_stamps[0] - run.measure_times[0])
    return out
