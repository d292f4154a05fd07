"""mirror_pre.growth: the zone beams beside a track, pruned to the beams that can reach it,
equal the full scan's."""

from __future__ import annotations

import numpy as np
import pytest
from kernel_inputs import BG, N, U, scene

from mirror_pre.crossings import NO_BG
from mirror_pre.growth import zone_beams


@pytest.mark.parametrize("seed", range(4))
def test_zone_beams_pruned_equal_the_full_scan(seed):
    r, valid, segs, lx, ly = scene(seed)
    res = []
    for bg in (BG, NO_BG):
        o = [np.empty(N, np.int64), np.empty(N), np.empty(N), np.empty(N, np.int64),
             np.empty((N, 2)), np.empty((N, 2))]
        m = zone_beams(r, valid, U, lx, ly, segs[0], 1.0, seed % 2 == 0, 0.08, 0.17, 0.999,
                         segs[1:], -1, 3, bg, *o)
        res.append((m, [a[:m] for a in o]))
    assert res[0][0] == res[1][0]
    for a, b in zip(res[0][1], res[1][1]):
        assert np.array_equal(a[np.isfinite(a)] if a.dtype.kind == "f" else a,
                              b[np.isfinite(b)] if b.dtype.kind == "f" else b)
