"""The kernels behind the fast per-scan path of the stage against slow NumPy references on
seeded inputs: crossing tests pruned to the beams a segment can reach, the beams a tracked
mirror explains, the sighting filter of the gap search, the padded neighbour search of the
ICP, the end estimate on kept-sorted observations, the measurement of a verified gap, the
input checks and the folding."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from reference import robust_end_ref

from mirror_pre import kernels as K
from mirror_pre import pipeline as PL
from mirror_pre.geometry import to_map

N = 360
B = np.linspace(-math.pi, math.pi, N, endpoint=False)
U = np.ascontiguousarray(np.column_stack([np.cos(B), np.sin(B)]))
BG = np.array([B[0], B[1] - B[0], 1.0])  # a full-turn uniform scan


def _scene(seed, n_segs=4):
    """Random ranges (some no-return) and random segments around the laser."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.3, 8.0, N)
    r[rng.uniform(size=N) < 0.1] = np.inf
    c = rng.uniform(-4, 4, (n_segs, 2))
    a = rng.uniform(0, math.pi, n_segs)
    half = rng.uniform(0.2, 3.0, n_segs)[:, None]
    d = np.column_stack([np.cos(a), np.sin(a)]) * half
    segs = np.ascontiguousarray(np.hstack([c - d, c + d]))
    valid = np.isfinite(r) & (r >= 0.05)
    lxy = rng.uniform(-0.3, 0.3, 2)
    return r, valid, segs, float(lxy[0]), float(lxy[1])


def _crossings(r, valid, segs, lx, ly, tol, use=None, vmin=0.0, inf_invalid=True):
    """NumPy reference: per beam the first nearest segment crossed at t < r - tol (any t for
    a no-return beam), with the crossing parameter v in [vmin, 1 - vmin]."""
    n = r.size
    best = np.full(n, -1)
    tb = np.where(valid, r - tol, np.inf) if inf_invalid else np.full(n, np.inf)
    for s, (ax, ay, bx, by) in enumerate(segs):
        if use is not None and not use[s]:
            continue
        ex, ey = bx - ax, by - ay
        den = U[:, 0] * ey - U[:, 1] * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((ax - lx) * ey - (ay - ly) * ex) / den
            v = ((ax - lx) * U[:, 1] - (ay - ly) * U[:, 0]) / den
        hit = (np.abs(den) >= 1e-12) & (t > 0) & (t < tb) & (v >= vmin) & (v <= 1 - vmin)
        tb = np.where(hit, t, tb)
        best = np.where(hit, s, best)
    return best, tb


@pytest.mark.parametrize("seed", range(6))
def test_explain_beams_matches_the_reference(seed):
    r, valid, segs, lx, ly = _scene(seed)
    use = np.array([True, False, True, True])
    q = np.empty(N, dtype=np.int64)
    t = np.empty(N)
    for bg in (BG, K.NO_BG):
        cnt = K.explain_beams(r, valid, U, lx, ly, segs, use, 0.08, bg, q, t)
        best, tb = _crossings(r, valid, segs, lx, ly, 0.08, use)
        assert np.array_equal(q, best) and cnt == int((best >= 0).sum())
        assert np.allclose(t[best >= 0], tb[best >= 0], rtol=0, atol=1e-12)
        assert np.array_equal(t[best < 0], r[best < 0])


@pytest.mark.parametrize("seed", range(6))
def test_pruned_crossing_test_equals_the_full_one(seed):
    r, valid, segs, lx, ly = _scene(seed, 6)
    out = []
    for bg in (BG, K.NO_BG):
        t = np.empty(N)
        sg = np.empty(N, dtype=np.int64)
        e = np.empty((N, 2))
        k = K._cross(r, valid, U, lx, ly, segs, 0.05, 3, True, bg, t, sg, e)
        out.append((k, t, sg, e))
    best, tb = _crossings(r, valid, segs, lx, ly, 0.05)
    for k, t, sg, _e in out:
        assert np.array_equal(sg, best) and k == int((best >= 0).sum())
        assert np.allclose(t[best >= 0], tb[best >= 0], rtol=0, atol=1e-12)
        assert np.all(np.isnan(t[best < 0]))
    assert np.array_equal(out[0][3], out[1][3], equal_nan=True)


