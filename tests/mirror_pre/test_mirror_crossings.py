"""mirror_pre.crossings: the beams a tracked mirror explains and the surface evidence, pruned
to the beams a segment can reach, against NumPy references."""

from __future__ import annotations

import numpy as np
import pytest
from kernel_inputs import BG, N, U, crossings_ref, scene

from mirror_pre.crossings import NO_BG, Beams, SurfaceOptions, explain_beams, surface_hits


@pytest.mark.parametrize("seed", range(6))
def test_explain_beams_matches_the_reference(seed):
    r, valid, segs, lx, ly = scene(seed)
    use = np.array([True, False, True, True])
    q = np.empty(N, dtype=np.int64)
    t = np.empty(N)
    for bg in (BG, NO_BG):
        cnt = explain_beams(Beams(r, valid, U, lx, ly), segs, use, 0.08, bg, q, t)
        best, tb = crossings_ref(r, valid, segs, lx, ly, 0.08, use)
        assert np.array_equal(q, best) and cnt == int((best >= 0).sum())
        assert np.allclose(t[best >= 0], tb[best >= 0], rtol=0, atol=1e-12)
        assert np.array_equal(t[best < 0], r[best < 0])


@pytest.mark.parametrize("seed", range(4))
def test_surface_hits_match_the_reference(seed):
    r, valid, segs, lx, ly = scene(seed)
    rng = np.random.default_rng(seed + 100)
    # returns on the segments for some beams: a wall there
    best, tb = crossings_ref(r, valid, segs, lx, ly, 0.0, inf_invalid=False)
    on = (best >= 0) & (rng.uniform(size=N) < 0.5)
    r = np.where(on, tb + rng.normal(0, 0.01, N), r)
    valid = np.isfinite(r)
    for bg in (BG, NO_BG):
        surf = np.empty(4, dtype=np.int64)
        thru = np.empty(4, dtype=np.int64)
        surface_hits(Beams(r, valid, U, lx, ly), segs, SurfaceOptions(0.05, 0.2, 0.99, 0.1), bg,
                     surf, thru)
        best, tb = crossings_ref(r, valid, segs, lx, ly, 0.0, vmin=0.1, inf_invalid=False)
        ref_s, ref_t = np.zeros(4, int), np.zeros(4, int)
        for k in np.flatnonzero(best >= 0):
            s = best[k]
            e = segs[s, 2:] - segs[s, :2]
            cos = abs(U[k] @ np.array([-e[1], e[0]])) / np.hypot(*e)
            if not 0.2 <= cos <= 0.99:
                continue
            if not valid[k] or r[k] > tb[k] + 0.05:
                ref_t[s] += 1
            elif abs(r[k] - tb[k]) <= 0.05:
                ref_s[s] += 1
        assert np.array_equal(surf, ref_s) and np.array_equal(thru, ref_t)
