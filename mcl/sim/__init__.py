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

Modules: :mod:`.scene` (the scene schema: sensor, odometry, route, world; ``load_scene``,
``scene_from_dict``, ``apply_effects``), :mod:`.effects` (the effect specifications and
``parse_effects``; the motion of unmapped objects), :mod:`.world` (``scene_map``,
``rasterize_world``; :class:`SimWorld`, the world compiled for the ray kernel, and
``effective_world`` with the effects' segments), :mod:`.route` (``plan_route``,
``interpolate_poses``, ``check_route_free``), :mod:`.odometry` (``noisy_odometry``),
:mod:`.run` (``simulate``, ``simulate_scan``, ``describe_run``), :mod:`.schema` (the parsing
rules the sections share), :mod:`.inject`
(effects injected into a real recording: ``inject_mirror``, ``inject_range_bias``,
``inject_yaw_offset``).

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

from .effects import (
    EFFECT_TYPES,
    EffectsSpec,
    GlassEffect,
    Latency,
    MirrorEffect,
    MixedPixels,
    MotionDistortion,
    MountOffset,
    Noise,
    ObjectMotion,
    Person,
    RangeBias,
    RayDrop,
    UnmappedObjects,
    parse_effects,
)
from .odometry import (
    noisy_odometry,
)
from .route import (
    check_route_free,
    interpolate_poses,
    plan_route,
)
from .run import (
    GLASS_DRAWS,
    SimulatedRun,
    beam_timing,
    describe_run,
    laser_rays,
    simulate,
    simulate_scan,
)
from .scene import (
    MATERIAL_CODES,
    MATERIALS,
    SEGMENT_MATERIALS,
    OdometrySpec,
    RouteSpec,
    Scene,
    Segment,
    SensorSpec,
    WorldSpec,
    apply_effects,
    load_scene,
    scene_from_dict,
)
from .world import (
    PARALLEL_RAYS,
    SimWorld,
    build_world,
    effective_world,
    mark_segment,
    rasterize_world,
    scene_map,
    segment_distance,
)

__all__ = [
    "apply_effects", "beam_timing", "build_world", "check_route_free", "describe_run",
    "EFFECT_TYPES", "effective_world", "EffectsSpec", "GLASS_DRAWS", "GlassEffect",
    "interpolate_poses", "laser_rays", "Latency", "load_scene", "mark_segment",
    "MATERIAL_CODES", "MATERIALS", "MirrorEffect", "MixedPixels", "MotionDistortion",
    "MountOffset", "Noise", "noisy_odometry", "ObjectMotion", "OdometrySpec", "PARALLEL_RAYS",
    "parse_effects", "Person", "plan_route", "RangeBias", "rasterize_world", "RayDrop",
    "RouteSpec", "Scene", "scene_from_dict", "scene_map", "Segment", "segment_distance",
    "SEGMENT_MATERIALS", "SensorSpec", "simulate", "simulate_scan", "SimulatedRun", "SimWorld",
    "UnmappedObjects", "WorldSpec",
]
