"""The EKF tracker of mirror lines (map frame): update, gating with wrapped angles and
flipped orientations, endpoints, confirmation and removal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mirror_pre.geometry import wrap
from mirror_pre.options import MirrorOptions
from mirror_pre.tracking import Measurement, Tracker


def meas(alpha, rho, a, b, cov=(3e-3, 0.0, 4e-2), outer=(None, None), stamp=0.0, w=(1e3, 1e3)):
    return Measurement(alpha, rho, cov, a, b, outer[0], outer[1], stamp, 1.0, *w)


def horizontal(x0, x1, y=3.0, noise=0.0, rng=None):
    """The line y = const (normal +y, rho = y) with inner ends x0, x1."""
    dy = rng.normal(0, noise) if rng is not None else 0.0
    da = rng.normal(0, noise / 3) if rng is not None else 0.0
    return meas(math.pi / 2 + da, y + dy, (x0, y + dy), (x1, y + dy))


def test_update_converges_and_shrinks_the_covariance():
    tr = Tracker(MirrorOptions(process_noise_alpha_deg=0.0, process_noise_rho=0.0))
    rng = np.random.default_rng(1)
    t = tr.update(horizontal(-1, 1, noise=0.05, rng=rng), 1)
    p0 = (t.p_aa, t.p_rr)
    for k in range(2, 60):
        t2 = tr.update(horizontal(-1, 1, noise=0.05, rng=rng), k)
        assert t2 is t
    assert len(tr.tracks) == 1
    assert t.p_aa < p0[0] / 20 and t.p_rr < p0[1] / 20
    assert abs(wrap(t.alpha - math.pi / 2)) < math.radians(1.0)
    assert abs(t.rho - 3.0) < 0.03
    assert t.n_scans == 59 and t.confirmed


def test_gate_wraps_angles_and_flips_orientation():
    tr = Tracker(MirrorOptions())
    # a line x = -2 seen with the normal at alpha = pi (rho = 2)
    t = tr.update(meas(math.pi - 1e-3, 2.0, (-2.0, -1.0), (-2.0, 1.0)), 1)
    # the same line at alpha just below -pi (wrapped) and with the normal flipped
    m1 = meas(-math.pi + 2e-3, 2.0, (-2.0, -0.5), (-2.0, 0.8))
    m2 = meas(2e-3, -2.0, (-2.0, -0.9), (-2.0, 0.5))
    assert tr.gate(t, m1) is not None and tr.gate(t, m2) is not None
    tr.update(m1, 2)
    tr.update(m2, 3)
    assert len(tr.tracks) == 1 and t.n_scans == 3
    assert abs(wrap(t.alpha - math.pi)) < 0.01 and abs(t.rho - 2.0) < 0.01


def test_gate_rejects_other_lines_and_distant_segments():
    tr = Tracker(MirrorOptions())
    t = tr.update(horizontal(-1, 1), 1)
    assert tr.gate(t, horizontal(-1, 1, y=3.5)) is None  # parallel, 0.5 m away
    assert tr.gate(t, meas(math.pi / 2 + math.radians(15), 3.0, (-1, 3.0), (1, 3.0))) is None
    assert tr.gate(t, horizontal(3.0, 5.0)) is None  # the same wall line, 2 m beyond the end
    assert tr.gate(t, horizontal(1.2, 2.0)) is not None  # just beyond the end: the same mirror
    tr.update(horizontal(3.0, 5.0), 2)
    assert len(tr.tracks) == 2  # a second mirror on the same wall


def test_farthest_pair_endpoint_rule():
    tr = Tracker(MirrorOptions(endpoint_mode="farthest"))
    t = tr.update(horizontal(-0.5, 0.5), 1)
    tr.update(horizontal(-0.2, 0.9), 2)
    tr.update(horizontal(-0.8, 0.1), 3)
    p1, p2 = t.ends("farthest")
    xs = sorted([p1[0], p2[0]])
    assert xs == pytest.approx([-0.8, 0.9], abs=1e-6)


def test_bounded_ends_use_the_wall_beside_the_mirror():
    """Inner ends short of the true end (x = 1) and outer returns beyond it bracket it."""
    tr = Tracker(MirrorOptions())
    rng = np.random.default_rng(2)
    t = None
    for k in range(40):
        gap = rng.uniform(0.02, 0.1)
        q = 1.0 - rng.uniform(0, gap)
        m = meas(math.pi / 2, 3.0, (-1.0, 3.0), (q, 3.0), outer=((-1.05, 3.0), (q + gap, 3.0)))
        t = tr.update(m, k + 1)
    p1, p2 = t.ends("bounded")
    hi = max(p1[0], p2[0])
    assert hi == pytest.approx(1.0, abs=0.02)
    far = max(t.ends("farthest")[0][0], t.ends("farthest")[1][0])
    assert far < 1.0  # the inner points alone stay short


def test_unconfirmed_tracks_go_stale_and_walls_lose_their_evidence():
    o = MirrorOptions(drop_after_scans=5)
    tr = Tracker(o)
    t = tr.update(horizontal(-1, 1), 1)
    assert not t.confirmed
    tr.maintain(3)
    assert tr.tracks
    tr.maintain(7)
    assert not tr.tracks and tr.n_removed == 1
    # a confirmed track on which the scans keep seeing a surface is removed too
    tr2 = Tracker(MirrorOptions())
    for k in range(1, 8):
        t2 = tr2.update(horizontal(-1, 1), k)
    assert t2.confirmed
    for k in range(8, 40):
        tr2.surface_evidence(t2)
        tr2.maintain(k)
        if not tr2.tracks:
            break
    assert not tr2.tracks and tr2.removed_confirmed


def test_tracks_of_the_same_mirror_merge():
    o = MirrorOptions()
    tr = Tracker(o)
    a = tr.update(horizontal(-1.0, -0.2), 1)
    # a second track that starts on the same line but far along it, then grows toward a
    b = tr.update(horizontal(0.5, 1.0), 2)
    assert a is not b and len(tr.tracks) == 2
    # b's end toward a (the one with the smaller x) now reaches close to a
    if b.lo[0] < b.hi[0]:
        b.lo = (-0.3, 3.0)
    else:
        b.hi = (-0.3, 3.0)
    tr.maintain(3)
    assert len(tr.tracks) == 1
    t = tr.tracks[0]
    assert t.n_scans == 2
    xs = sorted([t.ends("farthest")[0][0], t.ends("farthest")[1][0]])
    assert xs[0] == pytest.approx(-1.0, abs=0.05) and xs[1] == pytest.approx(1.0, abs=0.05)


def test_known_mirrors_are_confirmed_and_survive_reset():
    tr = Tracker(MirrorOptions())
    k = tr.add_known((-1.0, 3.0), (1.0, 3.0), math.pi / 2, 3.0, ((1e-4, 0.0), (0.0, 4e-4)))
    assert k.confirmed and k.known
    tr.update(horizontal(2.5, 3.5), 1)
    tr.reset()
    assert tr.tracks == [k]
    seg = tr.segments("confirmed")
    assert seg.shape == (1, 4) and np.allclose(sorted([seg[0, 0], seg[0, 2]]), [-1.0, 1.0])


def _random_measurement(rng, lines, stamp):
    """A sighting of one of ``lines`` ((alpha, rho, s_lo, s_hi) map frame), or now and then
    of a wall nowhere near them, with noise, ends, outer returns and weights."""
    from mirror_pre.tracking import Measurement

    if rng.uniform() < 0.1:
        a, r, lo, hi = rng.uniform(-math.pi, math.pi), rng.uniform(0, 6), -1.0, 1.0
    else:
        a, r, lo, hi = lines[rng.integers(len(lines))]
    a += rng.normal(0, 0.01)
    r += rng.normal(0, 0.02)
    if rng.uniform() < 0.5:  # the same line seen with the normal the other way
        a, r = wrap(a + math.pi), -r
    c, s = math.cos(a), math.sin(a)
    s1 = rng.uniform(lo, lo + 0.5 * (hi - lo))
    s2 = rng.uniform(s1 + 0.1, hi)
    pt = lambda t: (r * c - t * s, r * s + t * c)  # noqa: E731
    gap = rng.uniform(0.01, 0.2, 2)
    oa = pt(s1 - gap[0]) if rng.uniform() < 0.7 else None
    ob = pt(s2 + gap[1]) if rng.uniform() < 0.7 else None
    cov = (rng.uniform(1e-4, 3e-3), rng.normal(0, 1e-4), rng.uniform(1e-3, 4e-2))
    return Measurement(a, r, cov, pt(s1), pt(s2), oa, ob, stamp, 0.9,
                       float(rng.uniform(10, 2500)), float(rng.uniform(10, 2500)))


def _same_tracks(new, ref):
    assert len(new.tracks) == len(ref.tracks)
    assert (new.n_created, new.n_removed, new.next_id) == (ref.n_created, ref.n_removed,
                                                          ref.next_id)
    for t, u in zip(new.tracks, ref.tracks):
        for f in ("alpha", "rho", "p_aa", "p_ar", "p_rr", "evidence", "first_stamp",
                  "last_stamp"):
            assert getattr(t, f) == pytest.approx(getattr(u, f), rel=1e-9, abs=1e-12), f
        for f in ("id", "n_scans", "last_seen", "confirmed", "known", "surface_scans"):
            assert getattr(t, f) == getattr(u, f), f
        for f in ("lo", "hi"):
            assert np.allclose(getattr(t, f), getattr(u, f), rtol=0, atol=1e-9), f
        for mode in ("bounded", "farthest"):
            assert np.allclose(t.ends(mode), u.ends(mode), rtol=0, atol=1e-9), mode
        for side in ("inner_lo", "inner_hi", "mid_lo", "mid_hi"):
            assert np.allclose(getattr(t, side).view(), getattr(u, side).view(), rtol=0,
                               atol=1e-12), side


@pytest.mark.parametrize("seed", range(4))
def test_the_array_tracker_is_the_reference_tracker(seed):
    """mirror_pre.tracking (a store of arrays, numba kernels) against the plain-Python
    tracker of tests/mirror_pre/reference.py on seeded random sightings, growth, surface
    evidence, removal and merging."""
    from reference import Tracker as RefTracker

    o = MirrorOptions(drop_after_scans=6)
    new, ref = Tracker(o), RefTracker(o)
    for tr in (new, ref):
        tr.add_known((-2.0, 4.0), (2.0, 4.0), math.pi / 2, 4.0, ((1e-4, 0.0), (0.0, 4e-4)))
    rng = np.random.default_rng(seed)
    lines = [(math.pi / 2, 3.0, -1.0, 1.0), (0.0, 2.0, -2.0, 0.5), (math.pi / 2, 3.0, 1.2, 2.5)]
    for scan in range(1, 120):
        for _ in range(rng.integers(0, 4)):
            m = _random_measurement(rng, lines, float(scan))
            a, b = new.update(m, scan), ref.update(m, scan)
            assert new.tracks.index(a) == ref.tracks.index(b)
        if new.tracks and rng.uniform() < 0.5:
            q = int(rng.integers(len(new.tracks)))
            t = ref.tracks[q]
            s_in = t.s_of(t.hi) + rng.uniform(0.0, 0.3)
            inner = t.point(s_in)
            outer = t.point(s_in + 0.05) if rng.uniform() < 0.5 else None
            side = 1 if rng.uniform() < 0.5 else -1
            new.grow(new.tracks[q], side, inner, outer, 300.0)
            ref.grow(t, side, inner, outer, 300.0)
        if new.tracks and rng.uniform() < 0.2:
            q = int(rng.integers(len(new.tracks)))
            new.surface_evidence(new.tracks[q])
            ref.surface_evidence(ref.tracks[q])
        new.maintain(scan)
        ref.maintain(scan)
        _same_tracks(new, ref)
        assert np.allclose(new.segments("fold", "bounded", scan),
                           ref.segments("fold", "bounded", scan), rtol=0, atol=1e-9)
    assert new.n_created > 3 and new.n_removed > 0


def test_a_scans_rows_update_like_one_measurement_after_the_other():
    from mirror_pre.measurement import MEAS

    o = MirrorOptions()
    a, b = Tracker(o), Tracker(o)
    rng = np.random.default_rng(5)
    lines = [(math.pi / 2, 3.0, -1.0, 1.0), (0.0, 2.0, -2.0, 0.5)]
    for scan in range(1, 40):
        ms = [_random_measurement(rng, lines, float(scan)) for _ in range(3)]
        ms = [m for m in ms if m.outer_a is not None and m.outer_b is not None]
        rows = np.zeros((len(ms), len(MEAS)))
        for row, m in zip(rows, ms):
            row[2:7] = (m.alpha, m.rho, *m.cov)
            row[7:15] = (*m.a, *m.b, *m.outer_a, *m.outer_b)
            row[15:19] = (m.w_a, m.w_b, m.score, 1.0)
        a.update_rows(rows, float(scan), scan)
        for m in ms:
            b.update(m, scan)
        a.maintain(scan)
        b.maintain(scan)
        assert len(a.tracks) == len(b.tracks)
        for t, u in zip(a.tracks, b.tracks):
            assert (t.alpha, t.rho, t.n_scans, t.lo, t.hi) == (u.alpha, u.rho, u.n_scans,
                                                               u.lo, u.hi)
