"""mirror_pre.stage_inputs: the input checks, the clipped scores and the grid lookup a scoring
object carries, against NumPy references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from kernel_inputs import B, N, scan_of

from mirror_pre.stage_inputs import clean_scores, grid_scores, scan_inputs, score_grid


def test_scan_inputs_and_clean_scores():
    rng = np.random.default_rng(0)
    r = rng.uniform(-1, 13, N)
    r[::7] = np.nan
    r[::11] = np.inf
    sb = scan_of(np.zeros(N))
    pose, cov, lxy = np.array([1.0, 2.0, 0.5]), np.eye(3), np.array([0.1, -0.2])
    same, fin, nv = scan_inputs(sb.nb, r, B, B.copy(), pose, cov, lxy, 0.05, 12.0)
    ref = np.isfinite(r) & (r >= 0.05) & (r < 12.0)
    assert same and fin and nv == ref.sum() and np.array_equal(sb.valid, ref)
    # the scan bundle holds the inputs
    assert np.array_equal(sb.ranges, r, equal_nan=True)
    assert np.array_equal(sb.pose, pose) and np.array_equal(sb.cov, cov)
    assert np.array_equal(sb.laser, lxy)
    bad = cov.copy()
    bad[1, 2] = np.nan
    assert not scan_inputs(sb.nb, r, B, np.empty(0), pose, bad, lxy, 0.05, 0.0)[1]
    assert not scan_inputs(sb.nb, r, B, B[::-1].copy(), pose, cov, lxy, 0.05, 0.0)[0]
    sc = np.array([0.5, -1.0, 2.0, np.nan, np.inf, 1.0])
    assert np.array_equal(clean_scores(sc), np.where(np.isfinite(sc), np.clip(sc, 0, 1), 0))


def _grid_scores_ref(pts, index, lut, origin, res):
    """NumPy: the cell of each point (OccupancyMap.world_to_grid, floor), lut[index] there,
    lut[-1] off the map, for non-finite points or indices out of the table; clipped."""
    c, s = math.cos(origin[2]), math.sin(origin[2])
    dx, dy = pts[:, 0] - origin[0], pts[:, 1] - origin[1]
    with np.errstate(invalid="ignore"):
        gx = (c * dx + s * dy) / res
        gy = (-s * dx + c * dy) / res
        on = (gx >= 0) & (gy >= 0) & (gx < index.shape[1]) & (gy < index.shape[0])
    out = np.full(len(pts), lut[-1])
    q = index[gy[on].astype(np.int64), gx[on].astype(np.int64)]
    inside = (q >= 0) & (q < lut.size)
    out[np.flatnonzero(on)[inside]] = lut[q[inside]]
    return np.where(np.isfinite(out), np.clip(out, 0.0, 1.0), 0.0)


class _Grid:
    """A score object carrying its grid (duck-typed, as mcl.likelihood.GridScore)."""

    def __init__(self, index, lut, origin, res):
        self.grid_index, self.grid_lut, self.origin, self.resolution = index, lut, origin, res

    def __call__(self, pts):
        return _grid_scores_ref(np.asarray(pts, dtype=np.float64), self.grid_index,
                                self.grid_lut, self.origin, self.resolution)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grid_scores_is_the_lookup(seed):
    rng = np.random.default_rng(seed)
    h, w = rng.integers(5, 60, 2)
    lut = rng.uniform(-0.2, 1.2, 40)
    lut[3] = np.nan
    index = rng.integers(-2, 43, (h, w)).astype(np.int32)  # some out of the table
    origin = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi))
    res = float(rng.uniform(0.02, 0.2))
    pts = rng.uniform(-8, 8, (3000, 2))
    pts[::37] = np.nan
    pts[5::41, 1] = -np.inf
    g = score_grid(_Grid(index, lut, origin, res))
    assert g is not None
    out = np.empty(len(pts))
    grid_scores(pts, *g, out)
    assert np.array_equal(out, _grid_scores_ref(pts, index, lut, origin, res))
    assert np.all((out >= 0) & (out <= 1))


def test_score_grid_only_for_objects_carrying_one():
    assert score_grid(lambda p: np.ones(len(p))) is None
    good = _Grid(np.zeros((3, 4), np.int32), np.ones(2), (0.0, 0.0, 0.0), 0.1)
    assert score_grid(good) is not None
    for bad in (_Grid(np.zeros((3, 4)), np.ones(2), (0.0, 0.0, 0.0), 0.1),  # float index
                _Grid(np.zeros((3, 4), np.int32), np.ones(0), (0.0, 0.0, 0.0), 0.1),
                _Grid(np.zeros((3, 4), np.int32), np.ones(2), (0.0, 0.0), 0.1),
                _Grid(np.zeros((3, 4), np.int32), np.ones(2), (0.0, 0.0, 0.0), 0.0)):
        assert score_grid(bad) is None
