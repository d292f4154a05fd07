"""mirror_pre: detect, track and fold mirror reflections in 2D laser scans (after Yang & Wang,
"On Solving Mirror Reflection in LIDAR Sensing", IEEE/ASME Trans. Mechatronics 16(2), 2011).

A preprocessing stage of its own: it does not import the localizer. It receives plain arrays
(the scan, the pose estimate with its covariance) and a scoring function (the likelihood field)
and returns the corrected scan plus what it saw::

    from mirror_pre import make_stage
    stage = make_stage({"fold": "surface"})        # the ``mirror:`` section of a config
    ranges_out, report = stage.process(ranges, bearings, laser_xy, pose, cov, score, stamp)
    stage.summary()["mirrors"]                      # the tracked mirrors (map frame)

The modules follow the method (../shared/docs/mirror-method.md): ``gaps`` (step 1),
``reflection`` and ``verification`` (step 2), ``measurement`` with ``icp`` (steps 3-4: the
line and its ICP covariance), ``tracking`` with ``track_kernels`` and ``track_upkeep`` (step
4, EKF per mirror), ``growth`` (the beams beside the tracks, verified one by one),
``endpoints`` (step 5), ``folding`` (step 6); ``detection`` drives steps 1-5 of a scan in
three kernel calls, ``stage`` runs it all per scan. Beside them: ``bundles`` (the named
structures the kernels take), ``options``, ``common``, ``crossings`` and ``raycast``
(geometry the steps share), ``stage_inputs``, ``geometry`` (lines in (alpha, rho), frames),
``mirrors_file`` (mirrors.json), ``evaluation`` and ``plotting``.
"""

from __future__ import annotations

from . import jit as _jit  # noqa: F401  (first: hooks numba before any kernel compiles)
from .mirrors_file import MirrorSpec, load_mirrors, parse_mirrors, save_mirrors
from .options import FOLD_MODES, MirrorConfigError, MirrorOptions
from .stage import MirrorStage

__all__ = ["make_stage", "MirrorStage", "MirrorOptions", "MirrorConfigError", "MirrorSpec",
           "load_mirrors", "parse_mirrors", "save_mirrors", "FOLD_MODES"]


def make_stage(options: dict | None = None) -> MirrorStage:
    """The mirror stage for ``options`` (the ``mirror:`` config section; unknown keys raise
    MirrorConfigError listing the valid ones)."""
    return MirrorStage(MirrorOptions.from_dict(options))
