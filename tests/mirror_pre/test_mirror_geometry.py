"""mirror_pre.geometry: lines in (alpha, rho) form."""

from __future__ import annotations

import math

import pytest

from mirror_pre.geometry import line_from_points, wrap


def test_line_from_points_and_wrap():
    a, r = line_from_points(0.0, 2.0, 1.0, 2.0)
    assert a == pytest.approx(math.pi / 2) and r == pytest.approx(2.0)
    a, r = line_from_points(1.0, -3.0, -1.0, -3.0)  # the normal points away from the origin
    assert a == pytest.approx(-math.pi / 2) and r == pytest.approx(3.0)
    with pytest.raises(ValueError):
        line_from_points(1.0, 1.0, 1.0, 1.0)
    assert wrap(math.pi + 0.1) == pytest.approx(-math.pi + 0.1)
