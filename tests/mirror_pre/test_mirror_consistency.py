"""How the image moves against the map (mirror_pre.consistency, issue 14): the kernels against
NumPy references on seeded scans, and the decision: a pose from which the beams through a
track fit the map as measured and not reflected contradicts it, a mirror's image never does."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from kernel_inputs import N, U, scene

from mirror_pre.bundles import scan_bundle
from mirror_pre.consistency import ImageCheck, image_options, image_points, image_verdicts
from mirror_pre.options import MirrorOptions
from mirror_pre.track_kernels import F_EVIDENCE


def bundle(r, valid, lx, ly, pose):
    sb = scan_bundle(N, U, -math.pi, 2 * math.pi / N, True, True, N // 2)
    sb.ranges[:] = np.where(valid, r, 0.0)
    sb.valid[:] = valid
    sb.laser[:] = (lx, ly)
    sb.pose[:] = pose
    return sb


def points_reference(r, valid, lx, ly, pose, segs, cos_g, min_depth, margin):
    c, s = math.cos(pose[2]), math.sin(pose[2])
    R = np.array([[c, -s], [s, c]])
    o = np.asarray(pose[:2]) + R @ [lx, ly]
    u = U @ R.T
    pts, owner = [], []
    for q, sg in enumerate(segs):
        p1, p2 = sg[:2], sg[2:]
        ln = np.linalg.norm(p2 - p1)
        if ln <= 2 * margin:
            continue
        e = (p2 - p1) / ln
        nrm = np.array([-e[1], e[0]])
        for k in range(N):
            den = nrm @ u[k]
            if not valid[k] or abs(den) < cos_g or abs(den) < 1e-9:
                continue
            t = nrm @ (p1 - o) / den
            if not t > 0 or r[k] - t < min_depth:
                continue
            sa = e @ (o + t * u[k] - p1)
            if sa < margin or sa > ln - margin:
                continue
            p = o + r[k] * u[k]
            pts += [p, p - 2 * (nrm @ (p - p1)) * nrm]
            owner.append(q)
    return np.array(pts).reshape(-1, 2), np.array(owner, dtype=np.int64)


@pytest.mark.parametrize("seed", range(5))
def test_image_points_match_the_numpy_reference(seed):
    r, valid, segs, lx, ly = scene(seed, n_segs=5)
    rng = np.random.default_rng(50 + seed)
    pose = np.array([*rng.uniform(-1, 1, 2), rng.uniform(-math.pi, math.pi)])
    segs = segs + np.tile(pose[:2], 2)  # near the robot in the map frame
    opt = image_options(math.cos(math.radians(80.0)), 0.5, 0.5, 0.1)
    pts = np.empty((2 * N * segs.shape[0], 2))
    owner = np.empty(N * segs.shape[0], dtype=np.int64)
    m = image_points(bundle(r, valid, lx, ly, pose).nb, segs, opt, pts, owner)
    want_pts, want_owner = points_reference(r, valid, lx, ly, pose, segs,
                                            math.cos(math.radians(80.0)), 0.5, 0.1)
    assert m == want_owner.size and m > 10
    np.testing.assert_allclose(pts[:2 * m], want_pts, atol=1e-9)
    np.testing.assert_array_equal(owner[:m], want_owner)


def trimmed(x, trim):
    x = np.sort(x)[::-1]
    return x[:max(1, math.ceil(x.size * (1 - trim)))].mean() if x.size else 0.0


@pytest.mark.parametrize("seed", range(4))
def test_image_verdicts_match_the_numpy_reference(seed):
    rng = np.random.default_rng(seed)
    owner = np.sort(rng.choice([0, 2, 3], 40))
    sc = rng.uniform(size=80)
    out = np.zeros((5, 3))
    image_verdicts(sc, owner, owner.size, image_options(0.2, 0.5, 0.3), out)
    for q in range(5):
        sel = owner == q
        want = [trimmed(sc[1::2][sel], 0.3), trimmed(sc[0::2][sel], 0.3), sel.sum()]
        np.testing.assert_allclose(out[q], want, atol=1e-12)


def room_score(pts):
    """A mapped room x -4..+2, y -3..3 (walls scored 1 within 5 cm, fading by 15 cm)."""
    d = np.minimum.reduce([np.abs(pts[:, 0] + 4), np.abs(pts[:, 0] - 2),
                           np.abs(pts[:, 1] + 3), np.abs(pts[:, 1] - 3)])
    return np.clip(1 - (d - 0.05) / 0.1, 0.0, 1.0)


def room_ranges(o, far_x):
    """Ranges from o to the room's walls, with the wall x = -4 seen at x = far_x."""
    r = np.full(N, np.inf)
    for k, (dx, dy) in enumerate(U):
        ts = [t for t, ok in (((far_x - o[0]) / dx if dx < -1e-9 else -1, True),
                              ((2 - o[0]) / dx if dx > 1e-9 else -1, True),
                              ((3 - o[1]) / dy if dy > 1e-9 else -1, True),
                              ((-3 - o[1]) / dy if dy < -1e-9 else -1, True)) if t > 0 and ok]
        r[k] = min(ts)
    return r


def check(far_x, line_x):
    opts = MirrorOptions()
    F = np.zeros((1, F_EVIDENCE + 1))
    t = SimpleNamespace(known=False, _k=0, ends=lambda mode: ((line_x, -2.0), (line_x, 2.0)))
    tracker = SimpleNamespace(tracks=[t], store=SimpleNamespace(F=F))
    r = room_ranges((0.0, 0.0), far_x)
    ic = ImageCheck(opts)
    hit = ic.check(bundle(r, np.isfinite(r), 0.0, 0.0, np.zeros(3)), room_score, tracker)
    return hit, F[0, F_EVIDENCE]


def test_a_line_the_room_as_measured_explains_is_contradicted():
    # the beams through x = -1.6 return from the mapped wall x = -4 (they fit as measured);
    # reflected across x = -1.6 they land at x = 0.8, in the open room
    hit, ev = check(-4.0, -1.6)
    assert hit == 1 and ev == pytest.approx(-MirrorOptions().image_miss)


def test_a_mirror_image_is_not_contradicted():
    # a mirror at x = -1.6 would show the wall x = 2 at x = -5.2: its reflection fits, the
    # points as measured do not
    hit, ev = check(-5.2, -1.6)
    assert hit == 0 and ev == 0.0


def test_both_explanations_fitting_is_no_contradiction_either():
    # the symmetric case (line x = -1): measured and reflected both fit; not contradicted
    # here (the stage does not fold such gaps at once, the glass cues decide)
    hit, _ = check(-4.0, -1.0)
    assert hit == 0
