"""Odometry motion models, keyed by nav2's robot_model_type."""

from __future__ import annotations

import numpy as np

from .config import MotionConfig
from .kernels.motion import sample_differential, sample_omni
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

    def apply(self, particles: np.ndarray, old: Pose2D, new: Pose2D,
              rng: np.random.Generator) -> None:
        noise = rng.standard_normal((len(particles), 3))
        self._kernel(particles, odom_delta(old, new), old.yaw, self._alphas, self.cfg.corrected,
                     noise)
        cfg = self.cfg
        if cfg.slip_ratio > 0.0:
            slip = np.flatnonzero(rng.random(len(particles)) < cfg.slip_ratio)
            if slip.size:
                jolt = rng.standard_normal((slip.size, 3)) * (cfg.slip_xy, cfg.slip_xy,
                                                               cfg.slip_yaw)
                particles[slip] += jolt
                particles[slip, 2] = (particles[slip, 2] + np.pi) % (2 * np.pi) - np.pi
