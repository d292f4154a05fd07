"""The node without a network: the transform buffer (mcl.ros2.tf), conversions, NodeCore."""

import math

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from mcl.ros2 import convert as cv  # noqa: E402
from mcl.ros2.tf import LookupError_, TfBuffer  # noqa: E402
from mcl.types import Pose2D  # noqa: E402

NS = 1_000_000_000


def _tf(p: Pose2D) -> tuple:
    q = cv.quat_from_yaw(p.yaw)
    return (p.x, p.y, 0.0, q.x, q.y, q.z, q.w)


def _planar(tf) -> tuple:
    x, y, _z, qx, qy, qz, qw = tf
    return (x, y, math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz)))


def test_chain_interpolation_and_failures():
    buf = TfBuffer()
    a, b = Pose2D(1.0, 2.0, 0.3), Pose2D(2.0, 2.5, 0.9)
    buf.set("odom", "base_footprint", 10 * NS, _tf(a), False)
    buf.set("odom", "base_footprint", 11 * NS, _tf(b), False)
    buf.set("base_footprint", "base_link", 0, _tf(Pose2D(0.0, 0.0, 0.0)), True)
    buf.set("base_link", "laser", 0, _tf(Pose2D(0.2, -0.1, math.pi / 2)), True)
    # exact at a sample, interpolated between (linear x/y, slerp yaw)
    assert _planar(buf.lookup("odom", "base_link", 10 * NS)) == pytest.approx(
        (a.x, a.y, a.yaw), abs=1e-12)
    mid = _planar(buf.lookup("odom", "base_link", int(10.25 * NS)))
    assert mid == pytest.approx((1.25, 2.125, 0.45), abs=1e-9)
    # odom -> laser composes the chain; the inverse direction inverts it
    got = _planar(buf.lookup("odom", "laser", 11 * NS))
    want = b.compose(Pose2D(0.2, -0.1, math.pi / 2))
    assert got == pytest.approx((want.x, want.y, want.yaw), abs=1e-9)
    inv = _planar(buf.lookup("laser", "odom", 11 * NS))
    w = want.inverse()
    assert inv == pytest.approx((w.x, w.y, w.yaw), abs=1e-9)
    for stamp, reason in ((12 * NS, "future"), (9 * NS, "past")):
        with pytest.raises(LookupError_) as e:
            buf.lookup("odom", "base_link", stamp)
        assert e.value.reason == reason
    with pytest.raises(LookupError_) as e:
        buf.lookup("odom", "ghost", 10 * NS)
    assert e.value.reason == "unconnected"
    # bad transforms are refused with a reason; clear() keeps the static ones
    assert buf.set("odom", "x", 0, (0, 0, 0, 0, 0, 0, 0), False)
    assert buf.set("odom", "x", 0, (math.nan, 0, 0, 0, 0, 0, 1), False)
    buf.clear()
    assert _planar(buf.lookup("base_footprint", "laser", None))[0] == pytest.approx(0.2)
    with pytest.raises(LookupError_):
        buf.lookup("odom", "base_link", 10 * NS)


def test_stamps_and_covariance_round_trip():
    for s in (0.0, 12.345678901, 1.7e9 + 0.123456789):
        ns = cv.s_to_ns(s)
        assert cv.s_to_ns(cv.ns_to_s(ns)) == ns
        t = cv.ns_to_time(ns)
        assert cv.time_to_ns(t) == ns and 0 <= t.nanosec < NS
    c = np.array([[0.1, 0.01, 0.002], [0.01, 0.2, 0.003], [0.002, 0.003, 0.05]])
    six = np.array(cv.covariance6(c)).reshape(6, 6)
    assert six[5, 5] == 0.05 and six[0, 5] == 0.002 and six[2, 2] == 0.0
    assert np.array_equal(cv.covariance3(six), c)
    for yaw in (-3.0, -0.5, 0.0, 1.0, 3.1):
        assert cv.yaw_of(cv.quat_from_yaw(yaw)) == pytest.approx(yaw, abs=1e-12)
        assert cv.mount_from((0, 0, 0, *vars(cv.quat_from_yaw(yaw, True)).values())
                             ).upside_down


def test_node_core_without_network(tmp_path, small, demo_map):
    """NodeCore fed directly (no DDS): one pose per scan, map -> odom consistent, a replay
    restart re-initialises, nav2's saved-pose file round-trips."""
    from mcl.config import Config
    from mcl.ros2 import msgs as m
    from mcl.ros2.node import NodeCore, NodeOptions, load_saved_pose

    saved = tmp_path / "amcl_saved_pose"
    t = [0.0]
    core = NodeCore(Config(), NodeOptions(initial_pose=small.initial_pose,
                                          saved_pose_filepath=str(saved), save_pose_rate=1.0),
                    demo_map, clock=lambda: t[0])
    core.on_tf(m.TFMessage(transforms=[cv.transform_msg(
        "base_link", "laser", small.mount.as_pose(), 0)]), True)
    poses = []
    for step in small.steps[:30]:
        ns = cv.s_to_ns(step.scan.stamp)
        core.on_scan(cv.scan_msg(step.scan, "laser", ns))
        assert not core.process().amcl_pose  # its odometry has not arrived: it waits
        core.on_tf(m.TFMessage(transforms=[cv.transform_msg("odom", "base_link", step.odom,
                                                            ns)]), False)
        t[0] += 0.1
        out = core.process()
        assert len(out.amcl_pose) == 1 and len(out.tf) == 1
        pose = cv.pose2d_of(out.amcl_pose[0].pose.pose)
        tf = out.tf[0].transforms[0].transform
        base = Pose2D(tf.translation.x, tf.translation.y, cv.yaw_of(tf.rotation)).compose(
            step.odom)
        assert (base.x, base.y) == pytest.approx((pose.x, pose.y), abs=1e-9)
        if out.particle_cloud:
            cloud = out.particle_cloud[0]()  # built on demand
            assert len(m.ParticleCloud.deserialize(cloud.serialize()).particles) > 0
        poses.append(pose)
    assert np.hypot(poses[-1].x - small.steps[29].truth[0],
                    poses[-1].y - small.steps[29].truth[1]) < 0.3
    got = load_saved_pose(str(saved))  # saved at save_pose_rate (1 Hz of the clock)
    assert got is not None and got[1] == "map"
    assert min(abs(got[0].x - p.x) + abs(got[0].y - p.y) for p in poses) < 4e-6
    core.save_pose()
    got = load_saved_pose(str(saved))
    assert (got[0].x, got[0].y) == pytest.approx((poses[-1].x, poses[-1].y), abs=2e-6)
    # a replay restarting: stamps 1 s+ back clear the buffer and re-initialise
    # (the player's /tf of the restart arrives first, then its scan: that scan is used)
    first = small.steps[0]
    ns0 = cv.s_to_ns(first.scan.stamp)
    core.on_tf(m.TFMessage(transforms=[cv.transform_msg("odom", "base_link", first.odom,
                                                        ns0)]), False)
    core.on_scan(cv.scan_msg(first.scan, "laser", ns0))
    assert "time_reset" in core.issues and "tf_jump_back" in core.issues and core.loc is None
    out = core.process()
    assert len(out.amcl_pose) == 1 and core.n_dropped == 0
    p0 = cv.pose2d_of(out.amcl_pose[0].pose.pose)
    assert np.hypot(p0.x - first.truth[0], p0.y - first.truth[1]) < 0.5