@pytest.mark.parametrize("seed", range(4))
def test_surface_hits_match_the_reference(seed):
    r, valid, segs, lx, ly = _scene(seed)
    rng = np.random.default_rng(seed + 100)
    # returns on the segments for some beams: a wall there
    best, tb = _crossings(r, valid, segs, lx, ly, 0.0, inf_invalid=False)
    on = (best >= 0) & (rng.uniform(size=N) < 0.5)
    r = np.where(on, tb + rng.normal(0, 0.01, N), r)
    valid = np.isfinite(r)
    for bg in (BG, K.NO_BG):
        surf = np.empty(4, dtype=np.int64)
        thru = np.empty(4, dtype=np.int64)
        K.surface_hits(r, valid, U, lx, ly, segs, 0.05, 0.2, 0.99, 0.1, bg, surf, thru)
        best, tb = _crossings(r, valid, segs, lx, ly, 0.0, vmin=0.1, inf_invalid=False)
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


@pytest.mark.parametrize("seed", range(4))
def test_zone_beams_pruned_equal_the_full_scan(seed):
    r, valid, segs, lx, ly = _scene(seed)
    res = []
    for bg in (BG, K.NO_BG):
        o = [np.empty(N, np.int64), np.empty(N), np.empty(N), np.empty(N, np.int64),
             np.empty((N, 2)), np.empty((N, 2))]
        m = K.zone_beams(r, valid, U, lx, ly, segs[0], 1.0, seed % 2 == 0, 0.08, 0.17, 0.999,
                         segs[1:], -1, 3, bg, *o)
        res.append((m, [a[:m] for a in o]))
    assert res[0][0] == res[1][0]
    for a, b in zip(res[0][1], res[1][1]):
        assert np.array_equal(a[np.isfinite(a)] if a.dtype.kind == "f" else a,
                              b[np.isfinite(b)] if b.dtype.kind == "f" else b)


def test_robust_end_and_its_kept_sorted_version_match_the_reference():
    rng = np.random.default_rng(3)
    keep = 40
    q = np.zeros((keep, 3))
    p = np.zeros((keep, 3))
    oq = np.zeros(keep, dtype=np.int64)
    op = np.zeros(keep, dtype=np.int64)
    nq = n_p = sq = sp = 0
    pos_q = pos_p = 0
    for step in range(300):
        # a ring buffer of end observations, and a line that turns a little
        for _ in range(rng.integers(0, 3)):
            q[pos_q] = (rng.normal(1.0, 0.05), rng.normal(0, 0.02), rng.uniform(0, 2500))
            pos_q, nq = (pos_q + 1) % keep, min(nq + 1, keep)
        for _ in range(rng.integers(0, 3)):
            p[pos_p] = (np.round(rng.normal(1.03, 0.05), rng.integers(1, 4)),
                        rng.normal(0, 0.02), rng.uniform(0, 2500))
            pos_p, n_p = (pos_p + 1) % keep, min(n_p + 1, keep)
        a = 0.02 * math.sin(step / 20.0)
        tx, ty = math.cos(a), math.sin(a)
        sign = 1.0 if step % 2 else -1.0
        if step % 2 == 0:  # the kept order is per sign (a side of a track); reset for the other
            sq = sp = 0
        args = (tx, ty, sign, 0.5, 3, 0.1, 2000.0, 0.25)
        ref = robust_end_ref(q[:nq], p[:n_p], *args)
        assert K.robust_end(q[:nq].copy(), p[:n_p].copy(), *args) == pytest.approx(ref, abs=1e-12)
        got = K.robust_end_ordered(q[:nq], oq, sq, p[:n_p], op, sp, *args)
        sq, sp = nq, n_p
        assert got == pytest.approx(ref, abs=1e-12)


