"""mirror_pre.verification (method step 2) and the per-scan drivers of steps 1-2 before it:
a scan's candidates, their reflections in the score array, the end support and the
per-candidate judgement, against NumPy references on seeded scans of the mirror room."""

from __future__ import annotations

import math

import numpy as np
import pytest
from kernel_inputs import B, N, fit_line, gaps_of, scan_of, step_options

from mirror_pre import bundles as BD
from mirror_pre.common import NSUP, NSUP_STEPS, section_starts
from mirror_pre.gaps import find_candidates
from mirror_pre.growth import observe_tracks
from mirror_pre.reflection import geometric_ok, reflect_candidates
from mirror_pre.verification import judge_candidates, support_points, trimmed_mean


def _trimmed_ref(x, use, trim):
    v = np.asarray(x)[use]
    if v.size == 0:
        return 0.0, 0.0, 0
    k = max(1, int(math.ceil(v.size * (1.0 - trim))))
    return float(np.sort(v)[-k:].mean()), float(v.mean()), int(v.size)


def test_trimmed_mean_is_the_mean_of_the_best_share():
    rng = np.random.default_rng(0)
    for trim in (0.0, 0.3, 0.9):
        for n in (0, 1, 7, 50):
            x = rng.uniform(0, 1, n)
            use = rng.uniform(size=n) < 0.7
            got = trimmed_mean(x, 0, n, use, trim)
            ref = _trimmed_ref(x, use, trim)
            assert got[2] == ref[2]
            assert got[0] == pytest.approx(ref[0], abs=1e-12)
            assert got[1] == pytest.approx(ref[1], abs=1e-12)


def _detect_upto_scoring(room, pose, seed):
    """Steps 1-2 of a scan of the room up to the scoring, as the stage runs them (no
    tracks): (scan, work, options, number of points to score)."""
    r, b, _ = room.scan(pose)
    rng = np.random.default_rng(seed)
    cov = np.diag([rng.uniform(1e-4, 0.02), rng.uniform(1e-4, 0.02), 1e-4])
    sb = scan_of(r, b, pose=pose, cov=cov)
    sb.support_shift[:] = (2.0 * math.sqrt(cov[0, 0]), 2.0 * math.sqrt(cov[1, 1]))
    w = BD.ScanWork(N, 4)
    o = step_options()
    w.tracks.count[0] = 0
    cnt = find_candidates(sb.nb, w.tracks.nb, o["gaps"].nb, w.cand.nb)
    m1 = reflect_candidates(sb.nb, w.tracks.nb, w.cand.nb, o["reflect"].nb, w.refl.nb,
                            w.points.nb)
    observe_tracks(sb.nb, w.tracks.nb, o["grow"].nb, w.refl.nb, w.zones.nb, w.points.nb)
    support_points(sb.nb, w.cand.nb, w.refl.nb, w.zones.nb, w.points.nb)
    _, _, npts = section_starts(m1, 0, cnt)
    return sb, w, o, npts


