"""Bad input never produces NaN (other than dropped beams) or a crash: degenerate geometry,
scans without returns, garbage ranges, a misbehaving score function, bad shapes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mirror_pre import make_stage

COV = np.diag([0.02 ** 2, 0.02 ** 2, math.radians(1.0) ** 2])
B360 = np.linspace(-math.pi, math.pi, 360, endpoint=False)


def run(stage, r, b=B360, pose=(0.0, 0.0, 0.0), score=None, cov=COV):
    score = score or (lambda p: np.exp(-np.minimum(np.hypot(p[:, 0], p[:, 1]) % 1.0, 1.0)))
    r = np.asarray(r, dtype=float)
    out, rep = stage.process(r, b, np.zeros(2), np.asarray(pose, float), cov, score, 0.0)
    assert out.shape == r.shape
    new_nan = np.isnan(out) & ~np.isnan(r)
    if stage.opts.fold == "reflect" or (stage.opts.fold == "surface"
                                        and stage.opts.surface_from == "track"):
        assert not new_nan.any()
    else:  # drop, and surface from the scan: only mirror beams may be dropped
        assert new_nan.sum() <= rep["mirror_beams"]
    assert np.all(np.isfinite(out) | np.isnan(out) | np.isinf(r))
    for v in rep.values():
        assert isinstance(v, (int, float)) and math.isfinite(v)
    return out, rep


@pytest.mark.parametrize("fold", ["surface", "reflect", "drop"])
def test_degenerate_scans(fold):
    st = make_stage({"fold": fold})
    rng = np.random.default_rng(0)
    for r in (np.full(360, np.inf), np.full(360, np.nan), np.zeros(360), np.full(360, -1.0),
              np.full(360, 3.0), rng.uniform(0.0, 12.0, 360),
              np.where(np.arange(360) % 2 == 0, 1.0, 11.0),  # alternating near / far
              np.where(np.arange(360) % 3 == 0, np.inf, 2.0),
              np.r_[np.full(180, 2.0), np.full(180, np.inf)]):
        for _ in range(3):
            run(st, r)
    s = st.summary()
    assert np.isfinite(s["stage_ms_median"])


def test_gap_endpoints_collinear_with_the_laser():
    """Both ends of a gap on one ray (the segment through the laser): no line, no NaN."""
    st = make_stage({})
    b = B360.copy()
    r = np.full(360, 3.0)
    r[100:120] = 10.0
    b[99] = b[120]  # beams 99 and 120 point the same way
    run(st, r, b)


def test_coincident_gap_endpoints():
    st = make_stage({})
    b = B360.copy()
    r = np.full(360, 2.0)
    r[50:60] = 9.0
    b[49] = b[60]
    r[49] = r[60] = 2.0
    run(st, r, b)


def test_mirror_seen_edge_on(room):
    """The mirror's line through the laser: the robot stands on it (x = 0.5, y = 3)."""
    st = make_stage({})
    for yaw in (0.0, 0.5, math.pi / 2):
        r, b, _ = room.scan((1.5, 2.95, yaw))
        run(st, r, b, pose=(1.5, 2.95, yaw), score=room.score)


def test_gaps_at_the_scan_ends(room):
    from conftest import Room

    part = Room(n=181, fov=math.pi)
    st = make_stage({})
    for yaw in np.linspace(-math.pi, math.pi, 13):
        r, b, _ = part.scan((0.0, 0.0, yaw))
        run(st, r, b, pose=(0.0, 0.0, yaw), score=part.score)
        r, b, _ = room.scan((0.0, 0.0, yaw))
        run(st, r, b, pose=(0.0, 0.0, yaw), score=room.score)


def test_misbehaving_score_function(room):
    st = make_stage({})
    r, b, _ = room.scan((0.0, 0.0, 0.0))
    run(st, r, b, score=lambda p: np.full(len(p), np.nan))
    run(st, r, b, score=lambda p: np.full(len(p), 7.0))
    with pytest.raises(ValueError, match="score returned"):
        st.process(r, b, np.zeros(2), np.zeros(3), COV, lambda p: np.zeros(3), 0.0)


def test_unusable_pose_or_covariance_passes_the_scan_through(room):
    st = make_stage({})
    r, b, _ = room.scan((0.0, 0.0, 0.0))
    for pose, cov in (((np.nan, 0.0, 0.0), COV), ((0.0, 0.0, 0.0), np.full((3, 3), np.nan)),
                      ((0.0, 0.0, 0.0), np.eye(2))):
        out, rep = st.process(r, b, np.zeros(2), np.asarray(pose, float), cov, room.score, 0.0)
        assert np.array_equal(out, r, equal_nan=True) and rep["mirror_beams"] == 0


def test_tiny_and_mismatched_scans():
    st = make_stage({})
    out, rep = st.process(np.array([1.0, 2.0]), np.array([0.0, 0.1]), np.zeros(2),
                          np.zeros(3), COV, lambda p: np.ones(len(p)), 0.0)
    assert out.tolist() == [1.0, 2.0]
    with pytest.raises(ValueError, match="differ"):
        st.process(np.ones(10), np.ones(9), np.zeros(2), np.zeros(3), COV,
                   lambda p: np.ones(len(p)), 0.0)


def test_nonuniform_bearings(room):
    st = make_stage({})
    r, b, _ = room.scan((0.0, 0.0, 0.0))
    jitter = np.random.default_rng(1).uniform(-1e-3, 1e-3, b.size)
    for _ in range(3):
        run(st, r, b + jitter, score=room.score)
