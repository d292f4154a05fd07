"""The lidar simulator's physics (mcl.kernels.segments, mcl.sim): the segment ray kernel
against a NumPy reference, mirrors, glass, the grid/segment agreement, and every sensor effect
against its model. Everything is seeded and small."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binomtest

from mcl.errors import ConfigError
from mcl.maps import OccupancyMap, load_map
from mcl.sim import (
    EFFECT_TYPES,
    MATERIAL_CODES,
    Segment,
    SimWorld,
    WorldSpec,
    apply_effects,
    describe_run,
    interpolate_poses,
    load_scene,
    plan_route,
    rasterize_world,
    scene_from_dict,
    scene_map,
    simulate,
    simulate_scan,
)
from mcl.types import LaserMount

REPO = Path(__file__).resolve().parents[2]
SCENES = REPO / "configs" / "scenes"
SHIPPED = ("corridor_mirror", "control", "mirror_room", "glass_office", "mirror_office",
           "corridor_end_mirror", "hall_side_mirror", "corner_mirror", "long_corridor_mirror")
MIRROR, GLASS, WALL, OBJECT = (MATERIAL_CODES[k] for k in ("mirror", "glass", "wall", "object"))


# -- helpers ------------------------------------------------------------------------------
def blank_map(x0=-20.0, y0=-20.0, size_m=40.0, res=0.05) -> OccupancyMap:
    n = int(size_m / res)
    return OccupancyMap(np.zeros((n, n), np.int8), res, (x0, y0, 0.0))


def world_of(*segs, **kw) -> SimWorld:
    """A segment-only world from (x1, y1, x2, y2, material[, transmission]) tuples."""
    omap = kw.pop("omap", None) or blank_map()
    segments = tuple(Segment((s[0], s[1]), (s[2], s[3]), s[4] if len(s) > 4 else "wall",
                             s[5] if len(s) > 5 else 0.0) for s in segs)
    return SimWorld(WorldSpec(segments=segments, **kw), omap)


def cast1(world, origin, angle, max_range=30.0, u=None, circles=None):
    u = None if u is None else np.atleast_2d(np.asarray(u, dtype=np.float64))
    out = world.cast(np.array([origin], dtype=np.float64), np.array([angle]), max_range,
                     uniforms=u, circles_m=circles)
    return {k: v[0] for k, v in out.items()}


def reference_cast(origin, angle, max_range, segs, circles, u, normal_return, max_bounces):
    """Slow, obviously-correct caster in metres: solve each ray-segment intersection as a
    2x2 linear system, take the nearest, apply the material (mirror reflects about the unit
    normal, glass passes when the next uniform < transmission)."""
    p = np.array(origin, dtype=np.float64)
    d = np.array([math.cos(angle), math.sin(angle)])
    total, bounces, first, first_seg, last, k = 0.0, 0, -1, -1, -1, 0
    inc = float("nan")
    while total < max_range:
        best = (max_range - total, None, None, None)
        for i, (x1, y1, x2, y2, mat, _tr) in enumerate(segs):
            if i == last:
                continue
            a, b = np.array([x1, y1]), np.array([x2, y2])
            m = np.column_stack([d, a - b])
            if abs(np.linalg.det(m)) < 1e-14:
                continue
            t, v = np.linalg.solve(m, a - p)
            if 1e-6 < t < best[0] and 0.0 <= v <= 1.0:
                e = (b - a) / np.linalg.norm(b - a)
                best = (t, int(mat), i, np.array([-e[1], e[0]]))
        for cx, cy, r in circles:
            o = p - (cx, cy)
            if o @ o <= r * r:
                continue
            bb, cc = o @ d, o @ o - r * r
            if bb < 0 and bb * bb - cc >= 0:
                t = -bb - math.sqrt(bb * bb - cc)
                if 1e-6 < t < best[0]:
                    best = (t, OBJECT, -1, (p + t * d - (cx, cy)) / r)
        t, mat, idx, n = best
        if mat is None:
            break
        inc = math.acos(min(1.0, abs(d @ n)))
        if first == -1:
            first, first_seg = mat, idx
        hit = p + t * d
        if mat == MIRROR:
            if inc < normal_return:
                return total + t, bounces, first, first_seg, inc
            if bounces >= max_bounces:
                break
            d = d - 2 * (d @ n) * n
            p, total, bounces, last = hit, total + t, bounces + 1, idx
            continue
        if mat == GLASS:
            uk = u[k % len(u)]
            k += 1
            if uk < segs[idx][5]:
                p, total, last = hit, total + t, idx
                continue
        return total + t, bounces, first, first_seg, inc
    return math.inf, bounces, first, first_seg, inc


def room_doc(effects=None, sensor=None, route=None, world=None, seed=1) -> dict:
    """An 8 m x 6 m room of wall segments with a box, a short drive with a turn (~19 s)."""
    doc = {"seed": seed,
           "world": {"walls": [[0, 0, 8, 0, 8, 6, 0, 6, 0, 0]], "boxes": [[5.0, 2.0, 5.6, 2.6]]},
           "route": {"waypoints": [[1.5, 1.2], [6.5, 1.2], [6.5, 4.5]], "speed": 0.5,
                     "turn_rate": 0.8, "pause_s": 0.5},
           "sensor": {"noise_sigma": 0.0, "n_beams": 360, "range_max": 12.0},
           "effects": effects or {}}
    for key, extra in (("sensor", sensor), ("route", route), ("world", world)):
        if extra:
            doc[key] = {**doc[key], **extra}
    return doc


def run_doc(doc):
    scene = scene_from_dict(copy.deepcopy(doc))
    return scene, simulate(scene, scene_map(scene))


def ranges_of(run) -> np.ndarray:
    return np.array([s.ranges for s in run.scans])


# -- the kernel -----------------------------------------------------------------------------
def test_kernel_matches_the_numpy_reference_on_random_worlds():
    rng = np.random.default_rng(0)
    for _trial in range(6):
        segs = [(-6, -6, 6, -6, "wall"), (6, -6, 6, 6, "wall"), (6, 6, -6, 6, "mirror"),
                (-6, 6, -6, -6, "wall")]
        for _ in range(8):
            a = rng.uniform(-5, 5, 2)
            b = a + rng.uniform(-3, 3, 2)
            mat = rng.choice(["wall", "mirror", "glass"])
            segs.append((*a, *b, str(mat), 0.6 if mat == "glass" else 0.0))
        circles = np.column_stack([rng.uniform(-4, 4, (2, 2)), rng.uniform(0.2, 0.6, 2)])
        world = world_of(*segs, normal_return_deg=3.0)
        ref_segs = [(*s[:4], MATERIAL_CODES[s[4]], s[5] if len(s) > 5 else 0.0) for s in segs]
        n = 200
        origins = rng.uniform(-5, 5, (n, 2))
        angles = rng.uniform(-math.pi, math.pi, n)
        u = rng.random((n, 4))
        out = world.cast(origins, angles, 25.0, uniforms=u, circles_m=circles)
        for j in range(n):
            r, nb, fm, fs, inc = reference_cast(origins[j], angles[j], 25.0, ref_segs, circles,
                                                u[j], math.radians(3.0), 3)
            if math.isinf(r):
                assert math.isinf(out["range_m"][j]), j
            else:
                assert out["range_m"][j] == pytest.approx(r, rel=1e-9, abs=1e-9), j
            assert (out["bounces"][j], out["first_material"][j], out["first_segment"][j]) \
                == (nb, fm, fs), j
            if math.isfinite(r):
                assert out["incidence_rad"][j] == pytest.approx(inc, abs=1e-9)


def test_mirror_at_45_deg_sends_the_beam_where_geometry_says():
    # Mirror on the line y = x - 3 (through (3, 0) at 45 deg); a beam along +x from the origin
    # reflects to +y at (3, 0) and meets the wall y = 2 at (3, 2): path 3 + 2 = 5.
    w = world_of((2.0, -1.0, 4.0, 1.0, "mirror"), (-1.0, 2.0, 8.0, 2.0), (10.0, -5.0, 10.0, 5.0))
    out = cast1(w, (0.0, 0.0), 0.0)
    assert out["range_m"] == pytest.approx(5.0, abs=1e-9)
    assert out["bounces"] == 1 and out["first_material"] == MIRROR and out["first_segment"] == 0
    assert out["final_material"] == WALL
    np.testing.assert_allclose(out["hit_xy"], [3.0, 2.0], atol=1e-9)
    assert out["incidence_rad"] == pytest.approx(0.0, abs=1e-9)  # hits the wall head-on
    # Without the mirror the beam meets the far wall at 10 m.
    assert cast1(world_of((-1.0, 2.0, 8.0, 2.0), (10.0, -5.0, 10.0, 5.0)),
                 (0.0, 0.0), 0.0)["range_m"] == pytest.approx(10.0)


@pytest.mark.parametrize("deg", [20.0, 35.0, 60.0])
def test_mirror_image_is_the_reflection_of_the_real_point(deg):
    # Wall mirror on y = 2 (x -30..30), wall y = -1: the apparent point along the beam lies at
    # the mirror image of the true hit point (unfolded straight path).
    w = world_of((-30.0, 2.0, 30.0, 2.0, "mirror"), (-30.0, -1.0, 30.0, -1.0))
    a = math.radians(deg)
    out = cast1(w, (0.0, 0.0), a)
    expected = 5.0 / math.sin(a)  # 2 up to the mirror, 3 down to the wall
    assert out["range_m"] == pytest.approx(expected, rel=1e-12)
    apparent = out["range_m"] * np.array([math.cos(a), math.sin(a)])
    np.testing.assert_allclose([apparent[0], 4.0 - apparent[1]], out["hit_xy"], atol=1e-9)


def test_two_facing_mirrors_stop_after_three_bounces():
    w = world_of((-50, 0.0, 50, 0.0, "mirror"), (-50, 1.0, 50, 1.0, "mirror"))
    out = cast1(w, (0.0, 0.5), math.radians(60))
    assert math.isinf(out["range_m"]) and out["bounces"] == 3
    assert out["final_material"] == MIRROR
    w5 = world_of((-50, 0.0, 50, 0.0, "mirror"), (-50, 1.0, 50, 1.0, "mirror"), max_bounces=5)
    assert cast1(w5, (0.0, 0.5), math.radians(60))["bounces"] == 5
    # A wall across the channel at x = 1: reached after 2 bounces, unfolded path 1 / cos 60.
    ww = world_of((-50, 0.0, 50, 0.0, "mirror"), (-50, 1.0, 50, 1.0, "mirror"),
                  (1.0, -1.0, 1.0, 2.0))
    out = cast1(ww, (0.0, 0.5), math.radians(60))
    assert out["range_m"] == pytest.approx(2.0, rel=1e-12) and out["bounces"] == 2
    # ... and at x = 2.5 the fourth mirror (at x = 2.02) comes first: no return.
    ww = world_of((-50, 0.0, 50, 0.0, "mirror"), (-50, 1.0, 50, 1.0, "mirror"),
                  (2.5, -1.0, 2.5, 2.0))
    assert math.isinf(cast1(ww, (0.0, 0.5), math.radians(60))["range_m"])


def test_near_normal_incidence_returns_the_mirror_surface():
    w = world_of((3.0, -5.0, 3.0, 5.0, "mirror"), (-5.0, -5.0, -5.0, 5.0))
    for deg in (0.0, 1.0, 1.9, -1.9):
        out = cast1(w, (0.0, 0.0), math.radians(deg))
        assert out["range_m"] == pytest.approx(3.0 / math.cos(math.radians(deg)), rel=1e-12)
        assert out["bounces"] == 0 and out["final_material"] == MIRROR
    out = cast1(w, (0.0, 0.0), math.radians(2.1))  # reflects back to the wall at x = -5
    assert out["bounces"] == 1
    assert out["range_m"] == pytest.approx((3.0 + 8.0) / math.cos(math.radians(2.1)), rel=1e-12)
    w5 = world_of((3.0, -5.0, 3.0, 5.0, "mirror"), (-5.0, -5.0, -5.0, 5.0),
                  normal_return_deg=5.0)
    assert cast1(w5, (0.0, 0.0), math.radians(4.0))["bounces"] == 0


def test_glass_transmission_rate_matches_its_probability():
    w = world_of((2.0, -50.0, 2.0, 50.0, "glass", 0.7), (5.0, -50.0, 5.0, 50.0))
    rng = np.random.default_rng(1)
    n = 20000
    angles = rng.uniform(-0.5, 0.5, n)
    out = w.cast(np.zeros((n, 2)), angles, 30.0, uniforms=rng.random((n, 4)))
    passed = out["final_material"] == WALL
    np.testing.assert_allclose(out["range_m"][passed], 5.0 / np.cos(angles[passed]), rtol=1e-12)
    np.testing.assert_allclose(out["range_m"][~passed], 2.0 / np.cos(angles[~passed]),
                               rtol=1e-12)
    assert (out["first_material"] == GLASS).all() and (out["bounces"] == 0).all()
    assert binomtest(int(passed.sum()), n, 0.7).pvalue > 1e-3
    # Two panes: each takes its own uniform, so both pass with 0.7^2.
    w2 = world_of((2.0, -50.0, 2.0, 50.0, "glass", 0.7), (3.0, -50.0, 3.0, 50.0, "glass", 0.7),
                  (5.0, -50.0, 5.0, 50.0))
    out = w2.cast(np.zeros((n, 2)), angles, 30.0, uniforms=rng.random((n, 4)))
    assert binomtest(int((out["final_material"] == WALL).sum()), n, 0.49).pvalue > 1e-3
    # The draw is the uniform handed in: u < transmission passes.
    assert cast1(w, (0, 0), 0.0, u=[0.69, 0, 0, 0])["range_m"] == pytest.approx(5.0)
    assert cast1(w, (0, 0), 0.0, u=[0.71, 0, 0, 0])["range_m"] == pytest.approx(2.0)


def test_glass_in_a_simulated_scene_passes_at_its_rate():
    scene = load_scene(SCENES / "glass_office.yaml")
    run = simulate(scene, scene_map(scene))
    b = run.beams
    first_glass = b["first_material"] == GLASS
    # Beams that met glass first and returned: from the pane (not passed) or from behind it.
    returned = first_glass & np.isfinite(b["range_true"])
    at_pane = returned & (b["final_material"] == GLASS)
    # Behind one pane there may be another; the share returned by the first pane is 1 - 0.7
    # at least and not much more (second panes are rare): a loose two-sided check.
    share = at_pane.sum() / returned.sum()
    assert 0.28 < share < 0.42


def test_circles_are_hit_and_ignored_from_inside():
    w = world_of((10.0, -5.0, 10.0, 5.0))
    out = cast1(w, (0.0, 0.0), 0.0, circles=np.array([[4.0, 0.3, 0.5]]))
    assert out["range_m"] == pytest.approx(4.0 - math.sqrt(0.25 - 0.09), rel=1e-12)
    assert out["first_material"] == OBJECT and out["first_segment"] == -1
    out = cast1(w, (4.0, 0.3), 0.0, circles=np.array([[4.0, 0.3, 0.5]]))
    assert out["range_m"] == pytest.approx(6.0)


def test_mirror_on_a_grid_wall_reflects_onto_the_grid():
    # A grid room (walls from the rasterized segments) with a mirror segment on the face of
    # the right wall; the grid cells under the mirror are carved, the reflection lands on the
    # left grid wall within a cell of the analytic distance.
    walls = WorldSpec(segments=tuple(Segment(a, b) for a, b in [
        ((0, 0), (6, 0)), ((6, 0), (6, 4)), ((6, 4), (0, 4)), ((0, 4), (0, 0))]))
    omap = rasterize_world(walls, [(3.0, 2.0)])
    w = SimWorld(WorldSpec(segments=(Segment((5.975, 1.0), (5.975, 3.0), "mirror"),),
                           cast_grid=True), omap)
    a = math.radians(10.0)
    out = cast1(w, (3.0, 2.0), a, u=np.zeros(0))
    assert out["bounces"] == 1 and out["first_material"] == MIRROR
    assert out["final_material"] == MATERIAL_CODES["grid"]
    expected = (2.975 + 5.975 - 0.025) / math.cos(a)  # to the mirror, back to the wall face
    assert abs(out["range_m"] - expected) <= omap.resolution / math.cos(a) + 1e-9


def test_segment_caster_agrees_with_the_grid_caster_on_rasterized_walls():
    scene = load_scene(SCENES / "control.yaml")
    omap = scene_map(scene)
    seg_world = SimWorld(scene.world, omap)
    grid_world = SimWorld(WorldSpec(cast_grid=True), omap)
    rng = np.random.default_rng(4)
    _, poses = plan_route(scene.route, 0.5)
    origins = np.repeat(poses[:, :2], 90, axis=0)
    angles = rng.uniform(-math.pi, math.pi, origins.shape[0])
    rs = seg_world.cast(origins, angles, 12.0)
    rg = grid_world.cast(origins, angles, 12.0)
    hit = np.isfinite(rs["range_m"])
    diff = np.where(hit, rs["range_m"] - np.where(hit, rg["range_m"], 0.0), np.nan)
    # Every point of a wall line lies in a marked cell: the grid never reads longer.
    assert (diff[hit] >= -1e-9).all()
    ok = hit & (rs["incidence_rad"] < math.radians(70))
    cell = omap.resolution / np.cos(rs["incidence_rad"])
    # The grid wall starts half a cell before the line (the line runs through cell centres).
    within = ok & (diff <= cell + 1e-9)
    assert within.sum() > 0.98 * ok.sum()
    assert np.median(diff[ok] / cell[ok]) == pytest.approx(0.5, abs=0.1)
    # The others graze a wall end (a corner cell sticks out half a cell past the segment):
    # their ray passes within one cell of a segment end point.
    ends = np.array([p for s in scene.world.segments for p in (s.p1, s.p2)])
    for j in np.flatnonzero(ok & ~within):
        o, h = origins[j], rs["hit_xy"][j]
        e = h - o
        u = np.clip(((ends - o) @ e) / (e @ e), 0.0, 1.0)
        gap = np.hypot(*(ends - (o + u[:, None] * e)).T).min()
        assert gap < omap.resolution, (o, h, gap)


# -- scenes ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenes_load_have_their_committed_map_and_a_60_to_120_s_route(name):
    scene = load_scene(SCENES / f"{name}.yaml")
    assert scene.map_path().resolve() == (REPO / "maps" / f"{name}.yaml").resolve()
    committed = load_map(scene.map_path())
    fresh = rasterize_world(scene.world, scene.route.waypoints)
    np.testing.assert_array_equal(committed.data, fresh.data)
    np.testing.assert_allclose(committed.origin, fresh.origin, atol=1e-6)
    assert committed.resolution == pytest.approx(0.05)
    times, _ = plan_route(scene.route, 0.02)
    assert 60.0 <= times[-1] <= 120.0
    assert not scene.world.uses_grid and scene.effects.enabled() == {}


def test_shipped_scene_contents():
    mirrors = {n: load_scene(SCENES / f"{n}.yaml").world.of("mirror") for n in SHIPPED}
    (m,) = mirrors["corridor_mirror"]
    assert 1.5 <= math.dist(m.p1, m.p2) <= 2.0
    assert mirrors["control"] == [] and mirrors["glass_office"] == []
    room = load_scene(SCENES / "mirror_room.yaml").world
    length = {k: sum(math.dist(s.p1, s.p2) for s in room.of(k)) for k in ("wall", "mirror")}
    assert length["mirror"] > 0.5 * sum(math.dist(s.p1, s.p2) for s in room.segments)
    glass = load_scene(SCENES / "glass_office.yaml").world.of("glass")
    assert glass and all(g.transmission == pytest.approx(0.7) for g in glass)
    # control = corridor_mirror with a wall where the mirror is
    cm = load_scene(SCENES / "corridor_mirror.yaml")
    ctl = load_scene(SCENES / "control.yaml")
    as_wall = {(s.p1, s.p2) for s in cm.world.segments}
    assert as_wall == {(s.p1, s.p2) for s in ctl.world.segments}
    assert cm.route == ctl.route and cm.sensor == ctl.sensor and cm.seed == ctl.seed


def test_mirror_room_fills_the_view_with_mirrors():
    scene = load_scene(SCENES / "mirror_room.yaml")
    run = simulate(scene, scene_map(scene))
    b = run.beams
    assert (b["first_material"] == MIRROR).mean() > 0.4
    assert (b["bounces"] == 3).any() and (~np.isfinite(ranges_of(run))).mean() > 0.1


def test_control_scan_at_the_true_pose_matches_the_exact_geometry():
    import yaml

    doc = yaml.safe_load((SCENES / "control.yaml").read_text())
    doc["map"] = str((REPO / "maps" / "control.yaml").resolve())
    doc["route"]["waypoints"] = [[1.0, 1.2], [10.9, 1.2], [10.9, 0.7], [14.0, 0.7]]
    scene, run = run_doc(doc)
    sigma = scene.sensor.noise_sigma
    segs = [(*s.p1, *s.p2, WALL, 0.0) for s in scene.world.segments]
    m = run.true_mount
    bearings = scene.sensor.bearings()
    for k in range(0, len(run.scans), 40):
        p = run.truth_poses[k]
        c, s = math.cos(p[2]), math.sin(p[2])
        o = (p[0] + c * m.x - s * m.y, p[1] + s * m.x + c * m.y)
        exact = np.array([reference_cast(o, p[2] + m.yaw + b, 12.0, segs, [], [], 0.0, 3)[0]
                          for b in bearings])
        z = run.scans[k].ranges.astype(np.float64)
        exact[exact >= scene.sensor.range_max] = np.inf
        np.testing.assert_array_equal(np.isfinite(z), np.isfinite(exact))
        fin = np.isfinite(exact)
        assert fin.mean() > 0.5
        assert np.abs(z[fin] - exact[fin]).max() < 5 * sigma


def test_plain_scene_reproduces_the_grid_simulation_exactly():
    # No effects, no segments: simulate() is the plain grid simulation scan by scan.
    scene = load_scene(SCENES / "demo_office.yaml")
    doc_route = {"waypoints": [[2.0, 9.5], [9.0, 9.5], [10.5, 10.2]]}
    from dataclasses import replace

    from mcl.sim import RouteSpec, noisy_odometry

    scene = replace(scene, route=RouteSpec(waypoints=tuple(map(tuple, doc_route["waypoints"]))))
    omap = load_map(scene.map_path())
    run = simulate(scene, omap)
    rng = np.random.default_rng(scene.seed)
    times, truth = plan_route(scene.route, 1.0 / scene.odometry.rate_hz)
    noisy_odometry(truth, scene.odometry, rng)
    w = SimWorld(scene.world, omap)
    for k, (stamp, pose) in enumerate(zip(run.truth_stamps, run.truth_poses)):
        ref = simulate_scan(omap, w.blocked, w.skip, pose, scene.sensor, rng, stamp)
        np.testing.assert_array_equal(run.scans[k].ranges, ref.ranges)
        assert run.scans[k].stamp == ref.stamp and run.scans[k].time_increment == 0.0


# -- effects --------------------------------------------------------------------------------
def test_range_bias_is_exactly_scale_times_range_plus_offset():
    _, plain = run_doc(room_doc())
    _, biased = run_doc(room_doc({"range_bias": {"scale": 1.03, "offset_m": 0.05}}))
    z0 = ranges_of(plain).astype(np.float64)
    z = ranges_of(biased)
    expected = (1.03 * plain.beams["range_true"].astype(np.float64) + 0.05)
    fin = np.isfinite(z0)
    np.testing.assert_allclose(z[fin], expected[fin], rtol=1e-6)
    np.testing.assert_allclose(z[fin], 1.03 * z0[fin] + 0.05, rtol=2e-6)
    # Out of range after the bias: no return.
    _, far = run_doc(room_doc({"range_bias": {"scale": 2.0, "offset_m": 0.0}},
                              sensor={"range_max": 9.0}))
    r_true = far.beams["range_true"]
    zf = ranges_of(far)
    assert np.isinf(zf[2.0 * r_true >= 9.0]).all()
    assert np.isfinite(zf[2.0 * r_true < 8.9]).all()


def test_latency_shifts_the_stamps_while_the_geometry_is_at_the_true_time():
    scene, plain = run_doc(room_doc(sensor={"noise_sigma": 0.01}))
    _, late = run_doc(room_doc({"latency": {"delay_s": 0.037}}, sensor={"noise_sigma": 0.01}))
    np.testing.assert_array_equal(ranges_of(late), ranges_of(plain))
    stamps = np.array([s.stamp for s in late.scans])
    np.testing.assert_allclose(stamps - plain.truth_stamps, 0.037, atol=1e-6)
    np.testing.assert_allclose(late.measure_times, plain.truth_stamps, atol=1e-9)
    np.testing.assert_array_equal(late.measure_poses, plain.truth_poses)
    # Ground truth is the true pose at the (late) stamp, the odometry is unchanged.
    times, truth = plan_route(scene.route, 1.0 / scene.odometry.rate_hz)
    t0 = plain.truth_stamps[0]
    np.testing.assert_allclose(late.truth_poses,
                               interpolate_poses(times, truth, late.truth_stamps - t0),
                               atol=1e-6)  # stamps near 1.7e9 s carry ~2e-7 s
    assert [o.pose for o in late.odom] == [o.pose for o in plain.odom]


def test_mount_offset_declares_the_nominal_mount_and_casts_from_the_offset_one(tmp_path):
    import yaml

    from mcl.io import open_recording
    from mcl.jobs.simulate import simulate as simulate_scene

    offset = {"x_m": 0.05, "y_m": -0.03, "yaw_rad": 0.02}
    _, off = run_doc(room_doc({"mount_offset": offset}))
    true = [0.15 + 0.05, 0.0 - 0.03, 0.0 + 0.02]
    _, moved = run_doc(room_doc(sensor={"mount": true}))
    np.testing.assert_array_equal(ranges_of(off), ranges_of(moved))
    assert off.mount == LaserMount(0.15, 0.0, 0.0)
    assert (off.true_mount.x, off.true_mount.y, off.true_mount.yaw) == tuple(true)
    # In the bag: /tf_static declares the nominal mount; truth.json has both.
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(room_doc({"mount_offset": offset})))
    info = simulate_scene(path, tmp_path / "out", fmt="mcap")
    rec = open_recording(tmp_path / "out" / "recording")
    try:
        m = rec.laser_mount
        assert (m.x, m.y, m.yaw) == pytest.approx((0.15, 0.0, 0.0), abs=1e-9)
    finally:
        rec.close()
    assert info["laser_mount_declared"] == [0.15, 0.0, 0.0]
    assert info["laser_mount_true"] == pytest.approx(true)
    assert info["effects"] == {"mount_offset": offset}


@pytest.mark.parametrize("stamp_beam,ref", [("first", 0.0), ("last", 359.0), ("middle", 179.5)])
def test_motion_distortion_casts_each_beam_from_the_pose_at_its_time(stamp_beam, ref):
    md = {"scan_time_s": 0.1, "stamp_beam": stamp_beam}
    scene, run = run_doc(room_doc({"motion_distortion": md}))
    n = scene.sensor.n_beams
    dt = 0.1 / n
    assert all(s.time_increment == pytest.approx(dt) for s in run.scans)
    times, truth = plan_route(scene.route, 1.0 / scene.odometry.rate_hz)
    m = run.true_mount
    bearings = scene.sensor.bearings()
    t0 = run.truth_stamps[0]
    rng = np.random.default_rng(0)
    for k in rng.choice(len(run.scans), 6, replace=False):
        ts = run.measure_times[k] - t0
        for j in rng.choice(n, 20, replace=False):
            p = interpolate_poses(times, truth, ts + (j - ref) * dt)
            c, s = math.cos(p[2]), math.sin(p[2])
            o = (p[0] + c * m.x - s * m.y, p[1] + s * m.x + c * m.y)
            r = cast1(run.world, o, p[2] + m.yaw + bearings[j], 12.0)["range_m"]
            assert run.scans[k].ranges[j] == pytest.approx(r, rel=1e-6, abs=1e-6)
    # Standing still (the pause at the start) the distortion changes nothing.
    _, plain = run_doc(room_doc())
    np.testing.assert_allclose(ranges_of(run)[:3], ranges_of(plain)[:3], rtol=1e-6)
    # While turning it does.
    assert np.nanmax(np.abs(ranges_of(run) - ranges_of(plain))[np.isfinite(ranges_of(plain))
                                                                ]) > 0.05


def test_raydrop_rate_follows_the_logistic_in_incidence():
    fx = {"raydrop": {"incidence_deg": 50.0, "width_deg": 8.0}}
    scene, run = run_doc(room_doc(fx, route={"speed": 0.25}))
    b = run.beams
    returned = np.isfinite(b["range_true"])
    inc = np.degrees(b["incidence"][returned].astype(np.float64))
    dropped = b["dropped"][returned]
    assert np.isinf(ranges_of(run)[b["dropped"]]).all()
    p = 1.0 / (1.0 + np.exp(-(inc - 50.0) / 8.0))
    edges = np.arange(0.0, 91.0, 5.0)
    checked = 0
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (inc >= lo) & (inc < hi)
        if sel.sum() < 200:
            continue
        mean, var = p[sel].sum(), (p[sel] * (1 - p[sel])).sum()
        assert abs(dropped[sel].sum() - mean) < 4.5 * math.sqrt(var) + 2, (lo, hi)
        checked += 1
    assert checked >= 10
    assert dropped[inc < 20].mean() < 0.03 and dropped[inc > 75].mean() > 0.9


def test_raydrop_dark_segments_return_nothing():
    dark = [[8.0, 1.0, 8.0, 5.0]]  # part of the right wall
    fx = {"raydrop": {"incidence_deg": 1000.0, "width_deg": 1.0, "segments": dark}}
    _, run = run_doc(room_doc(fx))
    _, plain = run_doc(room_doc())
    z, z0 = ranges_of(run), ranges_of(plain)
    w = run.world
    # Where the beam ends on the dark part of the wall nothing returns; elsewhere nothing
    # changed.
    on_dark = np.zeros_like(z, dtype=bool)
    bearings = run.scene.sensor.bearings()
    m = run.true_mount
    for k, p in enumerate(run.truth_poses):
        c, s = math.cos(p[2]), math.sin(p[2])
        o = np.array([p[0] + c * m.x - s * m.y, p[1] + s * m.x + c * m.y])
        out = w.cast(o[None], p[2] + m.yaw + bearings, 12.0)
        hx = out["hit_xy"]
        on_dark[k] = (np.abs(hx[:, 0] - 8.0) < 0.05) & (hx[:, 1] >= 1.0 - 0.05) & \
            (hx[:, 1] <= 5.0 + 0.05)
    assert on_dark.any()
    assert np.isinf(z[on_dark]).all()
    np.testing.assert_array_equal(z[~on_dark], z0[~on_dark])


def test_mixed_pixels_only_near_depth_edges():
    width = 0.01
    world = {"boxes": [[5.0, 2.0, 5.6, 2.6], [3.0, 4.0, 3.2, 4.2]]}
    fx = {"mixed_pixels": {"beam_width_rad": width}}
    scene, mixed = run_doc(room_doc(fx, world=world))
    _, plain = run_doc(room_doc(world=world))
    z, z0 = ranges_of(mixed), ranges_of(plain)
    changed = ~((z == z0) | (np.isinf(z) & np.isinf(z0)))
    assert changed.any() and changed.mean() < 0.05
    bearings = scene.sensor.bearings()
    m = mixed.true_mount
    w = mixed.world
    for k, j in zip(*np.nonzero(changed)):
        p = mixed.truth_poses[k]
        c, s = math.cos(p[2]), math.sin(p[2])
        o = np.array([[p[0] + c * m.x - s * m.y, p[1] + s * m.x + c * m.y]])
        a = p[2] + m.yaw + bearings[j]
        sub = w.cast(o, a + np.linspace(-width, width, 9), 12.0)["range_m"]
        fg, bg = sub.min(), sub.max()
        assert bg - fg > 0.3  # a depth edge inside the footprint
        assert fg - 1e-5 <= z[k, j] <= bg + 1e-5
    # Far from the boxes' silhouettes nothing changes: beams whose footprint (+- width) sees
    # one surface only are bit-identical (checked on the whole scans above via `changed`).


def test_unmapped_objects_shorten_beams_only_where_they_are():
    circle = [3.0, 3.0, 0.3]
    fx = {"unmapped_objects": {"where": [circle], "persistent": True}}
    scene, run = run_doc(room_doc(fx))
    _, plain = run_doc(room_doc())
    z, z0 = ranges_of(run), ranges_of(plain)
    bearings = scene.sensor.bearings()
    m = run.true_mount
    for k, p in enumerate(run.truth_poses):
        c, s = math.cos(p[2]), math.sin(p[2])
        o = np.array([p[0] + c * m.x - s * m.y, p[1] + s * m.x + c * m.y])
        a = p[2] + m.yaw + bearings
        d = np.column_stack([np.cos(a), np.sin(a)])
        oc = o - circle[:2]
        bb = d @ oc
        disc = bb * bb - (oc @ oc - circle[2] ** 2)
        t = np.where((disc >= 0) & (bb < 0), -bb - np.sqrt(np.maximum(disc, 0)), np.inf)
        grazing = np.abs(disc) <= 1e-6  # tangent beams may go either way
        blocked = (t < z0[k]) & ~grazing
        free = ~blocked & ~grazing
        np.testing.assert_allclose(z[k, blocked], t[blocked], rtol=1e-6)
        np.testing.assert_array_equal(z[k, free], z0[k, free])
    assert (run.beams["first_material"] == OBJECT).any()
    assert all(np.array_equal(c, [circle]) for c in run.objects)


def test_moving_objects_move_and_people_walk_their_path():
    people = [{"path": [[2.0, 3.0], [6.0, 3.0]], "radius": 0.25, "speed": 1.0}]
    fx = {"unmapped_objects": {"where": [[3.0, 4.5, 0.3]], "people": people,
                               "persistent": False, "wander_m": 0.5, "speed": 0.5}}
    _, run = run_doc(room_doc(fx))
    objs = np.array(run.objects)  # (scans, 2, 3)
    t = run.measure_times - run.measure_times[0]
    np.testing.assert_allclose(np.hypot(objs[:, 0, 0] - 3.0, objs[:, 0, 1] - 4.5), 0.5)
    assert np.ptp(objs[:, 0, 0]) > 0.5
    s = (t % 8.0)
    expect_x = 2.0 + np.where(s > 4.0, 8.0 - s, s)
    np.testing.assert_allclose(objs[:, 1, 0], expect_x, atol=1e-9)
    assert (run.beams["first_material"] == OBJECT).any()
    # persistent: the same objects stand still (people at their first point)
    fx["unmapped_objects"]["persistent"] = True
    _, still = run_doc(room_doc(fx))
    np.testing.assert_array_equal(np.array(still.objects)[:, 1, :2],
                                  np.tile([2.0, 3.0], (len(still.objects), 1)))


def test_short_returns_at_the_requested_weight():
    fx = {"unmapped_objects": {"short_weight": 0.1, "short_rate": 0.5}}
    _, run = run_doc(room_doc(fx))
    short = run.beams["short"]
    assert binomtest(int(short.sum()), short.size, 0.1).pvalue > 1e-3
    z = ranges_of(run)
    true = run.beams["range_true"]
    ok = short & np.isfinite(z)
    assert (z[ok] <= true[ok] + 1e-6).all()
    _, plain = run_doc(room_doc())
    np.testing.assert_array_equal(z[~short], ranges_of(plain)[~short])


def test_noise_effect_overrides_the_sensor_noise():
    _, run = run_doc(room_doc({"noise": {"sigma_m": 0.03}}))
    z = ranges_of(run).astype(np.float64)
    r = z - run.beams["range_true"]
    r = r[np.isfinite(r)]
    assert r.std() == pytest.approx(0.03, rel=0.03) and abs(r.mean()) < 0.001


# -- format and records ---------------------------------------------------------------------
def test_effects_parse_strictly_and_profiles_lay_over_scenes(tmp_path):
    with pytest.raises(ConfigError, match="unknown effect"):
        scene_from_dict(room_doc({"latncy": {"delay_s": 0.1}}))
    with pytest.raises(ConfigError, match="unknown key"):
        scene_from_dict(room_doc({"latency": {"delay": 0.1}}))
    with pytest.raises(ConfigError, match="stamp_beam"):
        scene_from_dict(room_doc({"motion_distortion": {"stamp_beam": "centre"}}))
    s = scene_from_dict(room_doc({"latency": {"delay_s": 0.1, "delay_s_std": 0.01,
                                              "note": "fit"},
                                  "noise": {"sigma_m": 0.02, "enabled": False}}))
    assert s.effects.enabled() == {"latency": {"delay_s": 0.1}}
    profile = tmp_path / "profile.yaml"
    profile.write_text("effects:\n  range_bias: {scale: 1.01, offset_m: 0.02}\n"
                       "  latency: {delay_s: 0.02}\n")
    s2 = apply_effects(s, profile)
    assert s2.effects.enabled() == {"latency": {"delay_s": 0.02},
                                    "range_bias": {"scale": 1.01, "offset_m": 0.02}}
    assert set(EFFECT_TYPES) == {"range_bias", "mount_offset", "latency", "motion_distortion",
                                 "raydrop", "mixed_pixels", "unmapped_objects", "noise",
                                 "mirror", "glass"}


def test_world_parse_errors():
    with pytest.raises(ConfigError, match="material"):
        scene_from_dict(room_doc(world={"segments": [{"p1": [0, 0], "p2": [1, 0],
                                                      "material": "chrome"}]}))
    with pytest.raises(ConfigError, match="unknown key"):
        scene_from_dict(room_doc(world={"mirorrs": []}))
    with pytest.raises(ConfigError, match="zero length"):
        scene_from_dict(room_doc(world={"mirrors": [[1, 1, 1, 1]]}))
    doc = room_doc()
    doc["world"] = {}
    with pytest.raises(ConfigError, match="map"):
        scene_from_dict(doc)


def test_truth_json_records_the_world_and_the_effects(tmp_path):
    import json

    import yaml

    from mcl.jobs.simulate import simulate as simulate_scene

    doc = yaml.safe_load((SCENES / "corridor_mirror.yaml").read_text())
    doc["map"] = str((REPO / "maps" / "corridor_mirror.yaml").resolve())
    doc["route"]["waypoints"] = [[1.0, 1.2], [6.0, 1.2]]
    doc["effects"] = {"latency": {"delay_s": 0.02}, "raydrop": {"incidence_deg": 80.0,
                                                                 "width_deg": 3.0}}
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(doc))
    info = simulate_scene(path, tmp_path / "out", fmt="sqlite3", seed=99)
    truth = json.loads((tmp_path / "out" / "truth.json").read_text())
    assert truth["seed"] == 99 == info["seed"]
    assert truth["mirrors"] == [{"p1": [10.0, 2.4], "p2": [11.8, 2.4]}]
    mats = {s["material"] for s in truth["world"]["segments"]}
    assert mats == {"wall", "mirror"}
    assert truth["effects"]["latency"] == {"delay_s": 0.02}
    assert truth["effects"]["raydrop"]["incidence_deg"] == 80.0
    assert truth["laser_mount_declared"] == truth["laser_mount_true"] == [0.15, 0.0, 0.0]
    assert truth["sensor"]["n_beams"] == 360
    tum = np.loadtxt(tmp_path / "out" / "truth.tum")
    assert len(tum) == truth["scans"]


def test_segment_only_scene_without_a_map_file_writes_its_map(tmp_path):
    import yaml

    from mcl.jobs.simulate import simulate as simulate_scene

    path = tmp_path / "room.yaml"
    path.write_text(yaml.safe_dump(room_doc()))
    info = simulate_scene(path, tmp_path / "out", fmt="ros1")
    m = load_map(info["map"])
    assert Path(info["map"]).parent == tmp_path / "out" and m.occupied.any()
    assert (tmp_path / "out" / "recording.bag").exists()


def test_describe_run_is_json_ready():
    import json

    _, run = run_doc(room_doc({"unmapped_objects": {"people": [{"position": [3, 3]}]},
                               "raydrop": {"segments": [[0, 0, 1, 0]]}}))
    d = describe_run(run)
    json.dumps(d)
    assert d["effects"]["unmapped_objects"]["people"][0]["position"] == [3, 3]


def test_rounded_corners_keep_the_angular_rate():
    doc = room_doc(route={"corner_radius": 0.5, "turn_rate": 0.5})
    scene = scene_from_dict(doc)
    times, poses = plan_route(scene.route, 0.02)
    yaw = np.unwrap(poses[:, 2])
    rate = np.abs(np.diff(yaw)) / 0.02
    assert rate.max() <= 0.5 + 1e-6
    step = np.hypot(*np.diff(poses[:, :2], axis=0).T) / 0.02
    turning = rate > 0.1
    assert (step[turning] > 0.1).all()  # moving while turning: no turn in place
    np.testing.assert_allclose(poses[-1, :2], [6.5, 4.5], atol=0.5 * 0.02)  # last dt step


def test_cli_simulate_takes_seed_and_an_effects_profile(tmp_path, capsys):
    import json

    import yaml

    from mcl.cli import main

    scene = tmp_path / "room.yaml"
    scene.write_text(yaml.safe_dump(room_doc()))
    profile = tmp_path / "profile.yaml"
    profile.write_text(yaml.safe_dump({"effects": {"latency": {"delay_s": 0.03},
                                                   "mount_offset": {"yaw_rad": 0.01}}}))
    out = tmp_path / "out"
    assert main(["simulate", str(scene), "--out", str(out), "--seed", "5", "--effects",
                 str(profile), "--quiet"]) == 0
    assert "effects: mount_offset, latency" in capsys.readouterr().out
    truth = json.loads((out / "truth.json").read_text())
    assert truth["seed"] == 5 and truth["stamp_delay_s"] == pytest.approx(0.03, abs=1e-6)
    assert truth["laser_mount_true"] == pytest.approx([0.15, 0.0, 0.01])
    beams = np.load(out / "beams.npz")
    assert beams["range_true"].shape == (truth["scans"], 360)
    # A second run into the same folder needs --overwrite.
    assert main(["simulate", str(scene), "--out", str(out), "--quiet"]) == 2
    assert "already exists" in capsys.readouterr().err
