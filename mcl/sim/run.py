"""Running a scene: the scans (with every effect, in the order of :mod:`mcl.sim`), the noisy
odometry and the ground truth (:func:`simulate`), and what the run holds for truth.json
(:func:`describe_run`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..kernels.sensor import cast_rays
from ..maps import OccupancyMap
from ..types import LaserMount, OdomSample, Pose2D, Scan
from .effects import ObjectMotion, RayDrop
from .odometry import noisy_odometry
from .route import check_route_free, interpolate_poses, plan_route
from .scene import MATERIALS, Scene, SensorSpec
from .schema import plain
from .world import SimWorld, build_world, segment_distance

GLASS_DRAWS = 4  # uniforms per beam for glass panes (the k-th pane met uses the k-th, cycling)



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
        d, _ = segment_distance(hit_xy[:, 0], hit_xy[:, 1], (x1, y1), (x2, y2))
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
    sensor = plain(asdict(scene.sensor))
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
        "route": plain(asdict(scene.route)),
        "seed": scene.seed,
    }
    if run.objects is not None:  # unmapped circles per scan (they may move)
        out["objects_per_scan"] = [np.round(c, 6).tolist() for c in run.objects]
    if run.measure_times is not None:
        out["stamp_delay_s"] = float(run.truth_stamps[0] - run.measure_times[0])
    return out
