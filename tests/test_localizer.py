"""The Localizer API as navigation code uses it (library only, no I/O): initialisation, the
update step and its Estimate, the motion gate, determinism, KLD set sizes, resampling
schedules, recovery from kidnapping, preprocessing stages and the sensor / motion models."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mcl.config import Config, load_config
from mcl.errors import PoseError, StateError
from mcl.estimate import weighted_stats
from mcl.localizer import Localizer
from mcl.types import Estimate, Pose2D, Scan

TIMING_KEYS = {"predict", "preprocess", "weigh", "estimate", "resample", "total"}


def cfg(**sections) -> Config:
    return load_config(None, sections or None)


@pytest.fixture
def make_loc(demo_map, demo_field, small):
    """``make_loc(config=None, share_field=True, **kw)``: a Localizer on the demo map with the
    simulated mount; the default-laser likelihood field is shared when the laser section only
    changes the model type / combination."""

    def make(config: Config | None = None, share_field: bool = True, **kw) -> Localizer:
        config = config or Config()
        field = demo_field if share_field else None
        kw.setdefault("mount", small.mount)
        return Localizer(demo_map, config, field=field, **kw)

    return make


def track(loc: Localizer, steps) -> tuple[np.ndarray, list[Estimate]]:
    ests = [loc.update(s.odom, s.scan) for s in steps]
    return np.array([e.pose.as_array() for e in ests]), ests


def pose_err(p: Pose2D, truth) -> float:
    return math.hypot(p.x - truth[0], p.y - truth[1])


def offset(p: Pose2D, dx=0.0, dy=0.0, dyaw=0.0) -> Pose2D:
    """An odometry pose moved by (dx, dy) in the odom frame and turned by dyaw."""
    return Pose2D(p.x + dx, p.y + dy, math.remainder(p.yaw + dyaw, 2.0 * math.pi))


# ------------------------------------------------------------------------------- initialisation


def test_update_before_initialisation_is_a_state_error(make_loc, small):
    loc = make_loc()
    assert not loc.initialized and loc.estimate is None
    s = small.steps[0]
    with pytest.raises(StateError, match="set_pose|start_global"):
        loc.update(s.odom, s.scan)
    with pytest.raises(StateError):
        loc.pose_at(s.odom)


def test_set_pose_without_covariance_uses_the_initial_cov_defaults(make_loc):
    loc = make_loc()
    pose = Pose2D(2.0, 9.5, 0.3)
    loc.set_pose(pose)
    pf = loc.config.particle_filter
    p = loc.particles.poses
    assert len(loc.particles) == pf.max_particles and loc.initialized
    np.testing.assert_allclose(loc.particles.weights, 1.0 / pf.max_particles)
    np.testing.assert_allclose(p.mean(axis=0), pose.as_array(), atol=0.05)
    cov = np.cov(p.T)
    np.testing.assert_allclose(np.diag(cov), [pf.initial_cov_xx, pf.initial_cov_yy,
                                              pf.initial_cov_aa], rtol=0.15)
    assert abs(cov[0, 1]) < 0.03


def test_set_pose_with_covariance(make_loc):
    loc = make_loc()
    c = np.array([[0.04, 0.015, 0.0], [0.015, 0.09, 0.0], [0.0, 0.0, 0.01]])
    loc.set_pose(Pose2D(5.0, 9.5, -1.0), c)
    np.testing.assert_allclose(np.cov(loc.particles.poses.T), c, atol=0.01, rtol=0.15)
    # a zero covariance puts every particle on the pose
    loc.set_pose(Pose2D(5.0, 9.5, -1.0), np.zeros((3, 3)))
    np.testing.assert_allclose(loc.particles.poses, np.tile([5.0, 9.5, -1.0], (2000, 1)))
    # headings are wrapped around +-pi
    loc.set_pose(Pose2D(5.0, 9.5, 3.1), np.diag([0.01, 0.01, 0.04]))
    yaw = loc.particles.poses[:, 2]
    assert np.all((yaw >= -math.pi) & (yaw < math.pi)) and np.any(yaw < 0.0)


@pytest.mark.parametrize("cov", [np.eye(2), np.diag([0.1, -0.5, 0.1]),
                                 np.full((3, 3), np.nan)])
def test_set_pose_rejects_bad_covariances(make_loc, cov):
    with pytest.raises(PoseError, match="covariance"):
        make_loc().set_pose(Pose2D(2.0, 9.5, 0.0), cov)


def test_start_global_spreads_particles_over_free_space(make_loc, demo_map, small):
    loc = make_loc()
    loc.start_global()
    p = loc.particles.poses
    assert len(p) == loc.config.particle_filter.max_particles
    g = demo_map.world_to_grid(p[:, :2])
    ix, iy = np.floor(g[:, 0]).astype(int), np.floor(g[:, 1]).astype(int)
    assert np.all(demo_map.free[iy, ix])
    xmin, xmax, ymin, ymax = demo_map.extent()
    assert np.ptp(p[:, 0]) > 0.6 * (xmax - xmin) and np.ptp(p[:, 1]) > 0.6 * (ymax - ymin)
    assert np.all((p[:, 2] >= -math.pi) & (p[:, 2] <= math.pi)) and np.std(p[:, 2]) > 1.5
    est = loc.update(small.steps[0].odom, small.steps[0].scan)
    assert est.updated and not est.converged and est.n_clusters > 100


# ------------------------------------------------------------------------------- update


def test_update_returns_a_complete_estimate(make_loc, small):
    loc = make_loc()
    loc.set_pose(small.initial_pose)
    for s in small.steps[:40]:
        est = loc.update(s.odom, s.scan)
        assert isinstance(est, Estimate) and isinstance(est.pose, Pose2D)
        assert est.pose.is_finite() and est.mean_pose.is_finite()
        for c in (est.covariance, est.mean_covariance):
            assert c.shape == (3, 3) and np.all(np.isfinite(c))
            np.testing.assert_allclose(c, c.T, atol=1e-12)
            assert np.linalg.eigvalsh(c).min() >= -1e-12
        assert isinstance(est.converged, bool) and isinstance(est.updated, bool)
        assert 0.0 < est.ess <= est.n_particles + 1e-9
        assert est.stamp == s.scan.stamp
        assert "total" in est.timing_ms and all(v >= 0.0 for v in est.timing_ms.values())
        if est.updated:
            assert set(est.timing_ms) >= TIMING_KEYS
            assert 0 < est.preprocess["beams_used"] <= loc.config.laser.max_beams
            assert est.preprocess["beams_valid"] >= est.preprocess["beams_used"]
    assert est.converged and pose_err(est.pose, s.truth) < 0.1
    # ``estimate`` is the estimate the last update() returned, coasting steps included
    assert loc.estimate is est and loc.n_updates > 5


def test_first_update_always_runs_the_sensor_update(make_loc, small):
    loc = make_loc()
    loc.set_pose(small.initial_pose)
    s = small.steps[0]
    assert loc.update(s.odom, s.scan).updated
    assert not loc.update(s.odom, s.scan).updated  # no motion since: gated


def test_scan_none_runs_no_sensor_update_and_odom_none_means_still(make_loc, small):
    loc = make_loc()
    loc.set_pose(small.initial_pose)
    s = small.steps[0]
    e0 = loc.update(s.odom, s.scan)
    moved = offset(s.odom, dx=1.0)
    e1 = loc.update(moved, None)
    assert not e1.updated and math.isnan(e1.stamp)
    expected = e0.pose.compose(s.odom.inverse().compose(moved))  # coasting on odometry
    assert (e1.pose.x, e1.pose.y) == pytest.approx((expected.x, expected.y), abs=1e-9)
    e2 = loc.update(None, s.scan)  # no odometry: the robot is taken to be still
    assert not e2.updated and e2.pose.is_finite()


# ------------------------------------------------------------------------------- gating


@pytest.fixture
def gated(make_loc, small):
    """A localizer after its first (forced) update, gates update_min_d 0.25 / min_a 0.2."""
    loc = make_loc(cfg(particle_filter={"update_min_d": 0.25, "update_min_a": 0.2}))
    loc.set_pose(small.initial_pose)
    s = small.steps[0]
    first = loc.update(s.odom, s.scan)
    assert first.updated
    return loc, s.odom, s.scan, first


def test_small_motion_is_gated_and_the_pose_follows_odometry(gated):
    loc, odom0, scan, first = gated
    weights = loc.particles.weights.copy()
    for k, d in enumerate((0.05, 0.10, 0.15, 0.20), start=1):
        odom = offset(odom0, dx=d * math.cos(odom0.yaw + 0.3), dy=d * math.sin(odom0.yaw + 0.3),
                      dyaw=0.03 * k)
        est = loc.update(odom, scan)
        assert not est.updated
        expected = first.pose.compose(odom0.inverse().compose(odom))
        assert est.pose.x == pytest.approx(expected.x, abs=1e-9)
        assert est.pose.y == pytest.approx(expected.y, abs=1e-9)
        assert est.pose.yaw == pytest.approx(expected.yaw, abs=1e-9)
        assert est.timing_ms.keys() == {"total"}
    np.testing.assert_array_equal(loc.particles.weights, weights)  # no sensor update ran
    assert loc.n_updates == 1


def test_travelled_distance_is_the_euclidean_norm(gated):
    """0.2 m in x and 0.2 m in y is 0.28 m travelled: with update_min_d 0.25 this updates
    (nav2 compares |dx| and |dy| with update_min_d separately and would not)."""
    loc, odom0, scan, _ = gated
    assert loc.update(offset(odom0, dx=0.2, dy=0.2), scan).updated


def test_travel_below_the_gate_along_one_axis_does_not_update(gated):
    loc, odom0, scan, _ = gated
    assert not loc.update(offset(odom0, dx=0.2), scan).updated
    assert not loc.update(offset(odom0, dx=0.1, dy=0.2), scan).updated  # 0.224 m
    assert loc.update(offset(odom0, dx=0.16, dy=0.2), scan).updated  # 0.256 m


def test_gate_accumulates_motion_since_the_last_update(gated):
    loc, odom0, scan, _ = gated
    seen = [loc.update(offset(odom0, dx=0.1 * k), scan).updated for k in (1, 2, 3, 4, 5)]
    assert seen == [False, False, True, False, False]  # 0.3 m, then from there on


def test_rotation_gate(gated):
    loc, odom0, scan, _ = gated
    assert not loc.update(offset(odom0, dyaw=0.15), scan).updated
    assert loc.update(offset(odom0, dyaw=0.25), scan).updated
    # turning across +-pi is measured the short way round
    here = offset(odom0, dyaw=0.25)
    to_pi = Pose2D(here.x, here.y, 3.10)
    loc.update(to_pi, scan, force=True)
    # (the scan, taken at yaw 0, fits poorly at 3.10 rad: a pose in doubt weighs every scan
    # with motion, mcl.health.HealthMonitor.in_doubt; this checks the gate alone)
    loc.health.reset()
    assert not loc.health.in_doubt
    assert not loc.update(Pose2D(here.x, here.y, -3.10), scan).updated  # 0.083 rad


def test_force_and_request_update(gated):
    loc, odom0, scan, _ = gated
    small_move = offset(odom0, dx=0.05)
    assert not loc.update(small_move, scan).updated
    assert loc.update(small_move, scan, force=True).updated
    assert not loc.update(offset(odom0, dx=0.1), scan).updated
    loc.request_update()
    assert loc.update(offset(odom0, dx=0.11), scan).updated
    assert not loc.update(offset(odom0, dx=0.12), scan).updated  # a request is used once


def test_scan_change_gate_updates_when_the_scan_moved_but_odometry_did_not(make_loc, small):
    """Odometry that misses a turn (wheel slip) still gets a sensor update: the scan changed."""
    s = small.steps[0]
    turned = dataclasses.replace(s.scan, ranges=np.roll(s.scan.ranges, 12))
    for thr, expect in ((0.05, True), (0.0, False)):
        loc = make_loc(cfg(particle_filter={"update_min_d": 0.25, "update_min_a": 0.2,
                                            "update_min_scan_change": thr}))
        loc.set_pose(small.initial_pose)
        assert loc.update(s.odom, s.scan).updated
        assert not loc.update(s.odom, s.scan).updated  # same scan, no motion
        assert loc.update(s.odom, turned).updated is expect
        if expect:
            assert not loc.update(s.odom, turned).updated  # compared with the last update's


def test_slip_moves_the_configured_share_of_particles_with_the_slip_noise():
    from mcl.config import MotionConfig
    from mcl.motion import MotionModel

    still = Pose2D(1.0, 2.0, 0.5)  # no odometry motion: the nominal model adds no noise
    p = np.tile([1.0, 2.0, 3.1], (40000, 1))
    MotionModel(MotionConfig(slip_ratio=0.1, slip_yaw=0.2, slip_xy=0.05)).apply(
        p, still, still, np.random.default_rng(0))
    moved = np.any(p != [1.0, 2.0, 3.1], axis=1)
    assert moved.mean() == pytest.approx(0.1, abs=0.006)
    dyaw = np.remainder(p[moved, 2] - 3.1 + np.pi, 2 * np.pi) - np.pi
    assert np.all((p[:, 2] >= -np.pi) & (p[:, 2] < np.pi))  # wrapped across +-pi
    assert dyaw.std() == pytest.approx(0.2, rel=0.05)
    assert p[moved, 0].std() == pytest.approx(0.05, rel=0.05)
    q = np.tile([1.0, 2.0, 3.1], (1000, 1))
    MotionModel(MotionConfig(slip_ratio=0.0)).apply(q, still, still, np.random.default_rng(0))
    assert np.all(q == [1.0, 2.0, 3.1])


# ------------------------------------------------------------------------------- determinism


def test_same_seed_same_trajectory_different_seed_different(make_loc, small):
    runs = {}
    for name, seed in (("a", 11), ("b", 11), ("c", 12)):
        loc = make_loc(cfg(particle_filter={"random_seed": seed}))
        loc.set_pose(small.initial_pose)
        poses, ests = track(loc, small.steps)
        runs[name] = (poses, [e.n_particles for e in ests], loc.particles.poses.copy())
    np.testing.assert_array_equal(runs["a"][0], runs["b"][0])
    assert runs["a"][1] == runs["b"][1]
    np.testing.assert_array_equal(runs["a"][2], runs["b"][2])
    assert not np.array_equal(runs["a"][0], runs["c"][0])
    assert not np.array_equal(runs["a"][2], runs["c"][2])


def test_global_localization_is_deterministic_too(make_loc, small):
    out = []
    for _ in range(2):
        loc = make_loc(cfg(particle_filter={"random_seed": 4}))
        loc.start_global()
        out.append(track(loc, small.steps[:30])[0])
    np.testing.assert_array_equal(out[0], out[1])


# ------------------------------------------------------------------------------- KLD


def test_kld_converged_set_shrinks_to_min_particles(make_loc, small):
    loc = make_loc(cfg(particle_filter={"min_particles": 300, "max_particles": 3000}))
    loc.set_pose(small.initial_pose)
    _, ests = track(loc, small.steps)
    sizes = [e.n_particles for e in ests if e.updated]
    assert sizes[0] == 3000
    assert ests[-1].converged
    assert 300 <= len(loc.particles) <= 330
    assert max(sizes[5:]) < 1000


def test_global_seeding_from_the_first_scan_finds_the_robot(make_loc, small):
    # start_global() weighs global_candidates uniform poses against the first scan and draws
    # the set from them, so the robot need not drive before it is found (nav2: it must).
    for seed in (0, 1, 2):
        loc = make_loc(cfg(particle_filter={"random_seed": seed}))
        loc.start_global()
        errors = []
        for s in small.steps:
            est = loc.update(s.odom, s.scan)
            if est.updated:
                errors.append(math.hypot(est.pose.x - s.truth[0], est.pose.y - s.truth[1]))
            if len(errors) == 3:
                break
        assert errors[-1] < 0.25, (seed, errors)


def test_uniform_global_set_without_seeding_keeps_max_particles_at_first(make_loc, small):
    loc = make_loc(cfg(particle_filter={"global_candidates": 0}))
    loc.start_global()
    est = loc.update(small.steps[0].odom, small.steps[0].scan)
    assert est.n_particles == loc.config.particle_filter.max_particles


def test_kld_global_set_starts_at_max_particles(make_loc, small):
    loc = make_loc()
    loc.start_global()
    est = loc.update(small.steps[0].odom, small.steps[0].scan)
    assert est.n_particles == 2000  # the set that was weighed
    assert len(loc.particles) > loc.config.particle_filter.min_particles


# ------------------------------------------------------------------------------- resampling


def _is_uniform(w: np.ndarray) -> bool:
    return bool(np.allclose(w, 1.0 / len(w), rtol=0.0, atol=1e-15))


def test_selective_resampling_resamples_only_when_ess_is_low(make_loc, small):
    ratio = 0.18
    loc = make_loc(cfg(particle_filter={"selective_resampling": True,
                                        "resample_ess_ratio": ratio}))
    loc.set_pose(small.initial_pose)
    decisions = []
    for s in small.steps:
        before = loc.particles.updates_since_resample
        est = loc.update(s.odom, s.scan)
        if not est.updated:
            continue
        resampled = loc.particles.updates_since_resample == 0
        assert resampled == (est.ess < ratio * est.n_particles), (est.ess, est.n_particles)
        if not resampled:
            assert loc.particles.updates_since_resample == before + 1
            assert not _is_uniform(loc.particles.weights)
        decisions.append(resampled)
    assert any(decisions) and not all(decisions)
    assert pose_err(est.pose, small.steps[-1].truth) < 0.1


def test_without_selective_resampling_every_update_resamples(make_loc, small):
    loc = make_loc()
    loc.set_pose(small.initial_pose)
    n = 0
    for s in small.steps[:60]:
        if loc.update(s.odom, s.scan).updated:
            assert loc.particles.updates_since_resample == 0
            assert _is_uniform(loc.particles.weights)
            n += 1
    assert n >= 5


def test_resample_interval(make_loc, small):
    loc = make_loc(cfg(particle_filter={"resample_interval": 3}))
    loc.set_pose(small.initial_pose)
    counters = []
    for s in small.steps:
        est = loc.update(s.odom, s.scan)
        if est.updated:
            counters.append(loc.particles.updates_since_resample)
    assert len(counters) >= 9
    assert counters[:9] == [1, 2, 0, 1, 2, 0, 1, 2, 0]
    assert pose_err(est.pose, s.truth) < 0.1


# ------------------------------------------------------------------------------- recovery

RECOVERY = {"recovery_alpha_slow": 0.001, "recovery_alpha_fast": 0.1}
KIDNAP_AT, RESUME_AT = 349, 850  # (13.6, 13.5) in a room -> (13.7, 9.5) in the corridor


def kidnapped_steps(demo_frames):
    """The demo drive until frame KIDNAP_AT, then the truth teleports to frame RESUME_AT while
    the odometry carries on smoothly (a kidnapped robot). Returns [(odom, scan, truth)]."""
    fr, truth = demo_frames.frames, demo_frames.truth
    seq = [(fr[i].odom, fr[i].scan, truth[i]) for i in range(KIDNAP_AT + 1)]
    glue = fr[KIDNAP_AT].odom.compose(fr[RESUME_AT].odom.inverse())
    seq += [(glue.compose(fr[m].odom), fr[m].scan, truth[m]) for m in range(RESUME_AT, len(fr))]
    return seq


# Recovery driven by the health monitor is on by default (tests/test_health.py); these tests
# are about nav2's alphas, so it is switched off here unless a test says otherwise.
NO_HEALTH_RECOVERY = {"recovery": False}


def run_kidnapped(make_loc, demo_frames, pf: dict, health: dict | None = None):
    loc = make_loc(cfg(particle_filter=pf,
                       health=NO_HEALTH_RECOVERY if health is None else health),
                   mount=demo_frames.mount)
    assert loc.config.particle_filter.recovery_candidates > 0  # scan-guided random particles
    seq = kidnapped_steps(demo_frames)
    loc.set_pose(Pose2D.from_array(seq[0][2]))
    errs, injected = [], 0
    for odom, scan, truth in seq:
        est = loc.update(odom, scan)
        injected += int(est.preprocess.get("random_particles", 0))
        errs.append(pose_err(est.pose, truth))
    errs = np.array(errs)
    run_kidnapped.last_health = est.health
    return errs[: KIDNAP_AT + 1], errs[KIDNAP_AT + 1:], injected


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kidnapped_robot_recovers_with_random_particles(make_loc, demo_frames, seed):
    """Random particles drawn from 20k uniform poses weighed against the scan (sensor
    resetting): found again with every seed (uniform random particles, nav2's way, found the
    robot in 0 of 5 seeds with the default sigma_hit 0.08 while this was measured)."""
    before, after, injected = run_kidnapped(make_loc, demo_frames,
                                            {**RECOVERY, "random_seed": seed})
    assert before.max() < 0.15  # tracking fine until the kidnapping
    assert after[:5].min() > 2.0  # the teleport moved the truth away from the estimate
    assert injected > 0
    assert after[-30:].max() < 0.2  # found again by the end (66 s after the kidnapping)


def test_kidnapped_robot_without_recovery_stays_lost(make_loc, demo_frames):
    """Alphas 0 and the health monitor's recovery off (the default has it on): never found
    again, and the health says so."""
    before, after, injected = run_kidnapped(make_loc, demo_frames, {})
    assert before.max() < 0.15
    assert injected == 0
    assert after[-30:].min() > 1.0
    assert run_kidnapped.last_health.status == "lost"


def test_kidnapped_robot_recovers_with_the_defaults(make_loc, demo_frames):
    before, after, _ = run_kidnapped(make_loc, demo_frames, {}, health={})
    assert before.max() < 0.15
    assert after[-30:].max() < 0.2
    assert run_kidnapped.last_health.status == "ok"


def test_set_pose_far_from_the_truth_without_recovery_stays_wrong(make_loc, demo_frames):
    loc = make_loc(cfg(health=NO_HEALTH_RECOVERY), mount=demo_frames.mount)
    loc.set_pose(Pose2D(16.0, 9.5, 0.0))  # the truth is (2.0, 9.5, 0.0), 14 m west
    est = None
    for f in demo_frames.frames[:400]:
        est = loc.update(f.odom, f.scan)
        assert est.preprocess.get("random_particles", 0) == 0
    assert pose_err(est.pose, demo_frames.truth[399]) > 1.0


# ------------------------------------------------------------------------------- preprocessing


class ProbeStage:
    """A duck-typed preprocessing stage (mcl/preprocess.py) that records its arguments and
    returns ``edit(ranges)``."""

    name = "probe"

    def __init__(self, edit=None):
        self.edit = edit
        self.calls: list[dict] = []
        self.resets = 0

    def process(self, ranges, bearings, laser_xy, pose, covariance, score, stamp):
        self.calls.append({"ranges": ranges.copy(), "bearings": bearings.copy(),
                           "laser_xy": np.array(laser_xy), "pose": np.array(pose),
                           "covariance": np.array(covariance), "score": score,
                           "stamp": stamp})
        out = ranges if self.edit is None else self.edit(ranges.copy())
        return out, {"probe_calls": len(self.calls)}

    def reset(self):
        self.resets += 1

    def summary(self):
        return {"probe_calls": len(self.calls)}


def test_stage_is_called_with_the_documented_arguments(make_loc, small, demo_map):
    stage = ProbeStage()
    loc = make_loc(preprocessor=stage)
    loc.set_pose(small.initial_pose)
    assert stage.resets == 1
    s = small.steps[0]
    expected_pose = weighted_stats(loc.particles.poses, loc.particles.weights)
    est = loc.update(s.odom, s.scan)
    assert len(stage.calls) == 1
    c = stage.calls[0]
    assert c["ranges"].dtype == np.float64 and c["ranges"].shape == (s.scan.n_beams,)
    np.testing.assert_array_equal(c["ranges"], s.scan.ranges.astype(np.float64))
    np.testing.assert_allclose(c["bearings"], small.mount.yaw + s.scan.bearings())
    np.testing.assert_allclose(c["laser_xy"], [small.mount.x, small.mount.y])
    assert c["pose"].shape == (3,) and c["covariance"].shape == (3, 3)
    # the first update does not move (the robot stands still): the pose is the set's mean
    np.testing.assert_allclose(c["pose"], expected_pose.mean, atol=1e-9)
    np.testing.assert_allclose(c["covariance"], expected_pose.cov, atol=1e-9)
    assert c["stamp"] == s.scan.stamp
    occupied = demo_map.grid_to_world(np.argwhere(demo_map.occupied)[:5, ::-1] + 0.5)
    sc = c["score"](np.vstack([occupied, [[2.0, 9.5]]]))
    assert sc.shape == (6,) and np.all((sc >= 0.0) & (sc <= 1.0))
    np.testing.assert_allclose(sc[:5], 1.0)
    assert sc[5] < 0.5  # the corridor centre is far from any wall
    assert est.preprocess["probe_calls"] == 1
    # gated steps do not call the stage; re-initialising resets it
    loc.update(s.odom, s.scan)
    assert len(stage.calls) == 1
    loc.start_global()
    assert stage.resets == 2


def test_stage_that_drops_every_beam_makes_the_update_skip_weighting(make_loc, small):
    loc = make_loc(preprocessor=ProbeStage(lambda r: np.full_like(r, np.nan)))
    loc.set_pose(small.initial_pose)
    weights = loc.particles.weights.copy()
    n = len(loc.particles)
    for s in small.steps[:60]:
        est = loc.update(s.odom, s.scan)
        assert est.pose.is_finite()
        if est.updated:
            assert est.preprocess["beams_used"] == 0 and est.preprocess["beams_valid"] == 0
    assert len(loc.particles) == n  # never resampled
    np.testing.assert_array_equal(loc.particles.weights, weights)
    assert loc.particles.updates_since_resample == 0


def test_stage_corrected_ranges_are_the_ones_used(make_loc, small):
    def keep_front(r):
        r[: len(r) // 2] = np.nan
        return r

    stage_loc = make_loc(preprocessor=ProbeStage(keep_front))
    plain_loc = make_loc()
    for loc in (stage_loc, plain_loc):
        loc.set_pose(small.initial_pose)
    for s in small.steps[:80]:
        est = stage_loc.update(s.odom, s.scan)
        edited = Scan(s.scan.stamp, keep_front(s.scan.ranges.copy()), s.scan.angle_min,
                      s.scan.angle_increment, s.scan.range_min, s.scan.range_max)
        ref = plain_loc.update(s.odom, edited)
        assert est.updated == ref.updated
        if est.updated:
            half = s.scan.ranges[s.scan.n_beams // 2:]
            assert est.preprocess["beams_valid"] == int(np.isfinite(half).sum())
        assert est.pose == ref.pose  # same RNG stream, same beams: the same filter
    np.testing.assert_array_equal(stage_loc.particles.poses, plain_loc.particles.poses)


def test_stage_returning_the_wrong_shape_is_a_state_error(make_loc, small):
    loc = make_loc(preprocessor=ProbeStage(lambda r: r[:10]))
    loc.set_pose(small.initial_pose)
    with pytest.raises(StateError, match="preprocessing stage"):
        loc.update(small.steps[0].odom, small.steps[0].scan)


# ------------------------------------------------------------------------------- models


@pytest.mark.parametrize("combination", ["tempered_log", "nav2"])
@pytest.mark.parametrize("model", ["likelihood_field", "likelihood_field_prob", "beam"])
def test_every_laser_model_tracks_the_demo_recording(make_loc, demo_frames, helpers, model,
                                                     combination):
    loc = make_loc(cfg(laser={"laser_model_type": model, "combination": combination}),
                   mount=demo_frames.mount)
    assert loc.sensor.name == model
    loc.set_pose(Pose2D.from_array(demo_frames.truth[0]))
    poses, ests = track(loc, demo_frames.frames)
    ate_m, ate_deg = helpers.ate(poses, demo_frames.truth)
    assert ate_m < 0.10, (model, combination, ate_m)
    assert ate_deg < 2.0
    if combination == "tempered_log":
        assert np.mean([e.converged for e in ests]) > 0.5
    # nav2's 1 + sum(pz^3) is a flat likelihood: its cluster stays ~0.3 m wide, at the
    # converged_xy_std limit, so its converged flag is rarely set; accuracy is what counts.


def test_beam_skipping_runs_once_converged(make_loc, demo_frames, helpers):
    loc = make_loc(cfg(laser={"laser_model_type": "likelihood_field_prob",
                              "do_beamskip": True}), mount=demo_frames.mount)
    loc.set_pose(Pose2D.from_array(demo_frames.truth[0]))
    poses, _ = track(loc, demo_frames.frames[:600])
    assert helpers.ate(poses, demo_frames.truth[:600])[0] < 0.10
    assert "beams_skipped" in loc.sensor.last_info


def test_omni_motion_model_runs(make_loc, demo_frames, helpers):
    loc = make_loc(cfg(motion={"robot_model_type": "omni"}), mount=demo_frames.mount)
    assert loc.motion.cfg.kind == "omni"
    loc.set_pose(Pose2D.from_array(demo_frames.truth[0]))
    poses, ests = track(loc, demo_frames.frames)
    assert np.all(np.isfinite(poses))
    assert helpers.ate(poses, demo_frames.truth)[0] < 0.10
    assert ests[-1].converged


def test_motion_model_spreads_particles_with_the_alphas(make_loc, small):
    spreads = []
    for a in (0.005, 0.05):
        loc = make_loc(cfg(motion={"alpha1": a, "alpha2": a, "alpha3": a, "alpha4": a}))
        loc.set_pose(Pose2D(2.0, 9.5, 0.0), np.zeros((3, 3)))
        # 1 m forward and a 0.2 rad turn, from odometry (0, 0, 0)
        loc.motion.apply(loc.particles.poses, Pose2D(0.0, 0.0, 0.0), Pose2D(1.0, 0.0, 0.2),
                         loc.rng)
        p = loc.particles.poses
        np.testing.assert_allclose(np.mean(p[:, :2], axis=0), [3.0, 9.5], atol=0.05)
        np.testing.assert_allclose(np.mean(p[:, 2]), 0.2, atol=0.05)
        spreads.append(np.std(p[:, 0]))
    assert spreads[1] > 2.0 * spreads[0] > 0.0
