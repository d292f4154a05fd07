"""Mirror or glass (mirror_pre.glass, issue 14 part 1): the pane-evidence kernel against a
NumPy reference on seeded scans, the decision and the glass-line memory, and the scenes with
glass mapped as walls (glass_front, glass_partitions: mullions, transmission 0.8, symmetric
layouts, people, mixed pixels): no mirror confirmed, no beam folded."""

from __future__ import annotations

import math

import numpy as np
import pytest
from kernel_inputs import U

from mirror_pre.bundles import glass_options, scan_bundle
from mirror_pre.glass import GlassLines, is_glass, pane_evidence

N = U.shape[0]


def reference(r, valid, lx, ly, seg, i, j, window, reach, band, deep, cos_n, cos_s, cos_g):
    """NumPy reference of pane_evidence (full-turn scan)."""
    a, b = np.array(seg[:2]), np.array(seg[2:])
    ln = np.linalg.norm(b - a)
    e = (b - a) / ln
    nrm = np.array([-e[1], e[0]])
    if j < i:
        j += N
    ks = np.arange(i - window, j + window + 1)
    lab = np.full(ks.size, -1)
    out = np.zeros(5)
    for q, ku in enumerate(ks):
        k = ku % N
        den = nrm @ U[k]
        ci = abs(den)
        if ci < cos_g or ci < 1e-9:
            continue
        t = (nrm @ (a - [lx, ly])) / den
        if not t > 0:
            continue
        s = e @ (np.array([lx, ly]) + t * U[k] - a)
        if s < -reach or s > ln + reach:
            continue
        dp = (r[k] - t) * ci
        lb = 2 if not valid[k] else 0 if dp < -band else 1 if dp <= band else 2 if dp >= deep \
            else -1
        if ci >= cos_n:
            out[3] += 1
            out[4] += lb == 2
        if ci >= cos_s:
            continue
        lab[q] = lb
        out[1] += lb == 1
        out[2] += lb == 2
    for q in range(1, ks.size - 1):
        out[0] += lab[q] == 1 and lab[q - 1] == 2 and lab[q + 1] == 2
    return out


def pane_scan(seed, transmission=0.8):
    """A pane y = 2 (x -3..3) in front of a room wall y = 4.5, walls x = +-5, seen from near
    the origin: each beam through the pane region returns from it with 1 - transmission,
    else from behind; 1 cm noise."""
    rng = np.random.default_rng(seed)
    lx, ly = rng.uniform(-0.2, 0.2, 2)
    r = np.full(N, np.inf)
    for k in range(N):
        dx, dy = U[k]
        best = np.inf
        if dy > 1e-9:
            t = (2.0 - ly) / dy
            if abs(lx + t * dx) <= 3.0 and rng.uniform() > transmission:
                best = t
            else:
                best = (4.5 - ly) / dy
        if abs(dx) > 1e-9:
            best = min(best, ((5.0 if dx > 0 else -5.0) - lx) / dx)
        if dy < -1e-9:
            best = min(best, (-3.0 - ly) / dy)
        r[k] = best + rng.normal(0, 0.01)
    valid = np.isfinite(r)
    return r, valid, float(lx), float(ly)


# the rule's options (the cues' ones do not matter to is_glass)
RULE = glass_options(8, 0.5, 0.06, 0.3, 1.0, 1.0, 0.0, 2, 0.04, 3, 0.5)


