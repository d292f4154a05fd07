"""mirror_pre.common: the map transform of points and the score array's layout, against
NumPy."""

from __future__ import annotations

import math

import numpy as np

from mirror_pre.common import NSUP, argsort_small, points_to_map, section_starts, sort_small


def test_points_to_map_is_the_rigid_transform():
    rng = np.random.default_rng(0)
    for _ in range(5):
        src = rng.normal(0, 3, (50, 2))
        pose = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-4, 4)])
        dst = np.full((80, 2), np.nan)
        points_to_map(src, 40, pose, dst, 7)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        ref = src[:40] @ np.array([[c, -s], [s, c]]).T + pose[:2]
        assert np.allclose(dst[7:47], ref, rtol=0, atol=1e-12)
        assert np.all(np.isnan(dst[:7])) and np.all(np.isnan(dst[47:]))
        inplace = src.copy()
        points_to_map(inplace, 50, pose, inplace, 0)
        assert np.allclose(inplace, src @ np.array([[c, -s], [s, c]]).T + pose[:2],
                           rtol=0, atol=1e-12)


def test_section_starts_follow_the_layout():
    for m1, nthru, cnt in ((0, 0, 0), (7, 0, 2), (12, 5, 3)):
        zone, support, refined = section_starts(m1, nthru, cnt)
        assert zone == 3 * m1 and support == zone + 2 * nthru
        assert refined == support + 2 * NSUP * cnt


def test_small_sorts_are_numpys():
    rng = np.random.default_rng(2)
    for n in (0, 1, 5, 40):
        a = rng.normal(size=n)
        b = a.copy()
        sort_small(b)
        assert np.array_equal(b, np.sort(a))
        key = np.round(rng.normal(size=n), 1)  # ties: stable, as numpy's stable argsort
        assert np.array_equal(argsort_small(key), np.argsort(key, kind="stable"))
