"""Tests of mcl.beams: invalid beams are dropped before max_beams are chosen (nav2 strides over
the raw array first), limits and overrides, mount geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcl.beams import base_bearings, beam_stride_info, effective_limits, select_beams
from mcl.config import LaserConfig
from mcl.types import LaserMount, Scan

RMIN, RMAX = 0.1, 30.0


def _scan(ranges, angle_min=-2.35, inc=None, rmin=RMIN, rmax=RMAX):
    ranges = np.asarray(ranges, dtype=np.float32)
    inc = inc if inc is not None else math.radians(270.0) / max(len(ranges) - 1, 1)
    return Scan(0.0, ranges, angle_min, inc, rmin, rmax)


def _mixed_ranges(n, share_invalid, seed):
    """Valid readings in [0.5, 25) with a share replaced by every kind of invalid value."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.5, 25.0, n)
    bad = rng.random(n) < share_invalid
    kinds = np.array([np.nan, np.inf, -np.inf, 0.05, RMAX, RMAX + 5.0, -1.0, 0.0])
    r[bad] = kinds[rng.integers(len(kinds), size=bad.sum())]
    return r


def _valid_mask(r, rmin=RMIN, rmax=RMAX):
    r = np.asarray(r, dtype=np.float32).astype(np.float64)
    return np.isfinite(r) & (r >= rmin) & (r < rmax)


def ref_even_pick(n_valid, m):
    """m positions spread evenly over 0..n_valid-1, first and last included."""
    if n_valid <= m:
        return list(range(n_valid))
    return [round(k * (n_valid - 1) / (m - 1)) for k in range(m)] if m > 1 else [0]


