"""mirror_pre.endpoints (method step 5): a track's robust ends against the NumPy reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference import robust_end_ref

from mirror_pre.endpoints import (
    EndOptions,
    EndSightings,
    robust_end,
    robust_end_ordered,
    sort_projections,
)


def test_robust_end_balances_inner_and_outer_sightings():
    rng = np.random.default_rng(0)
    e = 2.0
    q = np.column_stack([e - rng.uniform(0, 0.1, 60) + rng.normal(0, 0.01, 60), np.zeros(60),
                         np.full(60, 100.0)])
    p = np.column_stack([e + rng.uniform(0, 0.1, 60) + rng.normal(0, 0.01, 60), np.zeros(60),
                         np.full(60, 100.0)])
    q[0, 0] = 2.5  # a stray sighting far beyond the end
    opt = EndOptions(3, 0.1, 96.0, 0.25)
    got = robust_end(np.ascontiguousarray(q), np.ascontiguousarray(p), (1.0, 0.0, 1.0), 0.0,
                     opt)
    assert got == pytest.approx(e, abs=0.02)
    only_inner = robust_end(np.ascontiguousarray(q), np.empty((0, 3)), (1.0, 0.0, 1.0), 0.0,
                            opt)
    assert e - 0.05 < only_inner < e + 0.05  # the 3rd most extreme: the stray one is ignored



def test_a_lone_stray_and_a_lone_outer_point_do_not_balance_half_way_out():
    """intel_corridor's slice: the inner sightings end at 3.59 but one stray at 3.79, the one
    outer point at 3.55; the balance alone put the end half way to the stray (3.69, 0.14 m
    out); the end stays at the k-th inner extreme."""
    q = np.array([[v, 0.0, 5.0] for v in (3.2, 3.4, 3.5, 3.54, 3.56, 3.57, 3.59, 3.79)])
    p = np.array([[3.551, 0.0, 2.0]])
    opt = EndOptions(3, 0.1, 1.0, 0.25)
    got = robust_end(q, p, (1.0, 0.0, 1.0), 0.0, opt)
    assert got == pytest.approx(3.57)
    assert got == pytest.approx(robust_end_ref(q, p, 1.0, 0.0, 1.0, 0.0, 3, 0.1, 1.0, 0.25))
    # an outer point beyond the stray: the balance holds (between 3.79 and 3.83)
    p2 = np.array([[3.551, 0.0, 2.0], [3.83, 0.0, 2.0]])
    assert robust_end(q, p2, (1.0, 0.0, 1.0), 0.0, opt) > 3.6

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
        along, opt = (tx, ty, sign), EndOptions(3, 0.1, 2000.0, 0.25)
        ref = robust_end_ref(q[:nq], p[:n_p], *args)
        got = robust_end(q[:nq].copy(), p[:n_p].copy(), along, 0.5, opt)
        assert got == pytest.approx(ref, abs=1e-12)
        got = robust_end_ordered(EndSightings(q[:nq], oq, sq), EndSightings(p[:n_p], op, sp),
                                 along, 0.5, opt)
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
        sort_projections(EndSightings(pts[:n], order, n_prev), (0.6, 0.8, -1.0), vals)
        n_prev = n
        ref = np.sort(-1.0 * (0.6 * pts[:n, 0] + 0.8 * pts[:n, 1]))
        assert np.array_equal(vals[:n], ref)
        assert sorted(order[:n].tolist()) == list(range(n))
