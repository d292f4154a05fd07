"""The named structures the stage's numba kernels take (numba structrefs): a scan, the tracked
mirrors as seen from it, one bundle of options per step of the method and one bundle of work
buffers per step, so that a kernel's signature reads like the step it does, e.g.
``find_candidates(scan, tracks, GapOptions, Candidates)``.

Each bundle is a :class:`Bundle` on the Python side: its arrays as attributes (what the stage
reads and fills) and ``.nb``, the structref holding the same arrays (what the kernels get:
one argument instead of a dozen; dispatching a structref costs about as much as one array,
a namedtuple of arrays twenty times more). Structrefs are built by the cached ``_new_*``
factories below (a structref constructor called from Python would compile in every process).

Frames and units as in the kernels: robot (base) frame, metres, radians. ``count`` fields are
int64 (1,) arrays that the kernels set (how many rows of the buffers are in use).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.core import types
from numba.experimental import structref

from .common import NSUP
from .measurement import MEAS

MAX_CANDIDATES = 64  # gaps examined per scan
MAX_CHECKS = 8  # jump-backs examined per jump-away


class _Type(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


def _define(name: str, fields: list[str]):
    """A structref type ``name`` with ``fields`` and its proxy class (fields readable from
    Python through jitted getters; the stage reads the Bundle's arrays instead)."""
    typ = structref.register(type(name + "Type", (_Type,), {"__module__": __name__}))
    proxy = type(name + "Nb", (structref.StructRefProxy,), {"__module__": __name__})
    structref.define_proxy(proxy, typ, fields)
    return typ, proxy


SCAN_FIELDS = ["ranges", "valid", "u", "laser", "pose", "cov", "support_shift", "b0", "inc",
               "circular", "uniform", "beam_geometry", "max_span"]
TRACK_FIELDS = ["segs", "confirmed", "skip", "count"]
GAP_FIELDS = ["distance", "segment_tol", "min_length", "cos_max_incidence", "max_checks",
              "fit_beams", "fit_tol", "explain_tol", "cos_gate", "gate_distance",
              "min_return_share"]
REFLECT_FIELDS = ["max_bounces", "cos_gate", "gate_distance", "max_points"]
VERIFY_FIELDS = ["min_depth", "trim", "tau", "min_return_share", "min_points", "direct_max",
                 "direct_margin", "end_support"]
MEASURE_FIELDS = ["icp_window", "icp_iterations", "icp_max_dist", "refine_line", "max_dalpha",
                  "max_drho", "max_refine", "sigma_alpha", "sigma_rho", "no_icp_factor"]
GROW_FIELDS = ["enabled", "reach", "tau", "step", "min_beams", "max_fail", "fold_tol",
               "cos_max_incidence", "cos_normal", "max_bounces", "min_depth", "direct_max",
               "direct_margin"]
GRID_FIELDS = ["index", "lut", "origin", "resolution", "occupied", "behind_share",
               "behind_band", "available", "lookup"]
CANDIDATE_FIELDS = ["gaps", "kind", "lines", "fitted", "count"]
REFLECTION_FIELDS = ["offsets", "points", "unfolded", "measured", "beam", "depth", "count"]
REFINE_FIELDS = ["lines", "motion", "usable", "early", "normals", "count"]
VERDICT_FIELDS = ["reflected_score", "measured_score", "plausible", "behind_wall", "chosen",
                  "final_lines", "final_score", "order", "measurements"]
ZONE_FIELDS = ["beam", "along", "to_line", "kind", "reflected", "measured", "offsets",
               "passing", "count", "passing_count", "fold", "runs", "fold_range", "fold_end",
               "rows", "surface_hits", "passes"]
POINT_FIELDS = ["xy", "scores"]
FOLD_FIELDS = ["tol", "max_bounces", "want_ends", "drop"]
# one scan's work buffers and the step options, each one structref holding the per-step ones
# (one argument for the detection drivers: a structref costs about 1 us to dispatch)
WORK_FIELDS = ["tracks", "cand", "refl", "refl_refined", "refine", "verdict", "zones",
               "points"]
STEP_FIELDS = ["gaps", "reflect", "verify", "measure", "grow"]
# the tracker's options (track_kernels.TPAR, all float64)
TRACKER_FIELDS = ["gate_angle", "gate_distance", "max_end_gap", "gate_chi2", "q_aa", "q_rr",
                  "evidence_hit", "evidence_max", "segment_tol", "confirm_scans",
                  "confirm_sigma_alpha", "confirm_sigma_rho", "evidence_miss", "bracket_max",
                  "robust_k", "mid_near", "end_good", "end_quality", "measure_every",
                  "mature_scans", "fold_min_scans", "evidence_min", "drop_after_scans",
                  "bounded", "end_margin"]
# the glass test (mirror_pre.glass: pane_evidence's cues, then is_glass's rule)
GLASS_FIELDS = ["window", "reach", "band", "deep", "cos_normal", "cos_surface", "cos_grazing",
                "min_isolated", "isolated_share", "min_normal_through", "both_fit"]
# the tracker's store (mirror_pre.tracking.TrackStore, layout in mirror_pre.track_kernels)
TRACK_STORE_FIELDS = ["floats", "ints", "end_obs", "end_count", "end_order", "scratch"]

ScanType, ScanNb = _define("Scan", SCAN_FIELDS)
TrackLinesType, TrackLinesNb = _define("TrackLines", TRACK_FIELDS)
GapOptionsType, GapOptionsNb = _define("GapOptions", GAP_FIELDS)
ReflectOptionsType, ReflectOptionsNb = _define("ReflectOptions", REFLECT_FIELDS)
VerifyOptionsType, VerifyOptionsNb = _define("VerifyOptions", VERIFY_FIELDS)
MeasureOptionsType, MeasureOptionsNb = _define("MeasureOptions", MEASURE_FIELDS)
GrowOptionsType, GrowOptionsNb = _define("GrowOptions", GROW_FIELDS)
MapGridType, MapGridNb = _define("MapGrid", GRID_FIELDS)
CandidatesType, CandidatesNb = _define("Candidates", CANDIDATE_FIELDS)
ReflectionsType, ReflectionsNb = _define("Reflections", REFLECTION_FIELDS)
RefinementType, RefinementNb = _define("Refinement", REFINE_FIELDS)
VerdictsType, VerdictsNb = _define("Verdicts", VERDICT_FIELDS)
ZonesType, ZonesNb = _define("Zones", ZONE_FIELDS)
PointsType, PointsNb = _define("Points", POINT_FIELDS)
FoldOptionsType, FoldOptionsNb = _define("FoldOptions", FOLD_FIELDS)
DetectionWorkType, DetectionWorkNb = _define("DetectionWork", WORK_FIELDS)
StepOptionsType, StepOptionsNb = _define("StepOptions", STEP_FIELDS)
TrackStoreType, TrackStoreNb = _define("TrackStore", TRACK_STORE_FIELDS)
# the tracker's options as one record (a structured array of one element: it costs the
# dispatch of an array, the tracker's kernels are called many times per scan)
TRACKER_DTYPE = np.dtype([(k, np.float64) for k in TRACKER_FIELDS])
# the glass test's options, a record too (called from Python once per scan with measurements)
GLASS_INTS = ("window", "min_isolated", "min_normal_through")
GLASS_DTYPE = np.dtype([(k, np.int64 if k in GLASS_INTS else np.float64) for k in GLASS_FIELDS])


# -- cached factories (one per bundle; argument order = the field lists above) -------------
@njit(cache=True)
def _new_scan(ranges, valid, u, laser, pose, cov, support_shift, b0, inc, circular, uniform,
              beam_geometry, max_span):
    return ScanNb(ranges, valid, u, laser, pose, cov, support_shift, b0, inc, circular,
                  uniform, beam_geometry, max_span)


@njit(cache=True)
def scan_with_ranges(scan, ranges, valid):
    """The scan bundle ``scan`` with other ranges and returned beams (the same geometry):
    e.g. the scan with the beams a tracked mirror explains folded onto it
    (gaps.propose_gaps)."""
    return ScanNb(ranges, valid, scan.u, scan.laser, scan.pose, scan.cov, scan.support_shift,
                  scan.b0, scan.inc, scan.circular, scan.uniform, scan.beam_geometry,
                  scan.max_span)


@njit(cache=True)
def _new_tracks(segs, confirmed, skip, count):
    return TrackLinesNb(segs, confirmed, skip, count)


@njit(cache=True)
def _new_gap_options(distance, segment_tol, min_length, cos_max_incidence, max_checks,
                     fit_beams, fit_tol, explain_tol, cos_gate, gate_distance,
                     min_return_share):
    return GapOptionsNb(distance, segment_tol, min_length, cos_max_incidence, max_checks,
                        fit_beams, fit_tol, explain_tol, cos_gate, gate_distance,
                        min_return_share)


@njit(cache=True)
def _new_reflect_options(max_bounces, cos_gate, gate_distance, max_points):
    return ReflectOptionsNb(max_bounces, cos_gate, gate_distance, max_points)


@njit(cache=True)
def _new_verify_options(min_depth, trim, tau, min_return_share, min_points, direct_max,
                        direct_margin, end_support):
    return VerifyOptionsNb(min_depth, trim, tau, min_return_share, min_points, direct_max,
                           direct_margin, end_support)


@njit(cache=True)
def _new_measure_options(icp_window, icp_iterations, icp_max_dist, refine_line, max_dalpha,
                         max_drho, max_refine, sigma_alpha, sigma_rho, no_icp_factor):
    return MeasureOptionsNb(icp_window, icp_iterations, icp_max_dist, refine_line,
                            max_dalpha, max_drho, max_refine, sigma_alpha, sigma_rho,
                            no_icp_factor)


@njit(cache=True)
def _new_grow_options(enabled, reach, tau, step, min_beams, max_fail, fold_tol,
                      cos_max_incidence, cos_normal, max_bounces, min_depth, direct_max,
                      direct_margin):
    return GrowOptionsNb(enabled, reach, tau, step, min_beams, max_fail, fold_tol,
                         cos_max_incidence, cos_normal, max_bounces, min_depth, direct_max,
                         direct_margin)


@njit(cache=True)
def _new_grid(index, lut, origin, resolution, occupied, behind_share, behind_band, available,
              lookup):
    return MapGridNb(index, lut, origin, resolution, occupied, behind_share, behind_band,
                     available, lookup)


@njit(cache=True)
def _new_candidates(gaps, kind, lines, fitted, count):
    return CandidatesNb(gaps, kind, lines, fitted, count)


@njit(cache=True)
def _new_reflections(offsets, points, unfolded, measured, beam, depth, count):
    return ReflectionsNb(offsets, points, unfolded, measured, beam, depth, count)


@njit(cache=True)
def _new_refinement(lines, motion, usable, early, normals, count):
    return RefinementNb(lines, motion, usable, early, normals, count)


@njit(cache=True)
def _new_verdicts(reflected_score, measured_score, plausible, behind_wall, chosen,
                  final_lines, final_score, order, measurements):
    return VerdictsNb(reflected_score, measured_score, plausible, behind_wall, chosen,
                      final_lines, final_score, order, measurements)


@njit(cache=True)
def _new_zones(beam, along, to_line, kind, reflected, measured, offsets, passing, count,
               passing_count, fold, runs, fold_range, fold_end, rows, surface_hits, passes):
    return ZonesNb(beam, along, to_line, kind, reflected, measured, offsets, passing, count,
                   passing_count, fold, runs, fold_range, fold_end, rows, surface_hits,
                   passes)


@njit(cache=True)
def _new_points(xy, scores):
    return PointsNb(xy, scores)


@njit(cache=True)
def _new_work(tracks, cand, refl, refl_refined, refine, verdict, zones, points):
    return DetectionWorkNb(tracks, cand, refl, refl_refined, refine, verdict, zones, points)


@njit(cache=True)
def _new_step_options(gaps, reflect, verify, measure, grow):
    return StepOptionsNb(gaps, reflect, verify, measure, grow)


@njit(cache=True)
def _new_track_store(floats, ints, end_obs, end_count, end_order, scratch):
    return TrackStoreNb(floats, ints, end_obs, end_count, end_order, scratch)


@njit(cache=True)
def _new_fold_options(tol, max_bounces, want_ends, drop):
    return FoldOptionsNb(tol, max_bounces, want_ends, drop)


class Bundle:
    """The arrays (and scalars) of one bundle as attributes, ``nb`` the structref the kernels
    take (built from the same arrays: writes on either side are seen by the other)."""

    def __init__(self, factory, fields: list[str], **values) -> None:
        if list(values) != fields:
            raise TypeError(f"bundle fields {list(values)} != {fields}")
        self.__dict__.update(values)
        self.nb = factory(*values.values())


def scan_bundle(n: int, u: np.ndarray, b0: float, inc: float, circular: bool,
                uniform: bool, max_span: int, reuse: Bundle | None = None) -> Bundle:
    """The scan (filled per scan by the stage): ranges (n,), valid (n,) bool, unit beam
    directions u (n, 2), laser position (2,), pose (3,) map frame and its covariance (3, 3),
    the end-support shift (2,), the beam geometry (first bearing b0, increment inc, full
    turn, uniform spacing; beam_geometry = (b0, inc, full-turn uniform scan) for
    crossings.beam_span) and the longest gap in beams. ``reuse``: a scan bundle for n beams
    whose per-scan buffers the new one shares (a new geometry for the same scan)."""
    bg = np.array([b0, inc, 1.0 if (uniform and circular) else 0.0])
    if reuse is not None and reuse.ranges.size == n:
        buf = {k: getattr(reuse, k) for k in ("ranges", "valid", "laser", "pose", "cov",
                                               "support_shift")}
    else:
        buf = {"ranges": np.zeros(n), "valid": np.zeros(n, np.bool_), "laser": np.zeros(2),
               "pose": np.zeros(3), "cov": np.zeros((3, 3)), "support_shift": np.zeros(2)}
    return Bundle(_new_scan, SCAN_FIELDS, ranges=buf["ranges"], valid=buf["valid"], u=u,
                  laser=buf["laser"], pose=buf["pose"], cov=buf["cov"],
                  support_shift=buf["support_shift"], b0=float(b0), inc=float(inc),
                  circular=bool(circular), uniform=bool(uniform), beam_geometry=bg,
                  max_span=int(max_span))


class ScanWork:
    """The work buffers of one scan's detection for n beams and up to nt_cap tracks, one
    bundle per step (allocated again only when n changes or the tracks outgrow them):

    * ``tracks``: the tracked mirrors in the robot frame (segments, confirmed, skip: no
      measurement needed this scan);
    * ``cand`` (step 1, gaps): the candidate gaps (i, j unwrapped), kind (1 a sighting of a
      confirmed track, 0 detection), initial lines (nx, ny, c), fitted to the wall or not;
    * ``refl`` (step 2, reflection): per candidate (offsets) the reflected returns, the
      returns as measured (unfolded through the tracks, and raw), their beams and depth
      behind the line;
    * ``refine`` (step 3, measurement): the ICP motion (dx, dy, dtheta) per candidate, the
      corrected line, whether usable, whether refined before the scoring (early), the scan's
      normals; ``refl_refined`` the reflections across the corrected lines;
    * ``verdict`` (verification): scores reflected / as measured, plausible, behind mapped
      structure, chosen for refinement, the final lines and scores, the accepted order and
      their measurements (rows, columns measurement.MEAS);
    * ``zones`` (beside the tracks): the beams near each track verified one by one (beam,
      position along the line, range to it, class, reflected / measured points), the runs
      (growth events, the beams to fold with range and moved return) and the surface
      evidence (beams meeting each track's surface / passing it);
    * ``points``: every map-frame point of the scan to score, in one array (sections in
      common.section_starts), and their scores where the kernels look them up in the map
      grid themselves (detection.after_scoring without scores);
    * ``fold_ends``: the moved returns of folded beams (reflect mode).
    """

    def __init__(self, n: int, nt_cap: int) -> None:
        mc = MAX_CANDIDATES
        cap = mc * n
        nt1 = max(nt_cap, 1)
        zc = n * nt1
        i64, f64, b1 = np.int64, np.float64, np.bool_
        self.n, self.nt_cap = n, nt1
        npt = 4 * cap + 2 * zc + 2 * NSUP * mc
        self.points = Bundle(_new_points, POINT_FIELDS, xy=np.empty((npt, 2)),
                             scores=np.empty(npt))
        xy = self.points.xy
        self.tracks = Bundle(_new_tracks, TRACK_FIELDS, segs=np.empty((nt1, 4)),
                             confirmed=np.empty(nt1, b1), skip=np.empty(nt1, b1),
                             count=np.zeros(1, i64))
        self.cand = Bundle(_new_candidates, CANDIDATE_FIELDS, gaps=np.empty((mc, 2), i64),
                           kind=np.empty(mc, i64), lines=np.empty((mc, 3)),
                           fitted=np.empty(mc, b1), count=np.zeros(1, i64))
        # the unfolded and raw points are written straight into the score array's sections
        # (moved down once the number of points is known)
        self.refl = Bundle(_new_reflections, REFLECTION_FIELDS, offsets=np.empty(mc + 1, i64),
                           points=np.empty((cap, 2)), unfolded=xy[cap:2 * cap],
                           measured=xy[2 * cap:3 * cap], beam=np.empty(cap, i64),
                           depth=np.empty(cap), count=np.zeros(1, i64))
        self.refl_refined = reflections_bundle(cap, mc)
        self.refine = Bundle(_new_refinement, REFINE_FIELDS, lines=np.empty((mc, 3)),
                             motion=np.empty((mc, 3)), usable=np.empty(mc, b1),
                             early=np.empty(mc, b1), normals=np.empty((n, 2)),
                             count=np.zeros(1, i64))
        self.verdict = Bundle(_new_verdicts, VERDICT_FIELDS, reflected_score=np.empty(mc),
                              measured_score=np.empty(mc), plausible=np.empty(mc, b1),
                              behind_wall=np.zeros(mc, b1), chosen=np.zeros(mc, b1),
                              final_lines=np.empty((mc, 3)), final_score=np.empty(mc),
                              order=np.empty(mc, i64),
                              measurements=np.empty((mc, len(MEAS)), f64))
        self.zones = Bundle(_new_zones, ZONE_FIELDS, beam=np.empty(zc, i64),
                            along=np.empty(zc), to_line=np.empty(zc),
                            kind=np.empty(zc, i64), reflected=np.empty((zc, 2)),
                            measured=np.empty((zc, 2)), offsets=np.empty(nt1 + 1, i64),
                            passing=np.empty(zc, i64), count=np.zeros(1, i64),
                            passing_count=np.zeros(1, i64),
                            fold=np.empty(zc, b1), runs=np.empty((2 * nt1, 4), i64),
                            fold_range=np.empty(n), fold_end=np.empty((n, 2)),
                            rows=np.empty((2 * nt1, 8)), surface_hits=np.empty(nt1, i64),
                            passes=np.empty(nt1, i64))
        self.fold_ends = np.empty((n, 2))
        # all of them as one structref (detection.before_scoring, after_scoring)
        self.nb = _new_work(self.tracks.nb, self.cand.nb, self.refl.nb, self.refl_refined.nb,
                            self.refine.nb, self.verdict.nb, self.zones.nb, self.points.nb)


def options_bundles(o) -> dict:
    """The per-step option bundles of MirrorOptions ``o`` (angles as cosines or radians) by
    step name, and "all": bundles.StepOptions holding them."""
    import math

    cos_gate = math.cos(math.radians(o.gate_angle_deg))
    cos_inc = math.cos(math.radians(o.max_incidence_deg))
    cos_normal = math.cos(math.radians(o.normal_return_deg))
    gaps = gap_options(o)
    reflect = Bundle(_new_reflect_options, REFLECT_FIELDS, max_bounces=int(o.max_bounces),
                     cos_gate=cos_gate, gate_distance=float(o.gate_distance),
                     max_points=int(o.max_gap_points))
    verify = Bundle(_new_verify_options, VERIFY_FIELDS, min_depth=float(o.min_depth),
                    trim=float(o.verify_trim), tau=float(o.tau),
                    min_return_share=float(o.min_return_share), min_points=int(o.min_points),
                    direct_max=float(o.direct_max), direct_margin=float(o.direct_margin),
                    end_support=float(o.end_support))
    measure = Bundle(_new_measure_options, MEASURE_FIELDS, icp_window=int(o.icp_window),
                     icp_iterations=int(o.icp_iterations),
                     icp_max_dist=float(o.icp_max_dist), refine_line=bool(o.refine_line),
                     max_dalpha=math.radians(o.refine_max_deg),
                     max_drho=float(o.refine_max_rho), max_refine=int(o.max_refine),
                     sigma_alpha=math.radians(o.sigma_alpha_deg),
                     sigma_rho=float(o.sigma_rho), no_icp_factor=float(o.no_icp_factor))
    grow = Bundle(_new_grow_options, GROW_FIELDS, enabled=bool(o.grow_m > 0),
                  reach=float(o.grow_m), tau=float(o.grow_tau), step=float(o.grow_step),
                  min_beams=int(o.grow_min_beams), max_fail=int(o.grow_max_fail),
                  fold_tol=float(o.fold_tol), cos_max_incidence=cos_inc,
                  cos_normal=cos_normal, max_bounces=int(o.max_bounces),
                  min_depth=float(o.min_depth), direct_max=float(o.direct_max),
                  direct_margin=float(o.direct_margin))
    steps = {"gaps": gaps, "reflect": reflect, "verify": verify, "measure": measure,
             "grow": grow}
    # all of them as one structref (bundles.StepOptions: the detection drivers' argument)
    steps["all"] = Bundle(_new_step_options, STEP_FIELDS,
                          **{k: steps[k].nb for k in STEP_FIELDS})
    return steps


def gap_options(o, max_checks: int = MAX_CHECKS) -> Bundle:
    """The gap search's options (bundles.GapOptions) of MirrorOptions ``o``, at most
    ``max_checks`` jump backs examined per jump away."""
    import math

    return Bundle(_new_gap_options, GAP_FIELDS, distance=float(o.gap_distance),
                  segment_tol=float(o.segment_tol), min_length=float(o.min_length),
                  cos_max_incidence=math.cos(math.radians(o.max_incidence_deg)),
                  max_checks=int(max_checks), fit_beams=int(o.line_fit_beams),
                  fit_tol=float(o.line_fit_tol), explain_tol=float(o.fold_tol),
                  cos_gate=math.cos(math.radians(o.gate_angle_deg)),
                  gate_distance=float(o.gate_distance),
                  min_return_share=float(o.min_return_share))


def fold_options(o) -> Bundle:
    """The folding options (bundles.FoldOptions) of MirrorOptions ``o``."""
    return Bundle(_new_fold_options, FOLD_FIELDS, tol=float(o.fold_tol),
                  max_bounces=int(o.max_bounces), want_ends=o.fold == "reflect",
                  drop=o.fold == "drop")


def glass_options(window: int, reach: float, band: float, deep: float, cos_normal: float,
                  cos_surface: float, cos_grazing: float, min_isolated: int = 2,
                  isolated_share: float = 0.04, min_normal_through: int = 3,
                  both_fit: float = 0.5) -> np.ndarray:
    """The glass test's options (mirror_pre.glass.pane_evidence's cues and is_glass's rule:
    what each means is said there) as a record array (1,) of GLASS_DTYPE (the kernels read
    ``opt[0].window``)."""
    rec = np.zeros(1, dtype=GLASS_DTYPE)
    values = (window, reach, band, deep, cos_normal, cos_surface, cos_grazing, min_isolated,
              isolated_share, min_normal_through, both_fit)
    for k, v in zip(GLASS_FIELDS, values):
        rec[0][k] = int(v) if k in GLASS_INTS else float(v)
    return rec


def track_store(floats, ints, end_obs, end_count, end_order, scratch):
    """The tracker's store as the kernels take it (bundles.TrackStore over these arrays;
    mirror_pre.tracking.TrackStore builds it again when its arrays grow)."""
    return _new_track_store(floats, ints, end_obs, end_count, end_order, scratch)


def tracker_options(values: dict) -> np.ndarray:
    """The tracker's options from ``values`` (TRACKER_FIELDS): a record array (1,) of
    TRACKER_DTYPE (the kernels read ``tp[0].gate_angle``)."""
    tp = np.zeros(1, dtype=TRACKER_DTYPE)
    for k in TRACKER_FIELDS:
        tp[0][k] = float(values[k])
    return tp


def reflections_bundle(cap: int, n_candidates: int = MAX_CANDIDATES) -> Bundle:
    """An empty bundles.Reflections for up to cap points of n_candidates candidates."""
    i64 = np.int64
    return Bundle(_new_reflections, REFLECTION_FIELDS, offsets=np.zeros(n_candidates + 1, i64),
                  points=np.zeros((cap, 2)), unfolded=np.zeros((cap, 2)),
                  measured=np.zeros((cap, 2)), beam=np.zeros(cap, i64), depth=np.zeros(cap),
                  count=np.zeros(1, i64))


NO_INDEX = np.zeros((1, 1), dtype=np.int32)
NO_LUT = np.zeros(1)


def grid_bundle(grid, behind_share: float, behind_band: float) -> Bundle:
    """The map grid for the behind-the-wall test (stage_inputs.score_grid of the scoring
    object: index, lut, origin, resolution; None: the test is off) and for the kernels'
    own score lookups (``lookup``: stage_inputs.grid_scores, the scores the scoring object
    gives)."""
    from .raycast import occupied_level

    if grid is None:
        return Bundle(_new_grid, GRID_FIELDS, index=NO_INDEX, lut=NO_LUT, origin=np.zeros(3),
                      resolution=0.0, occupied=0.0, behind_share=float(behind_share),
                      behind_band=float(behind_band), available=False, lookup=False)
    index, lut, origin, res = grid
    res = float(res)
    return Bundle(_new_grid, GRID_FIELDS, index=index, lut=lut,
                  origin=np.array([origin[0], origin[1], origin[2]], dtype=np.float64),
                  resolution=res, occupied=float(occupied_level(lut)),
                  behind_share=float(behind_share), behind_band=float(behind_band),
                  available=bool(res > 0.0 and behind_share <= 1.0), lookup=bool(res > 0.0))
