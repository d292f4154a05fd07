"""Is it lost? The health assessment (mcl.health), recovery on by default, the odometry and
non-finite guards of the Localizer, and what ``mcl localize`` leaves behind when it is stopped.

The kidnap is made as the benchmark makes them (mcl.kidnap.splice of the demo recording: at
t_k the scans and motion of a part of the route 15 m away, odometry continuous)."""

from __future__ import annotations

import csv
import dataclasses
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from mcl.beams import BeamSet
from mcl.config import Config, HealthConfig, from_dict
from mcl.errors import ConfigError
from mcl.health import HealthMonitor, Probe
from mcl.kidnap import kidnap_metrics, splice
from mcl.likelihood import LikelihoodField
from mcl.localizer import Localizer
from mcl.recorder import HEALTH_COLUMNS, health_summary
from mcl.scanfit import scan_agreement
from mcl.sim import scene_from_dict, simulate
from mcl.types import Estimate, Pose2D, Scan


# -- helpers -------------------------------------------------------------------------------
def _est(pose: Pose2D, stamp: float, converged: bool = True) -> Estimate:
    cov = np.diag([0.01, 0.01, 0.001])
    return Estimate(stamp, pose, cov, pose, cov, converged, 900.0, 2000, True, 0.95, 1)


def _beams_seen_from(field: LikelihoodField, pose: Pose2D, n: int = 60) -> BeamSet:
    """End points of beams that hit mapped walls from ``pose`` (ray march on the distance
    field), in the base frame."""
    ang = np.linspace(-math.pi, math.pi, n, endpoint=False)
    ranges = np.empty(n)
    for i, a in enumerate(ang):
        r = 0.1
        while r < 12.0:
            xy = np.array([[pose.x + r * math.cos(pose.yaw + a),
                            pose.y + r * math.sin(pose.yaw + a)]])
            d = field.distance_at(xy)[0]
            if d < 0.03:
                break
            r += max(d * 0.9, 0.02)
        ranges[i] = min(r, 12.0)
    ends = np.column_stack([ranges * np.cos(ang), ranges * np.sin(ang)])
    return BeamSet(np.arange(n), ranges, ang, ends, np.zeros(2), 0.1, 12.0, n, n)


def _drive(loc: Localizer, steps, start: int = 0, stop: int | None = None):
    out = []
    for s in steps[start:stop]:
        out.append(loc.update(s.odom, s.scan))
    return out


# -- the monitor ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def monitor_setup(demo_map, demo_field):
    truth = Pose2D(5.0, 9.5, 0.0)
    beams = _beams_seen_from(demo_field, truth)
    return demo_field, truth, beams


def test_fit_is_high_at_the_right_pose_and_low_at_a_wrong_one(monitor_setup):
    field, truth, beams = monitor_setup
    mon = HealthMonitor(HealthConfig(), field)
    assert mon.fit(truth, beams)[0] > 0.95
    assert mon.fit(Pose2D(15.0, 4.0, 1.0), beams)[0] < 0.5
    # a compact, converged estimate on the wrong pose is not ok for long: the fit says so
    h = mon.assess(_est(Pose2D(15.0, 4.0, 1.0), 0.0), beams)
    assert h.status == "uncertain" and "fit" in h.reason