def test_sort_projections_keeps_a_permutation_sorted():
    rng = np.random.default_rng(1)
    pts = rng.normal(0, 1, (50, 3))
    order = np.zeros(50, dtype=np.int64)
    vals = np.empty(50)
    n_prev = 0
    for n in (10, 10, 30, 50, 50):
        pts[:n, :2] += rng.normal(0, 0.01, (n, 2))
        K.sort_projections(pts[:n], order, n_prev, 0.6, 0.8, -1.0, vals)
        n_prev = n
        ref = np.sort(-1.0 * (0.6 * pts[:n, 0] + 0.8 * pts[:n, 1]))
        assert np.array_equal(vals[:n], ref)
        assert sorted(order[:n].tolist()) == list(range(n))


def _room_scan(seed):
    from conftest import Room

    room = Room(noise=0.005, seed=seed)
    rng = np.random.default_rng(seed)
    pose = (rng.uniform(-1.5, 1.5), rng.uniform(-1.0, 1.0), rng.uniform(-math.pi, math.pi))
    r, b, mb = room.scan(pose)
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    mirror = (np.array([[-1.0, 3.0], [1.0, 3.0]]) - [x, y]) @ np.array([[c, -s], [s, c]])
    return r, np.isfinite(r) & (r >= 0.05), np.ascontiguousarray(mirror.reshape(1, 4))


