"""mirror_pre: detect, track and fold mirror reflections in 2D laser scans (after Yang & Wang,
"On Solving Mirror Reflection in LIDAR Sensing", IEEE/ASME Trans. Mechatronics 16(2), 2011).

A preprocessing stage of its own: it does not import the localizer. It receives plain arrays
(the scan, the pose estimate with its covariance) and a scoring function (the likelihood field)
and returns the corrected scan plus what it saw::

    from mirror_pre import make_stage
    stage = make_stage({"fold": "surface"})        # the ``mirror:`` section of a config
    ranges_out, report = stage.process(ranges, bearings, laser_xy, pose, cov, score, stamp)
    stage.summary()["mirrors"]                      # the tracked mirrors (map frame)

Modules: ``options`` (the options and their defaults), ``kernels`` (numba: gap search,
reflection, crossing tests, ICP; it gathers ``kernels_common``, ``stage_inputs``, ``gaps``,
``crossings``, ``reflect``, ``zones``, ``icp`` and ``ends``, which hold them), ``pipeline``
(numba: a scan's detection in two passes around one call of the scoring function), ``geometry``
(lines in (alpha, rho), frames), ``tracking`` (EKF per mirror; the numbers in a store of
arrays) and ``track_kernels`` (numba: its work), ``stage`` (the stage), ``mirrors_file``
(mirrors.json), ``evaluation`` (estimates vs ground truth), ``plotting`` (figures; matplotlib
imported lazily).
"""

from __future__ import annotations

from .mirrors_file import MirrorSpec, load_mirrors, parse_mirrors, save_mirrors
from .options import FOLD_MODES, MirrorConfigError, MirrorOptions
from .stage import MirrorStage

__all__ = ["make_stage", "MirrorStage", "MirrorOptions", "MirrorConfigError", "MirrorSpec",
           "load_mirrors", "parse_mirrors", "save_mirrors", "FOLD_MODES"]


def make_stage(options: dict | None = None) -> MirrorStage:
    """The mirror stage for ``options`` (the ``mirror:`` config section; unknown keys raise
    MirrorConfigError listing the valid ones)."""
    return MirrorStage(MirrorOptions.from_dict(options))