def test_one_bad_scan_is_uncertain_and_a_sustained_one_with_a_better_match_is_lost(
        monitor_setup):
    field, truth, beams = monitor_setup
    cfg = HealthConfig()
    mon = HealthMonitor(cfg, field)
    wrong = Pose2D(15.0, 4.0, 1.0)
    probe = Probe(truth, 1.0, np.array([truth.as_array()]))
    calls = []

    def run_probe():
        calls.append(1)
        return probe

    assert mon.assess(_est(truth, 0.0), beams, run_probe).status == "ok"
    statuses = [mon.assess(_est(wrong, 0.1 * i), beams, run_probe).status
                for i in range(1, 26)]
    assert statuses[0] == "uncertain"  # one bad scan never cries wolf
    first_lost = statuses.index("lost")
    # lost once suspect for lost_after (1 s at 10 Hz) and the probe found the truth elsewhere
    assert 0.1 * (first_lost + 1) - 0.1 >= cfg.lost_after - 1e-9
    assert all(s == "lost" for s in statuses[first_lost:])
    assert "better" in mon.last.reason and calls
    assert mon.recovery_share(2.6) == cfg.reset_share
    assert mon.recovery_share(2.7) == cfg.inject_share
    # back on the right pose: ok again after ok_after seconds of good fit
    back = [mon.assess(_est(truth, 3.0 + 0.1 * i), beams, run_probe).status
            for i in range(15)]
    assert back[0] == "lost" and back[-1] == "ok"


def test_clutter_that_fits_nowhere_better_is_uncertain_not_lost(monitor_setup):
    """People / glass: the fit is low at the estimate, but no place in the map fits the scan
    better (the probe finds the estimate itself): uncertain for a while, not lost."""
    field, truth, beams = monitor_setup
    mon = HealthMonitor(HealthConfig(), field)
    cluttered = dataclasses.replace(beams, ranges=beams.ranges.copy(),
                                    endpoints=beams.endpoints.copy())
    cluttered.endpoints[::2] *= 0.5  # half the beams end short, on people
    cluttered.ranges[::2] *= 0.5
    fit = mon.fit(truth, cluttered)[0]
    assert 0.3 < fit < 0.8
    probe = Probe(truth, fit, np.array([truth.as_array()]))
    sts = [mon.assess(_est(truth, 0.1 * i), cluttered, lambda: probe).status
           for i in range(40)]
    assert "lost" not in sts and sts[-1] == "uncertain"


def test_scans_without_valid_beams_are_uncertain_never_lost(monitor_setup):
    field, truth, beams = monitor_setup
    mon = HealthMonitor(HealthConfig(), field)
    mon.assess(_est(truth, 0.0), beams)
    empty = dataclasses.replace(beams, indices=beams.indices[:3], ranges=beams.ranges[:3],
                                bearings=beams.bearings[:3], endpoints=beams.endpoints[:3],
                                n_valid=3)
    for i in range(1, 60):
        h = mon.assess(_est(truth, 0.1 * i), empty, lambda: pytest.fail("probed"))
        assert h.status == "uncertain" and "valid beams" in h.reason


def test_outside_the_map_is_lost_at_once_with_a_reason(monitor_setup):
    field, truth, beams = monitor_setup
    mon = HealthMonitor(HealthConfig(), field)
    h = mon.assess(_est(Pose2D(-5.0, 9.5, 0.0), 0.0), beams)
    assert h.status == "lost" and h.reason == "estimate outside the map"
    h = mon.carry(_est(Pose2D(-5.0, 9.5, 0.0), 0.1))
    assert h.status == "lost"


def test_health_config_is_validated():
    assert Config().health.recovery is True
    with pytest.raises(ConfigError, match="fit_lost"):
        from_dict({"health": {"fit_ok": 0.2, "fit_lost": 0.5}})
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict({"health": {"fit_okay": 0.5}})
    with pytest.raises(ConfigError, match="reset_share"):
        from_dict({"health": {"reset_share": 1.5}})


def test_health_summary_episodes():
    st = np.arange(10) * 0.5
    s = ["ok", "lost", "lost", "ok", "uncertain", "lost", "ok", "ok", "ok", "ok"]
    h = health_summary(st, s)
    assert h["lost_episodes"] == [[0.5, 1.0], [2.5, 2.5]]
    assert h["lost_share"] == pytest.approx(0.3) and h["uncertain_share"] == pytest.approx(0.1)


