"""Scan preprocessing stages: what the localizer calls between predict and weigh.

A stage is any object with a ``process`` method of this shape (duck-typed, so stages such as
``mirror_pre.MirrorStage`` need not import this package)::

    process(ranges, bearings, laser_xy, pose, covariance, score, stamp)
        -> (ranges_out, report)

* ``ranges``: float64 (n,) metres, the scan as read (NaN/inf for no return);
* ``bearings``: float64 (n,) beam directions in the base frame (rad);
* ``laser_xy``: float64 (2,) laser position in the base frame (m);
* ``pose``: float64 (3,) current estimate of the base in the map frame (x, y, yaw);
* ``covariance``: float64 (3, 3) its covariance;
* ``score``: callable, map-frame points (k, 2) -> match in [0, 1] per point (the likelihood
  field, 1 on an obstacle); the localizer passes a :class:`mcl.likelihood.GridScore`, which
  also carries its per-cell lookup (``grid_index``, ``grid_lut``, ``origin``, ``resolution``)
  so a stage may score inside its own kernels; a plain function is valid too;
* ``stamp``: scan time (s);
* returns the corrected ranges (same shape; NaN marks a dropped beam) and a JSON-ready dict of
  what the stage saw (e.g. ``{"mirror_beams": 12}``).

Stages may also define ``summary() -> dict`` (written into the run's results) and
``reset()`` (called when the localizer is re-initialised).
"""

from __future__ import annotations

import numpy as np


class NoPreprocessing:
    """The null stage: returns the scan unchanged. A/B runs swap it for the mirror stage."""

    name = "none"

    def process(self, ranges: np.ndarray, bearings: np.ndarray, laser_xy: np.ndarray,
                pose: np.ndarray, covariance: np.ndarray, score, stamp: float
                ) -> tuple[np.ndarray, dict]:
        return ranges, {}

    def summary(self) -> dict:
        return {}

    def reset(self) -> None:
        pass
