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
