"""Tests of mcl.kernels.sensor against slow NumPy references: the likelihood-field gather, the
beam-skip counter, the ray caster (analytic ray/box intersection) and the beam model
(Probabilistic Robotics Table 6.1, nav2_amcl's BeamModel)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt

from mcl.kernels.sensor import (
    CHUNK,
    beam_model_terms,
    cast_ray,
    cast_rays,
    count_near_endpoints,
    sum_field_at_endpoints,
    sum_field_at_endpoints_serial,
)


# -- references ---------------------------------------------------------------------------
def _cell_value(grid: np.ndarray, gx: float, gy: float, off: float) -> float:
    """Cell (ix, iy) spans [ix, ix+1) x [iy, iy+1); anything else is off the grid."""
    h, w = grid.shape
    ix, iy = math.floor(gx), math.floor(gy)
    if 0 <= ix < w and 0 <= iy < h:
        return float(grid[iy, ix])
    return off


def _end_points(particle, endpoints):
    c, s = math.cos(particle[2]), math.sin(particle[2])
    for bx, by in endpoints:
        yield particle[0] + c * bx - s * by, particle[1] + s * bx + c * by


def ref_sum_field(particles, endpoints, table, off):
    return np.array([sum(_cell_value(table, gx, gy, off) for gx, gy in _end_points(p, endpoints))
                     for p in particles])


def ref_count_near(particles, endpoints, dist, near, off):
    counts = np.zeros(len(endpoints), dtype=np.int64)
    for p in particles:
        for k, (gx, gy) in enumerate(_end_points(p, endpoints)):
            counts[k] += _cell_value(dist, gx, gy, off) < near
    return counts


def ref_cast(blocked, x0, y0, dx, dy, max_cells):
    """Exact: smallest t >= 0 at which the ray x0 + t d enters a blocked cell (an open
    intersection with the cell's box; 0 when the start point's half-open cell is blocked),
    capped at max_cells; max_cells when the start is off the grid."""
    h, w = blocked.shape
    if not (0.0 <= x0 < w and 0.0 <= y0 < h):
        return max_cells
    if blocked[int(y0), int(x0)]:
        return 0.0
    best = math.inf
    for iy, ix in zip(*np.nonzero(blocked)):
        t_in, t_out = 0.0, math.inf
        hit = True
        for p, d, lo in ((x0, dx, ix), (y0, dy, iy)):
            if d == 0.0:
                if not (lo <= p < lo + 1):
                    hit = False
            else:
                t1, t2 = (lo - p) / d, (lo + 1 - p) / d
                t_in, t_out = max(t_in, min(t1, t2)), min(t_out, max(t1, t2))
        if hit and t_in < t_out:
            best = min(best, t_in)
    return min(best, max_cells)


def ref_beam_model(particles_m, laser_m, bearings, ranges_m, blocked, res, c, cubic):
    """nav2_amcl BeamModel::sensorFunction in metres (without its leading p = 1)."""
    rmax = c["range_max"]
    out = np.empty(len(particles_m))
    for i, (px, py, pa) in enumerate(particles_m):
        ox = px + math.cos(pa) * laser_m[0] - math.sin(pa) * laser_m[1]
        oy = py + math.sin(pa) * laser_m[0] + math.cos(pa) * laser_m[1]
        acc = 0.0
        for bearing, obs in zip(bearings, ranges_m):
            a = pa + bearing
            map_range = res * ref_cast(blocked, ox / res, oy / res, math.cos(a), math.sin(a),
                                       rmax / res)
            z = obs - map_range
            pz = c["z_hit"] * math.exp(-(z * z) / (2 * c["sigma_hit"] ** 2))
            if z < 0:
                pz += c["z_short"] * c["lambda_short"] * math.exp(-c["lambda_short"] * obs)
            if obs == rmax:
                pz += c["z_max"]
            if obs < rmax:
                pz += c["z_rand"] / rmax
            acc += pz ** 3 if cubic else math.log(pz)
        out[i] = acc
    return out


def _skip_of(blocked: np.ndarray, cap: float = 1e4) -> np.ndarray:
    """What LikelihoodField hands the caster: distance (cells) to the nearest blocked cell."""
    if not blocked.any():
        return np.full(blocked.shape, cap, dtype=np.float32)
    return np.minimum(distance_transform_edt(blocked == 0), cap).astype(np.float32)


def _random_blocked(rng, h, w, density):
    return (rng.random((h, w)) < density).astype(np.uint8)


# -- sum_field_at_endpoints ---------------------------------------------------------------
GRID = (0.0, 0.0, 0.0, 1.0)  # frame whose grid coordinates are the map coordinates


def _pad(table: np.ndarray, off: float) -> np.ndarray:
    """What LikelihoodField.padded builds: the table inside a one-cell border of ``off``."""
    h, w = table.shape
    out = np.full((h + 2, w + 2), off, dtype=np.float32)
    out[1:-1, 1:-1] = table
    return out


def _to_grid(particles, endpoints, frame):
    """Map-frame particles and metric end points -> grid-frame particles and end points in
    cells, the way OccupancyMap.world_to_grid states it."""
    ox, oy, oyaw, inv = frame
    c, s = math.cos(oyaw), math.sin(oyaw)
    dx, dy = particles[:, 0] - ox, particles[:, 1] - oy
    pg = np.column_stack([(c * dx + s * dy) * inv, (-s * dx + c * dy) * inv,
                          particles[:, 2] - oyaw])
    return pg, endpoints * inv


@pytest.mark.parametrize("n", [1, 2, CHUNK - 1, CHUNK, CHUNK + 1, 2 * CHUNK + 3, 777])
def test_sum_field_matches_loop(n):
    rng = np.random.default_rng(n)
    table = rng.normal(size=(23, 31)).astype(np.float32)
    # particles in and around the grid (some outside, some at negative coordinates)
    particles = np.column_stack([rng.uniform(-5, 36, n), rng.uniform(-5, 28, n),
                                 rng.uniform(-math.pi, math.pi, n)])
    endpoints = rng.uniform(-12, 12, size=(17, 2))
    ref = ref_sum_field(particles, endpoints, table, -3.25)
    for kernel in (sum_field_at_endpoints, sum_field_at_endpoints_serial):
        out = np.full(n, np.nan)
        kernel(particles, endpoints, GRID, _pad(table, -3.25), out)
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("frame", [(-3.0, 2.5, 0.0, 20.0), (1.25, -0.75, 0.7, 10.0),
                                   (0.0, 0.0, -2.9, 4.0)])
def test_sum_field_map_frame_matches_loop(frame):
    """The kernel does the map -> grid transform itself (origin, yaw, resolution)."""
    rng = np.random.default_rng(7)
    table = rng.normal(size=(30, 40)).astype(np.float32)
    ox, oy, oyaw, inv = frame
    # particles around the map's area, in metres
    g = np.column_stack([rng.uniform(-4, 44, 600), rng.uniform(-4, 34, 600)]) / inv
    c, s = math.cos(oyaw), math.sin(oyaw)
    particles = np.column_stack([ox + c * g[:, 0] - s * g[:, 1], oy + s * g[:, 0] + c * g[:, 1],
                                 rng.uniform(-math.pi, math.pi, 600)])
    endpoints = rng.uniform(-8, 8, size=(23, 2)) / inv
    pg, eg = _to_grid(particles, endpoints, frame)
    out = np.empty(600)
    sum_field_at_endpoints(particles, endpoints, frame, _pad(table, 0.5), out)
    np.testing.assert_allclose(out, ref_sum_field(pg, eg, table, 0.5), rtol=1e-12, atol=1e-9)


def test_sum_field_off_grid_and_negative_coordinates():
    table = np.arange(12, dtype=np.float32).reshape(3, 4) + 1.0
    off = -100.0
    padded = _pad(table, off)
    particles = np.array([[0.5, 0.5, 0.0]])
    cases = {
        (-0.7, 0.0): off,  # gx = -0.2: int() would truncate to 0; it is off the grid
        (0.0, -0.7): off,
        (-0.5, -0.5): table[0, 0],  # (0, 0) exactly: the lower-left corner is on the grid
        (3.4, 0.0): table[0, 3],
        (3.5, 0.0): off,  # gx = 4.0 = width
        (0.0, 2.49): table[2, 0],
        (0.0, 2.5): off,  # gy = 3.0 = height
        (1.6, 1.2): table[1, 2],
        (-1e30, 0.0): off,
        (0.0, 1e30): off,
    }
    for (bx, by), expected in cases.items():
        out = np.empty(1)
        sum_field_at_endpoints(particles, np.array([[bx, by]]), GRID, padded, out)
        assert out[0] == expected, (bx, by)
    # all particles far off the grid: every beam gets off_value
    rng = np.random.default_rng(5)
    far = np.column_stack([rng.uniform(-1e4, -1e3, 300), rng.uniform(-50, 50, 300),
                           rng.uniform(-3, 3, 300)])
    out = np.empty(300)
    sum_field_at_endpoints(far, np.zeros((7, 2)), GRID, padded, out)
    np.testing.assert_array_equal(out, np.full(300, 7 * off))


def test_sum_field_non_finite_inputs_count_as_off_grid():
    """NaN / inf poses or end points never index outside the table: they are off the grid."""
    table = np.arange(12, dtype=np.float32).reshape(3, 4) + 1.0
    off = -7.0
    particles = np.full((9, 3), 0.5)
    particles[:7] = [[np.nan, 0.5, 0], [np.inf, 0.5, 0], [0.5, -np.inf, 0], [1e300, 1e300, 0],
                     [0.5, 0.5, np.nan], [0.5, 0.5, np.inf], [-1e300, 0.5, 1e300]]
    ends = np.array([[0.0, 0.0], [np.nan, 0.0], [1e300, 0.0], [0.0, -np.inf]])
    out = np.empty(9)
    sum_field_at_endpoints(particles, ends, GRID, _pad(table, off), out)
    np.testing.assert_array_equal(out[:7], np.full(7, 4 * off))
    np.testing.assert_array_equal(out[7:], np.full(2, table[0, 0] + 3 * off))


def test_sum_field_no_beams_gives_zero():
    out = np.full(3, np.nan)
    sum_field_at_endpoints(np.zeros((3, 3)), np.zeros((0, 2)), GRID,
                           np.ones((4, 4), np.float32), out)
    np.testing.assert_array_equal(out, np.zeros(3))


# -- count_near_endpoints -----------------------------------------------------------------
@pytest.mark.parametrize("seed", range(3))
def test_count_near_endpoints_matches_loop(seed):
    rng = np.random.default_rng(seed)
    blocked = rng.random((20, 25)) < 0.05
    dist = (distance_transform_edt(~blocked) * 0.05).astype(np.float32)  # metres
    n = int(rng.integers(1, 400))
    particles = np.column_stack([rng.uniform(-3, 28, n), rng.uniform(-3, 23, n),
                                 rng.uniform(-math.pi, math.pi, n)])
    endpoints = rng.uniform(-8, 8, size=(31, 2))
    counts = count_near_endpoints(particles, endpoints, dist, 0.12, 2.0)
    assert counts.dtype == np.int64
    np.testing.assert_array_equal(counts, ref_count_near(particles, endpoints, dist, 0.12, 2.0))
    # off-map end points use off_value: with off_value below `near` they all count
    counts_off = count_near_endpoints(particles + [1e4, 0, 0], endpoints, dist, 0.12, 0.0)
    np.testing.assert_array_equal(counts_off, np.full(31, n))


# -- cast_ray / cast_rays -----------------------------------------------------------------
def _grid_with_walls():
    blocked = np.zeros((8, 10), dtype=np.uint8)
    blocked[0, :] = 1
    blocked[:, 9] = 1
    blocked[5, 2:6] = 1
    blocked[2, 4] = 1
    return blocked


def test_cast_ray_simple_known_values():
    blocked = _grid_with_walls()
    zero = np.zeros(blocked.shape, dtype=np.float32)
    # +x from (0.5, 3.5): column 9 starts at x = 9
    assert cast_ray(blocked, zero, 0.5, 3.5, 1.0, 0.0, 100.0) == pytest.approx(8.5)
    # -y from (4.5, 4.5): cell (4, 2) blocked, its top edge y = 3
    assert cast_ray(blocked, zero, 4.5, 4.5, 0.0, -1.0, 100.0) == pytest.approx(1.5)
    # +y from (3.25, 1.5): row 5 starts at y = 5
    assert cast_ray(blocked, zero, 3.25, 1.5, 0.0, 1.0, 100.0) == pytest.approx(3.5)
    # -x from (3.5, 6.5): nothing until the grid edge -> max
    assert cast_ray(blocked, zero, 3.5, 6.5, -1.0, 0.0, 100.0) == 100.0
    # capped by max_cells
    assert cast_ray(blocked, zero, 0.5, 3.5, 1.0, 0.0, 4.0) == 4.0
    # start inside a blocked cell
    assert cast_ray(blocked, zero, 4.2, 2.9, 0.6, 0.8, 100.0) == 0.0
    assert cast_ray(blocked, zero, 9.0, 3.0, -1.0, 0.0, 100.0) == 0.0
    # start off the grid
    for x0, y0 in [(-0.1, 3.0), (3.0, -1e-9), (10.0, 3.0), (3.0, 8.0), (np.inf, 1.0)]:
        assert cast_ray(blocked, zero, x0, y0, 1.0, 0.0, 100.0) == 100.0


def test_cast_ray_diagonals():
    blocked = np.zeros((12, 12), dtype=np.uint8)
    blocked[9, 9] = 1
    zero = np.zeros(blocked.shape, dtype=np.float32)
    skip = _skip_of(blocked)
    s = math.sqrt(0.5)
    # through the diagonal cells' interiors: enters (9, 9) at x = 9
    for sk in (zero, skip):
        t = cast_ray(blocked, sk, 0.3, 0.7, s, s, 100.0)
        assert t == pytest.approx((9.0 - 0.3) / s, abs=1e-9)
        assert t == pytest.approx(ref_cast(blocked, 0.3, 0.7, s, s, 100.0), abs=1e-9)
        # the anti-diagonal misses the cell and leaves the grid
        assert cast_ray(blocked, sk, 0.3, 11.7, s, -s, 100.0) == 100.0
        # from the far side, going down-left
        t = cast_ray(blocked, sk, 11.6, 11.2, -s, -s, 100.0)
        assert t == pytest.approx(ref_cast(blocked, 11.6, 11.2, -s, -s, 100.0), abs=1e-9)
        assert t == pytest.approx((11.6 - 10.0) / s, abs=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_cast_rays_random_matches_reference_with_and_without_leaps(seed):
    rng = np.random.default_rng(seed)
    h, w = (int(v) for v in rng.integers(5, 40, size=2))
    blocked = _random_blocked(rng, h, w, [0.01, 0.03, 0.1, 0.3][seed])
    skip = _skip_of(blocked, cap=float(rng.uniform(3, 50)))
    zero = np.zeros(blocked.shape, dtype=np.float32)
    r = 300
    origins = np.column_stack([rng.uniform(-1, w + 1, r), rng.uniform(-1, h + 1, r)])
    angles = rng.uniform(-math.pi, math.pi, r)
    for max_cells in (5.5, 1e3):
        with_leaps = cast_rays(blocked, skip, origins, angles, max_cells)
        without = cast_rays(blocked, zero, origins, angles, max_cells)
        ref = np.array([ref_cast(blocked, x, y, math.cos(a), math.sin(a), max_cells)
                        for (x, y), a in zip(origins, angles)])
        np.testing.assert_allclose(without, ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(with_leaps, ref, rtol=0, atol=1e-9)
        assert np.all((with_leaps >= 0) & (with_leaps <= max_cells))


def test_cast_rays_empty_grid_long_leaps():
    # nothing blocked: every ray leaves the grid (or reaches max) and gets max_cells
    blocked = np.zeros((50, 60), dtype=np.uint8)
    skip = _skip_of(blocked, cap=40.0)
    rng = np.random.default_rng(11)
    origins = np.column_stack([rng.uniform(0, 60, 200), rng.uniform(0, 50, 200)])
    angles = rng.uniform(-math.pi, math.pi, 200)
    for sk in (skip, np.zeros_like(skip)):
        np.testing.assert_array_equal(cast_rays(blocked, sk, origins, angles, 500.0),
                                      np.full(200, 500.0))


# Rays along the axes starting exactly on cell boundaries (a previous version looped forever
# there). They run in a subprocess so that a hang fails the test instead of the whole suite.
_BOUNDARY_SCRIPT = textwrap.dedent("""
    import json, math, sys
    import numpy as np
    from mcl.kernels.sensor import cast_ray, cast_rays
    cases = json.loads(sys.stdin.read())
    blocked = np.array(cases["blocked"], dtype=np.uint8)
    skip = np.array(cases["skip"], dtype=np.float32)
    zero = np.zeros_like(skip)
    out = {"ray": [], "rays": []}
    for x0, y0, dx, dy, mx in cases["ray"]:
        out["ray"].append([cast_ray(blocked, zero, x0, y0, dx, dy, mx),
                           cast_ray(blocked, skip, x0, y0, dx, dy, mx)])
    o = np.array([c[:2] for c in cases["rays"]], dtype=np.float64)
    a = np.array([c[2] for c in cases["rays"]], dtype=np.float64)
    out["rays"] = [cast_rays(blocked, zero, o, a, 50.0).tolist(),
                   cast_rays(blocked, skip, o, a, 50.0).tolist()]
    print(json.dumps(out))
