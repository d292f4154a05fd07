"""The recording generator (mcl.sim): scene validation, routes, scans against an
independent ray caster, odometry noise and drift."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcl.errors import ConfigError
from mcl.sim import (
    OdometrySpec,
    RouteSpec,
    SensorSpec,
    load_scene,
    noisy_odometry,
    plan_route,
    scene_from_dict,
    simulate,
)
from mcl.types import wrap_angle


def reference_ranges(omap, pose, sensor, step_m=0.0025):
    """Slow, obviously-correct ray casting: march every beam from the laser in steps of
    ``step_m`` and stop at the first sample inside an occupied cell (error <= step_m) or when
    the beam leaves the grid (no return: inf). Returns float64 (n_beams,)."""
    mx, my, myaw = sensor.mount
    c, s = math.cos(pose[2]), math.sin(pose[2])
    lx, ly = pose[0] + c * mx - s * my, pose[1] + s * mx + c * my
    bearings = sensor.angle_min + sensor.angle_increment * np.arange(sensor.n_beams)
    ang = pose[2] + myaw + bearings
    t = np.arange(0.0, sensor.range_max + step_m, step_m)
    xs = lx + np.cos(ang)[:, None] * t[None, :]
    ys = ly + np.sin(ang)[:, None] * t[None, :]
    g = omap.world_to_grid(np.stack([xs, ys], axis=-1))
    ix, iy = np.floor(g[..., 0]).astype(int), np.floor(g[..., 1]).astype(int)
    inside = (ix >= 0) & (iy >= 0) & (ix < omap.width) & (iy < omap.height)
    occ = np.zeros_like(inside)
    occ[inside] = omap.occupied[iy[inside], ix[inside]]
    out = np.full(sensor.n_beams, np.inf)
    for b in range(sensor.n_beams):
        stop = np.flatnonzero(occ[b] | ~inside[b])
        if stop.size and inside[b, stop[0]]:
            out[b] = t[stop[0]]
    out[(out >= sensor.range_max) | (out < sensor.range_min)] = np.inf
    return out


# ------------------------------------------------------------------------------- scenes


def test_route_through_a_wall_is_a_config_error(demo_map, helpers):
    # (2, 9.5) lies in the corridor; straight down to y = 2 crosses the corridor's wall.
    doc = helpers.small_scene_doc(route={"waypoints": [[2.0, 9.5], [2.0, 2.0]]})
    scene = scene_from_dict(doc)
    with pytest.raises(ConfigError, match="obstacle"):
        simulate(scene, demo_map)


def test_route_leaving_the_map_is_a_config_error(demo_map, helpers):
    doc = helpers.small_scene_doc(route={"waypoints": [[2.0, 9.5], [-50.0, 9.5]]})
    with pytest.raises(ConfigError, match="leaves the map"):
        simulate(scene_from_dict(doc), demo_map)


@pytest.mark.parametrize("doc_change, match", [
    ({"weather": "rain"}, "unknown scene key"),
    ({"sensor": {"n_beams": 360, "fov": 3.0}}, "unknown key.*sensor"),
    ({"odometry": {"alpha9": 0.1}}, "unknown key.*odometry"),
    ({"route": {"waypoints": [[2.0, 9.5], [9.0, 9.5]], "sped": 1.0}}, "unknown key.*route"),
])
def test_scene_unknown_keys_are_config_errors(helpers, doc_change, match):
    doc = helpers.small_scene_doc()
    doc.update(doc_change)
    with pytest.raises(ConfigError, match=match):
        scene_from_dict(doc)


@pytest.mark.parametrize("doc_change", [
    {"sensor": {"n_beams": 1}},
    {"sensor": {"range_min": 5.0, "range_max": 1.0}},
    {"sensor": {"noise_sigma": -0.1}},
    {"sensor": {"dropout_prob": 1.0}},
    {"odometry": {"alpha1": -0.1}},
    {"odometry": {"rate_hz": 0.0}},
    {"route": {"waypoints": [[2.0, 9.5]]}},
    {"route": {"waypoints": [[2.0, 9.5], [9.0, 9.5]], "speed": 0.0}},
    {"sensor": "fast"},
])
def test_scene_invalid_values_are_config_errors(helpers, doc_change):
    doc = helpers.small_scene_doc()
    doc.update(doc_change)
    with pytest.raises(ConfigError):
        scene_from_dict(doc)


def test_scene_without_route_is_a_config_error(helpers):
    with pytest.raises(ConfigError, match="route"):
        scene_from_dict({"map": str(helpers.DEMO_MAP)})


def test_load_scene_errors(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_scene(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("map: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_scene(bad)


def test_demo_scene_loads_with_its_map_relative_to_the_scene(helpers):
    scene = load_scene(helpers.DEMO_SCENE)
    assert scene.map_path().resolve() == helpers.DEMO_MAP.resolve()
    assert scene.seed == 7 and len(scene.route.waypoints) == 14


# ------------------------------------------------------------------------------- route


def test_plan_route_pauses_turns_in_place_and_drives_at_speed():
    route = RouteSpec(waypoints=((0.0, 0.0), (2.0, 0.0), (2.0, 1.0)), speed=0.5,
                      turn_rate=1.0, pause_s=1.0)
    t, p = plan_route(route, 0.01)
    # pause 1 s + 4 s straight + pi/2 s turn + 2 s straight
    assert t[-1] == pytest.approx(1.0 + 4.0 + math.pi / 2 + 2.0, abs=0.011)
    assert np.allclose(p[t <= 1.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(p[-1], [2.0, 1.0, math.pi / 2], atol=1e-2)
    v = np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1])) / 0.01
    assert v.max() == pytest.approx(0.5, rel=1e-6)
    turning = (np.abs(np.diff(np.unwrap(p[:, 2]))) > 1e-9)
    # turns happen in place (up to the two samples straddling the turn's start and end)
    assert turning.sum() > 100 and np.sum(v[turning] > 1e-9) <= 2


# ------------------------------------------------------------------------------- scans


def test_scans_match_exact_ray_casting_within_the_noise(small, demo_map):
    sensor = small.run.scene.sensor
    sigma = sensor.noise_sigma
    checked = 0
    for k in (0, 60, 120, len(small.steps) - 1):
        step = small.steps[k]
        ref = reference_ranges(demo_map, step.truth, sensor)
        sim = step.scan.ranges.astype(np.float64)
        both = np.isfinite(ref) & np.isfinite(sim)
        res = sim[both] - ref[both]
        assert both.sum() > 300  # the corridor: almost every beam hits something
        # Noise N(0, sigma) plus the reference's marching step (<= 2.5 mm).
        assert abs(float(np.mean(res))) < 0.004
        assert 0.5 * sigma < float(np.std(res)) < 1.5 * sigma
        assert np.all(np.abs(res) < 6.0 * sigma + 0.003)
        # Beams without a return agree, up to beams grazing range_max.
        disagree = np.isfinite(ref) != np.isfinite(sim)
        near_max = np.where(np.isfinite(ref), ref, np.nan_to_num(sim, posinf=0.0))
        assert np.all(near_max[disagree] > sensor.range_max - 6.0 * sigma)
        checked += 1
    assert checked == 4


def test_scan_metadata_follows_the_sensor_spec(small):
    spec = small.run.scene.sensor
    scan = small.steps[0].scan
    assert scan.n_beams == spec.n_beams
    assert scan.angle_min == pytest.approx(spec.angle_min)
    assert scan.angle_increment == pytest.approx(2.0 * math.pi / 360)
    assert scan.bearings()[-1] == pytest.approx(spec.angle_max)
    assert scan.range_max == spec.range_max and scan.range_min == spec.range_min
    assert scan.ranges.dtype == np.float32
    stamps = np.array([s.scan.stamp for s in small.steps])
    np.testing.assert_allclose(np.diff(stamps), 1.0 / spec.rate_hz, atol=1e-6)


def test_noise_free_scan_equals_the_reference(demo_map, helpers):
    doc = helpers.small_scene_doc(sensor={"noise_sigma": 0.0},
                                  route={"waypoints": [[2.0, 9.5], [3.0, 9.5]]})
    run = simulate(scene_from_dict(doc), demo_map)
    sensor = run.scene.sensor
    ref = reference_ranges(demo_map, run.truth_poses[-1], sensor, step_m=0.001)
    sim = run.scans[-1].ranges.astype(np.float64)
    both = np.isfinite(ref) & np.isfinite(sim)
    assert both.sum() > 300
    assert np.all(np.abs(sim[both] - ref[both]) <= 0.0011)


def test_dropout_removes_about_the_requested_share(demo_map, helpers):
    doc = helpers.small_scene_doc(sensor={"dropout_prob": 0.3},
                                  route={"waypoints": [[2.0, 9.5], [4.0, 9.5]]})
    run = simulate(scene_from_dict(doc), demo_map)
    base = simulate(scene_from_dict(helpers.small_scene_doc(
        route={"waypoints": [[2.0, 9.5], [4.0, 9.5]]})), demo_map)
    hit = np.mean([np.isfinite(s.ranges).mean() for s in run.scans])
    hit0 = np.mean([np.isfinite(s.ranges).mean() for s in base.scans])
    assert hit == pytest.approx(0.7 * hit0, abs=0.03)


def test_simulation_is_deterministic_per_seed(demo_map, helpers):
    doc = helpers.small_scene_doc(route={"waypoints": [[2.0, 9.5], [4.0, 9.5]]})
    a = simulate(scene_from_dict(doc), demo_map)
    b = simulate(scene_from_dict(doc), demo_map)
    c = simulate(scene_from_dict({**doc, "seed": 4}), demo_map)
    assert all(np.array_equal(x.ranges, y.ranges) for x, y in zip(a.scans, b.scans))
    assert [o.pose for o in a.odom] == [o.pose for o in b.odom]
    assert not all(np.array_equal(x.ranges, y.ranges) for x, y in zip(a.scans, c.scans))


# ------------------------------------------------------------------------------- odometry


def _drift(run):
    """Per scan: position and heading error of odometry (odom frame = map frame at the start)
    against the truth, and the distance driven so far."""
    ot = np.array([o.stamp for o in run.odom])
    op = np.array([[o.pose.x, o.pose.y, o.pose.yaw] for o in run.odom])
    idx = np.array([int(np.argmin(np.abs(ot - s))) for s in run.truth_stamps])
    tp = run.truth_poses
    pos = np.hypot(op[idx, 0] - tp[:, 0], op[idx, 1] - tp[:, 1])
    yaw = np.abs([wrap_angle(a - b) for a, b in zip(op[idx, 2], tp[:, 2])])
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(tp[:, :2], axis=0).T))])
    return pos, yaw, dist


def test_odometry_drift_is_present_but_bounded(small):
    pos, yaw, dist = _drift(small.run)
    assert pos[0] == 0.0 and yaw[0] == 0.0  # the odom frame starts at the true pose
    assert dist[-1] > 7.0
    # present: 1 % scale error and heading drift make a visible error by the end ...
    assert pos[-1] > 0.03
    assert yaw[-1] > 0.01
    # ... but bounded: well under 10 % of the distance driven and a few degrees.
    assert np.all(pos <= 0.02 + 0.10 * dist)
    assert yaw.max() < math.radians(10.0)


def test_odometry_drift_on_the_demo_route_is_present_but_bounded(demo_frames):
    # The odometry as read back from the demo bag, against the ground truth.
    odo = np.array([[f.odom.x, f.odom.y, f.odom.yaw] for f in demo_frames.frames])
    tp = demo_frames.truth
    pos = np.hypot(odo[:, 0] - tp[:, 0], odo[:, 1] - tp[:, 1])
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(tp[:, :2], axis=0).T))])
    assert pos[0] < 1e-6
    assert pos.max() > 0.3  # a localizer has something to correct
    assert np.all(pos <= 0.05 + 0.10 * dist)


def test_noise_free_odometry_equals_the_truth(demo_map, helpers):
    doc = helpers.small_scene_doc(odometry={"alpha1": 0.0, "alpha2": 0.0, "alpha3": 0.0,
                                            "alpha4": 0.0, "scale": 1.0,
                                            "yaw_drift_per_m": 0.0})
    pos, yaw, _ = _drift(simulate(scene_from_dict(doc), demo_map))
    assert pos.max() < 1e-9 and yaw.max() < 1e-9


def test_odometry_scale_error_is_systematic():
    t = np.arange(0.0, 10.0, 0.02)
    poses = np.column_stack([0.5 * t, np.zeros_like(t), np.zeros_like(t)])
    spec = OdometrySpec(alpha1=0.0, alpha2=0.0, alpha3=0.0, alpha4=0.0, scale=1.05,
                        yaw_drift_per_m=0.0)
    odo = noisy_odometry(poses, spec, np.random.default_rng(0))
    assert odo[-1, 0] == pytest.approx(1.05 * poses[-1, 0], rel=1e-9)
    assert np.all(odo[:, 1] == 0.0)


def test_spec_defaults_are_consistent():
    s = SensorSpec()
    assert s.angle_increment == pytest.approx(2.0 * math.pi / 360)
    assert s.laser_mount.x == 0.15
    with pytest.raises(ConfigError):
        OdometrySpec(scale=0.0)
