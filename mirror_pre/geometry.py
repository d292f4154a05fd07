"""Lines in (alpha, rho) form and frame changes (method step 3 and the transform of step 4).

A line is ``n . x = rho`` with the unit normal ``n = (cos alpha, sin alpha)``; its tangent is
``t = (-sin alpha, cos alpha)`` and a point on it is ``rho n + s t`` (s: the coordinate along
the line). In the robot frame rho >= 0 (the normal points away from the robot). Map-frame
tracks may hold either sign; :func:`align` flips a measurement onto a track's orientation.
"""

from __future__ import annotations

import math

import numpy as np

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


def normal(alpha: float) -> tuple[float, float]:
    return math.cos(alpha), math.sin(alpha)


def along(alpha: float, pts: np.ndarray) -> np.ndarray:
    """Coordinate s of points (k, 2) projected onto a line of angle alpha."""
    return -math.sin(alpha) * pts[..., 0] + math.cos(alpha) * pts[..., 1]


def point_at(alpha: float, rho: float, s: float) -> tuple[float, float]:
    c, si = math.cos(alpha), math.sin(alpha)
    return rho * c - s * si, rho * si + s * c


def to_map(alpha_r: float, rho_r: float, sigma_r: np.ndarray, pose: np.ndarray,
           pose_cov: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Robot-frame line + covariance -> map frame (method step 4):

        alpha_G = alpha_R + theta,   rho_G = rho_R + x cos(alpha_G) + y sin(alpha_G),
        Sigma_G = J_x P J_x^T + J_M Sigma_R J_M^T.
    """
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    ag = wrap(alpha_r + th)
    c, s = math.cos(ag), math.sin(ag)
    rg = rho_r + x * c + y * s
    d = -x * s + y * c  # d rho_G / d theta = d rho_G / d alpha_R
    p = np.asarray(pose_cov, dtype=np.float64)
    p = 0.5 * (p + p.T)
    # J_x P J_x^T with J_x = [[0, 0, 1], [c, s, d]]
    a11 = p[2, 2]
    a12 = c * p[0, 2] + s * p[1, 2] + d * p[2, 2]
    a22 = (c * c * p[0, 0] + s * s * p[1, 1] + d * d * p[2, 2]
           + 2.0 * (c * s * p[0, 1] + c * d * p[0, 2] + s * d * p[1, 2]))
    # J_M S J_M^T with J_M = [[1, 0], [d, 1]]
    s11 = sigma_r[0, 0]
    s12 = 0.5 * (sigma_r[0, 1] + sigma_r[1, 0])
    s22 = sigma_r[1, 1]
    b12 = d * s11 + s12
    b22 = d * d * s11 + 2.0 * d * s12 + s22
    return ag, rg, np.array([[a11 + s11, a12 + b12], [a12 + b12, a22 + b22]])


def to_robot(alpha_g: float, rho_g: float, pose: np.ndarray) -> tuple[float, float]:
    """Map-frame line -> robot frame (rho may come out negative)."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(alpha_g), math.sin(alpha_g)
    return wrap(alpha_g - th), rho_g - x * c - y * s


def align(alpha: float, rho: float, cov: np.ndarray, ref_alpha: float
          ) -> tuple[float, float, np.ndarray]:
    """The same line with its normal on the side of ``ref_alpha`` (flip alpha by pi and the
    sign of rho when they point apart; the covariance's cross term changes sign)."""
    if abs(wrap(alpha - ref_alpha)) > 0.5 * math.pi:
        f = np.array([[1.0, 0.0], [0.0, -1.0]])
        return wrap(alpha + math.pi), -rho, f @ cov @ f
    return alpha, rho, cov


def pose_matrix(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (2, 2) and translation (2,) of robot -> map."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([[c, -s], [s, c]]), np.array([pose[0], pose[1]], dtype=np.float64)


def robot_to_map(pts: np.ndarray, pose: np.ndarray) -> np.ndarray:
    rot, t = pose_matrix(pose)
    return pts @ rot.T + t


def map_to_robot(pts: np.ndarray, pose: np.ndarray) -> np.ndarray:
    rot, t = pose_matrix(pose)
    return (pts - t) @ rot


def segment_angle_distance(p1, p2, q1, q2) -> tuple[float, float]:
    """Angle (rad, in [0, pi/2]) between two segments and the largest distance of q1, q2 from
    the line through p1, p2."""
    a = math.atan2(p2[1] - p1[1], p2[0] - p1[0])
    b = math.atan2(q2[1] - q1[1], q2[0] - q1[0])
    d = abs(wrap(a - b))
    d = min(d, math.pi - d)
    ex, ey = p2[0] - p1[0], p2[1] - p1[1]
    ln = math.hypot(ex, ey) or 1.0
    dist = max(abs((q[0] - p1[0]) * ey - (q[1] - p1[1]) * ex) / ln for q in (q1, q2))
    return d, dist