# -- the localizer -------------------------------------------------------------------------
def test_spliced_kidnap_is_lost_and_recovered_with_defaults(demo_frames, demo_map):
    frames, truth = demo_frames.frames, demo_frames.truth
    k, j = 1072, 616  # 15 m along the route (the seeded demo recording)
    fr, tr, tk = splice(frames, truth, k, j)
    assert math.hypot(*(tr[k, :2] - tr[k - 1, :2])) > 10.0
    loc = Localizer(demo_map, Config(), demo_frames.mount)
    a, b = k - 60, k + 160
    loc.set_pose(Pose2D(*tr[a]))
    rows = []
    for i in range(a, b):
        est = loc.update(fr[i].odom, fr[i].scan)
        assert est.pose.is_finite() and est.health is not None
        rows.append((fr[i].scan.stamp, est.health.status,
                     math.hypot(est.pose.x - tr[i, 0], est.pose.y - tr[i, 1])))
    m = kidnap_metrics(*zip(*rows, strict=True), tk)
    assert m["time_to_lost_s"] is not None and m["time_to_lost_s"] <= 2.0, m
    assert m["time_to_recover_s"] is not None and m["time_to_recover_s"] <= 10.0, m
    assert m["false_lost_s"] == 0.0 and rows[-1][1] == "ok"


def test_no_false_lost_on_a_normal_run_with_people(demo_map, helpers):
    doc = helpers.small_scene_doc(effects={"unmapped_objects": {
        "short_weight": 0.05, "persistent": False,
        "people": [{"path": [[3.0, 9.0], [10.0, 9.0]], "radius": 0.25, "speed": 0.8},
                   {"path": [[9.5, 10.0], [2.5, 10.0]], "radius": 0.3, "speed": 0.6},
                   {"position": [6.0, 10.2], "radius": 0.3}]}})
    run = simulate(scene_from_dict(doc), demo_map)
    steps = helpers.steps_from_run(run)
    loc = Localizer(demo_map, Config(), run.mount)
    loc.set_pose(Pose2D.from_array(steps[0].truth))
    ests = _drive(loc, steps)
    status = [e.health.status for e in ests]
    err = [math.hypot(e.pose.x - s.truth[0], e.pose.y - s.truth[1])
           for e, s in zip(ests, steps, strict=True)]
    assert max(err) < 0.3
    assert "lost" not in status
    # people near the robot make some scans uncertain (honestly), never lost
    assert status.count("ok") >= 0.5 * len(status)


def test_empty_scans_in_a_run_are_uncertain_not_lost(small, demo_map):
    loc = Localizer(demo_map, Config(), small.mount)
    loc.set_pose(small.initial_pose)
    _drive(loc, small.steps, 0, 20)
    for s in small.steps[20:60]:
        scan = dataclasses.replace(s.scan, ranges=np.full(s.scan.n_beams, np.nan))
        est = loc.update(s.odom, scan)
        assert est.health.status == "uncertain", est.health
        assert est.pose.is_finite()
    ests = _drive(loc, small.steps, 60, 120)
    assert ests[-1].health.status == "ok"


def test_driving_off_the_map_is_lost_with_a_reason(demo_map):
    loc = Localizer(demo_map, Config())
    loc.set_pose(Pose2D(0.5, 9.5, math.pi), np.diag([1e-4, 1e-4, 1e-5]))
    scan = Scan(0.0, np.full(360, np.inf), -math.pi, 2 * math.pi / 360, 0.1, 12.0)
    est = None
    for i in range(40):  # 4 m towards -x at 1 m/s: the map ends at x = -2
        s = dataclasses.replace(scan, stamp=0.1 * i)
        est = loc.update(Pose2D(0.1 * i, 0.0, 0.0), s)
    assert est.pose.x < -2.0
    assert est.health.status == "lost" and est.health.reason == "estimate outside the map"