""")


def test_axis_rays_starting_on_cell_boundaries_terminate_and_are_exact():
    blocked = _grid_with_walls()
    blocked[7, 0] = 1
    skip = _skip_of(blocked, cap=20.0)
    h, w = blocked.shape
    ray_cases = []
    for x0 in np.arange(0.0, w + 0.01, 0.5):
        for y0 in np.arange(0.0, h + 0.01, 0.5):
            if x0 % 1 and y0 % 1:
                continue  # at least one coordinate on a cell boundary
            for dx, dy in ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (-0.0, -1.0),
                           (1.0, -0.0)):
                for mx in (3.0, 50.0):
                    ray_cases.append([float(x0), float(y0), dx, dy, mx])
    # cast_rays takes angles: cos(pi/2) and sin(pi) are tiny non-zero components. Starts on
    # an edge but not on a corner (a ray leaving a corner with a tiny sideways component
    # touches a neighbour cell in one point: see test_rays_through_cell_corners).
    starts = [(x0, y0 + 0.5) for x0 in range(w + 1) for y0 in range(h)]
    starts += [(x0 + 0.5, y0) for x0 in range(w) for y0 in range(h + 1)]
    rays_cases = [[float(x0), float(y0), float(a)] for x0, y0 in starts
                  for a in (0.0, math.pi / 2, math.pi, -math.pi / 2, -math.pi)]
    payload = json.dumps({"blocked": blocked.tolist(), "skip": skip.tolist(),
                          "ray": ray_cases, "rays": rays_cases})
    try:
        proc = subprocess.run([sys.executable, "-c", _BOUNDARY_SCRIPT], input=payload,
                              capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("cast_ray did not return for an axis-aligned ray on a cell boundary")
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    for (x0, y0, dx, dy, mx), (t_zero, t_skip) in zip(ray_cases, got["ray"]):
        expected = ref_cast(blocked, x0, y0, dx, dy, mx)
        assert t_zero == pytest.approx(expected, abs=1e-9), (x0, y0, dx, dy, mx)
        assert t_skip == pytest.approx(expected, abs=1e-9), (x0, y0, dx, dy, mx)
    expected = [ref_cast(blocked, x0, y0, math.cos(a), math.sin(a), 50.0)
                for x0, y0, a in rays_cases]
    np.testing.assert_allclose(got["rays"][0], expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got["rays"][1], expected, rtol=0, atol=1e-9)


def test_rays_through_cell_corners_do_not_leak_through_diagonal_walls():
    # Two blocked cells touching only at a corner form a diagonal wall; a ray through that
    # exact corner must stop there (the traversal steps in y first on a tie), for both
    # orientations of the wall and all four diagonal directions.
    s = math.sqrt(0.5)
    for cells in (((1, 2), (2, 1)), ((1, 1), (2, 2))):
        blocked = np.zeros((4, 4), dtype=np.uint8)
        for ix, iy in cells:
            blocked[iy, ix] = 1
        skip = _skip_of(blocked)
        free = [(ix, iy) for ix in (1, 2) for iy in (1, 2) if not blocked[iy, ix]]
        for ix, iy in free:
            dx = s if ix == 1 else -s
            dy = s if iy == 1 else -s
            x0, y0 = ix + 0.5 - 0.4 * np.sign(dx), iy + 0.5 - 0.4 * np.sign(dy)
            for sk in (skip, np.zeros_like(skip)):
                t = cast_ray(blocked, sk, x0, y0, dx, dy, 100.0)
                assert t == pytest.approx(0.9 / s, abs=1e-9), (cells, ix, iy)


# -- beam_model_terms ---------------------------------------------------------------------
@pytest.mark.parametrize("cubic", [True, False])
@pytest.mark.parametrize("seed", range(3))
def test_beam_model_terms_match_nav2_beam_model(cubic, seed):
    rng = np.random.default_rng(seed)
    res = 0.1
    blocked = _random_blocked(rng, 30, 40, 0.04)
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = 1
    c = {"z_hit": 0.5, "z_short": 0.05, "z_max": 0.05, "z_rand": 0.5, "sigma_hit": 0.2,
         "lambda_short": 0.1, "range_max": 2.5}
    c = {k: v * float(rng.uniform(0.5, 1.5)) for k, v in c.items()}
    n, m = 23, 19
    particles_m = np.column_stack([rng.uniform(0.1, 3.9, n), rng.uniform(0.1, 2.9, n),
                                   rng.uniform(-math.pi, math.pi, n)])
    laser_m = np.array([0.12, -0.05])
    bearings = np.sort(rng.uniform(-2.0, 2.0, m))
    ranges_m = rng.uniform(0.05, c["range_max"], m)
    ranges_m[::5] = c["range_max"]  # no-return beams
    # the kernel's parameter vector, as mcl.sensor.BeamModel builds it
    params = np.array([c["z_hit"], c["z_short"] * c["lambda_short"], c["z_max"],
                       c["z_rand"] / c["range_max"], res * res / (2.0 * c["sigma_hit"] ** 2),
                       c["lambda_short"] * res, c["range_max"] / res])
    pg = particles_m.copy()
    pg[:, :2] /= res
    expected = ref_beam_model(particles_m, laser_m, bearings, ranges_m, blocked, res, c, cubic)
    for skip in (_skip_of(blocked, cap=20.0), np.zeros(blocked.shape, dtype=np.float32)):
        out = np.full(n, np.nan)
        beam_model_terms(pg, laser_m / res, bearings, ranges_m / res, blocked, skip, params,
                         cubic, out)
        np.testing.assert_allclose(out, expected, rtol=1e-9, atol=1e-12)


def test_beam_model_log_floor_for_impossible_beams():
    # pz = 0 (no random term, no max term, a far-off hit): log is floored, not -inf / NaN
    blocked = np.zeros((10, 10), dtype=np.uint8)
    blocked[:, 9] = 1
    params = np.array([1.0, 0.0, 0.0, 0.0, 1e6, 0.1, 100.0])
    out = np.empty(1)
    beam_model_terms(np.array([[0.5, 5.5, 0.0]]), np.zeros(2), np.zeros(1), np.array([1.0]),
                     blocked, np.zeros((10, 10), np.float32), params, False, out)
    assert np.isfinite(out[0]) and out[0] <= -690.0 + 1e-9
