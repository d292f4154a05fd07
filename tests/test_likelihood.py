"""Tests of mcl.likelihood.LikelihoodField: the capped distance field and the per-cell terms
(nav2_amcl likelihood field, Probabilistic Robotics Table 6.3)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt

from mcl.config import LaserConfig
from mcl.likelihood import TERM_CUBE, TERM_LOG, LikelihoodField
from mcl.maps import FREE, OCCUPIED, UNKNOWN, OccupancyMap

RES = 0.05


def _map(seed=0, shape=(40, 50), unknown=0.0, origin=(-1.0, 2.0, 0.0)):
    rng = np.random.default_rng(seed)
    data = np.where(rng.random(shape) < 0.02, OCCUPIED, FREE).astype(np.int8)
    data[rng.random(shape) < unknown] = UNKNOWN
    data[5, 7] = OCCUPIED
    return OccupancyMap(data, RES, origin=origin)


def _laser(**kw):
    base = {"laser_likelihood_max_dist": 0.4, "sigma_hit": 0.15, "z_hit": 0.7, "z_rand": 0.3}
    base.update(kw)
    return LaserConfig(**base)


def ref_pz(d, laser, range_max):
    return laser.z_hit * np.exp(-d ** 2 / (2 * laser.sigma_hit ** 2)) + laser.z_rand / range_max


def test_dist_m_is_edt_times_resolution_capped():
    m = _map()
    lf = LikelihoodField(m, _laser())
    ref = np.minimum(distance_transform_edt(~m.occupied) * RES, 0.4)
    assert lf.dist_m.dtype == np.float32 and lf.dist_m.shape == m.data.shape
    np.testing.assert_allclose(lf.dist_m, ref, rtol=1e-6, atol=1e-7)
    assert lf.dist_m.max() == pytest.approx(0.4)
    assert np.all(lf.dist_m[m.occupied] == 0.0)


def test_default_cap_is_nav2s_two_metres():
    m = _map(shape=(100, 100))
    lf = LikelihoodField(m)
    ref = np.minimum(distance_transform_edt(~m.occupied) * RES, 2.0)
    np.testing.assert_allclose(lf.dist_m, ref, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("range_max", [3.5, 30.0])
def test_tables_log_and_cube(range_max):
    laser = _laser()
    lf = LikelihoodField(_map(), laser)
    d = lf.dist_m.astype(np.float64)
    pz = ref_pz(d, laser, range_max)
    t_log, off_log = lf.table(TERM_LOG, range_max)
    t_cube, off_cube = lf.table(TERM_CUBE, range_max)
    assert t_log.dtype == np.float32
    padded, off_pad = lf.padded(TERM_LOG, range_max)  # what the kernel reads: C order,
    assert padded.flags.c_contiguous and off_pad == off_log  # a border of the off-map term
    np.testing.assert_array_equal(padded[1:-1, 1:-1], t_log)
    assert (padded[[0, -1], :] == np.float32(off_log)).all()
    assert (padded[:, [0, -1]] == np.float32(off_log)).all()
    np.testing.assert_allclose(t_log, np.log(pz), rtol=1e-6)
    np.testing.assert_allclose(t_cube, pz ** 3, rtol=1e-6)
    # off the map: the term at the cap
    p_cap = float(ref_pz(0.4, laser, range_max))
    assert off_log == pytest.approx(math.log(p_cap), rel=1e-12)
    assert off_cube == pytest.approx(p_cap ** 3, rel=1e-12)
    # the farthest cells equal the off-map term
    assert t_log.min() == pytest.approx(off_log, rel=1e-6)
    # on an obstacle: z_hit + z_rand / range_max
    iy, ix = np.argwhere(lf.map.occupied)[0]
    assert t_log[iy, ix] == pytest.approx(math.log(0.7 + 0.3 / range_max), rel=1e-6)
    # cached per (kind, range_max)
    assert lf.table(TERM_LOG, range_max)[0] is t_log
    assert lf.table(TERM_LOG, range_max + 1.0)[0] is not t_log
    # pz() caps at the exact max_dist (dist_m holds float32(0.4) = 0.4000000059)
    np.testing.assert_allclose(lf.pz(d, range_max), ref_pz(np.minimum(d, 0.4), laser, range_max),
                               rtol=1e-12)
    with pytest.raises(ValueError):
        lf.table("square", range_max)


def test_distance_at_and_score_points():
    m = _map()
    lf = LikelihoodField(m, _laser())
    rng = np.random.default_rng(3)
    ox, oy, _ = m.origin
    pts = np.column_stack([rng.uniform(ox - 1, ox + 3.5, 500), rng.uniform(oy - 1, oy + 3, 500)])
    d = lf.distance_at(pts)
    ix = np.floor((pts[:, 0] - ox) / RES).astype(int)
    iy = np.floor((pts[:, 1] - oy) / RES).astype(int)
    on = (ix >= 0) & (iy >= 0) & (ix < m.width) & (iy < m.height)
    assert (~on).any() and on.any()
    np.testing.assert_array_equal(d[~on], 0.4)  # off-map: the cap
    np.testing.assert_array_equal(d[on], lf.dist_m[iy[on], ix[on]])
    s = lf.score_points(pts)
    assert np.all((s >= 0.0) & (s <= 1.0))
    np.testing.assert_allclose(s, np.exp(-d ** 2 / (2 * 0.15 ** 2)), rtol=1e-12)
    # exactly 1 at obstacle cell centres
    oyx = np.argwhere(m.occupied)
    centres = m.grid_to_world(np.column_stack([oyx[:, 1] + 0.5, oyx[:, 0] + 0.5]))
    np.testing.assert_array_equal(lf.score_points(centres), 1.0)
    np.testing.assert_array_equal(lf.distance_at(centres), 0.0)


def test_unknown_space_penalized():
    m = _map(seed=1, unknown=0.1)
    assert m.unknown.any()
    free_lf = LikelihoodField(m, _laser(unknown_space="free"))
    pen_lf = LikelihoodField(m, _laser(unknown_space="penalized"))
    # the distance field is the same: distance to occupied cells
    np.testing.assert_array_equal(free_lf.dist_m, pen_lf.dist_m)
    t_free, off = free_lf.table(TERM_LOG, 10.0)
    t_pen, off_pen = pen_lf.table(TERM_LOG, 10.0)
    assert off == off_pen
    np.testing.assert_array_equal(t_pen[m.unknown], np.float32(off))
    np.testing.assert_array_equal(t_pen[~m.unknown], t_free[~m.unknown])
    assert np.any(t_free[m.unknown] > off)  # some unknown cells are near obstacles
    # map points in unknown cells score as off-map
    iy, ix = np.nonzero(m.unknown)
    centres = m.grid_to_world(np.column_stack([ix + 0.5, iy + 0.5]))
    np.testing.assert_array_equal(pen_lf.distance_at(centres), 0.4)
    np.testing.assert_array_equal(free_lf.distance_at(centres), free_lf.dist_m[iy, ix])
    # rays stop at unknown cells when penalized; skip distances are to the nearest blocked cell
    np.testing.assert_array_equal(pen_lf.blocked, (m.occupied | m.unknown).astype(np.uint8))
    np.testing.assert_array_equal(free_lf.blocked, m.occupied.astype(np.uint8))
    for lf, blocked in ((pen_lf, m.occupied | m.unknown), (free_lf, m.occupied)):
        ref = np.minimum(distance_transform_edt(~blocked), 0.4 / RES)
        np.testing.assert_allclose(lf.skip_cells, ref, rtol=1e-6)


def test_map_without_obstacles():
    m = OccupancyMap(np.zeros((20, 30), dtype=np.int8), RES)
    lf = LikelihoodField(m, _laser())
    np.testing.assert_array_equal(lf.dist_m, np.float32(0.4))
    t, off = lf.table(TERM_LOG, 8.0)
    np.testing.assert_array_equal(t, np.float32(off))
    assert off == pytest.approx(math.log(float(ref_pz(0.4, _laser(), 8.0))))
    assert not lf.blocked.any()
    np.testing.assert_allclose(lf.skip_cells, 0.4 / RES)
    assert np.all(np.isfinite(lf.skip_cells))
    s = lf.score_points(np.array([[0.5, 0.5], [-10.0, 0.0]]))
    np.testing.assert_allclose(s, math.exp(-0.4 ** 2 / (2 * 0.15 ** 2)), rtol=1e-6)
    # all unknown, penalized: no occupied cell, every cell blocked and off-map
    u = OccupancyMap(np.full((6, 7), UNKNOWN, dtype=np.int8), RES)
    lf = LikelihoodField(u, _laser(unknown_space="penalized"))
    assert lf.blocked.all()
    np.testing.assert_array_equal(lf.skip_cells, 0.0)
    t, off = lf.table(TERM_CUBE, 8.0)
    np.testing.assert_array_equal(t, np.float32(off))


@pytest.mark.parametrize("unknown_space", ["free", "penalized"])
@pytest.mark.parametrize("yaw", [0.0, 0.6])
def test_score_points_carries_its_grid(unknown_space, yaw):
    """score_points is callable as before and exposes the lookup it does (grid_index,
    grid_lut, origin, resolution): mirror_pre's kernel gives the same numbers."""
    from mirror_pre.stage_inputs import grid_scores, score_grid

    m = _map(seed=4, unknown=0.1, origin=(-1.0, 2.0, yaw))
    lf = LikelihoodField(m, _laser(unknown_space=unknown_space))
    sp = lf.score_points
    assert sp is lf.score_points  # built once
    assert sp.origin == tuple(m.origin) and sp.resolution == RES
    assert sp.grid_index.shape == m.occupied.shape and sp.grid_index.dtype == np.int32
    rng = np.random.default_rng(5)
    pts = rng.uniform(-4.0, 6.0, (5000, 2))
    pts[::53] = np.nan
    called = sp(pts)
    np.testing.assert_array_equal(called, np.exp(-lf.distance_at(pts) ** 2 / (2 * 0.15 ** 2)))
    g = score_grid(sp)
    assert g is not None
    out = np.empty(len(pts))
    grid_scores(pts, *g, out)
    np.testing.assert_array_equal(out, called)


