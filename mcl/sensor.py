"""Sensor models, keyed by nav2's laser_model_type. Each turns a BeamSet and the particles into
per-particle log-weight increments."""

from __future__ import annotations

import math

import numba
import numpy as np

from .beams import BeamSet
from .config import LaserConfig
from .kernels.sensor import (
    beam_model_terms,
    count_near_endpoints,
    sum_field_at_endpoints,
    sum_field_at_endpoints_serial,
)
from .likelihood import TERM_CUBE, TERM_LOG, LikelihoodField

# Particle-beams below which the likelihood-field sum runs on the calling thread: a thread-pool
# launch costs ~10-30 us, more than a second core gains on 2 x 128 k particle-beams.
SERIAL_WORK = 256_000


def particles_to_grid(particles: np.ndarray, field: LikelihoodField) -> np.ndarray:
    """Map-frame particles (N, 3) -> grid-frame particles in cells (N, 3)."""
    ox, oy, oyaw, inv = field.grid_frame
    out = np.empty_like(particles)
    dx = particles[:, 0] - ox
    dy = particles[:, 1] - oy
    if oyaw == 0.0:
        out[:, 0] = dx * inv
        out[:, 1] = dy * inv
    else:
        c, s = math.cos(oyaw), math.sin(oyaw)
        out[:, 0] = (c * dx + s * dy) * inv
        out[:, 1] = (-s * dx + c * dy) * inv
    out[:, 2] = particles[:, 2] - oyaw
    return out


class SensorModel:
    """Base: ``log_likelihood(particles, beams, converged) -> (N,) float64``."""

    name = ""
    keep_no_return = False

    def __init__(self, field: LikelihoodField, laser: LaserConfig) -> None:
        self.field = field
        self.cfg = laser
        self.nav2 = laser.combination == "nav2"
        self.last_info: dict = {}

    def log_likelihood(self, particles: np.ndarray, beams: BeamSet,
                       converged: bool = False) -> np.ndarray:
        raise NotImplementedError


class LikelihoodFieldModel(SensorModel):
    """nav2 "likelihood_field". Default combination: tempered sum of log pz (a proper
    likelihood, tempered for correlated beams); nav2 combination: p = 1 + sum pz^3."""

    name = "likelihood_field"

    def _sum(self, particles: np.ndarray, beams: BeamSet, kind: str,
             endpoints: np.ndarray | None = None) -> np.ndarray:
        padded, _ = self.field.padded(kind, beams.range_max)
        ends = beams.endpoints if endpoints is None else endpoints
        out = np.empty(len(particles), dtype=np.float64)
        kernel = (sum_field_at_endpoints_serial if len(particles) * len(ends) < SERIAL_WORK
                  or numba.get_num_threads() == 1 else sum_field_at_endpoints)
        kernel(np.ascontiguousarray(particles, dtype=np.float64),
               np.ascontiguousarray(ends, dtype=np.float64), self.field.grid_frame, padded, out)
        return out

    def log_likelihood(self, particles, beams, converged=False):
        if beams.size == 0:
            return np.zeros(len(particles))
        if self.nav2:
            return np.log1p(self._sum(particles, beams, TERM_CUBE))
        return self.cfg.laser_tempering * self._sum(particles, beams, TERM_LOG)


class LikelihoodFieldProbModel(LikelihoodFieldModel):
    """nav2 "likelihood_field_prob": product of pz (sum of logs), with nav2's beam skipping once
    the filter has converged: beams on which fewer than beam_skip_threshold of the particles
    find an obstacle within beam_skip_distance are left out (unless more than
    beam_skip_error_threshold of all beams would be)."""

    name = "likelihood_field_prob"

    def log_likelihood(self, particles, beams, converged=False):
        if beams.size == 0:
            return np.zeros(len(particles))
        ends = beams.endpoints
        self.last_info = {"beams_skipped": 0}
        if self.cfg.do_beamskip and converged:
            pg = particles_to_grid(particles, self.field)
            counts = count_near_endpoints(
                pg, np.ascontiguousarray(ends / self.field.map.resolution), self.field.dist_m,
                self.cfg.beam_skip_distance, self.field.max_dist)
            keep = counts / len(particles) >= self.cfg.beam_skip_threshold
            skipped = int((~keep).sum())
            if skipped < beams.size * self.cfg.beam_skip_error_threshold and keep.any():
                ends = ends[keep]
                self.last_info = {"beams_skipped": skipped}
        s = self._sum(particles, beams, TERM_LOG, endpoints=ends)
        return s if self.nav2 else self.cfg.laser_tempering * s


class BeamModel(SensorModel):
    """nav2 "beam": ray-cast expected range per particle and beam, 4-part mixture
    (Probabilistic Robotics Table 6.1). nav2 combination 1 + sum pz^3; default tempered log."""

    name = "beam"
    keep_no_return = True

    def log_likelihood(self, particles, beams, converged=False):
        if beams.size == 0:
            return np.zeros(len(particles))
        c = self.cfg
        res = self.field.map.resolution
        rmax_m = beams.range_max
        params = np.array([
            c.z_hit, c.z_short * c.lambda_short, c.z_max, c.z_rand / rmax_m,
            res * res / (2.0 * c.sigma_hit ** 2), c.lambda_short * res, rmax_m / res,
        ])
        pg = particles_to_grid(particles, self.field)
        out = np.empty(len(particles), dtype=np.float64)
        beam_model_terms(pg, np.ascontiguousarray(beams.laser_xy / res),
                         np.ascontiguousarray(beams.bearings),
                         np.ascontiguousarray(beams.ranges / res), self.field.blocked,
                         self.field.skip_cells, params, self.nav2, out)
        if self.nav2:
            return np.log1p(out)
        return c.laser_tempering * out


SENSOR_MODELS = {
    "likelihood_field": LikelihoodFieldModel,
    "likelihood_field_prob": LikelihoodFieldProbModel,
    "beam": BeamModel,
}


def make_sensor_model(field: LikelihoodField, laser: LaserConfig) -> SensorModel:
    return SENSOR_MODELS[laser.laser_model_type](field, laser)
