"""Tests of mcl.kernels.edt: the Felzenszwalb-Huttenlocher EDT against scipy and brute force."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt

from mcl.kernels.edt import distance_transform


def _brute_force(obstacle: np.ndarray) -> np.ndarray:
    """Obviously correct: distance from every cell centre to every obstacle cell centre."""
    oy, ox = np.nonzero(obstacle)
    h, w = obstacle.shape
    yy, xx = np.mgrid[0:h, 0:w]
    d2 = (yy[..., None] - oy) ** 2 + (xx[..., None] - ox) ** 2
    return np.sqrt(d2.min(axis=-1).astype(np.float64))


def _scipy(obstacle: np.ndarray) -> np.ndarray:
    return distance_transform_edt(~obstacle)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("density", [0.01, 0.1, 0.5])
def test_random_masks_equal_scipy_exactly(seed, density):
    rng = np.random.default_rng(seed)
    h, w = rng.integers(1, 40, size=2)
    obstacle = rng.random((h, w)) < density
    obstacle[rng.integers(h), rng.integers(w)] = True  # at least one obstacle
    d = distance_transform(obstacle)
    assert d.dtype == np.float64 and d.shape == (h, w)
    np.testing.assert_array_equal(d, _scipy(obstacle))


def test_random_masks_equal_brute_force():
    rng = np.random.default_rng(42)
    for _ in range(5):
        obstacle = rng.random((17, 23)) < 0.05
        obstacle[0, 0] = True
        np.testing.assert_array_equal(distance_transform(obstacle), _brute_force(obstacle))


@pytest.mark.parametrize("pos", [(0, 0), (6, 9), (12, 0), (0, 19), (12, 19), (5, 19), (12, 4)])
def test_single_obstacle(pos):
    obstacle = np.zeros((13, 20), dtype=bool)
    obstacle[pos] = True
    d = distance_transform(obstacle)
    yy, xx = np.mgrid[0:13, 0:20]
    expected = np.hypot(yy - pos[0], xx - pos[1])
    np.testing.assert_array_equal(d, expected)
    np.testing.assert_array_equal(d, _scipy(obstacle))
    assert d[pos] == 0.0


def test_no_obstacle_is_farther_than_the_diagonal():
    for shape in [(1, 1), (1, 7), (9, 1), (15, 22)]:
        d = distance_transform(np.zeros(shape, dtype=bool))
        assert d.shape == shape
        assert np.all(d > np.hypot(*shape))
        assert np.all(np.isfinite(d))


def test_all_obstacles_is_zero():
    d = distance_transform(np.ones((5, 8), dtype=bool))
    np.testing.assert_array_equal(d, np.zeros((5, 8)))


@pytest.mark.parametrize("shape", [(1, 1), (1, 2), (1, 31), (31, 1), (2, 1)])
@pytest.mark.parametrize("seed", range(3))
def test_single_row_and_column_shapes(shape, seed):
    rng = np.random.default_rng(seed)
    obstacle = rng.random(shape) < 0.2
    obstacle.flat[rng.integers(obstacle.size)] = True
    d = distance_transform(obstacle)
    np.testing.assert_array_equal(d, _scipy(obstacle))
    np.testing.assert_array_equal(d, _brute_force(obstacle))


def test_obstacles_on_all_borders():
    rng = np.random.default_rng(7)
    for h, w in [(10, 14), (3, 30), (30, 3)]:
        for border in ("top", "bottom", "left", "right", "frame"):
            obstacle = np.zeros((h, w), dtype=bool)
            if border in ("top", "frame"):
                obstacle[0, :] = True
            if border in ("bottom", "frame"):
                obstacle[-1, :] = True
            if border in ("left", "frame"):
                obstacle[:, 0] = True
            if border in ("right", "frame"):
                obstacle[:, -1] = True
            d = distance_transform(obstacle)
            np.testing.assert_array_equal(d, _scipy(obstacle))
        # sparse points on the borders only
        obstacle = np.zeros((h, w), dtype=bool)
        obstacle[0, rng.integers(w)] = True
        obstacle[-1, rng.integers(w)] = True
        obstacle[rng.integers(h), 0] = True
        obstacle[rng.integers(h), -1] = True
        np.testing.assert_array_equal(distance_transform(obstacle), _scipy(obstacle))


def test_accepts_non_bool_non_contiguous_input():
    rng = np.random.default_rng(3)
    base = (rng.random((30, 40)) < 0.05).astype(np.uint8)
    base[0, 0] = 1
    view = base[::2, ::3]  # non-contiguous, uint8
    np.testing.assert_array_equal(distance_transform(view), _scipy(view.astype(bool)))


# -- nav2_amcl's wavefront field ------------------------------------------------------------
class _Cell:
    """nav2's CellData in a heapq: ordered by distance only (heapq's sift is libstdc++'s)."""

    def __init__(self, dist, i, j, si, sj):
        self.dist, self.i, self.j, self.si, self.sj = np.float32(dist), i, j, si, sj

    def __lt__(self, other):
        return self.dist < other.dist


