"""numba kernels of the mirror stage: gap search, reflection (with unfolding through further
mirrors), crossing tests against mirror segments and a small 2-D ICP.

All geometry is in the robot (base) frame, metres; beams start at the laser position
(lx, ly) along the unit directions ``u`` (n, 2) = (cos b_k, sin b_k) of their bearings b_k
(computed once per scan: trigonometry per beam and kernel would dominate the cost);
``valid[k]`` says whether beam k returned (a no-return beam counts
as infinitely far). Segments are float64 arrays (m, 4): x1, y1, x2, y2. Nothing here allocates
per beam in the usual case; nothing returns NaN for degenerate input (degenerate candidates are
skipped).

This module gathers the kernels (``from mirror_pre import kernels as K``; every name, private
ones included, is re-exported here) and warms them up (warm_up); they live in:

* :mod:`mirror_pre.kernels_common`: EPS, TWO_PI, sort_small, argsort_small, _line_through,
  atan2_approx (ATAN_TOL, HALF_PI, _ATAN_C), segs_to_robot, segs_to_robot_into;
* :mod:`mirror_pre.stage_inputs`: valid_mask, scan_inputs, clean_scores, score_grid,
  grid_scores;
* :mod:`mirror_pre.gaps`: find_gaps, _find_gaps, fit_gap_line, _fit_gap_line, batch_lines,
  _fit_lines;
* :mod:`mirror_pre.crossings`: NO_BG, _ALL, _ray_segment, beam_span, _span_beams,
  _nearest_crossings, explain_beams, _trace, trace_ray, trace_ray_masked, cross_segments,
  _cross, fold_beams, surface_from_segments, surface_hits;
* :mod:`mirror_pre.reflect`: _similar, batch_reflect;
* :mod:`mirror_pre.zones`: zone_beams, batch_zones, grow_runs;
* :mod:`mirror_pre.icp`: _rel_angle, _bearing_index, _nearest_beam,
  scan_normals, icp_2d, pad_scan, pad_set, _icp;
* :mod:`mirror_pre.ends`: robust_end, _balance, sort_projections, robust_end_ordered.

They import from kernels_common (and reflect and zones from crossings), never from here.
"""

from __future__ import annotations

import numpy as np

from .crossings import (
    _ALL,
    NO_BG,
    _cross,
    _nearest_crossings,
    _ray_segment,
    _span_beams,
    _trace,
    beam_span,
    cross_segments,
    explain_beams,
    fold_beams,
    surface_from_segments,
    surface_hits,
    trace_ray,
    trace_ray_masked,
)
from .ends import (
    _balance,
    robust_end,
    robust_end_ordered,
    sort_projections,
)
from .gaps import (
    _find_gaps,
    _fit_gap_line,
    _fit_lines,
    batch_lines,
    find_gaps,
    fit_gap_line,
)
from .icp import (
    _bearing_index,
    _icp,
    _nearest_beam,
    _rel_angle,
    icp_2d,
    pad_scan,
    pad_set,
    scan_normals,
)
from .kernels_common import (
    _ATAN_C,
    ATAN_TOL,
    EPS,
    HALF_PI,
    TWO_PI,
    _line_through,
    argsort_small,
    atan2_approx,
    segs_to_robot,
    segs_to_robot_into,
    sort_small,
)
from .reflect import (
    _similar,
    batch_reflect,
)
from .stage_inputs import (
    clean_scores,
    grid_scores,
    scan_inputs,
    score_grid,
    valid_mask,
)
from .zones import (
    batch_zones,
    grow_runs,
    zone_beams,
)

# every name of the module before the split, private ones included (pipeline and the tests
# use some), in its order
__all__ = ["EPS", "_ALL", "TWO_PI", "NO_BG", "valid_mask", "sort_small", "argsort_small",
           "_line_through", "find_gaps", "_find_gaps", "_ray_segment", "beam_span",
           "_nearest_crossings", "_span_beams", "explain_beams", "_trace", "trace_ray",
           "cross_segments", "_cross", "fold_beams", "surface_from_segments",
           "scan_inputs", "clean_scores",
           "score_grid", "grid_scores", "_ATAN_C", "ATAN_TOL", "HALF_PI", "atan2_approx",
           "_rel_angle", "_bearing_index", "_nearest_beam",
           "scan_normals", "icp_2d", "pad_scan", "pad_set", "_icp", "warm_up", "surface_hits",
           "fit_gap_line", "_fit_gap_line", "zone_beams", "trace_ray_masked", "batch_lines",
           "_fit_lines", "_similar", "batch_reflect", "batch_zones", "robust_end", "_balance",
           "sort_projections", "robust_end_ordered", "grow_runs", "segs_to_robot",
           "segs_to_robot_into"]


def warm_up() -> None:
    """Compile (or load from the cache) the kernels on a tiny input."""
    n = 16
    r = np.full(n, 2.0)
    r[5:9] = 6.0
    b = np.linspace(-1.0, 1.0, n)
    u = np.ascontiguousarray(np.column_stack([np.cos(b), np.sin(b)]))
    v = valid_mask(r, 0.05, 0.0)
    segs = np.array([[1.0, -1.0, 1.0, 1.0]])
    t = np.empty(n)
    sg = np.empty(n, dtype=np.int64)
    ends = np.empty((n, 2))
    cross_segments(r, v, u, 0.0, 0.0, segs, 0.05, 3, True, t, sg, ends)
