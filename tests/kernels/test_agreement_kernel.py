"""mcl.kernels.health.count_agreeing (scan-to-scan agreement, mcl.scanfit.scan_agreement)
against a NumPy reference (all point and segment distances at once), on seeded scans."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcl.kernels.health import count_agreeing


def ref_agreeing(prev, prev_ok, ends, ok, rel, tol):
    c, s = math.cos(rel[2]), math.sin(rel[2])
    e = ends[ok]
    xy = np.column_stack([rel[0] + c * e[:, 0] - s * e[:, 1], rel[1] + s * e[:, 0] + c * e[:, 1]])
    lim = tol[0] + tol[1] * np.hypot(e[:, 0], e[:, 1])
    p = prev[prev_ok]
    d_pt = (np.hypot(xy[:, None, 0] - p[None, :, 0], xy[:, None, 1] - p[None, :, 1]).min(axis=1)
            if len(p) else np.full(len(xy), np.inf))
    seg = [(prev[i], prev[i + 1]) for i in range(len(prev) - 1) if prev_ok[i] and prev_ok[i + 1]
           and 0.0 < np.sum((prev[i + 1] - prev[i]) ** 2) <= tol[2] ** 2]
    d_seg = np.full(len(xy), np.inf)
    for a, b in seg:
        ab = b - a
        u = ((xy - a) @ ab) / (ab @ ab)
        inside = (u > 0.0) & (u < 1.0)
        q = a + u[:, None] * ab
        d = np.where(inside, np.hypot(*(xy - q).T), np.inf)
        d_seg = np.minimum(d_seg, d)
    return int(np.count_nonzero(np.minimum(d_pt, d_seg) <= lim)), int(len(e))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_count_agreeing_matches_the_reference(seed):
    rng = np.random.default_rng(seed)
    for _ in range(25):
        m0, m1 = int(rng.integers(0, 70)), int(rng.integers(0, 70))
        ang0 = np.sort(rng.uniform(-math.pi, math.pi, m0))
        r0 = rng.uniform(0.3, 8.0, m0)
        prev = np.column_stack([r0 * np.cos(ang0), r0 * np.sin(ang0)])
        rel = np.array([rng.normal(0, 0.2), rng.normal(0, 0.2), rng.normal(0, 0.1)])
        # half the new end points on the old surface (moved back by rel), half anywhere
        c, s = math.cos(rel[2]), math.sin(rel[2])
        pick = prev[rng.integers(0, max(m0, 1), m1)] if m0 else rng.uniform(-5, 5, (m1, 2))
        pick = pick + rng.normal(0, 0.1, pick.shape)
        back = np.column_stack([c * (pick[:, 0] - rel[0]) + s * (pick[:, 1] - rel[1]),
                                -s * (pick[:, 0] - rel[0]) + c * (pick[:, 1] - rel[1])])
        ends = np.where(rng.random((m1, 1)) < 0.5, back, rng.uniform(-6, 6, (m1, 2)))
        prev_ok, ok = rng.random(m0) > 0.1, rng.random(m1) > 0.1
        tol = np.array([float(rng.choice([0.1, 0.2])), 0.03, float(rng.choice([0.5, 1.5]))])
        got = count_agreeing(np.ascontiguousarray(prev), prev_ok, np.ascontiguousarray(ends),
                             ok, rel, tol)
        assert tuple(got) == ref_agreeing(prev, prev_ok, ends, ok, rel, tol)
