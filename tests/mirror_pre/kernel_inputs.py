"""Seeded inputs for the kernel tests (tests/mirror_pre/test_mirror_*.py): a full-turn
360-beam scan geometry, random scenes of ranges and segments, a room with a mirror, and the
bundles (mirror_pre.bundles) the stage's kernels take, built from plain arrays."""

from __future__ import annotations

import math

import numpy as np

from mirror_pre.bundles import Bundle, options_bundles, scan_bundle
from mirror_pre.options import MirrorOptions

N = 360
B = np.linspace(-math.pi, math.pi, N, endpoint=False)
U = np.ascontiguousarray(np.column_stack([np.cos(B), np.sin(B)]))
BG = np.array([B[0], B[1] - B[0], 1.0])  # a full-turn uniform scan


def unit(b):
    """Unit beam directions (n, 2) of bearings b."""
    return np.ascontiguousarray(np.column_stack([np.cos(b), np.sin(b)]))


def scene(seed, n_segs=4):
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


def crossings_ref(r, valid, segs, lx, ly, tol, use=None, vmin=0.0, inf_invalid=True):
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


def room_scan(seed):
    """A scan of conftest's mirror room from a random pose: (ranges, valid, the mirror
    segment in the robot frame (1, 4))."""
    from conftest import Room

    room = Room(noise=0.005, seed=seed)
    rng = np.random.default_rng(seed)
    pose = (rng.uniform(-1.5, 1.5), rng.uniform(-1.0, 1.0), rng.uniform(-math.pi, math.pi))
    r, b, mb = room.scan(pose)
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    mirror = (np.array([[-1.0, 3.0], [1.0, 3.0]]) - [x, y]) @ np.array([[c, -s], [s, c]])
    return r, np.isfinite(r) & (r >= 0.05), np.ascontiguousarray(mirror.reshape(1, 4))


def scan_of(r, b=B, laser=(0.0, 0.0), pose=(0.0, 0.0, 0.0), cov=None, valid=None,
            max_span=None, min_range=0.05) -> Bundle:
    """The scan bundle (bundles.scan_bundle) of ranges r at bearings b, filled as the stage
    fills it (valid: finite and >= min_range unless given; the geometry of b)."""
    r = np.asarray(r, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    n = r.size
    inc = float(b[1] - b[0])
    uniform = bool(np.allclose(np.diff(b), inc, rtol=0, atol=1e-6 * max(1.0, abs(inc))))
    circular = uniform and abs(inc) * n >= 2.0 * math.pi - 1.5 * abs(inc)
    sb = scan_bundle(n, unit(b), float(b[0]), inc, circular, uniform,
                     n // 2 if max_span is None else max_span)
    sb.ranges[:] = r
    sb.valid[:] = (np.isfinite(r) & (r >= min_range)) if valid is None else valid
    sb.laser[:] = laser
    sb.pose[:] = pose
    sb.cov[:] = np.eye(3) * 1e-4 if cov is None else cov
    return sb


def step_options(**options) -> dict:
    """The per-step option bundles (bundles.options_bundles) of MirrorOptions(**options)."""
    return options_bundles(MirrorOptions(**options))


def scan_along(r, valid, u, circular=True, max_span=None, laser=(0.0, 0.0)) -> Bundle:
    """A bundles.Scan of ranges r, returned beams valid and unit directions u, full turn or
    not as ``circular`` says (the laser at ``laser``; gaps up to max_span beams, default half
    the scan)."""
    n = r.size
    sb = scan_bundle(n, np.ascontiguousarray(u, dtype=np.float64), 0.0, 0.0, bool(circular),
                     False, n // 2 if max_span is None else int(max_span))
    sb.ranges[:] = r
    sb.valid[:] = valid
    sb.laser[:] = laser
    return sb


def gap_opts(max_checks=8, **options):
    """bundles.GapOptions of MirrorOptions(**options) (the paper's d = 1.5 m by default)."""
    from mirror_pre.bundles import gap_options

    return gap_options(MirrorOptions(**options), max_checks)


def gaps_of(r, b, circular=True, max_checks=8):
    """gaps.find_gaps of a scan with the paper's d = 1.5 m: (candidates (K, 2), valid)."""
    from mirror_pre.gaps import find_gaps

    v = np.isfinite(r) & (r >= 0.05)
    out = np.empty((64, 2), dtype=np.int64)
    sb = scan_along(r, v, unit(b), circular)
    n = find_gaps(sb.nb, gap_opts(max_checks).nb, out)
    return out[:n].copy(), v


def mirror_gap(gaps, mirror_beam, n):
    """The candidate that best matches the true mirror beams (covered minus others inside)."""
    best, cover, score = None, 0, 0
    for i, ju in gaps:
        inner = np.arange(i + 1, ju) % n
        c = int(mirror_beam[inner].sum())
        if c - int((~mirror_beam[inner]).sum()) > score:
            best, cover, score = (int(i), int(ju)), c, c - int((~mirror_beam[inner]).sum())
    return best, cover


def fit_line(r, valid, u, i, ju, w, tol, seg_tol, circular):
    """gaps.fit_gap_line from the laser at the origin, its scratch allocated here."""
    from mirror_pre.gaps import fit_gap_line, line_fit_scratch

    sb = scan_along(np.asarray(r, dtype=np.float64), valid, u, circular)
    opt = gap_opts(line_fit_beams=w, line_fit_tol=tol, segment_tol=seg_tol)
    return fit_gap_line(sb.nb, i, ju, opt.nb, line_fit_scratch(w))


def reflections(cap: int, n_candidates: int = 64) -> Bundle:
    """An empty bundles.Reflections for up to cap points."""
    from mirror_pre.bundles import reflections_bundle

    return reflections_bundle(cap, n_candidates)
