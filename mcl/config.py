"""Frozen configuration dataclasses, named as nav2_amcl's parameters where nav2 has them.

A config file is YAML with one mapping per section::

    particle_filter: {max_particles: 2000, ...}
    motion: {robot_model_type: differential, alpha1: 0.2, ...}
    laser: {laser_model_type: likelihood_field, z_hit: 0.5, ...}
    recording: {scan_topic: /scan, ...}

A nav2 amcl params file (``amcl: ros__parameters: {...}``, flat nav2 names) is accepted as is.
Unknown keys are errors that list the valid ones. Validation happens once, in
``__post_init__``; nothing is mutated after it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .errors import ConfigError

ROBOT_MODELS = {
    # name -> (kind, corrected).  "corrected" draws with sigma = sqrt(variance) (nav2 and
    # ROS 1 "*-corrected"); ROS 1's plain "diff"/"omni" passed the variance as the sigma.
    "differential": ("differential", True),
    "nav2_amcl::DifferentialMotionModel": ("differential", True),
    "diff-corrected": ("differential", True),
    "diff": ("differential", False),
    "omni": ("omni", True),
    "omnidirectional": ("omni", True),
    "nav2_amcl::OmniMotionModel": ("omni", True),
    "omni-corrected": ("omni", True),
    "omni-legacy": ("omni", False),
}
LASER_MODELS = ("likelihood_field", "likelihood_field_prob", "beam")
COMBINATIONS = ("tempered_log", "nav2")
UNKNOWN_SPACE = ("free", "penalized")
RESAMPLERS = ("systematic", "multinomial")


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


def _finite(name: str, v: float, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False) -> None:
    _check(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
           f"{name} must be a finite number, got {v!r}")
    if lo is not None:
        _check(v > lo if lo_open else v >= lo,
               f"{name} must be {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None:
        _check(v <= hi, f"{name} must be <= {hi}, got {v}")


TWO_PI = 2.0 * math.pi
# Hard upper bounds of the size settings (below them the memory check decides): far beyond any
# useful filter, and within the kernels' 32-bit particle indices.
MAX_PARTICLES = 100_000_000
MAX_CANDIDATES = 100_000_000
# Memory per particle / per candidate pose: peak RSS growth measured at 2M particles was 81 B
# per particle tracking and 136 B per particle + candidate in global localization (poses,
# weights, log weights, resampling copies, motion noise draws, sensor outputs); twice that here.
BYTES_PER_PARTICLE = 160
BYTES_PER_CANDIDATE = 160


def _int_range(name: str, v: int, lo: int, hi: int, bytes_each: int = 0) -> None:
    if lo <= v <= hi:
        return
    from .memory import human

    need = f" (it would need about {human(v * bytes_each)} of memory)" if bytes_each and v > hi \
        else ""
    raise ConfigError(f"{name} must be in [{lo}, {hi:,}], got {v:,}{need}")


def resolve_seed(seed: int) -> int:
    """nav2's random_seed: >= 0 is the seed; negative means "seed from entropy", drawn here
    once so the run can be reproduced with the seed recorded."""
    if seed >= 0:
        return seed
    import secrets

    return secrets.randbits(63)


def seed_value(value: Any, what: str = "seed") -> int:
    """A seed given in a file or on the command line: an integer; negative draws one from
    entropy (see resolve_seed)."""
    _check(isinstance(value, int) and not isinstance(value, bool),
           f"{what} must be an integer (negative: draw one), got {value!r}")
    return resolve_seed(value)


def check_memory(pf: ParticleFilterConfig, available: int | None = None) -> None:
    """ConfigError when the particle set and candidate draws of ``pf`` (alive at the same
    time) need more memory than the machine has available, saying how much they would need."""
    from .memory import check_fits

    parts = [(name, n, per) for name, n, per in (
        ("max_particles", pf.max_particles, BYTES_PER_PARTICLE),
        ("global_candidates", pf.global_candidates, BYTES_PER_CANDIDATE),
        ("recovery_candidates", pf.recovery_candidates, BYTES_PER_CANDIDATE)) if n]
    total = sum(n * per for _, n, per in parts)
    what = ", ".join(f"{name} = {n:,}" for name, n, _ in parts)
    check_fits(total, f"particle_filter {what} (about {BYTES_PER_PARTICLE} bytes each)",
               ConfigError, available)


@dataclass(frozen=True)
class ParticleFilterConfig:
    min_particles: int = 500
    max_particles: int = 2000
    pf_err: float = 0.05
    # Confidence of the KLD bound, as a probability (nav2 wrongly uses it as the z-value).
    pf_z: float = 0.99
    kld_bin_xy: float = 0.5  # nav2 hard-codes 0.5 m and 10 deg histogram bins
    kld_bin_theta: float = math.radians(10.0)
    resample_interval: int = 1
    resampler: str = "systematic"
    selective_resampling: bool = False
    resample_ess_ratio: float = 0.5  # resample only when ESS < ratio * N (if selective)
    # Adaptive tempering: an update may not leave fewer than this share of effective
    # particles (0 disables; nav2 has no such floor).
    min_ess_ratio: float = 0.0
    # Global localization: candidates weighed against the first scan to seed the set
    # (0: nav2's behaviour, max_particles uniform samples).
    global_candidates: int = 200_000
    recovery_alpha_slow: float = 0.0
    recovery_alpha_fast: float = 0.0
    # Where Augmented MCL's random particles come from: this many uniform free-space poses
    # weighed against the current scan, the random particles drawn from them (sensor
    # resetting, a few ms per injecting update); 0 = uniform, as nav2.
    recovery_candidates: int = 20_000
    update_min_d: float = 0.1
    update_min_a: float = 0.05
    # Also update when the scan itself changed: the median |range change| of the beams valid
    # in this scan and the last updated one reaches this (m; 0 = off). Catches turns and pushes
    # the odometry missed (wheel slip), which the distance/rotation gate cannot see. Keep it
    # above the range noise: two scans of a still robot differ by a median of ~0.95 sigma.
    update_min_scan_change: float = 0.05
    # Seed of the filter's random numbers; negative (nav2's -1): drawn from entropy when the
    # config is built, so the effective config (config.yaml, summary.json seed_used) holds the
    # seed that was used.
    random_seed: int = 0
    # Convergence flag: best cluster weight and compactness.
    converged_cluster_weight: float = 0.8
    converged_xy_std: float = 0.3
    converged_yaw_std: float = 0.2
    # Initial spread when a pose is given without covariance (nav2 initial_cov_* defaults).
    initial_cov_xx: float = 0.25
    initial_cov_yy: float = 0.25
    initial_cov_aa: float = (math.pi / 12.0) ** 2
    num_threads: int = 0  # 0: auto (all cores from 500k particle-beams per update, else 1)

    def __post_init__(self) -> None:
        for n in ("min_particles", "max_particles", "resample_interval", "random_seed",
                  "num_threads", "global_candidates", "recovery_candidates"):
            v = getattr(self, n)
            _check(isinstance(v, int) and not isinstance(v, bool), f"{n} must be an integer")
        _check(self.min_particles >= 1, f"min_particles must be >= 1, got {self.min_particles}")
        _int_range("max_particles", self.max_particles, 1, MAX_PARTICLES, BYTES_PER_PARTICLE)
        _int_range("global_candidates", self.global_candidates, 0, MAX_CANDIDATES,
                   BYTES_PER_CANDIDATE)
        _int_range("recovery_candidates", self.recovery_candidates, 0, MAX_CANDIDATES,
                   BYTES_PER_CANDIDATE)
        _int_range("resample_interval", self.resample_interval, 1, 1_000_000)
        _int_range("num_threads", self.num_threads, 0, 4096)
        _check(self.max_particles >= self.min_particles,
               f"max_particles ({self.max_particles}) must be >= min_particles "
               f"({self.min_particles})")
        _check(self.resample_interval >= 1, "resample_interval must be >= 1")
        _check(self.num_threads >= 0, "num_threads must be >= 0")
        _check(self.global_candidates >= 0, "global_candidates must be >= 0")
        _check(self.recovery_candidates >= 0, "recovery_candidates must be >= 0")
        _finite("pf_err", self.pf_err, 0.0, 1.0, lo_open=True)
        _finite("pf_z", self.pf_z, 0.0, 1.0, lo_open=True)
        _check(self.pf_z < 1.0, "pf_z is a confidence and must be < 1 (e.g. 0.99)")
        _finite("kld_bin_xy", self.kld_bin_xy, 1e-3, 100.0)
        _finite("kld_bin_theta", self.kld_bin_theta, 1e-3, TWO_PI)
        _finite("resample_ess_ratio", self.resample_ess_ratio, 0.0, 1.0)
        _finite("min_ess_ratio", self.min_ess_ratio, 0.0, 1.0)
        _finite("recovery_alpha_slow", self.recovery_alpha_slow, 0.0, 1.0)
        _finite("recovery_alpha_fast", self.recovery_alpha_fast, 0.0, 1.0)
        _check(self.recovery_alpha_slow <= self.recovery_alpha_fast
               or self.recovery_alpha_fast == 0.0,
               "recovery_alpha_slow must be smaller than recovery_alpha_fast")
        _finite("update_min_d", self.update_min_d, 0.0, 1000.0)
        _finite("update_min_a", self.update_min_a, 0.0, 100.0)
        _finite("update_min_scan_change", self.update_min_scan_change, 0.0, 100.0)
        _finite("converged_cluster_weight", self.converged_cluster_weight, 0.0, 1.0)
        _finite("converged_xy_std", self.converged_xy_std, 0.0, 1000.0, lo_open=True)
        _finite("converged_yaw_std", self.converged_yaw_std, 0.0, TWO_PI, lo_open=True)
        for n in ("initial_cov_xx", "initial_cov_yy"):  # m^2: up to a 1 km standard deviation
            _finite(n, getattr(self, n), 0.0, 1e6)
        _finite("initial_cov_aa", self.initial_cov_aa, 0.0, 100.0)  # rad^2 (pi^2: uniform)
        _check(self.resampler in RESAMPLERS,
               f"unknown resampler '{self.resampler}' (choices: {', '.join(RESAMPLERS)})")
        check_memory(self)
        object.__setattr__(self, "random_seed", resolve_seed(self.random_seed))


@dataclass(frozen=True)
class MotionConfig:
    robot_model_type: str = "differential"
    alpha1: float = 0.2
    alpha2: float = 0.2
    alpha3: float = 0.2
    alpha4: float = 0.2
    alpha5: float = 0.2
    # Wheel slip: each filter update moves this share of the particles with extra noise
    # (standard deviations slip_yaw rad, slip_xy m), so the filter can follow when odometry
    # misses a turn or a push (a heavy-tailed motion model; 0 = nav2's model).
    slip_ratio: float = 0.05
    slip_yaw: float = 0.15
    slip_xy: float = 0.05

    def __post_init__(self) -> None:
        _finite("slip_ratio", self.slip_ratio, 0.0, 1.0)
        _finite("slip_yaw", self.slip_yaw, 0.0, TWO_PI)
        _finite("slip_xy", self.slip_xy, 0.0, 10.0)
        _check(self.robot_model_type in ROBOT_MODELS,
               f"unknown robot_model_type '{self.robot_model_type}' "
               f"(choices: {', '.join(ROBOT_MODELS)})")
        for i in range(1, 6):
            _finite(f"alpha{i}", getattr(self, f"alpha{i}"), 0.0, 100.0)

    @property
    def kind(self) -> str:
        return ROBOT_MODELS[self.robot_model_type][0]

    @property
    def corrected(self) -> bool:
        return ROBOT_MODELS[self.robot_model_type][1]


@dataclass(frozen=True)
class LaserConfig:
    laser_model_type: str = "likelihood_field"
    z_hit: float = 0.5
    z_short: float = 0.05
    z_max: float = 0.05
    z_rand: float = 0.5
    sigma_hit: float = 0.08
    lambda_short: float = 0.1
    laser_likelihood_max_dist: float = 2.0
    max_beams: int = 60
    laser_min_range: float = -1.0  # <= 0: use the scan's range_min
    laser_max_range: float = 100.0  # <= 0: use the scan's range_max
    do_beamskip: bool = False
    beam_skip_distance: float = 0.5
    beam_skip_threshold: float = 0.3
    beam_skip_error_threshold: float = 0.9
    # "tempered_log": log w += laser_tempering * sum(log pz)  (principled default)
    # "nav2": nav2's rules, w *= 1 + sum(pz^3) (likelihood_field, beam) or prod(pz) (_prob)
    combination: str = "tempered_log"
    laser_tempering: float = 0.2
    unknown_space: str = "free"  # "penalized": end points in unknown cells score as off-map
    # "exact": map_server's cells ([i, i+1) x resolution from the origin), exact distance field;
    # "nav2": nav2_amcl's (cells centred on i x resolution, its wavefront distance field), for
    # like-for-like comparisons with nav2_amcl
    field_grid: str = "exact"

    def __post_init__(self) -> None:
        _check(self.field_grid in ("exact", "nav2"),
               f"unknown field_grid '{self.field_grid}' (choices: exact, nav2)")
        _check(self.laser_model_type in LASER_MODELS,
               f"unknown laser_model_type '{self.laser_model_type}' "
               f"(choices: {', '.join(LASER_MODELS)})")
        _check(self.combination in COMBINATIONS,
               f"unknown combination '{self.combination}' (choices: {', '.join(COMBINATIONS)})")
        _check(self.unknown_space in UNKNOWN_SPACE,
               f"unknown unknown_space '{self.unknown_space}' "
               f"(choices: {', '.join(UNKNOWN_SPACE)})")
        for n in ("z_hit", "z_short", "z_max", "z_rand"):
            _finite(n, getattr(self, n), 0.0, 1.0)
        _check(self.z_hit + self.z_rand > 0.0, "z_hit + z_rand must be > 0")
        _finite("sigma_hit", self.sigma_hit, 1e-4, 10.0)
        _finite("lambda_short", self.lambda_short, 1e-3, 1000.0)
        _finite("laser_likelihood_max_dist", self.laser_likelihood_max_dist, 0.0, 100.0,
                lo_open=True)
        _check(isinstance(self.max_beams, int) and not isinstance(self.max_beams, bool)
               and 1 <= self.max_beams <= 100_000, f"max_beams must be an integer in "
               f"[1, 100000], got {self.max_beams!r}")
        # <= 0: the scan's own range_min / range_max
        _finite("laser_min_range", self.laser_min_range, -1e4, 1e4)
        _finite("laser_max_range", self.laser_max_range, -1e4, 1e4)
        _finite("beam_skip_distance", self.beam_skip_distance, 0.0, 100.0, lo_open=True)
        _finite("beam_skip_threshold", self.beam_skip_threshold, 0.0, 1.0)
        _finite("beam_skip_error_threshold", self.beam_skip_error_threshold, 0.0, 1.0)
        _finite("laser_tempering", self.laser_tempering, 0.0, 1.0, lo_open=True)


@dataclass(frozen=True)
class RecordingConfig:
    """How to read a recording. Empty strings mean "find it"."""

    scan_topic: str = ""  # default: the only sensor_msgs/LaserScan topic
    odom_topic: str = ""  # nav_msgs/Odometry topic, used when odom_source is "odometry"
    # auto | tf | odometry | none. "none": read the scans only, every frame has odom=None
    # (for scan-only bags, e.g. ``mcl diagnose --poses``; localizing needs odometry). "auto"
    # still raises RecordingError when a bag has no odometry.
    odom_source: str = "auto"
    odom_frame_id: str = "odom"
    base_frame_id: str = "base_link"
    laser_pose: tuple | None = None  # [x, y, yaw] of the laser in base; overrides /tf_static
    laser_upside_down: bool | None = None  # override of the mount's flip
    carmen_beam_convention: str = "gmapping"  # CARMEN bearings: gmapping | centered
    # CARMEN odometry while reversing: "logged" as written; "tv" re-signs every increment the
    # ODOM records' tv says was driven backwards but the logged pose moved forward (fr079's
    # odometry integrates |v|); "auto" does that when the log shows the defect.
    carmen_odom_sign: str = "auto"
    max_odom_gap: float = 0.5  # seconds: a scan farther than this from odometry is skipped
    # Seconds by which a scan's stamp is later than its measurement (> 0: odometry is taken at
    # stamp - scan_latency); the diagnosis's latency.delay_s.
    scan_latency: float = 0.0

    def __post_init__(self) -> None:
        _check(self.odom_source in ("auto", "tf", "odometry", "none"),
               f"unknown odom_source '{self.odom_source}' (choices: auto, tf, odometry, none)")
        _check(self.carmen_beam_convention in ("gmapping", "centered"),
               "carmen_beam_convention must be 'gmapping' or 'centered'")
        _check(self.carmen_odom_sign in ("auto", "logged", "tv"),
               f"unknown carmen_odom_sign '{self.carmen_odom_sign}' (choices: auto, logged, "
               "tv)")
        if self.laser_pose is not None:
            lp = tuple(self.laser_pose)
            _check(len(lp) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                        and math.isfinite(v) and abs(v) <= 100.0
                                        for v in lp),
                   f"laser_pose must be [x, y, yaw] (m, m, rad, each within +-100), got "
                   f"{self.laser_pose!r}")
            object.__setattr__(self, "laser_pose", tuple(float(v) for v in lp))
        _finite("max_odom_gap", self.max_odom_gap, 0.0, 3600.0, lo_open=True)
        _finite("scan_latency", self.scan_latency, -1.0, 1.0)


@dataclass(frozen=True)
class HealthConfig:
    """Per-scan health (is the pose right?), recovery when lost, and the input guards
    (mcl.health; nav2 has no such section). Times are seconds of scan stamps."""

    # An end point fits the map when it lies within max(fit_sigmas * sigma_hit, fit_min_dist)
    # of mapped structure at the estimate; fit = share of the scan's valid used beams that do.
    fit_sigmas: float = 3.0
    fit_min_dist: float = 0.1
    fit_ok: float = 0.8  # fit >= this with a converged cluster: ok; below it: suspect
    # ... and so is a fit that fell below its own running level (the fit of the recent good
    # scans: what this sensor in this place gives at a correct pose) by max(fit_drop,
    # fit_drop_sigmas standard deviations of that level); a probe finding no better match
    # resets the level to what the scan gives
    fit_drop: float = 0.05
    fit_drop_sigmas: float = 3.0
    min_valid_beams: int = 10  # fewer valid beams: no evidence (uncertain, never lost)
    # Suspect for lost_after seconds and lost_min_scans scans: the scan is matched against
    # the whole map (probe_candidates uniform poses weighed, the best refined); lost when it
    # fits better by max(probe_margin, half the estimate's misfit 1 - fit), and at least
    # fit_lost, somewhere probe_min_dist m or probe_min_angle rad away. Probed again every
    # probe_every s while suspect.
    lost_after: float = 0.4
    lost_min_scans: int = 3
    probe_candidates: int = 50_000
    probe_margin: float = 0.1
    probe_min_dist: float = 2.0
    probe_min_angle: float = 0.5
    probe_every: float = 0.5
    # The better match is then followed with the estimate: lost once it still fits better on
    # confirm_scans scans over confirm_after s (one look-alike scan is not a kidnap).
    confirm_scans: int = 3
    confirm_after: float = 0.5
    # A scan that fits nowhere: fit below fit_lost for nowhere_after seconds is lost too.
    fit_lost: float = 0.3
    nowhere_after: float = 5.0
    ok_after: float = 1.0  # lost -> ok: fit >= fit_ok, converged, this long (s) ...
    ok_min_scans: int = 3  # ... and this many scans
    # Recovery from lost (sensor resetting): replace reset_share of the particles on the
    # update that declares lost (half around the probe's best matches, half drawn from
    # reset_candidates uniform free-space poses weighed against the scan), again every
    # reset_every s while lost, inject_share on the updates in between.
    recovery: bool = True
    reset_candidates: int = 50_000
    reset_share: float = 0.5
    inject_share: float = 0.1
    reset_every: float = 2.0
    # Input guards: odometry beyond max_odom_abs (m) from the odom origin, or moving faster
    # than max_odom_speed (m/s) / max_odom_turn_rate (rad/s) between two scans (plus one
    # scan's worth of slack), is a skipped frame with a note, not a motion.
    max_odom_abs: float = 1.0e6
    max_odom_speed: float = 10.0
    max_odom_turn_rate: float = 20.0

    def __post_init__(self) -> None:
        for n in ("min_valid_beams", "lost_min_scans", "ok_min_scans", "reset_candidates",
                  "probe_candidates", "confirm_scans"):
            v = getattr(self, n)
            _check(isinstance(v, int) and not isinstance(v, bool) and v >= 0,
                   f"{n} must be an integer >= 0, got {v!r}")
        _check(isinstance(self.recovery, bool), "recovery must be true or false")
        for n in ("reset_candidates", "probe_candidates"):
            _check(getattr(self, n) <= 10_000_000,
                   f"{n} must be <= 10000000, got {getattr(self, n)}")
        _finite("fit_sigmas", self.fit_sigmas, 0.0, 100.0, lo_open=True)
        _finite("fit_min_dist", self.fit_min_dist, 0.0, 10.0)
        _finite("fit_ok", self.fit_ok, 0.0, 1.0)
        _finite("fit_lost", self.fit_lost, 0.0, 1.0)
        _finite("fit_drop", self.fit_drop, 0.0, 1.0)
        _finite("fit_drop_sigmas", self.fit_drop_sigmas, 0.0, 100.0)
        _check(self.fit_lost <= self.fit_ok,
               f"fit_lost ({self.fit_lost}) must be <= fit_ok ({self.fit_ok})")
        for n in ("lost_after", "ok_after", "reset_every", "probe_every", "nowhere_after",
                  "confirm_after"):
            _finite(n, getattr(self, n), 0.0, 3600.0)
        _finite("probe_margin", self.probe_margin, 0.0, 1.0)
        _finite("probe_min_dist", self.probe_min_dist, 0.0, 1.0e6)
        _finite("probe_min_angle", self.probe_min_angle, 0.0, math.pi)
        _finite("reset_share", self.reset_share, 0.0, 1.0)
        _finite("inject_share", self.inject_share, 0.0, 1.0)
        _finite("max_odom_abs", self.max_odom_abs, 0.0, 1.0e12, lo_open=True)
        _finite("max_odom_speed", self.max_odom_speed, 0.0, 1.0e6, lo_open=True)
        _finite("max_odom_turn_rate", self.max_odom_turn_rate, 0.0, 1.0e6, lo_open=True)


@dataclass(frozen=True)
class Config:
    particle_filter: ParticleFilterConfig = field(default_factory=ParticleFilterConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    laser: LaserConfig = field(default_factory=LaserConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    health: HealthConfig = field(default_factory=HealthConfig)
    mirror: dict = field(default_factory=dict)  # options of the mirror stage (mirror_pre)

    def to_dict(self) -> dict:
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = dict(v) if isinstance(v, dict) else dataclasses.asdict(v)
        for sec in out.values():
            for k, v in list(sec.items()):
                if isinstance(v, tuple):
                    sec[k] = list(v)
        return out

    def replace(self, **sections: dict) -> Config:
        """A new Config with some fields of some sections changed, e.g.
        ``cfg.replace(laser={"max_beams": 30})``."""
        return from_dict({**self.to_dict(), **{
            k: {**self.to_dict().get(k, {}), **v} for k, v in sections.items()}})


SECTIONS = {
    "particle_filter": ParticleFilterConfig,
    "motion": MotionConfig,
    "laser": LaserConfig,
    "recording": RecordingConfig,
    "health": HealthConfig,
}

# nav2 amcl node parameters that have no meaning offline; accepted and ignored.
NAV2_IGNORED = {
    "global_frame_id", "scan_topic_name", "map_topic", "tf_broadcast", "transform_tolerance",
    "save_pose_rate", "first_map_only", "always_reset_initial_pose", "use_sim_time",
    "bond_heartbeat_period", "set_initial_pose", "initial_pose", "use_map_topic",
    "gui_publish_rate", "restore_defaults", "service_introspection_mode",
    "laser_model_type_compat", "introspection_mode",
}
NAV2_RENAMED = {"scan_topic": ("recording", "scan_topic"),
                "odom_frame_id": ("recording", "odom_frame_id"),
                "base_frame_id": ("recording", "base_frame_id")}


def _coerce(cls, key: str, value: Any) -> Any:
    """Ints given for float fields are fine; floats for int fields are errors."""
    f = {f.name: f for f in fields(cls)}[key]
    default = f.default if f.default is not dataclasses.MISSING else None
    if isinstance(default, bool):
        _check(isinstance(value, bool), f"{key} must be true or false, got {value!r}")
    elif isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        try:
            return float(value)
        except OverflowError:
            raise ConfigError(f"{key} = {str(value)[:24]}... is out of range") from None
    elif isinstance(default, str):
        _check(isinstance(value, str), f"{key} must be a string, got {value!r}")
    return value


def _build_section(cls, name: str, values: Any):
    if values is None:
        values = {}
    _check(isinstance(values, dict), f"config section '{name}' must be a mapping")
    valid = [f.name for f in fields(cls)]
    unknown = sorted(map(str, set(values) - set(valid)))
    _check(not unknown, f"unknown key(s) {', '.join(unknown)} in section '{name}' "
           f"(valid: {', '.join(valid)})")
    try:
        return cls(**{k: _coerce(cls, k, v) for k, v in values.items()})
    except TypeError as e:
        raise ConfigError(f"section '{name}': {e}") from None


def from_dict(doc: dict) -> Config:
    """Build a Config from our sectioned layout or a nav2 amcl params mapping."""
    _check(isinstance(doc, dict), "a config must be a mapping")
    if "amcl" in doc or "ros__parameters" in doc:
        return from_nav2(doc)
    unknown = sorted(map(str, set(doc) - set(SECTIONS) - {"mirror"}))
    _check(not unknown, f"unknown config section(s) {', '.join(unknown)} "
           f"(valid: {', '.join([*SECTIONS, 'mirror'])})")
    kwargs = {name: _build_section(cls, name, doc.get(name)) for name, cls in SECTIONS.items()}
    mirror = doc.get("mirror") or {}
    _check(isinstance(mirror, dict), "config section 'mirror' must be a mapping")
    return Config(**kwargs, mirror=dict(mirror))


def from_nav2(doc: dict) -> Config:
    """Map a nav2 amcl params YAML (``amcl: ros__parameters: {...}``) onto our sections."""
    params = doc.get("amcl", doc)
    if isinstance(params, dict) and "ros__parameters" in params:
        params = params["ros__parameters"]
    _check(isinstance(params, dict), "nav2 params: 'amcl: ros__parameters:' must be a mapping")
    sections: dict[str, dict] = {name: {} for name in SECTIONS}
    owner = {f.name: name for name, cls in SECTIONS.items() for f in fields(cls)}
    unknown = []
    for key, value in params.items():
        if key in NAV2_IGNORED:
            continue
        if key in NAV2_RENAMED:
            sec, k = NAV2_RENAMED[key]
            sections[sec][k] = value
        elif key in owner:
            sections[owner[key]][key] = value
        else:
            unknown.append(key)
    _check(not unknown, f"unknown nav2 amcl parameter(s): "
           f"{', '.join(sorted(map(str, unknown)))}")
    # nav2 semantics where they differ from our defaults.
    sections["laser"].setdefault("combination", "nav2")
    return from_dict(sections)


def load_config(path: str | Path | None = None, overrides: dict | None = None) -> Config:
    """Read a YAML config (ours or nav2's). ``None`` gives the defaults."""
    from .textfiles import load_yaml

    doc: dict = {}
    if path is not None:
        path = Path(path)
        doc = load_yaml(path, "config", ConfigError) or {}
        _check(isinstance(doc, dict), f"config {path} must be a YAML mapping of sections, "
               f"got {type(doc).__name__}")
    try:
        cfg = from_dict(doc)
    except ConfigError as e:
        if path is None:
            raise
        raise ConfigError(f"config {path}: {e}") from None
    if overrides:
        cfg = cfg.replace(**overrides)
    return cfg


def dump_config(cfg: Config, path: str | Path) -> None:
    import yaml

    Path(path).write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=False))
