"""Scan preprocessing stages: what the localizer calls between predict and weigh.

Every stage implements the :class:`ScanStage` protocol in full (structurally, so a stage such
as ``mirror_pre.MirrorStage`` need not import this package)::

    name: str                         # written into the run's summary ("none", "mirror", ...)
    process(ranges, bearings, laser_xy, pose, covariance, score, stamp)
        -> (ranges_out, report)
    reset() -> None                   # the localizer was re-initialised (new pose, global)
    summary() -> dict                 # written into the run's results ({} when nothing to say)

``process`` arguments and results:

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

:class:`NoPreprocessing` is the null stage (A/B runs swap it for the mirror stage);
:func:`require_stage` checks an object against the protocol and names what it lacks.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from .errors import StageError

#: the members every stage has (what :func:`require_stage` checks)
MEMBERS = ("name", "process", "reset", "summary")


@runtime_checkable
class ScanStage(Protocol):
    """A scan preprocessing stage (see the module docstring for the shapes and units)."""

    name: str

    def process(self, ranges: np.ndarray, bearings: np.ndarray, laser_xy: np.ndarray,
                pose: np.ndarray, covariance: np.ndarray,
                score: Callable[[np.ndarray], np.ndarray], stamp: float
                ) -> tuple[np.ndarray, dict]: ...

    def reset(self) -> None: ...

    def summary(self) -> dict: ...


class NoPreprocessing:
    """The null stage: returns the scan unchanged and reports nothing."""

    name = "none"

    def process(self, ranges: np.ndarray, bearings: np.ndarray, laser_xy: np.ndarray,
                pose: np.ndarray, covariance: np.ndarray,
                score: Callable[[np.ndarray], np.ndarray], stamp: float
                ) -> tuple[np.ndarray, dict]:
        return ranges, {}

    def reset(self) -> None:
        pass

    def summary(self) -> dict:
        return {}


def require_stage(stage: object) -> ScanStage:
    """``stage`` itself when it implements :class:`ScanStage` in full, else a
    :class:`mcl.errors.StageError` naming the members it lacks (or that are not callable)."""
    missing = [m for m in MEMBERS if not hasattr(stage, m)]
    not_callable = [m for m in MEMBERS[1:] if hasattr(stage, m)
                    and not callable(getattr(stage, m))]
    if missing or not_callable or not isinstance(getattr(stage, "name", ""), str):
        what = [f"lacks {', '.join(missing)}"] if missing else []
        what += [f"{', '.join(not_callable)} not callable"] if not_callable else []
        if not missing and not isinstance(stage.name, str):
            what.append("its name is not a string")
        raise StageError(f"{type(stage).__name__} is not a scan preprocessing stage: "
                         f"{'; '.join(what)} (a stage has {', '.join(MEMBERS)}; see "
                         f"mcl.preprocess.ScanStage)")
    return stage  # type: ignore[return-value]