@pytest.mark.parametrize("seed", range(5))
def test_sighting_gap_search_is_the_filtered_full_search(seed):
    r, valid, seg = _room_scan(seed)
    xq = np.empty(N, dtype=np.int64)
    xt = np.empty(N)
    K.explain_beams(r, valid, U, 0.0, 0.0, seg, np.ones(1, bool), 0.08, BG, xq, xt)
    pref = np.zeros((2, 2 * N + 1), dtype=np.int64)
    ku = np.arange(2 * N) % N
    pref[1, 1:] = np.cumsum(valid[ku])
    pref[0, 1:] = np.cumsum(valid[ku] & (xq[ku] == 0))
    args = (1.5, 0.05, 0.2, math.cos(math.radians(80)), N // 2, True, 64)
    full = np.empty((64, 2), dtype=np.int64)
    nf = K.find_gaps(r, valid, U, 0.0, 0.0, *args[:-1], 64, full)
    got = np.empty((64, 2), dtype=np.int64)
    ng = K._find_gaps(r, valid, U, 0.0, 0.0, *args[:-1], 64, got, xq, pref)
    keep = []
    for i, ju in full[:nf]:
        inner = np.arange(i + 1, ju) % N
        m = valid[inner].sum()
        share = (valid[inner] & (xq[inner] == 0)).sum()
        if (xq[i] < 0 or xq[ju % N] < 0) and m > 0 and share >= 0.6 * m:
            keep.append((i, ju))
    assert [tuple(x) for x in got[:ng]] == keep


def test_padded_neighbour_search_gives_the_plain_icp():
    for seed in range(4):
        r, valid, seg = _room_scan(seed)
        sx = np.where(valid, r * U[:, 0], 0.0)
        sy = np.where(valid, r * U[:, 1], 0.0)
        normals = np.empty((N, 2))
        K.scan_normals(sx, sy, valid, True, 0.3, normals)
        rng = np.random.default_rng(seed)
        sel = np.flatnonzero(valid)[::4]
        src = np.ascontiguousarray(np.column_stack([sx[sel], sy[sel]])
                                   + rng.normal(0, 0.05, (sel.size, 2)))
        use = valid.copy()
        use[rng.integers(0, N, 30)] = False
        args = (0.15, -0.05, B[0], B[1] - B[0], True, 6, 0.3, 6)
        fast = K.icp_2d(src, sx, sy, normals, use, *args)
        plain = K._icp(src, sx, sy, normals, use, np.empty((1, 2)), *args)
        assert fast[3] == plain[3] and np.allclose(fast[:3], plain[:3], rtol=0, atol=1e-12)


def _measure_ref(r, u, lx, ly, pose, cov, i, ju, line, d, sa, sr, f):
    """The measurement of pipeline._measurement, in plain Python (geometry.to_map)."""
    n = r.size
    j = ju % n
    pi = np.array([lx, ly]) + r[i] * u[i]
    pj = np.array([lx, ly]) + r[j] * u[j]
    alpha, rho = math.atan2(line[1], line[0]), line[2]
    nrm = np.array([math.cos(alpha), math.sin(alpha)])
    cl = rho - nrm @ [lx, ly]

    def crossing(k, fallback):
        den = nrm @ u[k]
        t = cl / den if abs(den) > 1e-9 else -1.0
        return np.array([lx, ly]) + t * u[k] if t > 0 and math.isfinite(t) else fallback

    qa, qb = crossing((i + 1) % n, pi), crossing((ju - 1) % n, pj)
    if np.all(np.isfinite(d)):
        sig = np.diag([sa ** 2 + d[2] ** 2, sr ** 2 + d[0] ** 2 + d[1] ** 2])
    else:
        sig = np.diag([(f * sa) ** 2, (f * sr) ** 2])
    ag, rg, sg = to_map(alpha, rho, sig, pose, cov)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    R = np.array([[c, -s], [s, c]])
    pts = [pose[:2] + R @ p for p in (qa, qb, pi, pj)]

    def weight(q):
        rng_ = np.hypot(*(q - [lx, ly]))
        cos = abs(nrm @ (q - [lx, ly])) / rng_
        a = rng_ * 0.0175 / max(cos, 0.1)
        return 1.0 / (0.02 ** 2 + a * a)

    return [ag, rg, sg[0, 0], sg[0, 1], sg[1, 1], *np.concatenate(pts), weight(qa),
            weight(qb)]


@pytest.mark.parametrize("seed", range(5))
def test_measurement_row_matches_the_reference(seed):
    rng = np.random.default_rng(seed)
    r = rng.uniform(1.0, 6.0, N)
    pose = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-3, 3)])
    a = rng.normal(0, 0.01, (3, 3))
    cov = a @ a.T + np.diag([1e-4, 1e-4, 1e-5])
    par = np.zeros(len(PL.PAR))
    par[PL.PAR.index("sigma_alpha")] = math.radians(3.0)
    par[PL.PAR.index("sigma_rho")] = 0.2
    par[PL.PAR.index("no_icp_factor")] = 2.0
    i = int(rng.integers(0, N - 40))
    ju = i + int(rng.integers(5, 40))
    phi = B[(i + ju) // 2] + rng.normal(0, 0.3)
    line = np.array([math.cos(phi), math.sin(phi), rng.uniform(0.5, 3.0)])
    for d in (rng.normal(0, 0.05, 3), np.full(3, np.nan)):
        row = np.zeros(len(PL.MEAS))
        PL._measurement(r, U, 0.15, 0.0, pose, cov, par, i, ju, line, d, row)
        ref = _measure_ref(r, U, 0.15, 0.0, pose, cov, i, ju, line, d, math.radians(3.0), 0.2,
                           2.0)
        assert np.allclose(row[2:17], ref, rtol=1e-9, atol=1e-9)
        assert row[18] == 1.0


def test_scan_inputs_and_clean_scores():
    rng = np.random.default_rng(0)
    r = rng.uniform(-1, 13, N)
    r[::7] = np.nan
    r[::11] = np.inf
    valid = np.empty(N, dtype=np.bool_)
    pose, cov, lxy = np.zeros(3), np.eye(3), np.zeros(2)
    same, fin, nv = K.scan_inputs(r, B, B.copy(), pose, cov, lxy, 0.05, 12.0, valid)
    ref = np.isfinite(r) & (r >= 0.05) & (r < 12.0)
    assert same and fin and nv == ref.sum() and np.array_equal(valid, ref)
    bad = cov.copy()
    bad[1, 2] = np.nan
    assert not K.scan_inputs(r, B, np.empty(0), pose, bad, lxy, 0.05, 0.0, valid)[1]
    assert not K.scan_inputs(r, B, B[::-1].copy(), pose, cov, lxy, 0.05, 0.0, valid)[0]
    sc = np.array([0.5, -1.0, 2.0, np.nan, np.inf, 1.0])
    assert np.array_equal(K.clean_scores(sc), np.where(np.isfinite(sc), np.clip(sc, 0, 1), 0))


@pytest.mark.parametrize("drop", [False, True])
def test_fold_beams_is_the_crossing_test_then_the_grown_beams(drop):
    r, valid, segs, lx, ly = _scene(7)
    rng = np.random.default_rng(7)
    grow_t = np.where(rng.uniform(size=N) < 0.1, rng.uniform(0.5, 2.0, N), np.nan)
    grow_end = rng.normal(0, 1, (N, 2))
    out = np.empty(N)
    folded = np.empty(N, dtype=np.bool_)
    ends = np.empty((N, 2))
    nm = K.fold_beams(r, valid, U, lx, ly, segs, 0.05, 3, True, grow_t, grow_end, drop, BG,
                      out, folded, ends)
    t = np.empty(N)
    sg = np.empty(N, dtype=np.int64)
    e = np.empty((N, 2))
    K.cross_segments(r, valid, U, lx, ly, segs, 0.05, 3, True, t, sg, e)
    grown = (sg < 0) & np.isfinite(grow_t)
    ref_f = (sg >= 0) | grown
    ref_t = np.where(sg >= 0, t, grow_t)
    assert nm == ref_f.sum() and np.array_equal(folded, ref_f)
    exp = np.where(ref_f, np.nan if drop else ref_t, r)
    assert np.array_equal(out, exp, equal_nan=True)
    ref_e = np.where(grown[:, None], grow_end, e)
    assert np.array_equal(ends, ref_e, equal_nan=True)


def _grid_scores_ref(pts, index, lut, origin, res):
    """NumPy: the cell of each point (OccupancyMap.world_to_grid, floor), lut[index] there,
    lut[-1] off the map, for non-finite points or indices out of the table; clipped."""
    c, s = math.cos(origin[2]), math.sin(origin[2])
    dx, dy = pts[:, 0] - origin[0], pts[:, 1] - origin[1]
    with np.errstate(invalid="ignore"):
        gx = (c * dx + s * dy) / res
        gy = (-s * dx + c * dy) / res
        on = (gx >= 0) & (gy >= 0) & (gx < index.shape[1]) & (gy < index.shape[0])
    out = np.full(len(pts), lut[-1])
    q = index[gy[on].astype(np.int64), gx[on].astype(np.int64)]
    inside = (q >= 0) & (q < lut.size)
    out[np.flatnonzero(on)[inside]] = lut[q[inside]]
    return np.where(np.isfinite(out), np.clip(out, 0.0, 1.0), 0.0)


class _Grid:
    """A score object carrying its grid (duck-typed, as mcl.likelihood.GridScore)."""

    def __init__(self, index, lut, origin, res):
        self.grid_index, self.grid_lut, self.origin, self.resolution = index, lut, origin, res

    def __call__(self, pts):
        return _grid_scores_ref(np.asarray(pts, dtype=np.float64), self.grid_index,
                                self.grid_lut, self.origin, self.resolution)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grid_scores_is_the_lookup(seed):
    rng = np.random.default_rng(seed)
    h, w = rng.integers(5, 60, 2)
    lut = rng.uniform(-0.2, 1.2, 40)
    lut[3] = np.nan
    index = rng.integers(-2, 43, (h, w)).astype(np.int32)  # some out of the table
    origin = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi))
    res = float(rng.uniform(0.02, 0.2))
    pts = rng.uniform(-8, 8, (3000, 2))
    pts[::37] = np.nan
    pts[5::41, 1] = -np.inf
    g = K.score_grid(_Grid(index, lut, origin, res))
    assert g is not None
    out = np.empty(len(pts))
    K.grid_scores(pts, *g, out)
    assert np.array_equal(out, _grid_scores_ref(pts, index, lut, origin, res))
    assert np.all((out >= 0) & (out <= 1))


