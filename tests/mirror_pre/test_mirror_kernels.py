"""Geometry and the numba kernels of the mirror stage against hand-made scans (the synthetic
room of conftest.Room: a mirror in the upper wall, x -1..1, y = 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mirror_pre import kernels as K
from mirror_pre.geometry import align, line_from_points, to_map, to_robot, wrap


def _u(b):
    return np.ascontiguousarray(np.column_stack([np.cos(b), np.sin(b)]))


def _gaps(r, b, circular=True, max_checks=8):
    v = K.valid_mask(r, 0.05, 0.0)
    out = np.empty((64, 2), dtype=np.int64)
    n = K.find_gaps(r, v, _u(b), 0.0, 0.0, 1.5, 0.05, 0.2, math.cos(math.radians(80)),
                    r.size // 2, circular, max_checks, out)
    return out[:n].copy(), v


def _mirror_gap(gaps, mirror_beam, n):
    """The candidate that best matches the true mirror beams (covered minus others inside)."""
    best, cover, score = None, 0, 0
    for i, ju in gaps:
        inner = np.arange(i + 1, ju) % n
        c = int(mirror_beam[inner].sum())
        if c - int((~mirror_beam[inner]).sum()) > score:
            best, cover, score = (int(i), int(ju)), c, c - int((~mirror_beam[inner]).sum())
    return best, cover


def test_line_from_points_and_frames():
    a, r = line_from_points(0.0, 2.0, 1.0, 2.0)
    assert a == pytest.approx(math.pi / 2) and r == pytest.approx(2.0)
    a, r = line_from_points(1.0, -3.0, -1.0, -3.0)  # the normal points away from the origin
    assert a == pytest.approx(-math.pi / 2) and r == pytest.approx(3.0)
    with pytest.raises(ValueError):
        line_from_points(1.0, 1.0, 1.0, 1.0)
    pose = np.array([1.0, -2.0, 0.3])
    ag, rg, _ = to_map(0.4, 1.5, np.eye(2) * 1e-4, pose, np.zeros((3, 3)))
    ar, rr = to_robot(ag, rg, pose)
    assert wrap(ar - 0.4) == pytest.approx(0.0, abs=1e-12) and rr == pytest.approx(1.5)
    assert wrap(math.pi + 0.1) == pytest.approx(-math.pi + 0.1)


def test_to_map_covariance_is_the_jacobian_propagation():
    """Sigma_G = J_x P J_x^T + J_M Sigma_R J_M^T, against finite differences."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(3, 3))
    p = a @ a.T * 1e-3
    b = rng.normal(size=(2, 2))
    sr = b @ b.T * 1e-3
    pose = np.array([4.0, -1.0, 0.7])
    ar, rr = 0.2, 2.5

    def f(v):  # (alpha_R, rho_R, x, y, theta) -> (alpha_G, rho_G)
        g = to_map(v[0], v[1], sr, v[2:], p)
        return np.array([g[0], g[1]])

    v0 = np.array([ar, rr, *pose])
    jac = np.empty((2, 5))
    for k in range(5):
        h = np.zeros(5)
        h[k] = 1e-6
        jac[:, k] = (f(v0 + h) - f(v0 - h)) / 2e-6
    full = np.zeros((5, 5))
    full[:2, :2] = sr
    full[2:, 2:] = p
    want = jac @ full @ jac.T
    _, _, got = to_map(ar, rr, sr, pose, p)
    assert np.allclose(got, want, rtol=1e-5, atol=1e-12)


def test_align_flips_onto_the_reference_orientation():
    cov = np.array([[1e-4, 2e-5], [2e-5, 4e-4]])
    a, r, c = align(math.pi / 2 + math.pi, -3.0, cov, math.pi / 2)
    assert wrap(a - math.pi / 2) == pytest.approx(0.0, abs=1e-12) and r == 3.0
    assert c[0, 1] == -cov[0, 1] and c[0, 0] == cov[0, 0]