def test_absurd_odometry_is_a_skipped_frame_not_nan(small, demo_map):
    loc = Localizer(demo_map, Config(), small.mount)
    loc.set_pose(small.initial_pose)
    _drive(loc, small.steps, 0, 30)
    s = small.steps[30]
    for bad in (Pose2D(1e200, -1e200, 0.5), Pose2D(s.odom.x + 300.0, s.odom.y, s.odom.yaw)):
        est = loc.update(bad, s.scan)
        assert est.pose.is_finite() and np.all(np.isfinite(est.covariance))
        assert est.health.skipped and "frame skipped" in est.health.skipped
        assert not est.updated
    ests = _drive(loc, small.steps, 31, 80)
    assert all(e.pose.is_finite() and not e.health.skipped for e in ests)
    assert np.all(np.isfinite(loc.particles.poses))
    last = small.steps[79].truth
    assert math.hypot(ests[-1].pose.x - last[0], ests[-1].pose.y - last[1]) < 0.3
    assert loc.n_skipped == 2


def test_an_odometry_reset_is_followed_not_skipped_forever(small, demo_map):
    """The odometry frame jumps by 500 m and stays there (a driver restart): one skipped
    frame, then the motion continues from the jump."""
    loc = Localizer(demo_map, Config(), small.mount)
    loc.set_pose(small.initial_pose)
    _drive(loc, small.steps, 0, 30)
    jump = Pose2D(500.0, -200.0, 1.0)
    ests = [loc.update(jump.compose(s.odom), s.scan) for s in small.steps[30:100]]
    assert ests[0].health.skipped and not any(e.health.skipped for e in ests[1:])
    last = small.steps[99].truth
    assert math.hypot(ests[-1].pose.x - last[0], ests[-1].pose.y - last[1]) < 0.3


def test_a_non_finite_particle_set_is_restored_and_reported(small, demo_map):
    loc = Localizer(demo_map, Config(), small.mount)
    loc.set_pose(small.initial_pose)
    _drive(loc, small.steps, 0, 30)
    loc.particles.poses[::7] = np.nan
    est = loc.update(small.steps[30].odom, small.steps[30].scan, force=True)
    assert est.health.restored and est.pose.is_finite() and loc.n_restored == 1
    assert np.all(np.isfinite(loc.particles.poses))
    ests = _drive(loc, small.steps, 31, 60)
    assert not any(e.health.restored for e in ests)