def _nav2_cspace(occupied: np.ndarray, res: float, max_dist: float) -> np.ndarray:
    """map_update_cspace as nav2_amcl's map_cspace.cpp describes it, in plain Python: squared
    cell distance to the obstacle whose front reached the cell first; -1 = not reached."""
    import heapq

    h, w = occupied.shape
    radius = int(max_dist / res)
    out = np.full((h, w), -1, dtype=np.int64)
    marked = np.zeros((h, w), dtype=bool)
    q = []
    for i in range(w):
        for j in range(h):
            if occupied[j, i]:
                out[j, i] = 0
                marked[j, i] = True
                heapq.heappush(q, _Cell(0.0, i, j, i, j))
    while q:
        c = q[0]
        for ni, nj, ok in ((c.i - 1, c.j, c.i > 0), (c.i, c.j - 1, c.j > 0),
                           (c.i + 1, c.j, c.i < w - 1), (c.i, c.j + 1, c.j < h - 1)):
            if not ok or marked[nj, ni]:
                continue
            d2 = (ni - c.si) ** 2 + (nj - c.sj) ** 2
            if np.sqrt(d2) > radius:
                continue
            out[nj, ni] = d2
            marked[nj, ni] = True
            heapq.heappush(q, _Cell(np.sqrt(d2) * res, ni, nj, c.si, c.sj))
        heapq.heappop(q)
    return out


@pytest.mark.parametrize("seed", range(4))
def test_nav2_wavefront_matches_reference(seed):
    from mcl.kernels.edt import nav2_wavefront_index

    rng = np.random.default_rng(seed)
    h, w = rng.integers(5, 45, size=2)
    occ = rng.random((h, w)) < [0.02, 0.05, 0.15, 0.3][seed]
    occ[rng.integers(h), rng.integers(w)] = True
    index, cap_sq = nav2_wavefront_index(occ, 0.05, 0.4)  # 8 cells
    ref = _nav2_cspace(occ, 0.05, 0.4)
    assert cap_sq == 64
    np.testing.assert_array_equal(index, np.where(ref < 0, cap_sq + 1, ref))
    # it never under-estimates the exact distance, and is exact on the obstacles
    exact = _brute_force(occ) ** 2
    reached = ref >= 0
    assert (index[reached] >= np.round(exact[reached])).all()
    assert (index[occ] == 0).all()


def test_parallel_driver_equals_serial():
    # maps of >= PARALLEL_MIN_CELLS take the parallel driver: the same numbers
    from mcl.kernels.edt import _edt_parallel, _edt_serial

    rng = np.random.default_rng(11)
    obstacle = rng.random((150, 333)) < 0.01
    big = float(150 + 333 + 1)
    np.testing.assert_array_equal(_edt_parallel(obstacle, big), _edt_serial(obstacle, big))
    np.testing.assert_array_equal(np.sqrt(_edt_serial(obstacle, big)),
                                  distance_transform_edt(~obstacle))