def test_gap_search_finds_the_mirror(room):
    r, b, mb = room.scan((0.0, 0.0, 0.0))
    gaps, _ = _gaps(r, b)
    best, cover = _mirror_gap(gaps, mb, r.size)
    assert best is not None and cover >= 0.9 * mb.sum()


def test_no_return_beams_inside_a_gap_do_not_break_it(room):
    r, b, mb = room.scan((0.0, 0.0, 0.0))
    idx = np.flatnonzero(mb)
    r[idx[2:-2:2]] = np.inf  # every other beam inside returns nothing
    r[idx[5]] = np.nan
    gaps, _ = _gaps(r, b)
    best, cover = _mirror_gap(gaps, mb, r.size)
    assert best is not None and cover >= 0.9 * mb.sum()


def test_gap_across_the_ends_of_a_full_turn_scan(room):
    """The mirror straddles beam 0 of a 360-degree scan: the gap wraps around."""
    r, b, mb = room.scan((0.0, 0.0, -math.pi / 2))  # facing down: the mirror behind
    n = r.size
    assert mb[0] or mb[-1]
    gaps, _ = _gaps(r, b, circular=True)
    best, cover = _mirror_gap(gaps, mb, n)
    assert best is not None and best[1] >= n  # j unwrapped past the end
    assert cover >= 0.9 * mb.sum()


def test_gap_cut_by_the_end_of_a_partial_scan_is_harmless():
    from conftest import Room

    room = Room(n=271, fov=math.radians(270))
    # the mirror at the edge of the field of view: its gap runs off the scan
    r, b, mb = room.scan((0.0, 0.0, math.pi / 2 + math.radians(120)))
    gaps, v = _gaps(r, b, circular=False)
    assert np.all(gaps[:, 1] < r.size) and np.all(gaps[:, 0] >= 0)


def test_all_no_return_and_empty_inputs():
    b = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    for fill in (np.inf, np.nan, 0.0):
        gaps, _ = _gaps(np.full(360, fill), b)
        assert len(gaps) == 0


def test_edge_on_mirror_is_not_a_candidate():
    """Points along one ray (a mirror seen edge-on, endpoints collinear with the laser)."""
    n = 90
    b = np.linspace(-0.5, 0.5, n)
    r = np.full(n, 3.0)
    r[40:50] = 9.0
    r[50] = 3.0
    b[39], b[50] = 0.0, 0.0  # two beams along the same ray: coincident directions
    gaps, _ = _gaps(r, b, circular=False)
    v = K.valid_mask(r, 0.05, 0.0)
    for i, ju in gaps:
        nx, ny, c, k = K.fit_gap_line(r, v, _u(b), 0.0, 0.0, int(i), int(ju), 3, 0.03, 0.05,
                                      False)
        assert np.all(np.isfinite([nx, ny, c]))


def test_reflection_lands_on_the_real_room(room):
    r, b, mb = room.scan((0.0, 0.0, 0.0))
    gaps, v = _gaps(r, b)
    (i, ju), _ = _mirror_gap(gaps, mb, r.size)
    pts, d, raw = np.empty((360, 2)), np.empty((360, 2)), np.empty((360, 2))
    idx, depth, off = np.empty(360, dtype=np.int64), np.empty(360), np.empty(2, np.int64)
    m = K.batch_reflect(r, v, _u(b), 0.0, 0.0, np.array([[i, ju]]), np.array([[0.0, 1.0, 3.0]]),
                        np.array([0]), np.empty((0, 4)), 1, 0.9, 0.1, pts, d, raw, idx, depth,
                        off)
    assert m >= 10
    # seen through the mirror: the lower wall (y = -3); reflected back across y = 3
    assert np.mean(room.score(pts[:m]) > 0.9) > 0.9
    assert np.mean(room.score(d[:m])) < 0.1  # as measured they fit nothing


