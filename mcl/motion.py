"""Odometry motion models, keyed by nav2's robot_model_type."""

from __future__ import annotations

import numpy as np

from .config import MotionConfig
from .kernels.motion import MotionParams, move_particles, sample_differential, sample_omni
from .kernels.random import new_state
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
        self.params = MotionParams(
            cfg.kind == "omni", bool(cfg.corrected),
            np.array([cfg.alpha1, cfg.alpha2, cfg.alpha3, cfg.alpha4, cfg.alpha5]),
            float(cfg.slip_ratio), np.array([cfg.slip_xy, cfg.slip_xy, cfg.slip_yaw]))

    def apply(self, particles: np.ndarray, old: Pose2D, new: Pose2D,
              stream: np.ndarray | np.random.Generator) -> bool:
        """Move ``particles`` (N, 3) in place; with slip_ratio > 0 a share of them also gets
        the slip noise. Returns whether every particle is still finite. The noise is drawn
        inside the kernel from ``stream`` (a kernels.random state, advanced; a NumPy Generator
        seeds a fresh state from one draw of it) by kernels.motion.move_particles."""
        if isinstance(stream, np.random.Generator):
            stream = new_state(int(stream.integers(0, 2**63 - 1)))
        return move_particles(particles, odom_delta(old, new), old.yaw, self.params, stream)
