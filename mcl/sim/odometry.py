"""Odometry along the true route: Probabilistic Robotics Table 5.6 noise on each increment and a
systematic scale / heading drift."""

from __future__ import annotations

import math

import numpy as np

from ..types import wrap_angle
from .scene import OdometrySpec


def noisy_odometry(poses: np.ndarray, spec: OdometrySpec, rng: np.random.Generator
                   ) -> np.ndarray:
    """Integrate true increments with PR Table 5.6 noise and systematic drift; the odom frame
    starts at the first true pose."""
    out = np.empty_like(poses)
    out[0] = poses[0]
    for k in range(1, len(poses)):
        p0, p1 = poses[k - 1], poses[k]
        dx, dy = p1[0] - p0[0], p1[1] - p0[1]
        trans = math.hypot(dx, dy)
        rot1 = wrap_angle(math.atan2(dy, dx) - p0[2]) if trans > 1e-6 else 0.0
        if abs(rot1) > math.pi / 2:  # driving backwards
            rot1 = wrap_angle(rot1 - math.pi)
            trans = -trans
        rot2 = wrap_angle(p1[2] - p0[2] - rot1)
        s1 = math.sqrt(spec.alpha1 * rot1 ** 2 + spec.alpha2 * trans ** 2)
        st = math.sqrt(spec.alpha3 * trans ** 2 + spec.alpha4 * (rot1 ** 2 + rot2 ** 2))
        s2 = math.sqrt(spec.alpha1 * rot2 ** 2 + spec.alpha2 * trans ** 2)
        n = rng.standard_normal(3)
        r1 = rot1 + s1 * n[0]
        tr = spec.scale * trans + st * n[1]
        r2 = rot2 + s2 * n[2] + spec.yaw_drift_per_m * abs(trans)
        th = out[k - 1, 2]
        out[k, 0] = out[k - 1, 0] + tr * math.cos(th + r1)
        out[k, 1] = out[k - 1, 1] + tr * math.sin(th + r1)
        out[k, 2] = wrap_angle(th + r1 + r2)
    return out