def test_crossing_test_folds_the_beams_through_the_mirror(room):
    r, b, mb = room.scan((0.3, -0.5, 0.2))
    v = K.valid_mask(r, 0.05, 0.0)
    n = r.size
    t = np.empty(n)
    seg = np.empty(n, dtype=np.int64)
    ends = np.empty((n, 2))
    # the mirror in the robot frame of that pose
    x, y, th = 0.3, -0.5, 0.2
    c, s = math.cos(th), math.sin(th)
    p = np.array([[-1.0, 3.0], [1.0, 3.0]]) - [x, y]
    p = p @ np.array([[c, -s], [s, c]])
    segs = np.ascontiguousarray(p.reshape(1, 4))
    k = K.cross_segments(r, v, _u(b), 0.0, 0.0, segs, 0.05, 3, True, t, seg, ends)
    folded = seg >= 0
    assert k == folded.sum() and np.array_equal(folded, mb)
    # the range to the crossing, and the unfolded end on the real lower wall
    assert np.all((t[folded] > 0) & (t[folded] < r[folded]))
    back = ends[folded] @ np.array([[c, s], [-s, c]]) + [x, y]
    assert np.all(room.score(back) > 0.99)  # on a real wall (or the box)


def test_icp_recovers_a_rigid_motion(room):
    r, b, _ = room.scan((0.0, 0.0, 0.0))
    v = K.valid_mask(r, 0.05, 0.0)
    u = _u(b)
    sx, sy = r * u[:, 0], r * u[:, 1]
    sx[~v] = 0
    sy[~v] = 0
    normals = np.empty((r.size, 2))
    K.scan_normals(sx, sy, v, True, 0.3, normals)
    sel = np.flatnonzero(v)[::3]
    th, tx, ty = 0.02, 0.04, -0.03
    c, s = math.cos(th), math.sin(th)
    p = np.column_stack([sx[sel], sy[sel]])
    # src = R^-1 (p - t): the ICP must find (t, th)
    src = np.ascontiguousarray((p - [tx, ty]) @ np.array([[c, -s], [s, c]]))
    dx, dy, dth, nc, rms = K.icp_2d(src, sx, sy, normals, v, 0.0, 0.0, float(b[0]),
                                     float(b[1] - b[0]), True, 6, 0.3, 20)
    assert nc > 50
    assert dth == pytest.approx(th, abs=2e-3)
    assert dx == pytest.approx(tx, abs=0.01) and dy == pytest.approx(ty, abs=0.01)


def test_line_fit_uses_the_wall_beside_the_mirror(room):
    r, b, mb = room.scan((0.0, 0.0, 0.0))
    gaps, v = _gaps(r, b)
    (i, ju), _ = _mirror_gap(gaps, mb, r.size)
    nx, ny, c, k = K.fit_gap_line(r, v, _u(b), 0.0, 0.0, i, ju, 5, 0.03, 0.05, True)
    assert k >= 3
    assert abs(abs(ny) - 1.0) < 1e-3 and abs(abs(c) - 3.0) < 0.01


def test_robust_end_balances_inner_and_outer_sightings():
    rng = np.random.default_rng(0)
    e = 2.0
    q = np.column_stack([e - rng.uniform(0, 0.1, 60) + rng.normal(0, 0.01, 60), np.zeros(60),
                         np.full(60, 100.0)])
    p = np.column_stack([e + rng.uniform(0, 0.1, 60) + rng.normal(0, 0.01, 60), np.zeros(60),
                         np.full(60, 100.0)])
    q[0, 0] = 2.5  # a stray sighting far beyond the end
    got = K.robust_end(np.ascontiguousarray(q), np.ascontiguousarray(p), 1.0, 0.0, 1.0, 0.0,
                       3, 0.1, 96.0, 0.25)
    assert got == pytest.approx(e, abs=0.02)
    only_inner = K.robust_end(np.ascontiguousarray(q), np.empty((0, 3)), 1.0, 0.0, 1.0, 0.0,
                              3, 0.1, 96.0, 0.25)
    assert e - 0.05 < only_inner < e + 0.05  # the 3rd most extreme: the stray one is ignored
