"""The behind-the-wall test of the verification (mirror_pre.raycast) against a slow NumPy
reference on seeded grids and rays. The rule it serves is tested on recordings: the
mirror_office scene (an image on mapped structure, caught) and the real lab bag (a line
between furniture, no mirror confirmed) in test_mirror_targets.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mirror_pre import raycast as RC
from mirror_pre.bundles import grid_bundle


def _nb(index, lut, origin, res):
    """The grid as the ray kernels take it (RC.GridCells of the bundles.MapGrid the stage
    makes; occupied: RC.occupied_level)."""
    g = grid_bundle((index, lut, origin, res), 0.5, 0.1)
    return RC.GridCells(g.index, g.lut, g.origin, g.resolution, g.occupied)


def _grid(seed, h=40, w=50, occ_share=0.03, yaw=0.0):
    rng = np.random.default_rng(seed)
    lut = np.array([1.0, 0.8, 0.5, 0.2, 0.05])  # the last: off the map
    index = rng.integers(1, 4, (h, w)).astype(np.int32)
    index[rng.uniform(size=(h, w)) < occ_share] = 0
    origin = np.array([rng.uniform(-2, 0), rng.uniform(-2, 0), yaw])
    return index, lut, origin, 0.05


def _blocked_ref(a, b, index, lut, origin, res, occ, steps=20000):
    """Dense sampling of the segment: any sample in an occupied cell."""
    t = np.linspace(0.0, 1.0, steps)
    p = a[None, :] + t[:, None] * (b - a)[None, :]
    c, s = math.cos(origin[2]), math.sin(origin[2])
    d = p - origin[:2]
    gx = (c * d[:, 0] + s * d[:, 1]) / res
    gy = (-s * d[:, 0] + c * d[:, 1]) / res
    h, w = index.shape
    on = (gx >= 0) & (gy >= 0) & (gx < w) & (gy < h)
    q = index[gy[on].astype(int), gx[on].astype(int)]
    return bool(np.any(lut[q] >= occ))


@pytest.mark.parametrize("seed,yaw", [(0, 0.0), (1, 0.3), (2, -1.2), (3, 2.5)])
def test_ray_blocked_matches_dense_sampling(seed, yaw):
    index, lut, origin, res = _grid(seed, yaw=yaw)
    occ = RC.occupied_level(lut)
    assert occ == 1.0
    grid = _nb(index, lut, origin, res)
    rng = np.random.default_rng(100 + seed)
    n_hit = 0
    for _ in range(400):
        g = rng.uniform(-0.5, 2.5, 2)  # around and on the 2.5 m x 2 m map, its frame
        c, s = math.cos(yaw), math.sin(yaw)
        a = origin[:2] + np.array([c * g[0] - s * g[1], s * g[0] + c * g[1]])
        b = a + rng.uniform(-1.5, 1.5, 2)
        got = RC.ray_blocked(a[0], a[1], b[0], b[1], grid)
        assert got == _blocked_ref(a, b, index, lut, origin, res, occ), (a, b)
        n_hit += got
    assert 40 < n_hit < 360  # both outcomes are exercised


def test_ray_blocked_degenerate_input_is_free():
    index, lut, origin, res = _grid(5, occ_share=1.0)  # everything occupied on the map
    grid = _nb(index, lut, origin, res)
    x = origin[0] + 0.5
    y = origin[1] + 0.5
    assert RC.ray_blocked(x, y, x, y, grid)  # a point on the map
    assert not RC.ray_blocked(np.nan, y, x, y, grid)
    assert not RC.ray_blocked(x, y, np.inf, y, grid)
    off = origin[0] - 5.0
    assert not RC.ray_blocked(off, y, off, y + 3.0, grid)
    assert not RC.ray_blocked(x, y, x + 1, y, _nb(index, lut, origin, 0.0))
    assert RC.occupied_level(np.array([1.0])) == math.inf


def test_band_blocked_looks_around_the_range_on_the_beam():
    h, w, res = 100, 100, 0.05
    index = np.full((h, w), 2, dtype=np.int32)
    index[:, 60] = 0  # a wall at x in [3.0, 3.05)
    lut = np.array([1.0, 0.5, 0.3, 0.01])
    origin = np.array([0.0, 0.0, 0.0])
    grid = _nb(index, lut, origin, res)
    pose = np.array([1.0, 2.5, 0.0])  # the sensor 2 m before the wall, looking along x
    for t, band, want in [(2.0, 0.1, True), (2.3, 0.1, False), (1.5, 0.1, False),
                          (2.2, 0.25, True), (0.05, 0.1, False)]:
        assert RC.band_blocked(pose, (0.0, 0.0, 1.0, 0.0), t, band, grid) == want, (t, band)
    # the robot turned by 90 deg: the same beam now runs along the wall's direction
    pose2 = np.array([1.0, 2.5, math.pi / 2])
    assert not RC.band_blocked(pose2, (0.0, 0.0, 1.0, 0.0), 2.0, 0.1, grid)