def test_mirror_stage_same_with_the_grid_or_the_call():
    """The stage fed the grid-carrying score_points and a plain function wrapping it: the same
    outputs, update for update (mirror_room, first 150 scans), with the one step that needs
    the grid off in both (the behind-the-wall test, mirror option behind_share > 1: a plain
    function carries no grid, so there it is off whatever the option; with it on the runs
    may differ on a scan where a gap's returns pass a mapped wall)."""
    from mcl.config import Config
    from mcl.localizer import Localizer
    from mcl.sim import load_scene, scene_map, simulate
    from mcl.types import Pose2D
    from mirror_pre import make_stage

    root = Path(__file__).resolve().parents[1]
    scene = load_scene(root / "configs" / "scenes" / "mirror_room.yaml")
    omap = scene_map(scene)
    run = simulate(scene, omap)

    class Plain:  # hands the stage a plain function
        name = "plain"

        def __init__(self):
            self.inner = make_stage({"behind_share": 2.0})
            self.outs = []

        def reset(self):
            self.inner.reset()

        def summary(self):
            return self.inner.summary()

        def process(self, r, b, lxy, pose, cov, score, stamp):
            out = self.inner.process(r, b, lxy, pose, cov, lambda p: score(p), stamp)
            self.outs.append(np.array(out[0]))
            return out

    class Grid(Plain):
        def process(self, r, b, lxy, pose, cov, score, stamp):
            assert hasattr(score, "grid_index")
            out = self.inner.process(r, b, lxy, pose, cov, score, stamp)
            self.outs.append(np.array(out[0]))
            return out

    stages = []
    for cls in (Plain, Grid):
        st = cls()
        loc = Localizer(omap, Config(), run.mount, st)
        loc.set_pose(Pose2D(*run.truth_poses[0]))
        ot = np.array([o.stamp for o in run.odom])
        for scan in run.scans[:150]:
            loc.update(run.odom[int(np.argmin(np.abs(ot - scan.stamp)))].pose, scan)
        stages.append(st)
    a, b = stages
    for k, (x, y) in enumerate(zip(a.outs, b.outs)):
        np.testing.assert_array_equal(x, y, err_msg=f"update {k}")
    assert len(a.outs) == len(b.outs) > 50
    assert a.inner.summary()["mirrors"] == b.inner.summary()["mirrors"]
    assert a.inner.summary()["candidates"] > 0