# -- mcl localize ----------------------------------------------------------------------------
def test_localize_writes_health_csv_and_summary(demo_cli_run, helpers):
    assert demo_cli_run.returncode == 0, demo_cli_run.stderr
    out = demo_cli_run.out
    s = helpers.read_summary(out)
    assert s["interrupted"] is False
    h = s["health"]
    assert set(h) >= {"lost_share", "lost_episodes", "uncertain_share"}
    assert h["lost_share"] == 0.0 and h["lost_episodes"] == []
    with open(out / "health.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == HEALTH_COLUMNS
    assert len(rows) - 1 == s["counts"]["frames"]
    assert {r[1] for r in rows[1:]} <= {"ok", "uncertain", "lost"}
    assert "lost" in demo_cli_run.stdout  # the CLI's health line


def test_sigterm_mid_run_still_writes_the_summary(demo, helpers, tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "mcl.cli", "localize", str(demo.recording), "--map",
           str(helpers.DEMO_MAP), "--out", str(out), "--initial-pose", demo.initial_pose_arg,
           "--quiet"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120.0
        # the recorder flushes trajectory.tum within a second of the first processed scans
        tum = out / "trajectory.tum"
        while not (tum.exists() and tum.stat().st_size > 0) and time.monotonic() < deadline:
            if p.poll() is not None:
                pytest.fail(f"mcl localize ended early: {p.stderr.read()}")
            time.sleep(0.05)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60.0)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 128 + signal.SIGTERM, err
    assert "interrupted" in err
    s = helpers.read_summary(out)
    assert s["interrupted"] is True and s["signal"] == "SIGTERM"
    assert "interrupted" in s["error"]
    n = s["counts"]["frames"]
    assert 0 < n < demo.info["scans"]
    assert len(helpers.tum_rows(out / "trajectory.tum")) == n
    with open(out / "health.csv", newline="") as fh:
        assert len(list(csv.reader(fh))) == n + 1
    assert (out / "trajectory.png").is_file() and "health" in s


def test_corrupt_odometry_record_in_a_bag_is_skipped_and_counted(small, tmp_path, helpers):
    """One odometry record of ~1e200 m (a corrupt log record): the scans next to it are
    skipped frames with a note, the run goes on to the end, no pose is NaN."""
    from mcl.cli import main
    from mcl.io import write_rosbag
    from mcl.types import OdomSample

    odom = list(small.run.odom)
    t_scan = small.run.scans[len(small.run.scans) // 2].stamp
    i = int(np.argmin([abs(o.stamp - t_scan) for o in odom]))  # the record at a scan stamp
    odom[i] = OdomSample(odom[i].stamp, Pose2D(1e200, -1e200, 0.3))
    bag = write_rosbag(tmp_path / "corrupt.bag", small.run.scans, odom, small.mount,
                       fmt="ros1")
    out = tmp_path / "out"
    p = small.initial_pose
    assert main(["localize", str(bag), "--map", str(helpers.DEMO_MAP), "--out", str(out),
                 "--initial-pose", f"{p.x!r},{p.y!r},{p.yaw!r}", "--quiet"]) == 0
    s = helpers.read_summary(out)
    c = s["counts"]
    assert c["skipped_frames"] >= 1
    assert any("frame skipped" in n for n in c["notes"])
    rows = np.array(helpers.tum_rows(out / "trajectory.tum"), dtype=np.float64)
    assert len(rows) == c["frames"] == len(small.run.scans) - c["skipped_frames"]
    assert np.all(np.isfinite(rows)) and s["interrupted"] is False
    last = small.steps[-1].truth
    assert math.hypot(rows[-1, 1] - last[0], rows[-1, 2] - last[1]) < 0.3


def test_a_pose_in_doubt_weighs_every_scan_not_only_after_update_min_d(demo_frames, demo_map):
    """While the health is in doubt every scan with motion is a filter update, so the streaks
    that decide lost take scans, not metres of travel (real logs update at 2-5 Hz)."""
    frames, truth = demo_frames.frames, demo_frames.truth
    k, j = 1072, 616
    fr, tr, tk = splice(frames, truth, k, j)
    cfg = Config().replace(particle_filter={"update_min_d": 0.6, "update_min_a": 1.0})
    loc = Localizer(demo_map, cfg, demo_frames.mount)
    a, b = k - 80, k + 120
    loc.set_pose(Pose2D(*tr[a]))
    rows, gated_ok, last = [], 0, None
    for i in range(a, b):
        doubt = loc.health.in_doubt
        moved = last is not None and fr[i].odom.relative_to(last).x != 0.0
        est = loc.update(fr[i].odom, fr[i].scan)
        if doubt and moved:
            assert est.updated, f"scan {i}: in doubt and moving but not weighed"
        gated_ok += int(not doubt and moved and not est.updated)
        last = fr[i].odom
        rows.append((fr[i].scan.stamp, est.health.status,
                     math.hypot(est.pose.x - tr[i, 0], est.pose.y - tr[i, 1])))
    assert gated_ok > 20  # the gate still holds scans back while all is well
    m = kidnap_metrics(*zip(*rows, strict=True), tk)
    assert m["time_to_lost_s"] is not None and m["time_to_lost_s"] <= 2.0, m


def test_localizers_share_no_state_with_the_mirror_stage(demo_frames, demo_map):
    """Three localizers with the mirror stage (the grid-carrying score object) over the same
    kidnap: one alone, two stepped in turn. Update for update the same estimates, health and
    stage outputs: no module-level buffer, cache or RNG draw leaks from one to another (what
    the stage sees also depends on the health: a pose in doubt weighs every scan)."""
    from mcl.jobs.localize import make_stage

    frames, truth = demo_frames.frames, demo_frames.truth
    k, j = 1072, 616
    fr, tr, _ = splice(frames, truth, k, j)
    a, b = k - 30, k + 50
    cfg = Config()

    class Spy:
        name = "spy"

        def __init__(self):
            self.inner = make_stage(cfg, True)
            self.outs = []

        def reset(self):
            self.inner.reset()

        def summary(self):
            return self.inner.summary()

        def process(self, r, bb, lxy, pose, cov, score, stamp):
            out = self.inner.process(r, bb, lxy, pose, cov, score, stamp)
            self.outs.append(np.array(out[0]))
            return out

    def new():
        st = Spy()
        loc = Localizer(demo_map, cfg, demo_frames.mount, st)
        loc.set_pose(Pose2D(*tr[a]))
        return loc, st, []

    def step(run, i):
        loc, _, rows = run
        est = loc.update(fr[i].odom, fr[i].scan)
        rows.append((est.updated, est.health.status, est.health.fit, *est.pose.as_array()))

    alone = new()
    for i in range(a, b):
        step(alone, i)
    x, y = new(), new()
    for i in range(a, b):
        step(x, i)
        step(y, i)
    assert any(r[1] != "ok" for r in alone[2])  # the kidnap put the health in doubt
    for run in (x, y):
        assert run[2] == alone[2]
        assert len(run[1].outs) == len(alone[1].outs) > 20
        for u, (p, q) in enumerate(zip(run[1].outs, alone[1].outs, strict=True)):
            np.testing.assert_array_equal(p, q, err_msg=f"update {u}")


def test_a_fit_below_its_own_level_is_suspect_and_a_probe_finding_nothing_lowers_it(
        monitor_setup):
    """The fit is judged against its running level too: a scan that drops from ~1.0 to 0.85
    (>= fit_ok) is suspect; two probes that find no better match lower the level to what the
    scan gives, so the same fit is ok again (clutter, not a kidnap)."""
    field, truth, beams = monitor_setup
    cfg = HealthConfig()
    mon = HealthMonitor(cfg, field)
    t = 0.0
    for _ in range(30):
        assert mon.assess(_est(truth, t), beams).status == "ok"
        t += 0.1
    assert mon.fit_ref > 0.95 and mon.fit_low > cfg.fit_ok
    # 9 of 60 end points pushed off the walls: fit 0.85
    ends = beams.endpoints.copy()
    ends[:9] *= 0.6
    worse = dataclasses.replace(beams, endpoints=ends)
    f = mon.fit(truth, worse)[0]
    assert cfg.fit_ok <= f < mon.fit_low
    calls = []

    def probe():
        calls.append(1)
        return Probe(truth, f, np.array([truth.as_array()]), f)

    h = mon.assess(_est(truth, t), worse, probe)
    assert h.status == "uncertain" and "below its level" in h.reason
    t_drop = t
    while len(calls) < 2:
        t += 0.1
        h = mon.assess(_est(truth, t), worse, probe)
        assert h.status == "uncertain" and t < t_drop + 2.0
    t += 0.1
    assert mon.assess(_est(truth, t), worse, probe).status == "ok"


# -- the monitor on scripted fits (what the scan gives where) -----------------------------
class _ScriptedFit:
    """Stands in for the monitor's fit lookup: ``table`` maps a place (x, y) to the fit the
    scan gives within 0.5 m of it (``default`` elsewhere); 60 valid beams."""

    def __init__(self, default: float):
        self.default, self.table = default, {}

    def __call__(self, pose: Pose2D, beams) -> tuple[float, int]:
        for (x, y), f in self.table.items():
            if math.hypot(pose.x - x, pose.y - y) < 0.5:
                return f, 60
        return self.default, 60


def _scripted(field, default=1.0):
    mon = HealthMonitor(HealthConfig(), field)
    mon._fit = _ScriptedFit(default)
    return mon, mon._fit


def _settle(mon, pose, beams, t=0.0, n=30):
    for _ in range(n):
        assert mon.assess(_est(pose, t), beams).status == "ok"
        t += 0.1
    return t


def test_a_small_lead_held_on_every_scan_is_lost_but_not_among_people(monitor_setup):
    """A kidnap along a corridor: the estimate fits 0.92, the true place 3 m away 1.0, less
    than probe_margin better on any one scan but on every one: lost within ~1.5 s (the
    summed lead). The same lead where the scan fits below fit_ok near the estimate (a crowd
    in front of the robot) is no evidence: never lost."""
    field, _, beams = monitor_setup
    est_pose, true_place = Pose2D(5.0, 9.5, 0.0), Pose2D(8.0, 9.5, 0.0)
    for near, there, want_lost in ((0.92, 1.0, True), (0.72, 0.80, False)):
        mon, fits = _scripted(field)
        t = _settle(mon, est_pose, beams)
        fits.default = near
        fits.table[(true_place.x, true_place.y)] = there
        probe = Probe(true_place, there, np.array([true_place.as_array()]), near)
        sts, reasons = [], []
        for i in range(50):
            h = mon.assess(_est(est_pose, t + 0.1 * i), beams, lambda p=probe: p)
            sts.append(h.status)
            reasons.append(h.reason)
        if want_lost:
            k = sts.index("lost")
            assert 0.1 * k <= 1.6 and "summed lead" in reasons[k], reasons[k]
        else:
            assert "lost" not in sts


def test_after_a_lowered_level_the_old_level_is_watched(monitor_setup):
    """Two probes finding nothing better lower the level (the fit 0.9 is ok again); the
    scans are still probed now and then while they fit below the old level, and a place
    that then fits clearly better is confirmed: lost, not ok for good."""
    field, _, beams = monitor_setup
    est_pose, true_place = Pose2D(5.0, 9.5, 0.0), Pose2D(8.0, 9.5, 0.0)
    mon, fits = _scripted(field)
    t = _settle(mon, est_pose, beams)
    fits.default = 0.85
    found = {"p": Probe(est_pose, 0.85, np.array([est_pose.as_array()]), 0.85)}
    calls = []

    def probe():
        calls.append(t)
        return found["p"]

    sts = []
    for _ in range(30):
        sts.append(mon.assess(_est(est_pose, t), beams, probe).status)
        t += 0.1
    assert sts[-1] == "ok" and math.isfinite(mon.watch_ref) and mon.fit_ref < 0.9
    n_calls = len(calls)
    # the true place shows up (as the next probe would find it)
    fits.table[(true_place.x, true_place.y)] = 1.0
    found["p"] = Probe(true_place, 1.0, np.array([true_place.as_array()]), 0.85)
    sts = []
    for _ in range(40):
        sts.append(mon.assess(_est(est_pose, t), beams, probe).status)
        t += 0.1
    assert len(calls) > n_calls and "lost" in sts


def test_three_probes_each_beating_the_estimate_are_lost(monitor_setup):
    """Each probe of a suspect streak finds another place fitting clearly better, none of
    them holding up when followed (the true place not yet among them): lost on the third."""
    field, _, beams = monitor_setup
    est_pose = Pose2D(5.0, 9.5, 0.0)
    mon, fits = _scripted(field)
    t = _settle(mon, est_pose, beams)
    fits.default = 0.5
    places = [Pose2D(9.0 + 3.0 * k, 9.5, 0.0) for k in range(6)]
    k = {"i": -1}

    def probe():
        k["i"] += 1
        p = places[k["i"]]
        fits.table = {(p.x, p.y): 0.95}  # fits on the probe's scan only
        return Probe(p, 0.95, np.array([p.as_array()]), 0.5)

    sts, reasons, probes = [], [], []
    for _ in range(30):
        h = mon.assess(_est(est_pose, t), beams, probe)
        fits.table = {}
        sts.append(h.status)
        reasons.append(h.reason)
        probes.append(k["i"] + 1)
        t += 0.1
    j = sts.index("lost")
    assert "3 probes in a row" in reasons[j] and probes[j] == 3


# -- a scan that jumped (mcl.scanfit.scan_agreement) --------------------------------------
# A scan that no longer agrees with the previous one moved by the odometry, and a probe
# finding a place that fits like a correct pose here: lost at once; the same fits without a
# jump wait for the confirmation. An estimate that fits almost nothing (a mirror leaves the
# true place fitting only 0.68) is lost once a place explains half its misfit.
_EST, _THERE = Pose2D(5.0, 9.5, 0.0), Pose2D(15.0, 4.0, 1.0)


def _run_jump(field, beams_before, beams_after, there, near, local, n=12):
    """Settle on beams_before (fit 1.0), then beams_after with the estimate fitting
    ``near`` and _THERE ``there``; the probe finds _THERE (its local fit
    ``local``). (statuses, reasons, probes called so far) over n scans 0.1 s apart."""
    mon = HealthMonitor(HealthConfig(), field)
    mon._fit = fits = _ScriptedFit(1.0)
    t = 0.0
    for _ in range(30):
        assert mon.assess(_est(_EST, t), beams_before, odom=_EST).status == "ok"
        t += 0.1
    fits.default = near
    fits.table[(_THERE.x, _THERE.y)] = there
    calls = []

    def probe():
        calls.append(t)
        return Probe(_THERE, there, np.array([_THERE.as_array()]), local)

    sts, reasons, n_probes = [], [], []
    for _ in range(n):
        h = mon.assess(_est(_EST, t), beams_after, probe, odom=_EST)
        sts.append(h.status)
        reasons.append(h.reason)
        n_probes.append(len(calls))
        t += 0.1
    return sts, reasons, n_probes


def test_scan_agreement_is_high_for_the_same_view_and_low_after_a_jump(demo_field):
    here = _beams_seen_from(demo_field, _EST)
    there = _beams_seen_from(demo_field, _THERE)
    assert scan_agreement(here, _EST, here, _EST) == 1.0
    # the robot drove 0.2 m: the scan from there, moved back by the odometry, agrees
    ahead = Pose2D(_EST.x + 0.2, _EST.y, 0.0)
    assert scan_agreement(here, _EST, _beams_seen_from(demo_field, ahead), ahead) > 0.8
    assert scan_agreement(here, _EST, there, _EST) < 0.45
    few = _beams_seen_from(demo_field, _EST, n=5)
    assert math.isnan(scan_agreement(here, _EST, few, _EST))


def test_a_jump_and_a_place_fitting_at_the_level_is_lost_on_the_first_probe(demo_field):
    here = _beams_seen_from(demo_field, _EST)
    there = _beams_seen_from(demo_field, _THERE)
    # a 0.07 lead over near the estimate: no clear win by probe_margin on its own
    sts, reasons, calls = _run_jump(demo_field, here, there, 1.0, 0.6, 0.93)
    k = sts.index("lost")
    assert calls[k] == 1 and "scan jumped" in reasons[k], reasons
    assert k == HealthConfig().lost_min_scans - 1  # after lost_min_scans scans, not lost_after s
    # the same fits on a scan that did not jump: not lost on that first probe
    sts, reasons, calls = _run_jump(demo_field, here, here, 1.0, 0.6, 0.93)
    assert all("scan jumped" not in r for r in reasons)
    assert "lost" not in sts[:len(sts) // 2]


def test_a_place_explaining_half_the_misfit_of_an_estimate_fitting_nothing_is_lost(
        demo_field):
    here = _beams_seen_from(demo_field, _EST)
    # the estimate fits 0.1, near it 0.45, the true place 0.68 (a mirror): lost
    sts, reasons, _ = _run_jump(demo_field, here, here, 0.68, 0.1, 0.45)
    assert "lost" in sts and "better" in reasons[sts.index("lost")]
    # but a place fitting only 0.5 does not explain half of it: uncertain
    sts, _, _ = _run_jump(demo_field, here, here, 0.5, 0.1, 0.45)
    assert "lost" not in sts
