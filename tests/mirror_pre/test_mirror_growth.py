"""mirror_pre.growth: the zone beams beside a track, pruned to the beams that can reach it,
equal the full scan's; the wall beside a track as the scan measures it and a growth run's
ends placed on it against the NumPy reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from kernel_inputs import B, N, U, scan_of, scene, step_options

from mirror_pre.bundles import ScanWork, scan_bundle
from mirror_pre.growth import zone_beams


@pytest.mark.parametrize("seed", range(4))
def test_zone_beams_pruned_equal_the_full_scan(seed):
    r, valid, segs, lx, ly = scene(seed)
    res = []
    opt = step_options(grow_m=1.0, fold_tol=0.08, max_incidence_deg=80.0,
                       normal_return_deg=2.5, max_bounces=3)["grow"]
    w = ScanWork(N, 1)
    z = w.zones
    for pruned in (True, False):  # the beams beam_span gives, all beams
        sb = scan_of(r, laser=(lx, ly), valid=valid)
        if not pruned:
            sb = scan_bundle(N, sb.u, sb.b0, sb.inc, False, False, N // 2, reuse=sb)
        m = zone_beams(sb.nb, segs[0], seed % 2 == 0, (segs[1:], -1), opt.nb, z.nb, 3)
        o = [z.beam, z.along, z.to_line, z.kind, z.reflected, z.measured]
        res.append((m, [a[3:3 + m].copy() for a in o]))
    assert res[0][0] == res[1][0]
    for a, b in zip(res[0][1], res[1][1]):
        assert np.array_equal(a[np.isfinite(a)] if a.dtype.kind == "f" else a,
                              b[np.isfinite(b)] if b.dtype.kind == "f" else b)


# -- the ends of a growth run placed on the wall as the scan measures it ---------------------
def _wall_scan(seed, dyaw):
    """A wall along y = 3 (map frame) seen from the true pose (0, 0, 0) with 5 mm range noise,
    a mirror on it at x -1..1 (its track in the map frame), the stage's predicted pose turned
    by dyaw; the zone entries: the beams whose return lies 1..2.2 m beyond either end."""
    rng = np.random.default_rng(seed)
    b = B
    r = np.full(N, np.inf)
    up = np.sin(b) > 0.2
    r[up] = 3.0 / np.sin(b[up]) + rng.normal(0, 0.005, up.sum())
    pose = np.array([rng.normal(0, 0.02), rng.normal(0, 0.02), dyaw])
    sb = scan_of(r, laser=(0.0, 0.0), pose=pose)
    track_map = np.array([-1.0, 3.0, 1.0, 3.0])
    c, s = math.cos(-pose[2]), math.sin(-pose[2])
    rot = np.array([[c, -s], [s, c]])
    seg = np.concatenate([rot @ (track_map[:2] - pose[:2]), rot @ (track_map[2:] - pose[:2])])
    x = r * np.cos(b)  # true pose: the robot frame is the map frame
    beams = np.flatnonzero(up & (np.abs(x) > 1.0) & (np.abs(x) < 2.2))
    return sb, r, seg, track_map, beams


def _wall_line_ref(px, py, seg):
    """NumPy reference of growth.wall_line on the return points px, py."""
    from mirror_pre import wall as G

    d = (seg[2:] - seg[:2]) / np.linalg.norm(seg[2:] - seg[:2])
    n0 = np.array([-d[1], d[0]])
    line = (n0, float(n0 @ seg[:2]))
    pts = np.column_stack([px, py])

    def fit(line, band):
        n, c = line
        sel = pts[np.abs(pts @ n - c) <= band]
        if len(sel) < 2:
            return 0, 0.0, line
        m = sel.mean(axis=0)
        w, v = np.linalg.eigh((sel - m).T @ (sel - m))
        t = v[:, 1]
        nn = np.array([-t[1], t[0]])
        nn = nn if nn @ n >= 0 else -nn
        along = sel @ t
        return len(sel), float(along.max() - along.min()), (nn, float(nn @ m))

    cnt, ext, ln = fit(line, G.WALL_BAND)
    for _ in range(2):
        if cnt < G.WALL_MIN_POINTS:
            return None
        cnt, ext, ln = fit(ln, G.WALL_TOL)
    if cnt < G.WALL_MIN_POINTS or ext < G.WALL_MIN_EXTENT or ln[0] @ n0 < math.cos(
            G.WALL_MAX_TURN):
        return None
    return ln


@pytest.mark.parametrize("seed", range(3))
def test_wall_line_and_placed_ends_match_the_reference(seed):
    from mirror_pre.wall import placed_on_wall, wall_line

    dyaw = math.radians((-4.0, 2.5, 6.0)[seed])
    sb, r, seg, track_map, beams = _wall_scan(seed, dyaw)
    w = ScanWork(N, 1)
    z = w.zones
    z.beam[:beams.size] = beams
    ok, nx, ny, c = wall_line(sb.nb, seg, z.nb, (0, beams.size))
    ref = _wall_line_ref(r[beams] * np.cos(B[beams]), r[beams] * np.sin(B[beams]), seg)
    assert ok and ref is not None
    assert np.allclose([nx, ny, c], [*ref[0], ref[1]], atol=1e-9)
    pose = sb.pose
    for k in beams[::5]:
        got = placed_on_wall(sb.nb, int(k), (nx, ny, c), tuple(track_map))
        # reference: the crossing with the measured wall, the pose turned by the measured
        # wall's angle against the track's, snapped onto the track's line
        u = U[k]
        h = u * (c / (np.array([nx, ny]) @ u))
        turn = (0.0 - (math.atan2(nx, -ny) + pose[2]) + math.pi / 2) % math.pi - math.pi / 2
        th = pose[2] + turn
        m = pose[:2] + np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]]) @ h
        assert np.allclose(got, (m[0], 3.0), atol=1e-9)


def test_placed_ends_take_out_the_predicted_yaw_error():
    """With the prediction 4 deg off, a beam's crossing with the track's line (as seen from the
    predicted pose) lies ~0.2 m along the wall from where it hits; placed on the measured wall
    it is within the pose's position error (2 cm) plus the range noise of the fit."""
    from mirror_pre.wall import placed_on_wall, wall_line

    sb, r, seg, track_map, beams = _wall_scan(7, math.radians(4.0))
    w = ScanWork(N, 1)
    z = w.zones
    z.beam[:beams.size] = beams
    wall = wall_line(sb.nb, seg, z.nb, (0, beams.size))
    assert wall[0]
    pose = sb.pose
    d = (seg[2:] - seg[:2]) / np.linalg.norm(seg[2:] - seg[:2])
    n0 = np.array([-d[1], d[0]])
    worst_raw = worst = 0.0
    for k in beams:
        true_x = r[k] * math.cos(B[k])
        t = (n0 @ seg[:2]) / (n0 @ U[k])  # the crossing with the predicted line
        h = U[k] * t
        c, s = math.cos(pose[2]), math.sin(pose[2])
        raw_x = pose[0] + c * h[0] - s * h[1]
        got = placed_on_wall(sb.nb, int(k), wall[1:], tuple(track_map))
        worst_raw = max(worst_raw, abs(raw_x - true_x))
        worst = max(worst, abs(got[0] - true_x))
    assert worst_raw > 0.15
    assert worst < 0.06


