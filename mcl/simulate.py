"""Recording generator: a map and a route become laser scans, noisy odometry and ground truth.

The ray caster is the one the beam model uses (mcl.kernels.sensor.cast_rays). The robot drives
a path of straight legs between waypoints with turns in place; odometry increments get
Probabilistic-Robotics noise (Table 5.6, alpha1..alpha4) and a systematic scale / heading drift.
A scene is a small YAML file (configs/scenes/); writing it to a bag is the I/O layer's job.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ConfigError
from .kernels.edt import distance_transform
from .kernels.sensor import cast_rays
from .maps import OccupancyMap
from .types import LaserMount, OdomSample, Pose2D, Scan, wrap_angle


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

    def __post_init__(self) -> None:
        if self.n_beams < 2:
            raise ConfigError("sensor.n_beams must be >= 2")
        if not 0 < self.range_min < self.range_max:
            raise ConfigError("sensor: need 0 < range_min < range_max")
        if self.noise_sigma < 0 or self.rate_hz <= 0:
            raise ConfigError("sensor: noise_sigma must be >= 0 and rate_hz > 0")
        if not 0 <= self.dropout_prob < 1:
            raise ConfigError("sensor.dropout_prob must be in [0, 1)")

    @property
    def angle_increment(self) -> float:
        return (self.angle_max - self.angle_min) / (self.n_beams - 1)

    @property
    def laser_mount(self) -> LaserMount:
        x, y, yaw = self.mount
        return LaserMount(float(x), float(y), float(yaw))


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
    turn_rate: float = 0.8  # rad/s when turning in place
    pause_s: float = 1.0  # standing still at the start

    def __post_init__(self) -> None:
        if len(self.waypoints) < 2:
            raise ConfigError("route.waypoints needs at least two [x, y] points")
        if self.speed <= 0 or self.turn_rate <= 0:
            raise ConfigError("route: speed and turn_rate must be > 0")


@dataclass(frozen=True)
class Scene:
    map: str
    route: RouteSpec
    sensor: SensorSpec = field(default_factory=SensorSpec)
    odometry: OdometrySpec = field(default_factory=OdometrySpec)
    seed: int = 0
    base_dir: str = "."

    def map_path(self) -> Path:
        p = Path(self.map)
        return p if p.is_absolute() else Path(self.base_dir) / p


def scene_from_dict(doc: dict, base_dir: str | Path = ".") -> Scene:
    if not isinstance(doc, dict) or "map" not in doc or "route" not in doc:
        raise ConfigError("a scene needs at least 'map' and 'route' sections")
    allowed = {"map", "route", "sensor", "odometry", "seed"}
    unknown = sorted(set(doc) - allowed)
    if unknown:
        raise ConfigError(f"unknown scene key(s) {', '.join(unknown)} "
                          f"(valid: {', '.join(sorted(allowed))})")

    def build(cls, name):
        vals = doc.get(name) or {}
        if not isinstance(vals, dict):
            raise ConfigError(f"scene section '{name}' must be a mapping")
        valid = set(cls.__dataclass_fields__)
        bad = sorted(set(vals) - valid)
        if bad:
            raise ConfigError(f"unknown key(s) {', '.join(bad)} in scene section '{name}' "
                              f"(valid: {', '.join(sorted(valid))})")
        vals = {k: tuple(tuple(x) if isinstance(x, list) else x for x in v)
                if isinstance(v, list) else v for k, v in vals.items()}
        try:
            return cls(**vals)
        except TypeError as e:
            raise ConfigError(f"scene section '{name}': {e}") from None

    return Scene(str(doc["map"]), build(RouteSpec, "route"), build(SensorSpec, "sensor"),
                 build(OdometrySpec, "odometry"), int(doc.get("seed", 0)), str(base_dir))


def load_scene(path: str | Path) -> Scene:
    import yaml

    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as e:
        raise ConfigError(f"cannot read scene {path}: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"scene {path} is not valid YAML: {str(e).splitlines()[0]}") from None
    return scene_from_dict(doc, path.parent)


# -- trajectory ---------------------------------------------------------------------------
def plan_route(route: RouteSpec, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth base poses (K, 3) at times (K,) every ``dt``: pause, then for each leg a
    turn in place towards the next waypoint and a straight drive at constant speed."""
    wps = np.asarray(route.waypoints, dtype=np.float64)
    yaw0 = route.start_yaw
    if yaw0 is None:
        d = wps[1] - wps[0]
        yaw0 = math.atan2(d[1], d[0])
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


def simulate_scan(omap: OccupancyMap, blocked: np.ndarray, skip: np.ndarray, pose: np.ndarray,
                  sensor: SensorSpec, rng: np.random.Generator, stamp: float) -> Scan:
    """One scan from the true base pose (3,) against the occupancy grid."""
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


@dataclass
class SimulatedRun:
    scans: list
    odom: list  # OdomSample (base in odom frame)
    truth_stamps: np.ndarray  # at the scan stamps
    truth_poses: np.ndarray  # (n, 3) base in the map frame
    mount: LaserMount
    scene: Scene


def simulate(scene: Scene, omap: OccupancyMap, t0: float = 1_700_000_000.0,
             progress=None) -> SimulatedRun:
    """Run a scene: ground truth, noisy odometry at odometry.rate_hz, scans at sensor.rate_hz.
    ``progress(done, total)`` is called per scan if given."""
    rng = np.random.default_rng(scene.seed)
    dt = 1.0 / scene.odometry.rate_hz
    times, truth = plan_route(scene.route, dt)
    check_route_free(omap, truth)
    odom = noisy_odometry(truth, scene.odometry, rng)
    blocked = omap.occupied.astype(np.uint8)
    skip = (np.minimum(distance_transform(omap.occupied), 1e6).astype(np.float32)
            if omap.occupied.any() else np.full(omap.data.shape, 1e6, np.float32))
    scan_dt = 1.0 / scene.sensor.rate_hz
    scan_times = np.arange(0.0, times[-1] + 1e-9, scan_dt)
    tp = np.column_stack([np.interp(scan_times, times, truth[:, 0]),
                          np.interp(scan_times, times, truth[:, 1]),
                          np.interp(scan_times, times, np.unwrap(truth[:, 2]))])
    tp[:, 2] = (tp[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    scans = []
    for k, (ts, pose) in enumerate(zip(scan_times, tp)):
        scans.append(simulate_scan(omap, blocked, skip, pose, scene.sensor, rng, t0 + ts))
        if progress is not None:
            progress(k + 1, len(scan_times))
    odom_samples = [OdomSample(float(t0 + t), Pose2D(*map(float, p))) for t, p in zip(times, odom)]
    return SimulatedRun(scans, odom_samples, t0 + scan_times, tp, scene.sensor.laser_mount,
                        scene)
