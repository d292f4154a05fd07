"""Odometry motion models, keyed by nav2's robot_model_type."""

from __future__ import annotations

import numpy as np

from .config import MotionConfig
from .kernels.motion import sample_differential, sample_omni, slip_and_check
from .types import Pose2D, wrap_angle

KERNELS = {"differential": sample_differential, "omni": sample_omni}


def odom_delta(old: Pose2D, new: Pose2D) -> np.ndarray:
    """(dx, dy, dyaw) of the base between two odometry poses, in the odom frame (nav2's
    ``delta``; the models rotate it by each particle's heading themselves)."""
    return np.array([new.x - old.x, new.y - old.y, wrap_angle(new.yaw - old.yaw)])


class MotionModel:
    """Samples particles forward by an odometry increment (in place)."""

    def __init__(self, cfg: MotionConfig) -> None:
        self.cfg = cfg
        self._kernel = KERNELS[cfg.kind]
        self._alphas = np.array([cfg.alpha1, cfg.alpha2, cfg.alpha3, cfg.alpha4, cfg.alpha5])
        self._slip_scale = np.array([cfg.slip_xy, cfg.slip_xy, cfg.slip_yaw])
        self._no_draws = np.zeros(0)

    def apply(self, particles: np.ndarray, old: Pose2D, new: Pose2D,
              rng: np.random.Generator) -> bool:
        """Move ``particles`` (N, 3) in place; with slip_ratio > 0 a share of them also gets
        the slip noise. Returns whether every particle is still finite."""
        cfg = self.cfg
        n = len(particles)
        self._kernel(particles, odom_delta(old, new), old.yaw, self._alphas, cfg.corrected,
                     rng.standard_normal((n, 3)))
        u = jolt = self._no_draws
        if cfg.slip_ratio > 0.0:
            u = rng.random(n)
            jolt = rng.standard_normal((int(np.count_nonzero(u < cfg.slip_ratio)), 3))
        return slip_and_check(particles, u, cfg.slip_ratio, jolt.reshape(-1, 3),
                              self._slip_scale)
