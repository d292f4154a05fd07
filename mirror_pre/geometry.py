"""Lines in (alpha, rho) form on the Python side (method step 3): the angle wrap and the line
through two points. The kernels' frame changes are measurement.line_to_map (a line and its
covariance to the map frame) and common.points_to_map.

A line is ``n . x = rho`` with the unit normal ``n = (cos alpha, sin alpha)``; its tangent is
``t = (-sin alpha, cos alpha)`` and a point on it is ``rho n + s t`` (s: the coordinate along
the line). In the robot frame rho >= 0 (the normal points away from the robot). Map-frame
tracks may hold either sign (the tracker turns a measurement onto a track's side).
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def wrap(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % TWO_PI - math.pi


def line_from_points(ax: float, ay: float, bx: float, by: float) -> tuple[float, float]:
    """(alpha, rho >= 0) of the line through a and b (a != b)."""
    ex, ey = bx - ax, by - ay
    ln = math.hypot(ex, ey)
    if not ln > 0.0:
        raise ValueError("coincident points define no line")
    nx, ny = -ey / ln, ex / ln
    rho = nx * ax + ny * ay
    if rho < 0.0:
        nx, ny, rho = -nx, -ny, -rho
    return math.atan2(ny, nx), rho
