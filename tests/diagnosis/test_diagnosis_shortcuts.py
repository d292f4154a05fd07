"""The diagnosis's shortcuts give what the long way gives: a range-bias state's simulation
rescaled from one cast of its geometry (Context.simulate), the per-scan pose corrections with
their normal equations formed once per weights (ScanPart), the mixed-pixel density over all
Gauss-Hermite nodes at once, the drop log-likelihood, the in-place EM of the hit mixture."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mcl.diagnosis.clutter import mixed_pixels as mp
from mcl.diagnosis.model import Context, ScanPart, fit_mixture, scan_part
from mcl.diagnosis.raydrop import drop_loglik
from mcl.diagnosis.residuals import MapCaster, SimState, make_observations, simulate
from mcl.maps import load_map

CONTROL_MAP = Path(__file__).resolve().parents[2] / "maps" / "control.yaml"


@pytest.fixture(scope="module")
def corridor():
    """12 scans of 90 beams along the control corridor, range_max short enough (4 m) that a
    range scale moves returns across it."""
    omap = load_map(CONTROL_MAP)
    t = np.arange(12) * 0.1
    traj = np.column_stack([1.0 + 0.5 * t, 1.2 + 0.05 * np.sin(t), 0.3 * np.sin(2 * t)])
    bearings = np.linspace(-math.pi, math.pi, 90, endpoint=False)
    ranges = np.full((12, 90), 2.0)
    obs = make_observations(t, ranges, bearings, (0.1, 0.0, 0.0), 0.05, 4.0, t, traj)
    return obs, MapCaster(omap)


def _same(a: dict, b: dict) -> None:
    assert set(a) >= set(b) - {"gain"}
    for k, v in b.items():
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(v), err_msg=k)


@pytest.mark.parametrize("scale,offset", [(1.0, 0.02), (1.05, -0.01), (0.93, 0.0), (0.95, 0.3)])
def test_range_bias_simulation_from_the_geometry_cast(corridor, scale, offset):
    obs, caster = corridor
    ctx = Context(obs, caster, n_folds=2)
    idx = np.arange(1, 11)
    for geo in (SimState(), SimState(mount_offset=(0.02, -0.01, 0.01), delay_s=0.01)):
        st = geo.copy(scale=scale, offset_m=offset)
        got = ctx.simulate(st, idx)
        want = simulate(obs, caster, st, idx)
        _same(got, want)
        # returns beyond the shorter cast exist in this scene (the test would be void else)
        z_far = simulate(obs, caster, geo.copy(scale=0.9), idx)["z_geom"]
        assert (np.isfinite(z_far) & ~np.isfinite(want["z_geom"])).any() or scale <= 1.0
        # and the simulation of a subset of those scans is the same rows
        _same(ctx.simulate(st, idx[2:5]), simulate(obs, caster, st, idx[2:5]))


def _scan_part_reference(y, scan, jac, w, n):
    """Per scan, weighted least squares of y on jac (3 columns) over its beams, when their
    weights sum to at least 30 (the NumPy long way)."""
    out = np.zeros(y.size)
    k = 0
    for i in range(n):
        m = scan == i
        if w[m].sum() < 30:
            continue
        sw = np.sqrt(w[m])
        d, *_ = np.linalg.lstsq(jac[m] * sw[:, None], y[m] * sw, rcond=None)
        out[m] = jac[m] @ d
        k += 1
    return out, k


def test_scan_part_is_per_scan_least_squares():
    rng = np.random.default_rng(3)
    n = 7
    scan = np.sort(rng.integers(0, n, 900))
    jac = rng.standard_normal((900, 3))
    y = jac @ np.array([0.01, -0.02, 0.003]) + 0.001 * rng.standard_normal(900)
    w = (rng.random(900) < 0.9).astype(np.float64)
    w[scan == 2] = 0.0  # a scan without inliers: no correction
    got, k = scan_part(y, scan, jac, w, n)
    want, kw = _scan_part_reference(y, scan, jac, w, n)
    assert k == kw == n - 1
    np.testing.assert_allclose(got, want, atol=1e-10)
    part = ScanPart(scan, jac, n)
    for yy in (y, 2 * y, y - 0.01):  # the cached normal equations, same weights
        np.testing.assert_array_equal(part(yy, w)[0], scan_part(yy, scan, jac, w, n)[0])
    w2 = w.copy()
    w2[:50] = 0.0  # new weights: new equations
    np.testing.assert_array_equal(part(y, w2)[0], scan_part(y, scan, jac, w2, n)[0])


def test_mixed_pixel_density_over_the_nodes():
    rng = np.random.default_rng(4)
    n = 300
    e = mp.EdgeBeams(np.zeros(n, np.int64), rng.uniform(1, 4, n), rng.uniform(1, 2, n),
                     rng.uniform(2.5, 4, n), np.full(n, 1.0), rng.uniform(0, 0.01, n),
                     np.where(rng.random(n) < 0.5, -1.0, 1.0), rng.uniform(0, 1, n),
                     rng.uniform(0, 1, n), 0.0087, 30.0)
    th = np.array([0.01, math.log(0.004), math.log(0.01), math.log(0.02), 2.0])
    for w in (0.0, 0.003):
        deff, sa, sc, so = mp._mp_parts(th, e, w)
        p, z, b = np.zeros(n), np.zeros(n), np.zeros(n)
        for g, om in zip(mp._GH_X, mp._GH_W):  # one node at a time
            q = mp.mixed_fraction(deff + sa * g, w)
            zq, sb = e.zc + (e.zo - e.zc) * q, sc + (so - sc) * q
            p += om * np.exp(-0.5 * ((e.zr - zq) / sb) ** 2) / (sb * mp.SQ2PI)
            z += om * zq
            b += om * ((q > 0) & (q < 1))
        np.testing.assert_allclose(mp.mp_density(th, e, w), p, rtol=1e-13)
        np.testing.assert_allclose(mp.mp_expected(th, e, w), z, rtol=1e-13)
        np.testing.assert_allclose(mp.mp_between(th, e, w), b, rtol=1e-13)


def test_drop_loglik_and_hit_mixture():
    rng = np.random.default_rng(5)
    p = rng.uniform(1e-4, 0.5, 1000)
    y = rng.random(1000) < p
    assert drop_loglik(y, p) == pytest.approx(
        float(np.where(y, np.log(p), np.log1p(-p)).sum()), rel=1e-13)
    r = np.concatenate([0.02 * rng.standard_normal(2000), rng.uniform(-5, 5, 200), [np.nan] * 30])
    w, s = fit_mixture(r, 30.0)
    # the EM written out
    fin = r[np.isfinite(r)]
    ww, ss = 0.9, max(1.4826 * float(np.median(np.abs(fin))), 1e-3)
    for _ in range(8):
        g = ww * np.exp(-0.5 * (fin / ss) ** 2) / (ss * math.sqrt(2 * math.pi))
        resp = g / (g + (1 - ww) / 30.0)
        ss = max(math.sqrt(float((resp * fin ** 2).sum() / max(resp.sum(), 1e-9))), 1e-3)
        ww = float(np.clip(resp.sum() / r.size, 0.05, 0.999))
    assert (w, s) == pytest.approx((ww, ss), rel=1e-12)
    assert abs(s - 0.02) < 0.002
