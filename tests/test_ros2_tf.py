"""The node's transform buffer (mcl.ros2.tf) against direct planar composition; conversions."""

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