def test_field_grid_nav2_places_cells_as_nav2_amcl():
    """field_grid: nav2: cell i spans [i - 1/2, i + 1/2) resolutions from the origin (nav2's
    MAP_GXWX) and holds nav2's wavefront distance, never below the exact one."""
    from mcl.errors import ConfigError

    omap = _map()
    exact = LikelihoodField(omap, _laser())
    nav2 = LikelihoodField(omap, _laser(field_grid="nav2"))
    assert (nav2.dist_m >= exact.dist_m - 1e-7).all()
    res, (ox, oy, _) = omap.resolution, omap.origin
    iy, ix = 7, 11
    # just below / above the boundary at (ix + 1/2) cells: map_server's cell ix for both,
    # nav2's cells ix and ix + 1
    for dx, (ex_cell, nav2_cell) in {0.49: (ix, ix), 0.51: (ix, ix + 1)}.items():
        p = np.array([[ox + (ix + dx) * res, oy + (iy + 0.2) * res]])
        assert exact.distance_at(p)[0] == pytest.approx(exact.dist_m[iy, ex_cell], abs=1e-6)
        assert nav2.distance_at(p)[0] == pytest.approx(nav2.dist_m[iy, nav2_cell], abs=1e-6)
    with pytest.raises((ConfigError, ValueError)):
        _laser(field_grid="centred")
