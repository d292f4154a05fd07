"""mirror_pre.gaps (method step 1): the gap search, the line from the wall beside a gap, the
sighting filter with tracks in view, and a scan's candidates, against references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from kernel_inputs import (
    BG,
    N,
    U,
    fit_line,
    gap_opts,
    gaps_of,
    mirror_gap,
    room_scan,
    scan_along,
    unit,
)

from mirror_pre.crossings import Beams, explain_beams
from mirror_pre.gaps import find_gaps, find_gaps_filtered


def test_gap_search_finds_the_mirror(room):
    r, b, mb = room.scan((0.0, 0.0, 0.0))
    gaps, _ = gaps_of(r, b)
    best, cover = mirror_gap(gaps, mb, r.size)
    assert best is not None and cover >= 0.9 * mb.sum()


def test_no_return_beams_inside_a_gap_do_not_break_it(room):
    r, b, mb = room.scan((0.0, 0.0, 0.0))
    idx = np.flatnonzero(mb)
    r[idx[2:-2:2]] = np.inf  # every other beam inside returns nothing
    r[idx[5]] = np.nan
    gaps, _ = gaps_of(r, b)
    best, cover = mirror_gap(gaps, mb, r.size)
    assert best is not None and cover >= 0.9 * mb.sum()


def test_gap_across_the_ends_of_a_full_turn_scan(room):
    """The mirror straddles beam 0 of a 360-degree scan: the gap wraps around."""
    r, b, mb = room.scan((0.0, 0.0, -math.pi / 2))  # facing down: the mirror behind
    n = r.size
    assert mb[0] or mb[-1]
    gaps, _ = gaps_of(r, b, circular=True)
    best, cover = mirror_gap(gaps, mb, n)
    assert best is not None and best[1] >= n  # j unwrapped past the end
    assert cover >= 0.9 * mb.sum()


def test_gap_cut_by_the_end_of_a_partial_scan_is_harmless():
    from conftest import Room

    room = Room(n=271, fov=math.radians(270))
    # the mirror at the edge of the field of view: its gap runs off the scan
    r, b, mb = room.scan((0.0, 0.0, math.pi / 2 + math.radians(120)))
    gaps, v = gaps_of(r, b, circular=False)
    assert np.all(gaps[:, 1] < r.size) and np.all(gaps[:, 0] >= 0)


def test_all_no_return_and_empty_inputs():
    b = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    for fill in (np.inf, np.nan, 0.0):
        gaps, _ = gaps_of(np.full(360, fill), b)
        assert len(gaps) == 0


def test_edge_on_mirror_is_not_a_candidate():
    """Points along one ray (a mirror seen edge-on, endpoints collinear with the laser)."""
    n = 90
    b = np.linspace(-0.5, 0.5, n)
    r = np.full(n, 3.0)
    r[40:50] = 9.0
    r[50] = 3.0
    b[39], b[50] = 0.0, 0.0  # two beams along the same ray: coincident directions
    gaps, _ = gaps_of(r, b, circular=False)
    v = np.isfinite(r) & (r >= 0.05)
    for i, ju in gaps:
        nx, ny, c, k = fit_line(r, v, unit(b), int(i), int(ju), 3, 0.03, 0.05,
                                      False)
        assert np.all(np.isfinite([nx, ny, c]))


def test_line_fit_uses_the_wall_beside_the_mirror(room):
    r, b, mb = room.scan((0.0, 0.0, 0.0))
    gaps, v = gaps_of(r, b)
    (i, ju), _ = mirror_gap(gaps, mb, r.size)
    nx, ny, c, k = fit_line(r, v, unit(b), i, ju, 5, 0.03, 0.05, True)
    assert k >= 3
    assert abs(abs(ny) - 1.0) < 1e-3 and abs(abs(c) - 3.0) < 0.01


@pytest.mark.parametrize("seed", range(5))
def test_sighting_gap_search_is_the_filtered_full_search(seed):
    r, valid, seg = room_scan(seed)
    xq = np.empty(N, dtype=np.int64)
    xt = np.empty(N)
    explain_beams(Beams(r, valid, U, 0.0, 0.0), seg, np.ones(1, bool), 0.08, BG, xq, xt)
    pref = np.zeros((2, 2 * N + 1), dtype=np.int64)
    ku = np.arange(2 * N) % N
    pref[1, 1:] = np.cumsum(valid[ku])
    pref[0, 1:] = np.cumsum(valid[ku] & (xq[ku] == 0))
    sb, opt = scan_along(r, valid, U, True, N // 2), gap_opts(64)
    full = np.empty((64, 2), dtype=np.int64)
    nf = find_gaps(sb.nb, opt.nb, full)
    got = np.empty((64, 2), dtype=np.int64)
    ng = find_gaps_filtered(sb.nb, opt.nb, got, xq, pref)
    keep = []
    for i, ju in full[:nf]:
        inner = np.arange(i + 1, ju) % N
        m = valid[inner].sum()
        share = (valid[inner] & (xq[inner] == 0)).sum()
        if (xq[i] < 0 or xq[ju % N] < 0) and m > 0 and share >= 0.6 * m:
            keep.append((i, ju))
    assert [tuple(x) for x in got[:ng]] == keep
