"""Effects injected into a recording (mcl.sim.inject) against plain NumPy geometry: a
rectangular room rasterized into a grid, scans cast analytically, a wall made a mirror; the
range bias and the rotated mount exactly. Small, seeded."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ray_reference import ray_hit

from mcl.errors import ConfigError
from mcl.maps import OccupancyMap
from mcl.recording import Frame, Recording
from mcl.sim.inject import (
    fit_wall_segment,
    inject_mirror,
    inject_range_bias,
    inject_yaw_offset,
    no_return_value,
)
from mcl.trajectory import Trajectory
from mcl.types import LaserMount, Pose2D, Scan

RES = 0.05
X0, Y0, X1, Y1 = 0.0, 0.0, 8.0, 5.0  # the room's inner faces
FACES = np.array([[X0, Y0, X1, Y0], [X1, Y0, X1, Y1], [X1, Y1, X0, Y1], [X0, Y1, X0, Y0]])
BOX = np.array([[5.0, 1.0, 5.6, 1.0], [5.6, 1.0, 5.6, 1.6], [5.6, 1.6, 5.0, 1.6],
                [5.0, 1.6, 5.0, 1.0]])
MIRROR = (2.0, Y1, 6.0, Y1)  # part of the top wall
MOUNT = LaserMount(0.1, 0.0, 0.0)
NO_RETURN = 30.0


def room_map() -> OccupancyMap:
    """Walls one cell thick just outside the inner faces (the faces on cell borders), the box
    filled; origin (-1, -1)."""
    w, h = int(round((X1 - X0 + 2) / RES)), int(round((Y1 - Y0 + 2) / RES))
    data = np.zeros((h, w), dtype=np.int8)
    ox = oy = -1.0
    ix0, ix1 = int(round((X0 - ox) / RES)), int(round((X1 - ox) / RES))
    iy0, iy1 = int(round((Y0 - oy) / RES)), int(round((Y1 - oy) / RES))
    data[:, :ix0] = data[:, ix1:] = 100
    data[:iy0, :] = data[iy1:, :] = 100
    data[int(round(2.0 / RES)):int(round(2.6 / RES)), int(round(6.0 / RES)):int(round(6.6 / RES))
         ] = 100
    return OccupancyMap(data, RES, (ox, oy, 0.0))


def mirror_reference(o, ang, range_max):
    """The range a mirror at MIRROR gives in the room (NumPy): None if the beam does not
    reach the mirror first, else the reflected path (inf beyond range_max)."""
    segs = np.vstack([FACES, BOX])
    t, k = ray_hit(o, ang, segs)
    p = o + t * np.array([math.cos(ang), math.sin(ang)])
    if k != 2 or not (MIRROR[0] <= p[0] <= MIRROR[2]):
        return None, t
    t2, _ = ray_hit(p, -ang, segs)  # reflected at y = const: the angle mirrors
    total = t + t2
    return (total if total < range_max else math.inf), t


class ListRecording(Recording):
    def __init__(self, frames, mount=MOUNT):
        super().__init__()
        self._f = frames
        self.laser_mount = mount
        self.source = "test"

    def frames(self):
        yield from self._f


def make_scans(poses, n=181, fov=math.pi, range_max=20.0, noise=0.0, seed=0,
               yaw_extra=0.0, mount=MOUNT):
    rng = np.random.default_rng(seed)
    segs = np.vstack([FACES, BOX])
    a0 = -fov / 2 if fov < 2 * math.pi - 1e-9 else -math.pi
    inc = fov / (n - 1) if fov < 2 * math.pi - 1e-9 else 2 * math.pi / n
    frames = []
    for i, p in enumerate(poses):
        c, s = math.cos(p[2]), math.sin(p[2])
        o = np.array([p[0] + c * mount.x - s * mount.y, p[1] + s * mount.x + c * mount.y])
        r = np.empty(n)
        for k in range(n):
            t, _ = ray_hit(o, p[2] + mount.yaw + yaw_extra + a0 + k * inc, segs)
            r[k] = t + (rng.normal(0, noise) if noise else 0.0)
            if not r[k] < range_max:
                r[k] = NO_RETURN
        sc = Scan(stamp=0.1 * i, ranges=r, angle_min=a0, angle_increment=inc, range_min=0.05,
                  range_max=range_max)
        frames.append(Frame(i, sc, Pose2D(*p)))
    return frames


POSES = [(1.0, 1.0, 0.3), (4.0, 2.5, 1.2), (3.0, 4.0, 0.0), (7.0, 3.5, 2.5), (4.0, 1.0, 1.5708)]


def test_mirror_matches_the_numpy_reference():
    omap = room_map()
    frames = make_scans(POSES, noise=0.005, seed=3)
    rec = ListRecording(frames)
    new, truth = inject_mirror(rec, omap, np.array(POSES), MIRROR)
    new_frames = list(new.frames())
    assert [f.index for f in new_frames] == [f.index for f in frames]
    assert all(a.odom == b.odom for a, b in zip(new_frames, frames))
    n_checked = n_surface = 0
    for i, (f, g) in enumerate(zip(frames, new_frames)):
        p = POSES[i]
        c, s = math.cos(p[2]), math.sin(p[2])
        o = np.array([p[0] + c * MOUNT.x, p[1] + s * MOUNT.x])
        for k in range(f.scan.n_beams):
            ang = p[2] + f.scan.angle_min + k * f.scan.angle_increment
            ref, t = mirror_reference(o, ang, f.scan.range_max)
            z, z2 = float(f.scan.ranges[k]), float(g.scan.ranges[k])
            if ref is None:
                assert z2 == pytest.approx(z, abs=1e-6), (i, k)
                assert not truth.rerange[i, k]
                continue
            inc = abs(math.degrees(math.asin(min(1.0, abs(math.sin(ang))))) - 90.0)
            if inc < 2.0:  # the mirror's own surface near normal incidence
                assert truth.surface[i, k] and z2 == pytest.approx(z, abs=1e-6)
                n_surface += 1
                continue
            assert truth.rerange[i, k], (i, k)
            if math.isinf(ref):
                assert z2 == NO_RETURN and truth.no_return[i, k]
            else:
                # measured leg (with its noise) + the reflected leg cast through the grid
                assert z2 == pytest.approx(ref + (z - t), abs=1.5 * RES), (i, k, z2, ref)
            n_checked += 1
    assert n_checked > 40 and n_surface >= 1
    assert truth.rerange.sum() == n_checked
    assert truth.as_dict()["mirrors"] == [{"p1": [2.0, 5.0], "p2": [6.0, 5.0]}]


def test_mirror_keeps_beams_the_wall_did_not_return():
    """A person in front of the wall (short reading), a beam farther than the wall (an open
    door) and scans without a reference pose stay as recorded."""
    omap = room_map()
    pose = (3.0, 3.5, math.pi / 2)
    frames = make_scans([pose] * 3)
    r = frames[0].scan.ranges.copy()
    k_short, k_long = 80, 100  # 10 deg either side of straight at the wall
    r[k_short] = 0.5 * r[k_short]
    r[k_long] = r[k_long] + 1.0
    from dataclasses import replace

    frames[0] = Frame(0, replace(frames[0].scan, ranges=r), frames[0].odom)
    traj = Trajectory([0.0, 0.1], [pose, pose])  # scan 2 (t = 0.2) has no pose
    new, truth = inject_mirror(ListRecording(frames), omap, traj, MIRROR)
    g = list(new.frames())
    assert g[0].scan.ranges[k_short] == r[k_short] and g[0].scan.ranges[k_long] == r[k_long]
    assert not truth.rerange[0, k_short] and not truth.rerange[0, k_long]
    assert truth.rerange[1].sum() > 20 and truth.rerange[0].sum() == truth.rerange[1].sum() - 2
    assert list(truth.posed) == [True, True, False] and not truth.rerange[2].any()
    np.testing.assert_array_equal(g[2].scan.ranges, frames[2].scan.ranges)


def test_mirror_bad_input():
    omap = room_map()
    rec = ListRecording(make_scans(POSES[:2]))
    with pytest.raises(ConfigError, match="segment"):
        inject_mirror(rec, omap, np.array(POSES[:2]), (1.0, 2.0, 3.0))
    with pytest.raises(ConfigError, match="shape"):
        inject_mirror(rec, omap, np.array(POSES[:3]), MIRROR)
    with pytest.raises(ConfigError, match="no scans"):
        inject_mirror(ListRecording([]), omap, np.zeros((0, 3)), MIRROR)


def test_range_bias_is_exact_and_loses_beams_beyond_range_max():
    frames = make_scans(POSES[:2], range_max=6.0)
    new, truth = inject_range_bias(ListRecording(frames), 0.25, scale=1.01)
    for f, g in zip(frames, new.frames()):
        z = f.scan.ranges.astype(float)
        valid = z < 6.0
        exp = np.where(valid, 1.01 * z + 0.25, z)
        exp[valid & (exp >= 6.0)] = NO_RETURN
        np.testing.assert_allclose(g.scan.ranges, exp.astype(np.float32), rtol=0, atol=1e-6)
    assert truth["beams_lost"] > 0 and truth["no_return_value"] == NO_RETURN


@pytest.mark.parametrize("fov,n", [(2 * math.pi, 360), (math.pi, 181)])
def test_yaw_offset_whole_beams_equals_a_rotated_scanner(fov, n):
    """A whole-beam rotation is the scan the rotated scanner records (cast by NumPy), within
    the recorded field of view; outside it no return (partial FOV) or wrapped (full)."""
    inc = fov / n if fov > 6 else fov / (n - 1)
    yaw = 7 * inc
    frames = make_scans(POSES, n=n, fov=fov)
    rotated = make_scans(POSES, n=n, fov=fov, yaw_extra=yaw)
    new, truth = inject_yaw_offset(ListRecording(frames), yaw)
    assert truth["mount_offset"]["yaw_rad"] == yaw
    for g, want in zip(new.frames(), rotated):
        got = g.scan.ranges
        if fov > 6:
            np.testing.assert_allclose(got, want.scan.ranges, atol=1e-4)
        else:
            np.testing.assert_allclose(got[:-7], want.scan.ranges[:-7], atol=1e-4)
            # the recording has no beam without return here: REP 117's +inf
            assert truth["no_return_value"] == math.inf and np.isinf(got[-7:]).all()


def test_yaw_offset_fraction_interpolates_surfaces_not_edges():
    n = 360
    z = np.full(n, 4.0)
    z[100:110] = 2.0  # an object: depth edges at 99/100 and 109/110
    z[200:210] = 4.0 + 0.01 * np.arange(10)
    sc = Scan(0.0, z, -math.pi, 2 * math.pi / n, 0.05, 20.0)
    rec = ListRecording([Frame(0, sc, Pose2D(0, 0, 0))])
    yaw = 0.3 * sc.angle_increment
    g = next(inject_yaw_offset(rec, yaw)[0].frames()).scan.ranges
    assert g[99] == pytest.approx(4.0)  # 99.3: neighbours 4.0 / 2.0 differ: nearer (99)
    assert g[109] == pytest.approx(2.0)  # 109.3 -> 109
    np.testing.assert_allclose(g[200:209], 4.0 + 0.01 * (np.arange(9) + 0.3), atol=1e-6)
    up = ListRecording([Frame(0, sc, Pose2D(0, 0, 0))], LaserMount(upside_down=True))
    g2 = next(inject_yaw_offset(up, sc.angle_increment)[0].frames()).scan.ranges
    np.testing.assert_allclose(g2, np.roll(z, 1), atol=1e-6)  # clockwise bearings: k - 1
    with pytest.raises(ConfigError):
        inject_yaw_offset(rec, 4.0)


def test_no_return_value_is_the_recordings_own():
    mk = lambda r: Scan(0.0, np.array(r, float), 0.0, 0.1, 0.1, 10.0)  # noqa: E731
    assert no_return_value([mk([1.0, 10.0, 10.0, math.inf])]) == 10.0
    assert math.isnan(no_return_value([mk([1.0, math.nan, math.nan])]))
    assert no_return_value([mk([1.0, 2.0])]) == math.inf


def test_fit_wall_segment_finds_the_face():
    omap = room_map()
    x1, y1, x2, y2 = fit_wall_segment(omap, (2.2, 5.03), (5.8, 5.0), band_m=0.04)
    assert abs(y1 - 5.025) < 1e-6 and abs(y2 - 5.025) < 1e-6  # the first row of wall cells
    assert x1 == pytest.approx(2.225, abs=0.03) and x2 == pytest.approx(5.775, abs=0.03)
    with pytest.raises(ConfigError, match="occupied cells"):
        fit_wall_segment(omap, (3.0, 3.0), (4.0, 3.0))


def test_poses_along_odometry_carries_sparse_references():
    """Reference poses at scans 0 and 4 of a straight drive whose odometry frame is rotated
    against the map: the scans between get the references carried along the odometry."""
    from mcl.sim.inject import poses_along_odometry

    true = np.array([[1.0 + 0.5 * k, 2.0, 0.3] for k in range(6)])
    rot = Pose2D(5.0, -1.0, 1.0)  # odom = rot * map pose (any rigid transform)
    frames = []
    for k, p in enumerate(true):
        sc = Scan(0.1 * k, np.ones(4), 0.0, 0.1, 0.05, 10.0)
        frames.append(Frame(k, sc, rot.compose(Pose2D(*p))))
    ref = Trajectory([0.0, 0.4], true[[0, 4]])
    got = poses_along_odometry(frames, ref)
    np.testing.assert_allclose(got[:5], true[:5], atol=1e-9)
    assert np.isnan(got[5]).all()  # after the last reference pose
