"""mirror_pre.folding (method step 6): the crossing test (pruned and full), one scan's folding
and the surface from this scan's measured lines, against NumPy references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from kernel_inputs import BG, N, U, crossings_ref, scan_of, scene, unit

from mirror_pre.bundles import fold_options
from mirror_pre.crossings import NO_BG, Beams
from mirror_pre.folding import (
    Crossings,
    CrossOptions,
    cross_segments,
    cross_spanned,
    fold_beams,
    surface_from_segments,
)
from mirror_pre.options import MirrorOptions


def test_crossing_test_folds_the_beams_through_the_mirror(room):
    r, b, mb = room.scan((0.3, -0.5, 0.2))
    v = np.isfinite(r) & (r >= 0.05)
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
    k = cross_segments(Beams(r, v, unit(b), 0.0, 0.0), segs, CrossOptions(0.05, 3, True),
                       Crossings(t, seg, ends))
    folded = seg >= 0
    assert k == folded.sum() and np.array_equal(folded, mb)
    # the range to the crossing, and the unfolded end on the real lower wall
    assert np.all((t[folded] > 0) & (t[folded] < r[folded]))
    back = ends[folded] @ np.array([[c, s], [-s, c]]) + [x, y]
    assert np.all(room.score(back) > 0.99)  # on a real wall (or the box)


@pytest.mark.parametrize("seed", range(6))
def test_pruned_crossing_test_equals_the_full_one(seed):
    r, valid, segs, lx, ly = scene(seed, 6)
    out = []
    for bg in (BG, NO_BG):
        t = np.empty(N)
        sg = np.empty(N, dtype=np.int64)
        e = np.empty((N, 2))
        k = cross_spanned(Beams(r, valid, U, lx, ly), segs, CrossOptions(0.05, 3, True), bg,
                          Crossings(t, sg, e))
        out.append((k, t, sg, e))
    best, tb = crossings_ref(r, valid, segs, lx, ly, 0.05)
    for k, t, sg, _e in out:
        assert np.array_equal(sg, best) and k == int((best >= 0).sum())
        assert np.allclose(t[best >= 0], tb[best >= 0], rtol=0, atol=1e-12)
        assert np.all(np.isnan(t[best < 0]))
    assert np.array_equal(out[0][3], out[1][3], equal_nan=True)


@pytest.mark.parametrize("fold", ["surface", "reflect", "drop"])
def test_fold_beams_is_the_crossing_test_then_the_grown_beams(fold):
    drop = fold == "drop"
    r, valid, segs, lx, ly = scene(7)
    rng = np.random.default_rng(7)
    grow_t = np.where(rng.uniform(size=N) < 0.1, rng.uniform(0.5, 2.0, N), np.nan)
    grow_end = rng.normal(0, 1, (N, 2))
    out = np.empty(N)
    folded = np.empty(N, dtype=np.bool_)
    ends = np.empty((N, 2))
    opt = fold_options(MirrorOptions(fold_tol=0.05, max_bounces=3, fold=fold))
    sb = scan_of(r, laser=(lx, ly), valid=valid)
    nm = fold_beams(sb.nb, segs, opt.nb, True, grow_t, grow_end, out, folded, ends)
    t = np.empty(N)
    sg = np.empty(N, dtype=np.int64)
    e = np.empty((N, 2))
    cross_segments(Beams(r, valid, U, lx, ly), segs, CrossOptions(0.05, 3, True),
                   Crossings(t, sg, e))
    grown = (sg < 0) & np.isfinite(grow_t)
    ref_f = (sg >= 0) | grown
    ref_t = np.where(sg >= 0, t, grow_t)
    assert nm == ref_f.sum() and np.array_equal(folded, ref_f)
    exp = np.where(ref_f, np.nan if drop else ref_t, r)
    assert np.array_equal(out, exp, equal_nan=True)
    if fold == "reflect":  # the moved returns
        ref_e = np.where(grown[:, None], grow_end, e)
        assert np.array_equal(ends, ref_e, equal_nan=True)
    # without the growth: the crossing test alone
    nm = fold_beams(sb.nb, segs, opt.nb, False, grow_t, grow_end, out, folded, ends)
    assert nm == (sg >= 0).sum() and np.array_equal(folded, sg >= 0)


def _surface_from_segments_ref(r, valid, segs, lx, ly, reach, match, out, folded):
    """NumPy: the folded beams' first crossings ``out`` replaced by the crossing with the
    extended segments when it lies within ``match``, else NaN."""
    near = out.copy()
    res = out.copy()
    res[folded] = np.nan
    if not segs.shape[0]:
        return res
    d = segs[:, 2:] - segs[:, :2]
    ln = np.hypot(d[:, 0], d[:, 1])[:, None]
    d = np.where(ln > 1e-9, d * reach / np.maximum(ln, 1e-9), 0.0)
    ext = np.ascontiguousarray(np.hstack([segs[:, :2] - d, segs[:, 2:] + d]))
    s, t = crossings_ref(r, valid, ext, lx, ly, 0.0)
    for k in np.flatnonzero(folded):
        if s[k] >= 0 and abs(t[k] - near[k]) <= match:
            res[k] = t[k]
    return res


@pytest.mark.parametrize("seed", range(4))
def test_surface_from_segments_matches_reference(seed):
    r, valid, segs, lx, ly = scene(seed, n_segs=3)
    rng = np.random.default_rng(50 + seed)
    # the first crossings: of the segments themselves, jittered for some beams (another
    # mirror first), on a random share of the beams
    s0, t0 = crossings_ref(r, valid, segs, lx, ly, 0.0)
    folded = (s0 >= 0) & (rng.uniform(size=N) < 0.8)
    out = np.where(folded, t0 + rng.choice([0.0, 0.0, 0.05, 0.3], N), r)
    measured = np.ascontiguousarray(segs[: 1 + seed % 3] * 1.0)
    measured[:, :2] += rng.normal(0, 0.01, (measured.shape[0], 2))
    sb = scan_of(r, laser=(lx, ly), valid=valid)
    for reach, match in ((0.5, 0.1), (0.0, 0.02), (10.0, 0.1)):
        got = out.copy()
        kept = surface_from_segments(sb.nb, measured, reach, match, got, folded)
        ref = _surface_from_segments_ref(r, valid, measured, lx, ly, reach, match, out,
                                         folded)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
        assert kept == int(np.sum(folded & np.isfinite(ref)))
        assert np.array_equal(got[~folded], out[~folded])
    empty = out.copy()
    assert surface_from_segments(sb.nb, np.empty((0, 4)), 0.5, 0.1, empty, folded) == 0
    assert np.all(np.isnan(empty[folded]))