def test_score_grid_only_for_objects_carrying_one():
    assert K.score_grid(lambda p: np.ones(len(p))) is None
    good = _Grid(np.zeros((3, 4), np.int32), np.ones(2), (0.0, 0.0, 0.0), 0.1)
    assert K.score_grid(good) is not None
    for bad in (_Grid(np.zeros((3, 4)), np.ones(2), (0.0, 0.0, 0.0), 0.1),  # float index
                _Grid(np.zeros((3, 4), np.int32), np.ones(0), (0.0, 0.0, 0.0), 0.1),
                _Grid(np.zeros((3, 4), np.int32), np.ones(2), (0.0, 0.0), 0.1),
                _Grid(np.zeros((3, 4), np.int32), np.ones(2), (0.0, 0.0, 0.0), 0.0)):
        assert K.score_grid(bad) is None


# -- the bearing lookup of the ICP: a polynomial atan2 with a proven fallback -------------

@njit
def _approx_many(y, x, out):
    for k in range(y.shape[0]):
        out[k] = K.atan2_approx(y[k], x[k])


@njit
def _index_many(px, py, lx, ly, b0, inc, out):
    for k in range(px.shape[0]):
        out[k] = K._bearing_index(px[k], py[k], lx, ly, b0, inc)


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
    assert K.ATAN_TOL >= 20 * 4e-8