@pytest.mark.parametrize("seed", range(3))
def test_candidates_reflections_and_support_are_the_references(room, seed):
    rng = np.random.default_rng(seed)
    pose = np.array([rng.uniform(-1, 1), rng.uniform(-0.8, 0.8), rng.uniform(-3, 3)])
    sb, w, o, npts = _detect_upto_scoring(room, pose, seed)
    r, valid = sb.ranges, sb.valid
    cnt, m1 = int(w.cand.count[0]), int(w.refl.count[0])
    # step 1 without tracks: the gap search, each line fitted to the wall beside the gap
    gaps, _ = gaps_of(r, B)
    assert cnt == len(gaps) > 0 and np.array_equal(w.cand.gaps[:cnt], gaps)
    share = step_options()["verify"].min_return_share
    for c, (i, ju) in enumerate(gaps):
        if valid[np.arange(i + 1, ju) % N].sum() < share * (ju - i - 1):
            # returns from too few of its beams: no line (no reflected points)
            assert not w.cand.fitted[c] and not w.cand.lines[c].any()
            assert w.refl.offsets[c + 1] == w.refl.offsets[c]
            continue
        nx, ny, cc, k = fit_line(r, valid, sb.u, int(i), int(ju), 5, 0.03, 0.05, True)
        if k >= 3:
            ref = np.array([nx, ny, cc]) * (1.0 if cc >= 0 else -1.0)
            assert np.allclose(w.cand.lines[c], ref, rtol=0, atol=1e-12)
        assert w.cand.fitted[c] == (k >= 3)
    # step 2: the reflected, unfolded and raw points, map frame, in their sections
    c, s = math.cos(pose[2]), math.sin(pose[2])
    rot = np.array([[c, -s], [s, c]])
    xy = w.points.xy
    assert np.allclose(xy[:m1], w.refl.points[:m1] @ rot.T + pose[:2], rtol=0, atol=1e-12)
    beams = w.refl.beam[:m1]
    raw = (np.column_stack([r[beams], r[beams]]) * sb.u[beams]) @ rot.T + pose[:2]
    assert np.allclose(xy[2 * m1:3 * m1], raw, rtol=0, atol=1e-9)
    assert np.allclose(xy[m1:2 * m1], raw, rtol=0, atol=1e-9)  # no tracks: nothing unfolds
    # reflected: p' = p - 2 (n . p - c) n for the returns behind the line
    for q in range(cnt):
        a0, a1 = w.refl.offsets[q], w.refl.offsets[q + 1]
        nx, ny, cc = w.cand.lines[q]
        p = np.column_stack([r[w.refl.beam[a0:a1]]] * 2) * sb.u[w.refl.beam[a0:a1]]
        d = p @ [nx, ny] - cc
        ref = np.where((d > 0)[:, None], p - 2 * d[:, None] * [nx, ny], p)
        assert np.allclose(w.refl.points[a0:a1], ref, rtol=0, atol=1e-9)
        den = sb.u[w.refl.beam[a0:a1]] @ [nx, ny]
        rk = r[w.refl.beam[a0:a1]]
        with np.errstate(divide="ignore"):
            t = np.where(np.abs(den) > 1e-9, cc / den, -1.0)
        assert np.allclose(w.refl.depth[a0:a1], np.where((t > 0) & (t < rk), rk - t, 0.0),
                           rtol=0, atol=1e-9)
    # the end support: where the line meets the end beams' rays, and the shifted points
    base = 3 * m1
    for q in range(cnt):
        nx, ny, cc = w.cand.lines[q]
        for e, k in enumerate((w.cand.gaps[q, 0], w.cand.gaps[q, 1] % N)):
            den = nx * sb.u[k, 0] + ny * sb.u[k, 1]
            t = cc / den if abs(den) > 1e-9 else -1.0
            if not 0.0 < t < 2.0 * r[k] + 1.0:
                t = r[k]
            pm = (t * sb.u[k]) @ rot.T + pose[:2]
            at = base + NSUP * (2 * q + e)
            assert np.allclose(xy[at], pm, rtol=0, atol=1e-9)
            for st in range(NSUP_STEPS):
                f = (st + 1.0) / NSUP_STEPS
                sh = f * sb.support_shift
                want = [pm + [sh[0], 0], pm - [sh[0], 0], pm + [0, sh[1]], pm - [0, sh[1]]]
                assert np.allclose(xy[at + 1 + 4 * st:at + 5 + 4 * st], want, atol=1e-12)
    assert npts == base + 2 * NSUP * cnt


@pytest.mark.parametrize("seed", range(3))
def test_judge_candidates_is_the_reference(room, seed):
    rng = np.random.default_rng(10 + seed)
    pose = np.array([rng.uniform(-1, 1), rng.uniform(-0.8, 0.8), rng.uniform(-3, 3)])
    sb, w, o, npts = _detect_upto_scoring(room, pose, seed)
    scores = rng.uniform(0, 1, npts)
    scores[rng.uniform(size=npts) < 0.3] = 1.0
    m1 = int(w.refl.count[0])
    # no tracks: the points as measured with and without them are the same points, and a
    # scoring function gives them the same scores (judge_candidates scores them once)
    scores[2 * m1:3 * m1] = scores[m1:2 * m1]
    grid = BD.grid_bundle(None, 0.6, 0.15)
    any_p = judge_candidates(sb.nb, w.nb, o["all"].nb, grid.nb, scores)
    opt = step_options()["verify"]
    cnt, m1 = int(w.cand.count[0]), int(w.refl.count[0])
    deep = w.refl.depth[:m1] >= opt.min_depth
    plaus = []
    for c in range(cnt):
        a0, a1 = w.refl.offsets[c], w.refl.offsets[c + 1]
        use = deep[a0:a1]
        tr, _, nd = _trimmed_ref(scores[a0:a1], use, opt.trim)
        md = max(_trimmed_ref(scores[m1 + a0:m1 + a1], use, opt.trim)[0],
                 _trimmed_ref(scores[2 * m1 + a0:2 * m1 + a1], use, opt.trim)[0])
        i, ju = w.cand.gaps[c]
        inner = np.arange(i + 1, ju) % N
        nret = int(sb.valid[inner].sum())
        base_ok = (nd >= opt.min_points and nret >= opt.min_return_share * inner.size
                   and (tr >= opt.tau or tr > md))
        if base_ok:  # the exact trimmed means
            assert w.verdict.reflected_score[c] == pytest.approx(tr, abs=1e-12)
            assert w.verdict.measured_score[c] == pytest.approx(md, abs=1e-12)
        else:  # or, where bounds ruled the candidate out, those bounds
            assert w.verdict.reflected_score[c] >= tr - 1e-12
            assert w.verdict.measured_score[c] <= md + 1e-12
        assert geometric_ok(sb.valid, w.cand.gaps, w.refl.nb, c, opt.nb) == (
            nd >= opt.min_points and nret >= opt.min_return_share * inner.size)
        sup = min(scores[3 * m1 + NSUP * 2 * c], scores[3 * m1 + NSUP * (2 * c + 1)])
        p = (nd >= opt.min_points and nret >= opt.min_return_share * inner.size
             and (tr >= opt.tau or tr > md) and sup >= opt.end_support)
        plaus.append(p)
        assert not w.verdict.behind_wall[c]  # no grid: the test is off
    assert list(w.verdict.plausible[:cnt]) == plaus and any_p == any(plaus)
