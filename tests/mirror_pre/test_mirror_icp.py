"""mirror_pre.icp: the ICP recovers a rigid motion; the padded neighbour search gives the plain
one; the bearing lookup's polynomial atan2 and beam index against math.atan2."""

from __future__ import annotations

import math

import numpy as np
import pytest
from kernel_inputs import B, N, U, room_scan, unit
from numba import njit

from mirror_pre.common import ATAN_TOL, TWO_PI, atan2_approx
from mirror_pre.icp import IcpOptions, IcpScan, bearing_index, icp_2d, icp_padded, scan_normals


def test_icp_recovers_a_rigid_motion(room):
    r, b, _ = room.scan((0.0, 0.0, 0.0))
    v = np.isfinite(r) & (r >= 0.05)
    u = unit(b)
    sx, sy = r * u[:, 0], r * u[:, 1]
    sx[~v] = 0
    sy[~v] = 0
    normals = np.empty((r.size, 2))
    scan_normals(sx, sy, v, True, 0.3, normals)
    sel = np.flatnonzero(v)[::3]
    th, tx, ty = 0.02, 0.04, -0.03
    c, s = math.cos(th), math.sin(th)
    p = np.column_stack([sx[sel], sy[sel]])
    # src = R^-1 (p - t): the ICP must find (t, th)
    src = np.ascontiguousarray((p - [tx, ty]) @ np.array([[c, -s], [s, c]]))
    target = IcpScan(sx, sy, normals, v, np.empty((1, 2)), 0.0, 0.0, float(b[0]),
                     float(b[1] - b[0]), True)
    dx, dy, dth, nc, rms = icp_2d(src, target, IcpOptions(6, 0.3, 20))
    assert nc > 50
    assert dth == pytest.approx(th, abs=2e-3)
    assert dx == pytest.approx(tx, abs=0.01) and dy == pytest.approx(ty, abs=0.01)


def test_padded_neighbour_search_gives_the_plain_icp():
    for seed in range(4):
        r, valid, seg = room_scan(seed)
        sx = np.where(valid, r * U[:, 0], 0.0)
        sy = np.where(valid, r * U[:, 1], 0.0)
        normals = np.empty((N, 2))
        scan_normals(sx, sy, valid, True, 0.3, normals)
        rng = np.random.default_rng(seed)
        sel = np.flatnonzero(valid)[::4]
        src = np.ascontiguousarray(np.column_stack([sx[sel], sy[sel]])
                                   + rng.normal(0, 0.05, (sel.size, 2)))
        use = valid.copy()
        use[rng.integers(0, N, 30)] = False
        target = IcpScan(sx, sy, normals, use, np.empty((1, 2)), 0.15, -0.05, float(B[0]),
                         float(B[1] - B[0]), True)
        fast = icp_2d(src, target, IcpOptions(6, 0.3, 6))
        plain = icp_padded(src, target, IcpOptions(6, 0.3, 6))
        assert fast[3] == plain[3] and np.allclose(fast[:3], plain[:3], rtol=0, atol=1e-12)


@njit
def _approx_many(y, x, out):
    for k in range(y.shape[0]):
        out[k] = atan2_approx(y[k], x[k])


@njit
def _index_many(px, py, lx, ly, b0, inc, out):
    for k in range(px.shape[0]):
        out[k] = bearing_index(px[k], py[k], lx, ly, b0, inc)


def test_atan2_approx_is_within_its_bound_of_atan2():
    rng = np.random.default_rng(0)
    a = rng.uniform(-math.pi, math.pi, 400_000)
    rad = 10.0 ** rng.uniform(-6, 3, a.size)
    y, x = rad * np.sin(a), rad * np.cos(a)
    # the axes, the diagonals, tiny and huge components
    y = np.concatenate([y, [1e-300, -1e-300, 1.0, -1.0, 1.0, -1.0, 5e-324, 1e300]])
    x = np.concatenate([x, [-1.0, -1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1e-300]])
    out = np.empty(y.size)
    _approx_many(y, x, out)
    assert np.max(np.abs(out - np.arctan2(y, x))) < 4e-8
    assert ATAN_TOL >= 20 * 4e-8


def test_bearing_index_is_the_atan2_reference():
    """bearing_index against the plain formula: round(((atan2 - b0) mod 2 pi) / inc) as the
    modulo by adding or subtracting 2 pi, on points at and near the half-beam boundaries."""
    rng = np.random.default_rng(1)
    n = 360
    for b0, inc in ((-math.pi, 2 * math.pi / n), (0.3, -2 * math.pi / n), (-2.0, 0.0061)):
        k = rng.integers(-2, n + 2, 50_000)
        off = rng.choice([0.5, -0.5, 0.0, 0.25], k.size) + rng.normal(0, 1e-6, k.size)
        ang = b0 + (k + off) * inc
        rad = 10.0 ** rng.uniform(-2, 1.5, k.size)
        lx, ly = 0.2, -0.1
        px, py = lx + rad * np.cos(ang), ly + rad * np.sin(ang)
        got = np.empty(k.size, dtype=np.int64)
        _index_many(px, py, lx, ly, b0, inc, got)
        ref = np.empty(k.size, dtype=np.int64)
        for q in range(k.size):
            a = math.atan2(py[q] - ly, px[q] - lx)
            rel = a - b0 if inc > 0 else b0 - a
            if rel < 0.0:
                while rel < -TWO_PI:
                    rel += TWO_PI
                rel += TWO_PI
            else:
                while rel >= TWO_PI:
                    rel -= TWO_PI
            ref[q] = int(round(rel / abs(inc)))
        assert np.array_equal(got, ref)
