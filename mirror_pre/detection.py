"""Steps 1-5 of one scan as the stage runs them, around the one call of the (Python) scoring
function: the drivers of the per-step kernels (stumpy's driver tier), so that a scan costs three
kernel calls, each taking the scan, its work buffers (bundles.DetectionWork) and the step
options (bundles.StepOptions):

* :func:`before_scoring`: step 1, gaps (gaps.find_candidates); step 2, reflection of the
  candidates' returns (reflection.reflect_candidates); beside the tracks, the beams to verify
  one by one and the surface evidence (growth.observe_tracks); the end support
  (verification.support_points); step 3 for the tracks' sightings, their ICP now
  (measurement.refine_sightings) so that one scoring usually serves the scan;
* :func:`after_scoring`: step 2, the verification by mirror symmetry
  (verification.judge_candidates); beside the tracks, the beam-by-beam verification and the
  runs that grow the tracks (growth.verify_beside_tracks); step 3, the choice of candidates
  to refine (verification.choose_for_refinement) and, when their ICP was done before the
  scoring, the final verification and the measurements (verification.verify_and_measure);
  otherwise the ICP of the others (measurement.refine_chosen), whose points are scored
  before :func:`finish` does the final verification.

Conventions in :mod:`mirror_pre.gaps`.
"""

from __future__ import annotations

from numba import njit

from .common import section_starts
from .gaps import find_candidates
from .growth import observe_tracks, verify_beside_tracks
from .measurement import refine_chosen, refine_sightings
from .reflection import reflect_candidates
from .verification import (
    choose_for_refinement,
    judge_candidates,
    score_range,
    support_points,
    verify_and_measure,
)


@njit(cache=True)
def before_scoring(scan, w, o):
    """Steps 1-3 up to the scoring for ``scan`` (bundles.Scan) into ``w``
    (bundles.DetectionWork; w.tracks holds the tracks in the robot frame) with the options
    ``o`` (bundles.StepOptions). Returns (candidates, zone entries, points to score: the
    first rows of w.points.xy)."""
    cnt = find_candidates(scan, w.tracks, o.gaps, w.cand)
    m1 = reflect_candidates(scan, w.tracks, w.cand, o.reflect, w.refl, w.points)
    mz = observe_tracks(scan, w.tracks, o.grow, w.refl, w.zones, w.points)
    support_points(scan, w.cand, w.refl, w.zones, w.points)
    m2 = refine_sightings(scan, w, o)
    _, _, refined_at = section_starts(m1, w.zones.passing_count[0], cnt)
    return cnt, mz, refined_at + m2


@njit(cache=True)
def after_scoring(scan, w, o, grid, scores):
    """Steps 2-5 after the scoring (``scores`` of the points before_scoring left; grid:
    bundles.MapGrid). Returns (accepted measurements in w.verdict.measurements, growth rows
    in w.zones.rows, points of w.refl_refined to score for :func:`finish`: -1 none, the
    accepted ones are final). ``scores`` empty: the kernels look up the scores they need in
    the grid (grid.lookup: the scoring object's own numbers, stage_inputs.grid_scores) into
    w.points.scores, the candidates' only where their geometry passes
    (verification.judge_candidates), and the corrected lines' too (then no finish)."""
    lazy = scores.shape[0] == 0
    sc = w.points.scores if lazy else scores
    any_plausible = judge_candidates(scan, w, o, grid, scores)
    zone, _, refined_at = section_starts(w.refl.count[0], w.zones.passing_count[0],
                                         w.cand.count[0])
    if lazy:
        score_range(w.points.xy, zone, zone + 2 * w.zones.passing_count[0], grid, sc)
    grown = verify_beside_tracks(scan, w.tracks, o.grow, w.refl, w.zones, grid, sc)
    if not any_plausible:
        return 0, grown, -1
    late = choose_for_refinement(scan, w.cand, w.verdict, w.refine, o.measure)
    if late:
        m2 = refine_chosen(scan, w, o)
        if not lazy:
            return 0, grown, m2
        # scored where the sightings' corrected lines were (finish takes only these)
        score_range(w.refl_refined.points, 0, m2, grid, sc[refined_at:])
        return verify_and_measure(scan, w, o, sc[refined_at:refined_at + m2]), grown, -1
    if lazy:
        score_range(w.points.xy, refined_at, refined_at + w.refl_refined.count[0], grid, sc)
    na = verify_and_measure(scan, w, o, sc[refined_at:])
    return na, grown, -1


@njit(cache=True)
def finish(scan, w, o, refined_scores) -> int:
    """The final verification and the measurements when after_scoring left the corrected
    lines' points to score (``refined_scores``). Returns the accepted measurements."""
    return verify_and_measure(scan, w, o, refined_scores)