def test_bearing_index_is_the_atan2_reference():
    """_bearing_index against the plain formula: round(((atan2 - b0) mod 2 pi) / inc) as the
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
                while rel < -K.TWO_PI:
                    rel += K.TWO_PI
                rel += K.TWO_PI
            else:
                while rel >= K.TWO_PI:
                    rel -= K.TWO_PI
            ref[q] = int(round(rel / abs(inc)))
        assert np.array_equal(got, ref)


# -- the surface from this scan's measured lines (MirrorStage, surface_from 'scan') ----------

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
    s, t = _crossings(r, valid, ext, lx, ly, 0.0)
    for k in np.flatnonzero(folded):
        if s[k] >= 0 and abs(t[k] - near[k]) <= match:
            res[k] = t[k]
    return res


@pytest.mark.parametrize("seed", range(4))
def test_surface_from_segments_matches_reference(seed):
    r, valid, segs, lx, ly = _scene(seed, n_segs=3)
    rng = np.random.default_rng(50 + seed)
    # the first crossings: of the segments themselves, jittered for some beams (another
    # mirror first), on a random share of the beams
    s0, t0 = _crossings(r, valid, segs, lx, ly, 0.0)
    folded = (s0 >= 0) & (rng.uniform(size=N) < 0.8)
    out = np.where(folded, t0 + rng.choice([0.0, 0.0, 0.05, 0.3], N), r)
    measured = np.ascontiguousarray(segs[: 1 + seed % 3] * 1.0)
    measured[:, :2] += rng.normal(0, 0.01, (measured.shape[0], 2))
    for reach, match in ((0.5, 0.1), (0.0, 0.02), (10.0, 0.1)):
        got = out.copy()
        kept = K.surface_from_segments(r, valid, U, lx, ly, measured, reach, match, BG, got,
                                       folded)
        ref = _surface_from_segments_ref(r, valid, measured, lx, ly, reach, match, out,
                                         folded)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
        assert kept == int(np.sum(folded & np.isfinite(ref)))
        assert np.array_equal(got[~folded], out[~folded])
    empty = out.copy()
    assert K.surface_from_segments(r, valid, U, lx, ly, np.empty((0, 4)), 0.5, 0.1, BG, empty,
                                   folded) == 0
    assert np.all(np.isnan(empty[folded]))
