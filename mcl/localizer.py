"""The stateful localizer navigation code calls: feed odometry and scans, get the pose back.

    loc = Localizer(load_map("maps/office.yaml"), load_config())
    loc.set_pose(Pose2D(1.0, 2.0, 0.0))          # or loc.start_global()
    est = loc.update(odom_pose, scan)             # per scan; est.pose is in the map frame
    est.health.status                             # "ok" | "uncertain" | "lost" (mcl.health)

When the health monitor says lost, the update re-localizes from scan-matched candidates
(health.recovery, on by default). Odometry no robot can produce (health.max_odom_*) is a
skipped frame (``est.health.skipped`` says why); a particle set that became non-finite is
restored from the last good estimate (``est.health.restored``).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numba as _numba
import numpy as np

from .beams import BeamSet, base_bearings, select_beams
from .config import Config
from .errors import MapError, PoseError, StateError
from .estimate import estimate_and_bins, weighted_stats
from .filter import ParticleSet
from .health import HealthMonitor, Probe
from .kernels.random import new_state
from .kernels.resample import systematic_indices
from .likelihood import LikelihoodField
from .maps import OccupancyMap
from .motion import MotionModel
from .preprocess import NoPreprocessing, require_stage
from .sensor import make_sensor_model
from .threads import thread_cap, threads_for
from .types import Estimate, LaserMount, Pose2D, Scan, wrap_angle


class Localizer:
    """Monte Carlo localization of a planar robot in an occupancy map.

    Parameters: ``omap`` the map; ``config`` a Config; ``mount`` the laser pose in the base
    frame; ``preprocessor`` a scan preprocessing stage (see mcl.preprocess; None = no stage);
    ``field`` an already built LikelihoodField of this map (to share one between localizers).
    All poses are base poses: odometry in the odom frame, estimates in the map frame.
    """

    def __init__(self, omap: OccupancyMap, config: Config | None = None,
                 mount: LaserMount | None = None, preprocessor=None,
                 field: LikelihoodField | None = None) -> None:
        self.config = config or Config()
        self.map = omap
        self.mount = mount or LaserMount()
        self.stage = require_stage(preprocessor if preprocessor is not None
                                   else NoPreprocessing())
        pf = self.config.particle_filter
        self.field = field or LikelihoodField(omap, self.config.laser)
        free = np.flatnonzero(omap.free.ravel())
        self._free_index = free.astype(np.int32) if omap.data.size < 2**31 else free
        if self._free_index.size == 0:
            raise MapError(f"map {omap.source or ''} has no free cell to localize in".strip())
        self.motion = MotionModel(self.config.motion)
        self.sensor = make_sensor_model(self.field, self.config.laser)
        self.rng = np.random.default_rng(pf.random_seed)
        # the hot path's draws (motion noise, resampling) come from a kernel-side stream of
        # the same seed (kernels.random: no NumPy call per draw, no Generator to pass in)
        self.stream = new_state(pf.random_seed)
        self.particles = ParticleSet(pf, self.rng, self.stream)
        self._last_odom: Pose2D | None = None
        self._T_map_odom: Pose2D | None = None
        self._estimate: Estimate | None = None  # of the last sensor update
        self._last_returned: Estimate | None = None
        self._global_pending = False
        self._force = True
        self._last_ranges: np.ndarray | None = None  # of the last sensor update's scan
        self.n_updates = 0
        self.health = HealthMonitor(self.config.health, self.field)
        self._last_odom_stamp = math.nan
        self._skipped_odom: tuple[Pose2D, float] | None = None  # the last refused odometry
        self._last_good: Estimate | None = None  # the last estimate with a finite set
        self.n_skipped = 0  # frames refused (absurd odometry)
        self.n_restored = 0  # times the particle set was restored from the last good estimate
        self._bearings_key: tuple | None = None  # the scan geometry of _bearings_cache
        self._bearings_cache = np.zeros(0)
        self._est_bins: np.ndarray | None = None  # KLD bins of the set _make_estimate saw
        self._threads: tuple[int, int] = (-1, 0)  # (work, numba threads) of the last update

    # -- initialisation ------------------------------------------------------------------
    def set_pose(self, pose: Pose2D, covariance: np.ndarray | None = None) -> None:
        """Start tracking from ``pose`` (map frame) with a Gaussian of ``covariance`` (3x3;
        default: diag(initial_cov_xx, initial_cov_yy, initial_cov_aa))."""
        pf = self.config.particle_filter
        if not pose.is_finite():
            raise PoseError(f"initial pose {pose} is not finite")
        self.map.check_pose(pose.x, pose.y)
        if covariance is None:
            covariance = np.diag([pf.initial_cov_xx, pf.initial_cov_yy, pf.initial_cov_aa])
        cov = np.asarray(covariance, dtype=np.float64)
        if cov.shape != (3, 3) or not np.all(np.isfinite(cov)):
            raise PoseError("initial covariance must be a finite 3x3 matrix")
        cov = 0.5 * (cov + cov.T)
        if np.linalg.eigvalsh(cov).min() < -1e-12:
            raise PoseError("initial covariance is not positive semi-definite")
        n = pf.max_particles
        draws = self.rng.multivariate_normal(np.zeros(3), cov, size=n, method="eigh")
        poses = pose.as_array() + draws
        poses[:, 2] = (poses[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
        self._reset(poses)

    def start_global(self) -> None:
        """Global localization: max_particles drawn uniformly over free space and heading.

        With ``global_candidates`` > 0 the first scan then seeds the set instead: that many
        uniform candidates are weighed against it (a few ms with the gather kernel) and
        max_particles drawn from them, tempered so the draw keeps max_particles effective
        samples. The robot need not move first (nav2's uniform set does need it to).
        """
        self._reset(self._uniform_free(self.config.particle_filter.max_particles))
        self._global_pending = self.config.particle_filter.global_candidates > 0

    def _seed_from_scan(self, beams: BeamSet) -> None:
        pf = self.config.particle_filter
        self.particles.reset(self._scan_weighted(pf.max_particles, beams, pf.global_candidates))

    def _scan_weighted(self, k: int, beams: BeamSet, n_candidates: int) -> np.ndarray:
        """k poses drawn from n_candidates uniform free-space poses weighed against the scan,
        tempered so the draw keeps k effective samples."""
        cand = self._uniform_free(max(n_candidates, k))
        ll = self.sensor.log_likelihood(cand, beams, False)
        _, w = ParticleSet._temper(np.zeros(len(cand)), ll, float(k))
        idx = systematic_indices(w / w.sum(), k, float(self.rng.random()))
        return cand[idx]

    def _recovery_draw(self, beams: BeamSet):
        """The random particles of Augmented MCL: drawn from recovery_candidates uniform poses
        weighed against the current scan (sensor resetting), or uniform when that is 0."""
        n_cand = self.config.particle_filter.recovery_candidates

        def draw(k: int) -> np.ndarray:
            if n_cand <= 0 or beams.size == 0:
                return self._uniform_free(k)
            return self._scan_weighted(k, beams, n_cand)

        return draw

    def _reset_draw(self, beams: BeamSet, odom: Pose2D):
        """Recovery when the health monitor says lost: half of the poses around the last
        probe's best matches, half drawn from reset_candidates uniform free-space poses
        weighed against the scan (sensor resetting)."""
        n_cand = self.config.health.reset_candidates
        cands = self.health.recovery_poses(odom)

        def draw(k: int) -> np.ndarray:
            parts = []
            if cands is not None and len(cands):
                m = k // 2
                pick = cands[self.rng.integers(0, len(cands), size=m)]
                pick = pick + self.rng.normal(0.0, 1.0, size=(m, 3)) * [0.1, 0.1, 0.05]
                parts.append(pick)
            rest = k - sum(len(p) for p in parts)
            if n_cand <= 0 or beams.size == 0:
                parts.append(self._uniform_free(rest))
            else:
                parts.append(self._scan_weighted(rest, beams, n_cand))
            out = np.concatenate(parts)
            out[:, 2] = (out[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
            return out

        return draw

    def _probe(self, beams: BeamSet, pose: Pose2D, n_top: int = 24, n_pert: int = 40,
               rounds: int = 6, n_local: int = 8) -> Probe:
        """Match the scan against the whole map: probe_candidates uniform free-space poses
        weighed against it, the n_top best refined by ``rounds`` of random local search
        (n_pert perturbations each, shrinking from 0.3 m / 0.2 rad); the refined poses
        ranked by their fit. The last probe's matches of this suspect streak, moved along
        the odometry, are refined with them (each probe adds its draw to the last one's:
        one draw of a large map can miss the true place). The same search from n_local
        seeds around ``pose`` (the estimate) gives the best fit near it
        (``Probe.local_fit``): what a correct pose gives in this scan if the estimate is
        merely off by a little. A few ms; run only when the health monitor suspects the
        pose. The probe draws from its own generator (seeded from random_seed): probing
        does not change the filter's random stream, so a run tracks alike whatever the
        health asked for (measured: the filter's draws moved by 7 probes on fr079 let the
        mirror stage confirm a mirror there is not)."""
        rng = getattr(self, "_probe_rng", None)
        if rng is None:
            seed = abs(int(self.config.particle_filter.random_seed))
            rng = self._probe_rng = np.random.default_rng([seed, 0x9E3779B9])
        n = max(self.config.health.probe_candidates, n_top)
        cand = self._uniform_free(n, rng)
        seeds = (self.health.probe_seeds(self._last_odom) if self._last_odom is not None
                 else None)
        if seeds is not None and len(seeds):
            cand = np.concatenate([cand, seeds[:n_top]])
        ll = self.sensor.log_likelihood(cand, beams, False)
        order = _distinct_best(cand, ll, n_top)
        local = pose.as_array() + rng.normal(0.0, 1.0, size=(n_local, 3)) * [0.1, 0.1,
                                                                                  0.05]
        local[0] = pose.as_array()
        top = np.concatenate([cand[order], local])
        top_ll = np.concatenate([ll[order], self.sensor.log_likelihood(local, beams, False)])
        is_local = np.arange(len(top)) >= n_top
        n_top = len(top)
        sig = np.array([0.3, 0.3, 0.2])
        # (the search near the estimate reaches as far, ~1 m / 0.5 rad in all: measured, a
        # third of that caught a kidnap 6 s sooner but let a place 3.9 m away fitting 0.92
        # vs 0.80 at the true pose on intel give a false lost)
        for _ in range(rounds):
            pert = top[:, None, :] + rng.normal(0.0, 1.0, size=(n_top, n_pert, 3)) * sig
            flat = pert.reshape(-1, 3)
            pll = self.sensor.log_likelihood(flat, beams, False).reshape(n_top, n_pert)
            best = np.argmax(pll, axis=1)
            better = pll[np.arange(n_top), best] > top_ll
            top[better] = pert[np.arange(n_top), best][better]
            top_ll[better] = pll[np.arange(n_top), best][better]
            sig = sig * 0.6
        top[:, 2] = (top[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
        fits = np.array([self.health.fit(Pose2D.from_array(p), beams)[0] for p in top])
        fits = np.where(np.isfinite(fits), fits, -1.0)
        local_fit = float(max(fits[is_local].max(), 0.0))
        fits_g = np.where(is_local, -1.0, fits)
        order = np.argsort(-fits_g)[:int(np.count_nonzero(~is_local))]
        b = int(order[0])
        return Probe(Pose2D.from_array(top[b]), float(max(fits_g[b], 0.0)),
                     np.ascontiguousarray(top[order]), local_fit)

    # -- input guards ----------------------------------------------------------------------
    def _odom_refused(self, odom: Pose2D, stamp: float) -> str:
        """Why this odometry cannot be a robot's motion ('' when it can). A jump that the next
        odometry confirms (the odometry frame was reset) is accepted as no motion."""
        hc = self.config.health
        if max(abs(odom.x), abs(odom.y)) > hc.max_odom_abs:
            self._skipped_odom = None
            return (f"odometry ({odom.x:.3g}, {odom.y:.3g}) beyond max_odom_abs "
                    f"{hc.max_odom_abs:g} m: frame skipped")
        last = self._last_odom
        if last is None:
            return ""
        why = self._implausible(last, self._last_odom_stamp, odom, stamp)
        if not why:
            self._skipped_odom = None
            return ""
        prev = self._skipped_odom
        if prev is not None and not self._implausible(prev[0], prev[1], odom, stamp):
            # the odometry jumped and stayed there: carry on from the jump, as no motion
            if self._T_map_odom is not None:
                self._T_map_odom = self.pose_at(last).compose(prev[0].inverse())
            self._last_odom, self._last_odom_stamp = prev[0], prev[1]
            self._skipped_odom = None
            return ""
        self._skipped_odom = (odom, stamp)
        return why

    def _implausible(self, a: Pose2D, ta: float, b: Pose2D, tb: float) -> str:
        hc = self.config.health
        dt = tb - ta if math.isfinite(ta) and math.isfinite(tb) else math.nan
        if not math.isfinite(dt):
            return ""  # no stamps to judge a speed by
        dt = max(dt, 0.0) + 0.5  # half a second of slack: stamps of odometry and scans differ
        moved = math.hypot(b.x - a.x, b.y - a.y)
        turned = abs(wrap_angle(b.yaw - a.yaw))
        if moved > hc.max_odom_speed * dt:
            return (f"odometry jump of {moved:.3g} m in {dt - 0.5:.3g} s (max_odom_speed "
                    f"{hc.max_odom_speed:g} m/s): frame skipped")
        if turned > hc.max_odom_turn_rate * dt:
            return (f"odometry turn of {turned:.3g} rad in {dt - 0.5:.3g} s "
                    f"(max_odom_turn_rate {hc.max_odom_turn_rate:g} rad/s): frame skipped")
        return ""

    def _skip(self, odom: Pose2D, stamp: float, why: str, t0: float) -> Estimate:
        """A refused frame: the last estimate again, marked skipped (nothing changes)."""
        self.n_skipped += 1
        base = self._last_returned
        if base is None:
            base = self._make_estimate(stamp, self.particles.ess(), False, None, {})
        h = base.health or self.health.carry(base)
        est = _with(base, stamp=stamp, updated=False, timing_ms={"total": _ms(t0)},
                    preprocess={}, health=dataclasses.replace(h, skipped=why))
        return est

    def _ensure_finite(self, force: bool = False, poses_finite: bool | None = None) -> bool:
        """If any particle is not finite (or ``force``), restore the set around the last good
        estimate (its covariance, at least 0.1 m / 0.1 rad), or over the free space when
        there is none. ``poses_finite``: whether the poses are known finite (the motion step
        checks; None: check here). Returns whether it restored."""
        p = self.particles.poses
        if poses_finite is None:
            poses_finite = bool(np.isfinite(p).all())
        if not force and poses_finite and np.isfinite(self.particles.weights).all():
            return False
        n = max(len(self.particles), self.config.particle_filter.min_particles)
        good = self._last_good
        if good is not None and good.pose.is_finite():
            cov = np.asarray(good.covariance, dtype=np.float64)
            if not np.all(np.isfinite(cov)):
                cov = np.zeros((3, 3))
            cov = 0.5 * (cov + cov.T) + np.diag([0.01, 0.01, 0.01])
            try:
                draws = self.rng.multivariate_normal(np.zeros(3), cov, size=n, method="eigh")
            except (np.linalg.LinAlgError, ValueError):
                draws = self.rng.normal(0.0, 0.1, size=(n, 3))
            poses = good.pose.as_array() + draws
            poses[:, 2] = (poses[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
        else:
            poses = self._uniform_free(n)
        poses = np.where(np.isfinite(poses), poses, 0.0)
        self.particles.poses = np.ascontiguousarray(poses)
        self.particles.weights = np.full(n, 1.0 / n)
        self.n_restored += 1
        return True

    def _scan_changed(self, scan: Scan | None) -> bool:
        """True when the scan moved on from the last updated one by update_min_scan_change
        (median over the beams valid in both)."""
        thr = self.config.particle_filter.update_min_scan_change
        last = self._last_ranges
        if thr <= 0.0 or scan is None or last is None or last.shape != scan.ranges.shape:
            return False
        r = scan.ranges
        ok = (np.isfinite(r) & np.isfinite(last) & (r > scan.range_min) & (r < scan.range_max)
              & (last > scan.range_min) & (last < scan.range_max))
        if ok.sum() < 10:
            return False
        return bool(np.median(np.abs(r[ok] - last[ok])) >= thr)

    def _reset(self, poses: np.ndarray) -> None:
        self.particles.reset(poses)
        self._global_pending = False
        self._force = True
        self._last_odom = None
        self._T_map_odom = None
        self._estimate = None
        self._last_returned = None
        self._last_ranges = None
        self._skipped_odom = None
        self._last_good = None
        self.health.reset()
        self.stage.reset()

    def _uniform_free(self, k: int, rng: np.random.Generator | None = None) -> np.ndarray:
        rng = self.rng if rng is None else rng
        cells = rng.choice(self._free_index, size=k)
        iy, ix = np.divmod(cells, self.map.width)
        g = np.stack([ix + rng.random(k), iy + rng.random(k)], axis=-1)
        xy = self.map.grid_to_world(g)
        yaw = rng.uniform(-math.pi, math.pi, size=k)
        return np.column_stack([xy, yaw])

    def request_update(self) -> None:
        """Force a sensor update at the next scan, whatever the distance travelled."""
        self._force = True

    @property
    def initialized(self) -> bool:
        return len(self.particles) > 0

    @property
    def estimate(self) -> Estimate | None:
        """The estimate returned by the last update() (carried along the odometry when that
        step ran no sensor update); None before the first update."""
        return self._last_returned

    # -- the algorithm -------------------------------------------------------------------
    def update(self, odom: Pose2D | None, scan: Scan | None, force: bool = False) -> Estimate:
        """One localization step for a scan and the odometry pose of the base at its stamp.

        gate -> predict -> preprocess -> weigh -> estimate -> resample. When the robot has
        moved less than update_min_d / update_min_a since the last update (and nothing forces
        one), only the odometry is applied to the last estimate. ``odom`` None means "no
        odometry" (the robot is taken to be still); ``scan`` None runs no sensor update.
        """
        if not self.initialized:
            raise StateError("localizer has no particles: call set_pose() or start_global()")
        t0 = time.perf_counter()
        timing: dict[str, float] = {}
        stamp = scan.stamp if scan is not None else math.nan
        n_work = len(self.particles) * self.config.laser.max_beams
        if self._global_pending:
            n_work = max(n_work, self.config.particle_filter.global_candidates
                         * self.config.laser.max_beams)
        if n_work != self._threads[0]:  # the policy once per set size, not per update
            want = threads_for(n_work, self.config.particle_filter.num_threads)
            self._threads = (n_work, max(1, min(want, thread_cap())))
        if _numba.get_num_threads() != self._threads[1]:
            _numba.set_num_threads(self._threads[1])
        if odom is None:
            odom = self._last_odom or Pose2D(0.0, 0.0, 0.0)
        elif not odom.is_finite():
            raise PoseError(f"odometry pose {odom} is not finite")
        why = self._odom_refused(odom, stamp)
        if why:
            return self._skip(odom, stamp, why, t0)

        # 1. gate: on travelled distance and rotation since the last filter update.
        if self._last_odom is None:
            self._last_odom = odom
            self._last_odom_stamp = stamp
        moved = math.hypot(odom.x - self._last_odom.x, odom.y - self._last_odom.y)
        turned = abs(wrap_angle(odom.yaw - self._last_odom.yaw))
        pf = self.config.particle_filter
        run = (self._force or force or moved >= pf.update_min_d or turned >= pf.update_min_a
               or self._scan_changed(scan) or (self.health.in_doubt and (moved > 0 or turned > 0)))
        if not run or scan is None:
            return self._coast(odom, stamp, timing, t0)

        # 2. predict: sample the motion model with the odometry increment.
        t = time.perf_counter()
        # (the slip term also when odometry says "still": a scan-change update means it was
        # not; not on the first update after (re)initialisation)
        slip = self.config.motion.slip_ratio > 0.0 and self._estimate is not None
        finite = None
        if moved > 0.0 or turned > 0.0 or slip:
            finite = self.motion.apply(self.particles.poses, self._last_odom, odom,
                                       self.stream)
        restored = self._ensure_finite(poses_finite=finite)
        timing["predict"] = _ms(t)

        # 3. preprocess: the stage may correct the scan (mirrors) given the predicted pose.
        t = time.perf_counter()
        ranges, report = self._preprocess(scan, odom)
        beams = select_beams(scan, ranges, self.mount, self.config.laser,
                             keep_no_return=self.sensor.keep_no_return)
        timing["preprocess"] = _ms(t)

        # 4. weigh: per-particle measurement likelihood.
        t = time.perf_counter()
        converged = self._estimate.converged if self._estimate is not None else False
        if beams.size > 0 and self._global_pending:
            self._seed_from_scan(beams)
            self._global_pending = False
        elif beams.size > 0:
            self.particles.reweight(self.sensor.log_likelihood(self.particles.poses, beams,
                                                                converged))
        timing["weigh"] = _ms(t)

        # 5. estimate: best cluster, covariance, convergence.
        t = time.perf_counter()
        ess = self.particles.ess()
        weighed = beams.size > 0
        est = self._make_estimate(stamp, ess, weighed, beams, report)
        if not est.pose.is_finite() or not np.all(np.isfinite(est.covariance)):
            restored = self._ensure_finite(force=True) or restored
            est = self._make_estimate(stamp, self.particles.ess(), weighed, beams, report)
        bins = self._est_bins  # of the set as it is until the resampling
        self._T_map_odom = est.pose.compose(odom.inverse())
        self._last_odom = odom
        self._last_odom_stamp = stamp
        timing["estimate"] = _ms(t)

        # 5b. health: does the scan fit the map at the estimate? (hysteresis over scans)
        t = time.perf_counter()
        health = self.health.assess(est, beams if weighed else None,
                                    (lambda: self._probe(beams, est.pose)) if weighed else None,
                                    odom)
        recover = self.health.recovery_share(stamp) if weighed else 0.0
        timing["health"] = _ms(t)

        # 6. resample: KLD-sized, selective, with Augmented-MCL random particles; when lost,
        # a share of scan-weighted candidates from the whole map (sensor resetting).
        t = time.perf_counter()
        if weighed and (recover > 0.0 or self.particles.should_resample()):
            draw = (self._reset_draw(beams, odom) if recover > 0.0
                    else self._recovery_draw(beams))
            n_rand = self.particles.resample(draw, recover, bins)
            report = {**report, "random_particles": n_rand}
            # copies of the (finite) weighed set are finite: only drawn poses need the check
            restored = self._ensure_finite(poses_finite=None if n_rand else True) or restored
        timing["resample"] = _ms(t)
        if restored:
            health = dataclasses.replace(health, restored=True)
        # A scan without one usable beam moved the particles but told nothing: the next scan
        # gets a sensor update whatever the distance travelled.
        self._force = not weighed
        self.n_updates += int(weighed)
        if weighed:
            self._last_ranges = np.array(scan.ranges, copy=True)
        report = {**report, "tempering_beta": self.particles.last_beta} if weighed else report
        timing["total"] = _ms(t0)
        est = _with(est, health=health, timing_ms=timing,
                    preprocess={**est.preprocess, **report})
        if not restored:
            self._last_good = est
        self._estimate = est
        self._last_returned = est
        return est

    # -- helpers -------------------------------------------------------------------------
    def _preprocess(self, scan: Scan, odom: Pose2D) -> tuple[np.ndarray, dict]:
        """The stage's ranges for this scan, given the predicted set's mean and covariance
        (not computed for the null stage, which reads neither: ~20-50 us at 2k particles)."""
        ranges = scan.ranges.astype(np.float64)
        if type(self.stage) is NoPreprocessing:  # reads neither the moments nor the bearings
            return ranges, {}
        st = weighted_stats(self.particles.poses, self.particles.weights)
        out, report = self.stage.process(
            ranges, self._bearings(scan), np.array([self.mount.x, self.mount.y]), st.mean, st.cov,
            self.field.score_points, scan.stamp)
        out = np.asarray(out, dtype=np.float64)
        if out.shape != ranges.shape:
            raise StateError(f"preprocessing stage returned {out.shape} ranges for a scan of "
                             f"{ranges.shape}")
        return out, dict(report or {})

    def _bearings(self, scan: Scan) -> np.ndarray:
        """base_bearings(scan, mount), a fresh copy, computed once per scan geometry."""
        key = (scan.n_beams, scan.angle_min, scan.angle_increment, self.mount)
        if key != self._bearings_key:
            self._bearings_cache = base_bearings(scan, self.mount)
            self._bearings_key = key
        return self._bearings_cache.copy()

    def _make_estimate(self, stamp: float, ess: float, updated: bool, beams: BeamSet | None,
                       report: dict) -> Estimate:
        p, w = self.particles.poses, self.particles.weights
        pf = self.config.particle_filter
        whole, best, n_clusters, self._est_bins = estimate_and_bins(p, w, pf.kld_bin_xy,
                                                                    pf.kld_bin_theta)
        cov = best.cov
        std_xy = math.sqrt(max(cov[0, 0], cov[1, 1], 0.0))
        std_yaw = math.sqrt(max(cov[2, 2], 0.0))
        converged = (best.weight >= pf.converged_cluster_weight
                     and std_xy <= pf.converged_xy_std and std_yaw <= pf.converged_yaw_std)
        info = dict(report)
        if beams is not None:
            info.update(beams_used=beams.size, beams_valid=beams.n_valid)
        return Estimate(stamp, Pose2D.from_array(best.mean), cov, Pose2D.from_array(whole.mean),
                        whole.cov, bool(converged), float(ess), len(p), updated,
                        float(best.weight), n_clusters, {}, info)

    def _coast(self, odom: Pose2D, stamp: float, timing: dict, t0: float) -> Estimate:
        """No sensor update: carry the last estimate along the odometry."""
        if self._estimate is None:
            est = self._make_estimate(stamp, self.particles.ess(), False, None, {})
            self._T_map_odom = est.pose.compose(odom.inverse())
            self._estimate = est
        pose = self._T_map_odom.compose(odom) if self._T_map_odom else self._estimate.pose
        if not pose.is_finite():
            pose = self._estimate.pose
        est = _with(self._estimate, stamp=stamp, pose=pose, updated=False, preprocess={})
        est = _with(est, health=self.health.carry(est))
        timing["total"] = _ms(t0)
        est = _with(est, timing_ms=timing)
        self._last_returned = est
        return est

    def pose_at(self, odom: Pose2D) -> Pose2D:
        """Map-frame base pose for an odometry pose, with the current map->odom correction."""
        if self._T_map_odom is None:
            raise StateError("no estimate yet")
        return self._T_map_odom.compose(odom)


def _distinct_best(poses: np.ndarray, score: np.ndarray, k: int, sep_xy: float = 0.5,
                   sep_yaw: float = 0.5, pool: int = 50) -> np.ndarray:
    """Indices of up to k poses (N, 3) of the highest score, best first, at most one per
    cell of sep_xy m x sep_xy m x sep_yaw rad (from the best pool * k; a self-similar place,
    a corridor, would otherwise fill the list with one pose and its neighbours)."""
    top = np.argsort(score)[::-1][:pool * k]
    p = poses[top]
    # one per cell of sep_xy x sep_xy x sep_yaw (the best, as top is sorted), vectorized
    cell = np.column_stack([np.floor(p[:, 0] / sep_xy), np.floor(p[:, 1] / sep_xy),
                            np.floor(np.remainder(p[:, 2], 2.0 * math.pi) / sep_yaw)])
    _, first = np.unique(cell, axis=0, return_index=True)
    return top[np.sort(first)[:k]]


def _ms(t: float) -> float:
    return (time.perf_counter() - t) * 1e3


def _with(est: Estimate, **changes) -> Estimate:
    import dataclasses

    return dataclasses.replace(est, **changes)