def test_wall_line_needs_a_wall():
    """Scattered returns (no straight wall beside the mirror): no line, the ends stay where
    the predicted pose puts them."""
    from mirror_pre.wall import wall_line

    rng = np.random.default_rng(5)
    sb, r, seg, track_map, beams = _wall_scan(5, 0.0)
    sb.ranges[beams] = rng.uniform(1.0, 6.0, beams.size)
    w = ScanWork(N, 1)
    z = w.zones
    z.beam[:beams.size] = beams
    assert not wall_line(sb.nb, seg, z.nb, (0, beams.size))[0]


@pytest.mark.parametrize("seed", range(3))
def test_seg_on_wall_matches_the_reference(seed):
    from mirror_pre.wall import seg_on_wall

    rng = np.random.default_rng(seed)
    seg = rng.uniform(-3, 3, 4)
    a = rng.uniform(0, 2 * math.pi)
    n = np.array([math.cos(a), math.sin(a)])
    c = float(rng.uniform(-1, 1))
    got = seg_on_wall(seg, (n[0], n[1], c))
    m = 0.5 * (seg[:2] + seg[2:])
    m = m - (n @ m - c) * n
    d = np.array([-n[1], n[0]])
    d = d if d @ (seg[2:] - seg[:2]) >= 0 else -d
    h = 0.5 * np.linalg.norm(seg[2:] - seg[:2])
    assert np.allclose(got, np.concatenate([m - h * d, m + h * d]), atol=1e-12)
    assert abs(n @ got[:2] - c) < 1e-12 and abs(n @ got[2:] - c) < 1e-12