def kernel(r, valid, lx, ly, *args):
    sb = scan_bundle(N, U, -math.pi, 2 * math.pi / N, True, True, N // 2)
    sb.ranges[:] = np.where(valid, r, 0.0)
    sb.valid[:] = valid
    sb.laser[:] = (lx, ly)
    out = np.zeros(5)
    seg, i, j, *opt = args
    pane_evidence(sb.nb, np.ascontiguousarray(seg, dtype=np.float64), (i, j),
                  glass_options(*opt), out)
    return out


@pytest.mark.parametrize("seed", range(6))
def test_pane_evidence_matches_the_numpy_reference(seed):
    r, valid, lx, ly = pane_scan(seed, transmission=0.8 if seed % 2 else 0.0)
    rng = np.random.default_rng(100 + seed)
    seg = (-1.5 + rng.uniform(-0.2, 0.2), 2.0, 1.5, 2.0 + rng.uniform(-0.03, 0.03))
    i, j = 350 - seed, 20 + seed  # across the end of the scan (no pane there)
    if seed < 3:
        i, j = 240 + seed, 300 - seed  # bearings 60..120 deg: through the pane
    cos = [math.cos(math.radians(d)) for d in (1.0, 3.0, 80.0)]
    args = (seg, i, j, 8, 0.5, 0.06, 0.3, *cos)
    got = kernel(r, valid, lx, ly, *args)
    want = reference(r, valid, lx, ly, *args)
    np.testing.assert_array_equal(got, want)


def test_a_pane_shows_isolated_returns_a_mirror_none():
    cos = [math.cos(math.radians(d)) for d in (1.0, 3.0, 80.0)]
    seg = (-2.0, 2.0, 2.0, 2.0)
    glass = kernel(*pane_scan(1, 0.8), seg, 240, 300, 8, 0.5, 0.06, 0.3, *cos)
    assert glass[0] >= 2 and is_glass(glass, 0.0, RULE)
    # a mirror: every beam passes the line (its image lies behind it), but those near
    # normal incidence come back from the surface
    r, valid, lx, ly = pane_scan(1, 1.0)
    r = r.copy()
    near = np.abs(np.degrees(np.arccos(np.clip(U[:, 1], -1, 1)))) < 3.0
    r[near] = (2.0 - ly) / U[near, 1]
    mirror = kernel(r, valid, lx, ly, seg, 240, 300, 8, 0.5, 0.06, 0.3, *cos)
    assert mirror[0] == 0 and mirror[1] == 0 and mirror[3] >= 1 and mirror[4] == 0
    assert not is_glass(mirror, 0.9, RULE)
    # fully transparent: the beams near normal incidence pass, which no mirror does
    clear = kernel(*pane_scan(1, 1.0), seg, 240, 300, 8, 0.5, 0.06, 0.3, *cos)
    assert clear[4] == clear[3] >= 1
    assert is_glass(np.array([0, 0, 20, 3, 3.0]), 0.0, RULE)
    assert not is_glass(np.array([0, 0, 20, 4, 2.0]), 0.0, RULE)
    # one isolated pane return is enough only where the points as measured fit too
    one = np.array([1, 3, 9, 0, 0.0])
    assert is_glass(one, 0.8, RULE) and not is_glass(one, 0.2, RULE)


def test_glass_lines_remember_and_merge():
    g = GlassLines()
    g.add((0.0, 5.0), (1.0, 5.01))
    assert not g.covers((0.5, 5.0), (1.5, 5.0), min_scans=2)
    g.add((0.8, 5.02), (2.0, 5.0))
    assert len(g) == 1 and g.covers((0.5, 5.0), (1.5, 5.0), min_scans=2)
    assert g.to_list()[0]["p1"][0] == pytest.approx(0.0)
    assert g.to_list()[0]["p2"][0] == pytest.approx(2.0, abs=1e-3)  # projected on the line
    assert not g.covers((0.5, 5.5), (1.5, 5.5))  # parallel, 0.5 m off
    assert not g.covers((3.0, 4.0), (3.0, 6.0))  # across it
    assert not g.covers((3.0, 5.0), (4.0, 5.0))  # on the line, beyond its end


@pytest.fixture(scope="module")
def glass_runs():
    import conftest as C

    out = {}
    for name in ("glass_front", "glass_partitions"):
        scene, omap, sim = C.simulate_scene(name)
        out[name] = (scene, sim, C.localize_run(omap, sim, True))
    return out


@pytest.mark.parametrize("name", ["glass_front", "glass_partitions"])
def test_glass_mapped_as_walls_is_never_a_mirror(glass_runs, name):
    scene, sim, run = glass_runs[name]
    assert scene.world.of("glass") and not scene.world.of("mirror")
    assert scene.world.of("glass")[0].transmission == 0.8
    s = run.stage.summary()
    assert s["n_confirmed"] == 0, s["mirrors"]
    assert int(run.folded.sum()) == 0
    assert s["glass_lines"], "the glass cues were not seen at all"
    assert run.fail_share == 0.0 and run.ate_m < 0.03
