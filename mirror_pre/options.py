"""Options of the mirror stage (the ``mirror:`` section of an mcl config), with the paper's
defaults (Yang & Wang 2011: d = 1.5 m, tau = 0.5, sigma_alpha = 3 deg, sigma_rho = 0.2 m).

The options are grouped by the step of the method they belong to (:data:`STEPS`: ``gaps``,
``verification``, ``measurement``, ``tracking``, ``growth``, ``endpoints``, ``folding``,
``known``). A config may give them flat (``mirror: {tau: 0.6}``, the documented keys) or
nested per step (``mirror: {verification: {tau: 0.6}}``), the key names the same either way;
``MirrorOptions.verification.tau`` reads one step's options. Unknown keys and bad values
raise :class:`MirrorConfigError` (a ValueError) naming the key and listing the valid ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, make_dataclass

FOLD_MODES = ("surface", "reflect", "drop")
SIGNED = ("evidence_min",)
# the options of each step of the method (every option in exactly one step)
STEPS = {
    "gaps": ("gap_distance", "segment_tol", "min_length", "max_incidence_deg", "max_gap_beams",
             "max_gap_points", "line_fit_beams", "line_fit_tol", "min_range", "max_range"),
    "verification": ("tau", "verify_trim", "min_points", "min_depth", "min_return_share",
                     "direct_max", "direct_margin", "behind_share", "behind_band",
                     "support_sigmas", "end_support", "max_bounces", "normal_return_deg"),
    "measurement": ("sigma_alpha_deg", "sigma_rho", "icp_iterations", "icp_max_dist",
                    "icp_window", "no_icp_factor", "refine_line", "refine_max_deg",
                    "refine_max_rho", "max_refine"),
    "tracking": ("gate_chi2", "gate_angle_deg", "gate_distance", "max_end_gap",
                 "process_noise_alpha_deg", "process_noise_rho", "confirm_scans",
                 "mature_scans", "measure_every", "confirm_sigma_alpha_deg",
                 "confirm_sigma_rho", "drop_after_scans", "evidence_hit", "evidence_miss",
                 "evidence_min", "evidence_max", "max_pose_std_xy", "max_pose_std_yaw_deg"),
    "growth": ("grow_m", "grow_tau", "grow_step", "grow_min_beams", "grow_max_fail"),
    "endpoints": ("endpoint_mode",),
    "folding": ("fold", "surface_from", "surface_reach", "surface_match", "fold_tol",
                "fold_unconfirmed", "fold_min_scans", "end_margin"),
    "known": ("known_mirrors", "known_sigma_alpha_deg", "known_sigma_rho"),
    "glass": ("glass_check", "glass_window", "glass_reach", "glass_band", "glass_deep",
              "glass_normal_deg", "glass_grazing_deg", "glass_min_isolated", "glass_isolated_share",
              "glass_min_normal_through", "glass_both_fit", "glass_confirm_scans",
              "image_check", "image_miss", "image_margin", "fold_measured_max",
              "fold_unconfirmed_growth"),
}
# one read-only view class per step (MirrorOptions.gaps, .verification, ...)
_VIEWS = {step: make_dataclass(step.capitalize() + "Options", list(keys), frozen=True)
          for step, keys in STEPS.items()}


class MirrorConfigError(ValueError):
    """A bad option of the mirror stage or a malformed mirrors file."""


@dataclass(frozen=True)
class MirrorOptions:
    # -- 1. prediction: gaps --------------------------------------------------------------
    gap_distance: float = 1.5  # d: the jump into / out of a mirror (m)
    segment_tol: float = 0.05  # a gap beam may lie this much in front of the segment (m)
    min_length: float = 0.2  # shortest candidate segment (m)
    max_incidence_deg: float = 80.0  # candidates seen more edge-on than this are ignored
    max_gap_beams: int = 0  # longest gap in beams (0: half the scan)
    max_gap_points: int = 0  # >0: a longer gap's returns are thinned to this many (cost; 0: off)
    max_refine: int = 8  # ICP for at most this many gaps per scan, the best (cost)
    line_fit_beams: int = 5  # the line is fitted to the returns this many beams either side
    line_fit_tol: float = 0.03  # of the gap that lie on one line within this (m)
    min_range: float = 0.05  # readings below this are "no return" (0 in many drivers)
    max_range: float = 0.0  # readings at or beyond this are "no return" (0: no limit)
    # -- 2. verification ------------------------------------------------------------------
    tau: float = 0.5  # mean likelihood of the reflected points needed
    verify_trim: float = 0.3  # ... over the best (1 - verify_trim) share of them
    min_points: int = 3  # reflected returns needed to verify a gap, counting those
    min_depth: float = 0.5  # at least this far behind the line (m; nearer ones tell nothing)
    min_return_share: float = 0.3  # and returns from at least this share of the gap's beams
    direct_max: float = 0.5  # the points as measured may fit the map at most this well
    direct_margin: float = 0.1  # and the reflected ones must fit better by this much (a
    #                             doorway or a pane of glass fits as measured, a mirror not)
    behind_share: float = 0.6  # unless this share of its returns pass mapped structure
    #                            where they cross the line (a mirror the map has as a wall:
    #                            no beam goes through a wall, so they are images even where
    #                            they fit the map; beside a track such a beam need only fit
    #                            reflected as well as measured; > 1: off; needs a grid)
    behind_band: float = 0.15  # (m) how far along the beam from the line that is looked for
    support_sigmas: float = 2.0  # where they do, the end support may lie this many pose
    #                              standard deviations off (at most max_pose_std_xy)
    end_support: float = 0.5  # the line must meet mapped structure (score) at both gap ends
    max_bounces: int = 3  # unfold reflected rays through other mirrors up to this many times
    normal_return_deg: float = 3.0  # a mirror returns its own surface this close to normal
    # -- 3. measurement covariance (ICP of the reflected points against the scan) ---------
    sigma_alpha_deg: float = 3.0
    sigma_rho: float = 0.2
    icp_iterations: int = 6
    icp_max_dist: float = 0.3  # correspondences farther than this are ignored (m)
    icp_window: int = 6  # beams searched either side of a reflected point's bearing
    no_icp_factor: float = 2.0  # sigma multiplier when the ICP finds no correspondences
    refine_line: bool = True  # correct the line by the ICP motion (see stage.py)
    refine_max_deg: float = 3.0  # largest correction accepted
    refine_max_rho: float = 0.15
    # -- 4. tracking -----------------------------------------------------------------------
    gate_chi2: float = 9.21  # Mahalanobis gate (chi2, 2 dof, 99 %)
    gate_angle_deg: float = 10.0  # and at most this angle apart
    gate_distance: float = 0.3  # and measurement ends at most this far from the track line
    max_end_gap: float = 0.5  # along the line, at most this far beyond the track's ends (m)
    process_noise_alpha_deg: float = 0.02  # per processed scan (mirrors do not move)
    process_noise_rho: float = 0.002
    confirm_scans: int = 5  # scans that must see a track before it is confirmed
    mature_scans: int = 30  # a confirmed track seen this often is measured only
    measure_every: int = 3  # every measure_every-th scan (cost; 1: every scan)
    confirm_sigma_alpha_deg: float = 8.0  # and its 1-sigma uncertainty below these
    confirm_sigma_rho: float = 0.25  # (across the line, at its middle)
    drop_after_scans: int = 30  # an unconfirmed track not seen for this many scans goes
    evidence_hit: float = 0.4  # log-odds of existence per scan that sees it
    evidence_miss: float = 0.6  # per scan whose beams return from its surface (a wall)
    evidence_min: float = -2.0  # tracks whose existence log-odds falls below are removed
    evidence_max: float = 6.0
    max_pose_std_xy: float = 0.5  # no detection while the pose is more uncertain (m)
    max_pose_std_yaw_deg: float = 20.0
    # -- 5./6. using the mirrors -----------------------------------------------------------
    fold: str = "surface"  # surface | reflect | drop
    surface_from: str = "scan"  # surface: the surface as this scan measures it, beams
    #                             crossing a mirror not measured in this scan are dropped |
    #                             track (the tracked line seen from the predicted pose)
    surface_reach: float = 0.5  # (m) a measured line serves this far beyond its gap (its
    #                             angle error grows into the ranges farther out)
    surface_match: float = 0.1  # (m) and only where it lies this near the first crossing
    fold_tol: float = 0.08  # a beam must pass a mirror by this much to be folded (m)
    fold_unconfirmed: bool = True  # also fold with the gaps verified in this scan
    fold_min_scans: int = 0  # and with unconfirmed tracks seen this often, lately (0: no)
    end_margin: float = 0.03  # mirrors are extended by this much for the crossing test (m)
    grow_m: float = 1.0  # beams crossing a track's line up to this beyond its ends are
    #                      verified one by one (0: off); runs of them extend the track
    grow_tau: float = 0.6  # a single beam's reflection must fit at least this well
    grow_step: float = 0.3  # a run stops at a gap along the line larger than this (m)
    grow_min_beams: int = 2  # verified beams a run needs
    grow_max_fail: int = 2  # unverified beams passing the line a run may skip in a row
    endpoint_mode: str = "bounded"  # farthest (the paper) | bounded (see tracking.py)
    known_mirrors: str | None = None  # mirrors.json loaded as confirmed prior tracks
    known_sigma_alpha_deg: float = 0.5  # their uncertainty
    known_sigma_rho: float = 0.02
    # -- mirror or glass (mirror_pre/glass.py): a verified gap whose beams show what a pane
    # does and a mirror cannot is glass: no track, no fold, and its line stays glass ---------
    glass_check: bool = True
    glass_window: int = 8  # beams either side of the gap looked at too
    glass_reach: float = 0.5  # (m) where they cross the line this far beyond the gap
    glass_band: float = 0.06  # (m) a return this near the line (across it) is on it
    glass_deep: float = 0.3  # (m) and one this far behind it passed it
    glass_normal_deg: float = 1.0  # beams this near normal incidence return from a mirror
    glass_grazing_deg: float = 80.0  # beams crossing the line more edge-on are not looked at
    glass_min_isolated: int = 2  # isolated returns on the line (both neighbours passed it)
    glass_isolated_share: float = 0.04  # ... and this share of the beams on or through it
    glass_min_normal_through: int = 3  # beams near normal incidence passing the line
    glass_both_fit: float = 0.5  # one isolated return is enough where the points as
    #                              measured fit the map this well (both explanations fit)
    glass_confirm_scans: int = 2  # scans with glass cues that make a line glass for the run
    # how the image moves against the map (mirror_pre/consistency.py): a scan whose beams
    # through a track's segment fit the map as measured and not reflected (their reflection
    # below tau, the points as measured better by image_margin) contradicts a mirror there
    image_check: bool = True
    image_miss: float = 1.0  # existence log-odds a contradicting scan costs the track
    image_margin: float = 0.1  # how much better the points as measured must fit
    fold_measured_max: float = 0.1  # a gap verified in this scan folds at once only where
    #                                 its points as measured fit the map at most this well (a
    #                                 mirror's image lies where the map has nothing); one that
    #                                 fits more (glass behind a mapped pane, a room symmetric
    #                                 about a line) folds once its track is confirmed: both
    #                                 explanations may fit, and folding a correct return is harm
    fold_unconfirmed_growth: bool = False  # fold the beams verified one by one beside an
    #                                        unconfirmed track (off: once it is confirmed)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "fold":
                if v not in FOLD_MODES:
                    raise MirrorConfigError(f"mirror option fold must be one of "
                                            f"{', '.join(FOLD_MODES)}, got {v!r}")
                continue
            if f.name == "surface_from":
                if v not in ("scan", "track"):
                    raise MirrorConfigError("mirror option surface_from must be 'scan' or "
                                            f"'track', got {v!r}")
                continue
            if f.name == "endpoint_mode":
                if v not in ("farthest", "bounded"):
                    raise MirrorConfigError("mirror option endpoint_mode must be 'farthest' or "
                                            f"'bounded', got {v!r}")
                continue
            if f.name == "known_mirrors":
                if v is not None and not isinstance(v, str):
                    raise MirrorConfigError(f"mirror option known_mirrors must be a path, "
                                            f"got {v!r}")
                continue
            if isinstance(f.default, bool):
                if not isinstance(v, bool):
                    raise MirrorConfigError(f"mirror option {f.name} must be true or false, "
                                            f"got {v!r}")
                continue
            if isinstance(f.default, int):
                if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                    raise MirrorConfigError(f"mirror option {f.name} must be an integer >= 0, "
                                            f"got {v!r}")
                continue
            signed = f.name in SIGNED
            if (not isinstance(v, (int, float)) or isinstance(v, bool)
                    or not math.isfinite(v) or (v < 0 and not signed)):
                raise MirrorConfigError(f"mirror option {f.name} must be a finite number"
                                        f"{'' if signed else ' >= 0'}, got {v!r}")
            object.__setattr__(self, f.name, float(v))
        if self.gap_distance <= 0:
            raise MirrorConfigError("mirror option gap_distance must be > 0")
        if self.tau > 1.0:
            raise MirrorConfigError(f"mirror option tau is a likelihood in [0, 1], got "
                                    f"{self.tau}")
        if self.sigma_alpha_deg <= 0 or self.sigma_rho <= 0:
            raise MirrorConfigError("mirror options sigma_alpha_deg and sigma_rho must be > 0")
        if self.known_sigma_alpha_deg <= 0 or self.known_sigma_rho <= 0:
            raise MirrorConfigError("mirror options known_sigma_* must be > 0")
        if self.max_incidence_deg >= 90.0:
            raise MirrorConfigError("mirror option max_incidence_deg must be < 90")
        if self.min_points < 1:
            raise MirrorConfigError("mirror option min_points must be >= 1")

    @classmethod
    def from_dict(cls, options: dict | None) -> MirrorOptions:
        """The options of a ``mirror:`` section: flat keys, or nested per step (a mapping
        under a step's name, :data:`STEPS`), or both (a key given twice is an error)."""
        options = {} if options is None else options
        if not isinstance(options, dict):
            raise MirrorConfigError(f"mirror options must be a mapping, got "
                                    f"{type(options).__name__}")
        valid = [f.name for f in fields(cls)]
        flat = {k: v for k, v in options.items() if k not in STEPS}
        for step, section in options.items():
            if step not in STEPS:
                continue
            if not isinstance(section, dict):
                raise MirrorConfigError(f"mirror option section {step} must be a mapping, "
                                        f"got {type(section).__name__}")
            bad = sorted(str(k) for k in set(section) - set(STEPS[step]))
            if bad:
                raise MirrorConfigError(f"unknown mirror option(s) {', '.join(bad)} in "
                                        f"section {step} (valid: {', '.join(STEPS[step])})")
            twice = sorted(str(k) for k in set(section) & set(flat))
            if twice:
                raise MirrorConfigError(f"mirror option(s) {', '.join(twice)} given both "
                                        f"flat and in section {step}")
            flat.update(section)
        unknown = sorted(str(k) for k in set(flat) - set(valid))
        if unknown:
            raise MirrorConfigError(f"unknown mirror option(s) {', '.join(unknown)} "
                                    f"(valid: {', '.join(valid)}; sections: "
                                    f"{', '.join(STEPS)})")
        return cls(**flat)

    def to_dict(self) -> dict:
        """The options, flat (the documented keys)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def to_nested_dict(self) -> dict:
        """The options nested per step (:data:`STEPS`)."""
        return {step: {k: getattr(self, k) for k in keys} for step, keys in STEPS.items()}

    def _view(self, step: str):
        return _VIEWS[step](**{k: getattr(self, k) for k in STEPS[step]})

    # one step's options, read-only (e.g. ``opts.verification.tau``)
    gaps = property(lambda self: self._view("gaps"))
    verification = property(lambda self: self._view("verification"))
    measurement = property(lambda self: self._view("measurement"))
    tracking = property(lambda self: self._view("tracking"))
    growth = property(lambda self: self._view("growth"))
    endpoints = property(lambda self: self._view("endpoints"))
    folding = property(lambda self: self._view("folding"))
    known = property(lambda self: self._view("known"))
    glass = property(lambda self: self._view("glass"))

    @staticmethod
    def valid_keys() -> list[str]:
        return [f.name for f in fields(MirrorOptions)]