def test_60_of_723_with_many_invalid_gives_60_valid_beams():
    r = _mixed_ranges(723, 0.6, seed=1)
    scan = _scan(r)
    valid = _valid_mask(r)
    assert 200 < valid.sum() < 400
    bs = select_beams(scan, scan.ranges, LaserMount(), LaserConfig(max_beams=60))
    assert bs.size == 60 and bs.n_valid == valid.sum() and bs.n_total == 723
    assert np.all(valid[bs.indices])
    assert np.all(np.diff(bs.indices) > 0)
    np.testing.assert_array_equal(bs.ranges, scan.ranges[bs.indices].astype(np.float64))
    # spread evenly over the valid beams, first and last included
    valid_idx = np.flatnonzero(valid)
    np.testing.assert_array_equal(bs.indices, valid_idx[ref_even_pick(valid.sum(), 60)])
    # nav2's stride over the raw array ((723 - 1) / (60 - 1) = 12) keeps far fewer
    nav2_pick = np.arange(0, 723, (723 - 1) // (60 - 1))
    assert valid[nav2_pick].sum() < 40


@pytest.mark.parametrize("m", [1, 2, 7, 60, 180])
@pytest.mark.parametrize("seed", range(3))
def test_even_choice_over_valid_beams(m, seed):
    r = _mixed_ranges(361, [0.0, 0.3, 0.9][seed], seed)
    scan = _scan(r)
    valid_idx = np.flatnonzero(_valid_mask(r))
    bs = select_beams(scan, scan.ranges, LaserMount(), LaserConfig(max_beams=m))
    assert bs.size == min(m, valid_idx.size)
    np.testing.assert_array_equal(bs.indices, valid_idx[ref_even_pick(valid_idx.size, m)])


def test_fewer_valid_beams_than_max_beams_gives_all():
    r = np.full(100, np.nan)
    r[[3, 17, 50, 99]] = [1.0, 2.0, 3.0, 4.0]
    scan = _scan(r)
    bs = select_beams(scan, scan.ranges, LaserMount(), LaserConfig(max_beams=60))
    np.testing.assert_array_equal(bs.indices, [3, 17, 50, 99])
    np.testing.assert_array_equal(bs.ranges, [1.0, 2.0, 3.0, 4.0])
    assert beam_stride_info(bs.n_total, bs.n_valid, 60) == \
        "only 4 of 100 beams valid (max_beams 60)"
    # a scan with fewer beams in total than max_beams
    scan = _scan([1.0, 2.0, 3.0])
    bs = select_beams(scan, scan.ranges, LaserMount(), LaserConfig(max_beams=60),
                      keep_no_return=True)
    assert bs.size == 3
    bs = select_beams(scan, scan.ranges, LaserMount(), LaserConfig(max_beams=3))
    assert bs.size == 3 and beam_stride_info(3, 3, 3) == ""


def test_all_invalid_gives_an_empty_set():
    scan = _scan([np.nan, -np.inf, 0.01, -2.0, np.nan, 0.0])
    for keep in (False, True):
        bs = select_beams(scan, scan.ranges, LaserMount(), LaserConfig(), keep_no_return=keep)
        assert bs.size == 0 and bs.n_valid == 0
        assert bs.endpoints.shape == (0, 2) and bs.ranges.shape == (0,)
        assert bs.bearings.shape == (0,)
    scan = _scan([np.inf, RMAX, 40.0])
    assert select_beams(scan, scan.ranges, LaserMount(), LaserConfig()).size == 0


def test_keep_no_return_maps_inf_to_range_max_but_drops_nan():
    r = [1.0, np.inf, np.nan, -np.inf, RMAX, 45.0, 0.05, -1.0, 2.5]
    scan = _scan(r)
    bs = select_beams(scan, scan.ranges, LaserMount(), LaserConfig(), keep_no_return=True)
    np.testing.assert_array_equal(bs.indices, [0, 1, 4, 5, 8])
    np.testing.assert_array_equal(bs.ranges, [1.0, RMAX, RMAX, RMAX, 2.5])
    assert bs.range_max == RMAX
    # without it, only the finite in-range readings
    bs = select_beams(scan, scan.ranges, LaserMount(), LaserConfig())
    np.testing.assert_array_equal(bs.indices, [0, 8])
    # no-return beams at the effective (overridden) range_max
    bs = select_beams(scan, scan.ranges, LaserMount(), LaserConfig(laser_max_range=2.0),
                      keep_no_return=True)
    np.testing.assert_array_equal(bs.indices, [0, 1, 4, 5, 8])
    np.testing.assert_array_equal(bs.ranges, [1.0, 2.0, 2.0, 2.0, 2.0])


def test_ranges_argument_replaces_the_scans():
    scan = _scan([1.0, 2.0, 3.0])
    corrected = np.array([1.5, np.nan, 3.5])
    bs = select_beams(scan, corrected, LaserMount(), LaserConfig())
    np.testing.assert_array_equal(bs.indices, [0, 2])
    np.testing.assert_array_equal(bs.ranges, [1.5, 3.5])


def test_laser_min_and_max_range_overrides():
    scan = _scan([0.3, 0.6, 5.0, 9.9, 10.0, 12.0, 29.0])
    cases = [
        (LaserConfig(), (RMIN, RMAX), [0, 1, 2, 3, 4, 5, 6]),  # nav2 defaults -1 / 100
        (LaserConfig(laser_min_range=0.5, laser_max_range=10.0), (0.5, 10.0), [1, 2, 3]),
        (LaserConfig(laser_min_range=0.05, laser_max_range=200.0), (RMIN, RMAX),
         [0, 1, 2, 3, 4, 5, 6]),  # overrides only narrow the scan's limits
        (LaserConfig(laser_min_range=0.0, laser_max_range=0.0), (RMIN, RMAX),
         [0, 1, 2, 3, 4, 5, 6]),  # <= 0: use the scan's
        (LaserConfig(laser_min_range=-1.0, laser_max_range=-1.0), (RMIN, RMAX),
         [0, 1, 2, 3, 4, 5, 6]),
    ]
    for laser, limits, idx in cases:
        assert effective_limits(scan, laser) == pytest.approx(limits)
        bs = select_beams(scan, scan.ranges, LaserMount(), laser)
        assert (bs.range_min, bs.range_max) == pytest.approx(limits)
        np.testing.assert_array_equal(bs.indices, idx)


def _ref_endpoints(scan, ranges, mount):
    """Laser-frame points (r cos a, r sin a), the y axis flipped when upside down, then
    rotated by the mount yaw and shifted by its position."""
    a = scan.angle_min + scan.angle_increment * np.arange(scan.n_beams)
    px, py = ranges * np.cos(a), ranges * np.sin(a)
    if mount.upside_down:
        py = -py
    c, s = math.cos(mount.yaw), math.sin(mount.yaw)
    return np.column_stack([mount.x + c * px - s * py, mount.y + s * px + c * py])


@pytest.mark.parametrize("upside_down", [False, True])
def test_endpoints_in_the_base_frame_with_the_mount(upside_down):
    rng = np.random.default_rng(2)
    r = rng.uniform(0.5, 20.0, 181)
    scan = _scan(r, angle_min=-math.pi / 2, inc=math.pi / 180)
    mount = LaserMount(0.25, -0.1, 0.4, upside_down)
    bs = select_beams(scan, scan.ranges, mount, LaserConfig(max_beams=500))
    assert bs.size == 181
    ref = _ref_endpoints(scan, scan.ranges.astype(np.float64), mount)
    np.testing.assert_allclose(bs.endpoints, ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(bs.laser_xy, [0.25, -0.1])
    # bearings point from the laser to the end points
    d = bs.endpoints - bs.laser_xy
    np.testing.assert_allclose(np.arctan2(d[:, 1], d[:, 0]),
                               np.arctan2(np.sin(bs.bearings), np.cos(bs.bearings)), atol=1e-12)


def test_upside_down_mount_mirrors_bearings():
    scan = _scan(np.ones(5), angle_min=-0.2, inc=0.1)
    a = np.array([-0.2, -0.1, 0.0, 0.1, 0.2])
    np.testing.assert_allclose(base_bearings(scan, LaserMount(yaw=0.5)), 0.5 + a, atol=1e-15)
    np.testing.assert_allclose(base_bearings(scan, LaserMount(yaw=0.5, upside_down=True)),
                               0.5 - a, atol=1e-15)
    # a beam 90 deg to the laser's left ends up on the base's right when inverted
    scan = _scan([2.0], angle_min=math.pi / 2, inc=0.1)
    bs = select_beams(scan, scan.ranges, LaserMount(upside_down=True), LaserConfig())
    np.testing.assert_allclose(bs.endpoints, [[0.0, -2.0]], atol=1e-12)
    bs = select_beams(scan, scan.ranges, LaserMount(), LaserConfig())
    np.testing.assert_allclose(bs.endpoints, [[0.0, 2.0]], atol=1e-12)
