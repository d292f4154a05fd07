"""mcl.kernels.health.count_fitting (the health monitor's scan-to-map fit) against a NumPy
reference built on LikelihoodField.distance_at, on seeded random end points and poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcl.beams import BeamSet
from mcl.config import LaserConfig
from mcl.health import scan_fit
from mcl.likelihood import LikelihoodField
from mcl.maps import OccupancyMap
from mcl.types import Pose2D


def ref_fit(field, pose, ends, ranges, range_max, band):
    ok = ranges < range_max
    e = ends[ok]
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    xy = np.column_stack([pose.x + c * e[:, 0] - s * e[:, 1], pose.y + s * e[:, 0] + c * e[:, 1]])
    d = field.distance_at(xy)
    return (float(np.mean(d <= band)) if len(e) else math.nan), int(len(e))


def beamset(ends, ranges, range_max):
    m = len(ranges)
    return BeamSet(np.arange(m), ranges, np.zeros(m), ends, np.zeros(2), 0.1, range_max, m, m)


@pytest.mark.parametrize("unknown_space", ["free", "penalized"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_count_fitting_matches_the_distance_lookup(seed, unknown_space):
    rng = np.random.default_rng(seed)
    data = np.zeros((60, 80), dtype=np.int8)
    data[rng.random(data.shape) < 0.05] = 100
    data[:, :5] = -1  # unknown strip
    omap = OccupancyMap(data, 0.1, (-1.0, -2.0, 0.3 if seed == 2 else 0.0))
    field = LikelihoodField(omap, LaserConfig(unknown_space=unknown_space))
    for _ in range(20):
        m = int(rng.integers(0, 80))
        ranges = rng.uniform(0.1, 9.0, m)
        ranges[rng.random(m) < 0.1] = 9.0  # no-return beams at range_max
        ang = rng.uniform(-math.pi, math.pi, m)
        ends = np.column_stack([ranges * np.cos(ang), ranges * np.sin(ang)])
        pose = Pose2D(rng.uniform(-2, 9), rng.uniform(-3, 5), rng.uniform(-3, 3))
        band = float(rng.choice([0.1, 0.24, 0.5]))
        fit, n = scan_fit(field, pose, beamset(ends, ranges, 9.0), band)
        rfit, rn = ref_fit(field, pose, ends, ranges, 9.0, band)
        assert n == rn
        if n:
            assert fit == pytest.approx(rfit, abs=1e-12)
        else:
            assert math.isnan(fit)
