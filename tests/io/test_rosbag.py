"""ROS 1 / ROS 2 bag reading and writing (mcl.io.rosbag) and open_recording dispatch."""

from __future__ import annotations

import math
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from mcl.config import RecordingConfig
from mcl.errors import RecordingError
from mcl.io import open_recording, write_rosbag
from mcl.io.rosbag import open_rosbag
from mcl.types import LaserMount, OdomSample, Pose2D, Scan, wrap_angle

LAB_BAG = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "quickmcl_lab"
           / "test_drive.bag")
FORMATS = ("ros1", "sqlite3", "mcap")


# --------------------------------------------------------------------------- helpers


def bag_path(tmp_path: Path, fmt: str, name: str = "rec") -> Path:
    return tmp_path / (f"{name}.bag" if fmt == "ros1" else name)


def make_scans(stamps, n=90, seed=0, angle_min=-1.5, inc=None):
    rng = np.random.default_rng(seed)
    inc = inc if inc is not None else 3.0 / (n - 1)
    return [Scan(stamp=float(s), ranges=rng.uniform(0.2, 9.0, n).astype(np.float32),
                 angle_min=angle_min, angle_increment=inc, range_min=0.1, range_max=10.0,
                 time_increment=1e-4, scan_time=0.1) for s in stamps]


def trajectory(t: float) -> Pose2D:
    # yaw crosses +pi around t = 10.3, to exercise shortest-arc interpolation
    return Pose2D(0.5 * (t - 10.0), 0.2 * math.sin(t), wrap_angle(3.0 + 0.5 * (t - 10.0)))


def make_odom(t0=10.0, dt=0.02, n=121):
    return [OdomSample(t0 + dt * j, trajectory(t0 + dt * j)) for j in range(n)]


def interp(odom: list[OdomSample], s: float) -> Pose2D:
    ts = [o.stamp for o in odom]
    i = int(np.searchsorted(ts, s))
    a, b = odom[i - 1], odom[i]
    f = (s - a.stamp) / (b.stamp - a.stamp)
    return Pose2D(a.pose.x + f * (b.pose.x - a.pose.x), a.pose.y + f * (b.pose.y - a.pose.y),
                  wrap_angle(a.pose.yaw + f * wrap_angle(b.pose.yaw - a.pose.yaw)))


def assert_pose(p: Pose2D, q: Pose2D, tol=1e-9):
    assert abs(p.x - q.x) < tol and abs(p.y - q.y) < tol, (p, q)
    assert abs(wrap_angle(p.yaw - q.yaw)) < tol, (p, q)


def yaw_quat(yaw: float, roll: float = 0.0):
    """(x, y, z, w) of Rz(yaw) * Rx(roll)."""
    cz, sz, cr, sr = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(roll / 2), math.sin(roll / 2)
    return (cz * sr, sz * sr, sz * cr, cz * cr)


class CustomBag:
    """Hand-made bags (any frames, topics, stamps, log times) written with rosbags itself."""

    def __init__(self, fmt: str) -> None:
        self.fmt = fmt
        self.ros1 = fmt == "ros1"
        self.ts = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        if "tf2_msgs/msg/TFMessage" not in self.ts.fielddefs:
            self.ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                                "tf2_msgs/msg/TFMessage"))
        self.msgs: list[tuple[int, str, str, object]] = []

    def _header(self, stamp: float, frame: str):
        T = self.ts.types
        ns = int(round(stamp * 1e9))
        t = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        if self.ros1:
            return T["std_msgs/msg/Header"](seq=0, stamp=t, frame_id=frame)
        return T["std_msgs/msg/Header"](stamp=t, frame_id=frame)

    def _add(self, topic, msgtype, msg, log):
        self.msgs.append((int(round(log * 1e9)), topic, msgtype, msg))

    def scan(self, stamp, topic="/scan", frame="laser", log=None, n=36, inc=0.05, angle_max=None,
             seed=0):
        T = self.ts.types
        rng = np.random.default_rng(seed)
        amax = -0.9 + (n - 1) * inc if angle_max is None else angle_max
        msg = T["sensor_msgs/msg/LaserScan"](
            header=self._header(stamp, frame), angle_min=-0.9, angle_max=amax,
            angle_increment=inc, time_increment=0.0, scan_time=0.1, range_min=0.1,
            range_max=10.0, ranges=rng.uniform(0.5, 5.0, n).astype(np.float32),
            intensities=np.zeros(0, dtype=np.float32))
        self._add(topic, "sensor_msgs/msg/LaserScan", msg, stamp if log is None else log)

    def tf(self, stamp, parent, child, xyz=(0.0, 0.0, 0.0), q=(0.0, 0.0, 0.0, 1.0),
           static=False, log=None):
        T = self.ts.types
        tr = T["geometry_msgs/msg/TransformStamped"](
            header=self._header(stamp, parent), child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
                rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))
        self._add("/tf_static" if static else "/tf", "tf2_msgs/msg/TFMessage",
                  T["tf2_msgs/msg/TFMessage"](transforms=[tr]), stamp if log is None else log)

    def write(self, path: Path) -> Path:
        self.msgs.sort(key=lambda m: m[0])
        serialize = self.ts.serialize_ros1 if self.ros1 else self.ts.serialize_cdr
        if self.ros1:
            writer = Writer1(path)
        else:
            writer = Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP
                             if self.fmt == "mcap" else StoragePlugin.SQLITE3)
        with writer:
            conns = {}
            for _t, topic, msgtype, _m in self.msgs:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msgtype, typestore=self.ts)
            for t, topic, msgtype, msg in self.msgs:
                writer.write(conns[topic], t, serialize(msg, msgtype))
        return path


def odom_tf(bag: CustomBag, t0=10.0, dt=0.02, n=121, parent="odom", child="base_link"):
    for o in make_odom(t0, dt, n):
        bag.tf(o.stamp, parent, child, (o.pose.x, o.pose.y, 0.0), yaw_quat(o.pose.yaw))


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("fmt", FORMATS)
def test_roundtrip(tmp_path, fmt):
    stamps = [10.013 + 0.1 * k for k in range(20)]
    scans = make_scans(stamps, seed=1)
    odom = make_odom()
    mount = LaserMount(0.2, -0.05, 0.3, False)
    path = write_rosbag(bag_path(tmp_path, fmt), scans, odom, mount, fmt=fmt)
    with open_recording(path) as rec:
        assert rec.source == {"ros1": "ros1", "sqlite3": "ros2-sqlite3",
                              "mcap": "ros2-mcap"}[fmt]
        assert rec.scan_topic == "/scan"
        assert rec.odom_source == "tf"
        assert rec.path == str(path)
        m = rec.laser_mount
        assert abs(m.x - 0.2) < 1e-9 and abs(m.y + 0.05) < 1e-9 and abs(m.yaw - 0.3) < 1e-9
        assert not m.upside_down
        frames = list(rec.frames())
        assert rec.stats.scans_read == 20
        assert rec.stats.odom_read == len(odom)
    assert [f.index for f in frames] == list(range(20))
    for f, s in zip(frames, scans, strict=True):
        assert abs(f.scan.stamp - s.stamp) < 1e-9
        np.testing.assert_array_equal(f.scan.ranges, s.ranges)
        assert f.scan.ranges.dtype == np.float32
        assert abs(f.scan.angle_min - s.angle_min) < 1e-6  # float32 in the message
        assert abs(f.scan.angle_increment - s.angle_increment) < 1e-7
        assert abs(f.scan.range_max - 10.0) < 1e-6
        assert_pose(f.odom, interp(odom, s.stamp))
    # the yaw wrap at +pi was interpolated along the short arc
    assert any(abs(f.odom.yaw) > 3.1 for f in frames)


@pytest.mark.parametrize("fmt", ["sqlite3", "mcap"])
def test_ros2_storage_file_path(tmp_path, fmt):
    path = write_rosbag(bag_path(tmp_path, fmt), make_scans([10.05, 10.15]), make_odom(),
                        LaserMount(), fmt=fmt)
    storage = next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
    with open_recording(storage) as rec:  # uses the bag folder
        assert rec.path == str(path)
        assert len(list(rec.frames())) == 2


def test_bare_mcap_file(tmp_path):
    path = write_rosbag(tmp_path / "b", make_scans([10.05, 10.15]), make_odom(), LaserMount(),
                        fmt="mcap")
    bare = tmp_path / "bare.mcap"
    next(path.glob("*.mcap")).rename(bare)
    with open_recording(bare) as rec:
        assert rec.source == "ros2-mcap"
        assert len(list(rec.frames())) == 2


def test_write_refuses_overwrite_and_bad_format(tmp_path):
    path = write_rosbag(tmp_path / "a.bag", make_scans([10.1]), make_odom(), None, fmt="ros1")
    with pytest.raises(RecordingError, match="already exists"):
        write_rosbag(path, make_scans([10.1]), make_odom(), None, fmt="ros1")
    with pytest.raises(RecordingError, match="choices"):
        write_rosbag(tmp_path / "x", [], [], None, fmt="ros3")


# --------------------------------------------------------------------------- odometry sources


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_tf_chain_through_intermediate_frame(tmp_path, fmt):
    bag = CustomBag(fmt)
    fp_to_base = Pose2D(0.05, 0.01, 0.1)
    bag.tf(10.0, "base_footprint", "base_link", (fp_to_base.x, fp_to_base.y, 0.12),
           yaw_quat(fp_to_base.yaw), static=True)
    bag.tf(10.0, "base_link", "laser", (0.3, 0.0, 0.2), yaw_quat(-0.2), static=True)
    odom_tf(bag, child="base_footprint")
    stamps = [10.011 + 0.1 * k for k in range(10)]
    for k, s in enumerate(stamps):
        bag.scan(s, seed=k)
    path = bag.write(bag_path(tmp_path, fmt))
    with open_recording(path) as rec:
        assert rec.odom_source == "tf"
        assert rec.odom_chain == ["odom", "base_footprint", "base_link"]
        assert abs(rec.laser_mount.x - 0.3) < 1e-9 and abs(rec.laser_mount.yaw + 0.2) < 1e-9
        frames = list(rec.frames())
    assert len(frames) == 10
    odom = make_odom()
    for f, s in zip(frames, stamps, strict=True):
        # interpolation happens on the composed odom -> base_link pose
        composed = [OdomSample(o.stamp, o.pose.compose(fp_to_base)) for o in odom]
        assert_pose(f.odom, interp(composed, s))


def test_laser_mount_through_chain_and_from_tf(tmp_path):
    bag = CustomBag("ros1")
    bag.tf(10.0, "base_link", "mount", (0.1, 0.0, 0.3), yaw_quat(0.5), static=True)
    odom_tf(bag)
    # mount -> laser only on /tf (an old-style robot_state_publisher)
    for t in (10.0, 11.0):
        bag.tf(t, "mount", "laser", (0.2, 0.0, 0.0), yaw_quat(0.25))
    bag.scan(10.05)
    path = bag.write(tmp_path / "m.bag")
    with open_recording(path) as rec:
        m = rec.laser_mount
        assert rec.laser_mount_source == "/tf"
        assert abs(m.x - (0.1 + 0.2 * math.cos(0.5))) < 1e-9
        assert abs(m.y - 0.2 * math.sin(0.5)) < 1e-9
        assert abs(m.yaw - 0.75) < 1e-9
        assert any("/tf" in n for n in rec.stats.notes)


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3"])
def test_odometry_message_source(tmp_path, fmt):
    stamps = [10.013 + 0.1 * k for k in range(15)]
    odom = make_odom()
    path = write_rosbag(bag_path(tmp_path, fmt), make_scans(stamps), odom, LaserMount(),
                        fmt=fmt, write_tf=False, odom_topic="/wheel_odom")
    with open_recording(path) as rec:
        assert rec.odom_source == "odometry" and rec.odom_topic == "/wheel_odom"
        frames = list(rec.frames())
    assert len(frames) == 15
    for f, s in zip(frames, stamps, strict=True):
        assert_pose(f.odom, interp(odom, s))


def test_odom_source_forced(tmp_path):
    odom = make_odom()
    path = write_rosbag(tmp_path / "b", make_scans([10.05]), odom, LaserMount(), fmt="mcap")
    with open_rosbag(path, RecordingConfig(odom_source="odometry")) as rec:
        assert rec.odom_source == "odometry"
        assert_pose(next(rec.frames()).odom, interp(odom, 10.05))
    with open_rosbag(path, RecordingConfig(odom_source="tf")) as rec:
        assert rec.odom_source == "tf"
    path2 = write_rosbag(tmp_path / "c", make_scans([10.05]), odom, LaserMount(), fmt="mcap",
                         write_tf=False)
    with pytest.raises(RecordingError, match="no odometry.*'odom' to 'base_link'"):
        open_rosbag(path2, RecordingConfig(odom_source="tf"))


def test_missing_odometry(tmp_path):
    path = write_rosbag(tmp_path / "b.bag", make_scans([10.05]), make_odom(), LaserMount(),
                        fmt="ros1", write_tf=False, write_odometry=False)
    with pytest.raises(RecordingError) as e:
        open_recording(path)
    msg = str(e.value)
    assert "no odometry" in msg and "'odom'" in msg and "'base_link'" in msg
    assert "nav_msgs/Odometry" in msg and str(path) in msg


@pytest.mark.parametrize("fmt", FORMATS)
def test_odom_source_none_reads_scan_only_bag(tmp_path, fmt):
    stamps = [10.05, 10.15, 10.25]
    path = write_rosbag(bag_path(tmp_path, fmt), make_scans(stamps), make_odom(), LaserMount(),
                        fmt=fmt, write_tf=False, write_odometry=False)
    with pytest.raises(RecordingError, match="no odometry"):  # "auto" is unchanged
        open_recording(path)
    with open_recording(path, RecordingConfig(odom_source="none")) as rec:
        assert rec.odom_source == "none" and not rec.has_odometry
        frames = list(rec.frames())
        assert any("odom_source is 'none'" in n for n in rec.stats.notes)
    assert [f.scan.stamp for f in frames] == pytest.approx(stamps)
    assert [f.index for f in frames] == [0, 1, 2]
    assert all(f.odom is None for f in frames)


def test_odom_source_none_ignores_present_odometry(tmp_path):
    path = write_rosbag(tmp_path / "b", make_scans([10.05, 10.15]), make_odom(), LaserMount(),
                        fmt="mcap")
    with open_rosbag(path, RecordingConfig(odom_source="none")) as rec:
        frames = list(rec.frames())
        assert rec.stats.odom_read == 0
    assert len(frames) == 2 and all(f.odom is None for f in frames)


def test_odom_source_validated():
    from mcl.errors import ConfigError

    with pytest.raises(ConfigError, match="auto, tf, odometry, none"):
        RecordingConfig(odom_source="gps")


def test_wrong_base_frame_finds_no_odometry(tmp_path):
    path = write_rosbag(tmp_path / "b", make_scans([10.05]), make_odom(), LaserMount(),
                        fmt="mcap", write_odometry=False, base_frame="base_footprint")
    with pytest.raises(RecordingError, match="odom->base_footprint"):
        open_recording(path)


def test_odometry_gap_clamp_and_skip(tmp_path):
    # odometry covers [10.0, 12.4]; max_odom_gap 0.5
    stamps = [9.3, 9.7, 10.5, 12.7, 13.1]
    odom = make_odom()
    path = write_rosbag(tmp_path / "b", make_scans(stamps), odom, LaserMount(), fmt="mcap")
    with open_recording(path, RecordingConfig(max_odom_gap=0.5)) as rec:
        frames = list(rec.frames())
        assert rec.stats.skipped_no_odom == 2
    assert [round(f.scan.stamp, 6) for f in frames] == [9.7, 10.5, 12.7]
    assert_pose(frames[0].odom, odom[0].pose)  # clamped to the first sample
    assert_pose(frames[1].odom, interp(odom, 10.5))
    assert_pose(frames[2].odom, odom[-1].pose)  # clamped to the last sample


# --------------------------------------------------------------------------- laser mount


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_laser_mount_upside_down(tmp_path, fmt):
    path = write_rosbag(bag_path(tmp_path, fmt), make_scans([10.05]), make_odom(),
                        LaserMount(0.1, 0.02, 0.5, True), fmt=fmt)
    with open_recording(path) as rec:
        m = rec.laser_mount
        assert m.upside_down
        assert abs(m.x - 0.1) < 1e-9 and abs(m.y - 0.02) < 1e-9 and abs(m.yaw - 0.5) < 1e-9
    with open_recording(path, RecordingConfig(laser_upside_down=False)) as rec:
        assert not rec.laser_mount.upside_down
        assert abs(rec.laser_mount.yaw - 0.5) < 1e-9


def test_laser_mount_pitched_upside_down(tmp_path):
    bag = CustomBag("ros1")
    # pitch pi = yaw pi + roll pi: z down, x axis backwards
    bag.tf(10.0, "base_link", "laser", (0.0, 0.0, 0.3), (0.0, 1.0, 0.0, 0.0), static=True)
    odom_tf(bag)
    bag.scan(10.05)
    with open_recording(bag.write(tmp_path / "p.bag")) as rec:
        assert rec.laser_mount.upside_down
        assert abs(abs(rec.laser_mount.yaw) - math.pi) < 1e-9


def test_laser_pose_override(tmp_path):
    path = write_rosbag(tmp_path / "b", make_scans([10.05]), make_odom(),
                        LaserMount(0.1, 0.0, 0.2, False), fmt="mcap")
    cfg = RecordingConfig(laser_pose=(1.0, 2.0, 0.5))
    with open_recording(path, cfg) as rec:
        assert rec.laser_mount == LaserMount(1.0, 2.0, 0.5, False)
        assert rec.laser_mount_source == "config"
    cfg = RecordingConfig(laser_pose=(1.0, 2.0, 0.5), laser_upside_down=True)
    with open_recording(path, cfg) as rec:
        assert rec.laser_mount == LaserMount(1.0, 2.0, 0.5, True)
    # no /tf_static at all: the override alone is enough
    path2 = write_rosbag(tmp_path / "c", make_scans([10.05]), make_odom(), None, fmt="mcap",
                         write_tf_static=False)
    with open_recording(path2, RecordingConfig(laser_pose=(0.0, 0.0, 0.0))) as rec:
        assert len(list(rec.frames())) == 1


def test_scan_in_base_frame_is_identity(tmp_path):
    path = write_rosbag(tmp_path / "b", make_scans([10.05]), make_odom(), None, fmt="mcap",
                        write_tf_static=False, laser_frame="base_link")
    with open_recording(path) as rec:
        assert rec.laser_mount == LaserMount()


def test_missing_laser_transform(tmp_path):
    path = write_rosbag(tmp_path / "b.bag", make_scans([10.05]), make_odom(), None, fmt="ros1",
                        write_tf_static=False, laser_frame="hokuyo")
    with pytest.raises(RecordingError) as e:
        open_recording(path)
    msg = str(e.value)
    assert "'base_link'" in msg and "'hokuyo'" in msg
    assert "recording.laser_pose" in msg and "--laser-pose" in msg


# --------------------------------------------------------------------------- topics and scans


def test_two_scan_topics_need_a_choice(tmp_path):
    bag = CustomBag("mcap")
    bag.tf(10.0, "base_link", "laser", static=True)
    odom_tf(bag)
    bag.scan(10.05, topic="/scan_front")
    bag.scan(10.06, topic="/scan_rear")
    path = bag.write(tmp_path / "two")
    with pytest.raises(RecordingError) as e:
        open_recording(path)
    assert "/scan_front" in str(e.value) and "/scan_rear" in str(e.value)
    assert "recording.scan_topic" in str(e.value)
    with open_recording(path, RecordingConfig(scan_topic="/scan_rear")) as rec:
        frames = list(rec.frames())
        assert rec.scan_topic == "/scan_rear"
    assert len(frames) == 1 and abs(frames[0].scan.stamp - 10.06) < 1e-9
    with pytest.raises(RecordingError, match="/scan_side"):
        open_recording(path, RecordingConfig(scan_topic="/scan_side"))


def test_no_scan_topic(tmp_path):
    path = write_rosbag(tmp_path / "b", [], make_odom(), None, fmt="mcap")
    with pytest.raises(RecordingError, match="no sensor_msgs/LaserScan topic"):
        open_recording(path)


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3"])
def test_non_monotonic_scans_skipped(tmp_path, fmt):
    bag = CustomBag(fmt)
    bag.tf(10.0, "base_link", "laser", static=True)
    odom_tf(bag)
    stamps = [10.1, 10.2, 10.15, 10.3, 10.3, 10.4]
    for k, s in enumerate(stamps):  # logged in this order, 10 ms apart
        bag.scan(s, log=10.5 + 0.01 * k, seed=k)
    with open_recording(bag.write(bag_path(tmp_path, fmt))) as rec:
        frames = list(rec.frames())
        assert rec.stats.skipped_non_monotonic == 2
        assert rec.stats.scans_read == 6
    assert [round(f.scan.stamp, 6) for f in frames] == [10.1, 10.2, 10.3, 10.4]
    assert [f.index for f in frames] == [0, 1, 2, 3]


def test_bad_scans_skipped(tmp_path):
    bag = CustomBag("ros1")
    bag.tf(10.0, "base_link", "laser", static=True)
    odom_tf(bag)
    bag.scan(10.1)
    bag.scan(10.2, inc=0.0)  # angle_increment 0
    bag.scan(10.3, n=36, angle_max=2.5)  # angle_max does not match the beam count
    bag.scan(10.4)
    with open_recording(bag.write(tmp_path / "bad.bag")) as rec:
        frames = list(rec.frames())
        assert rec.stats.skipped_bad_scan == 2
        notes = [n for n in rec.stats.notes if "malformed LaserScan" in n]
    assert [round(f.scan.stamp, 6) for f in frames] == [10.1, 10.4]
    assert len(notes) == 1 and "#1" in notes[0] and "angle_increment is 0" in notes[0]


# --------------------------------------------------------------------------- damaged bags


def test_truncated_ros1_bag(tmp_path):
    stamps = [10.0 + 0.1 * k for k in range(300)]
    scans = make_scans(stamps, n=720, inc=2 * math.pi / 720, angle_min=-math.pi)
    odom = make_odom(9.9, 0.02, 1520)
    path = write_rosbag(tmp_path / "full.bag", scans, odom, LaserMount(0.1, 0.0, 0.0),
                        fmt="ros1")
    cut = tmp_path / "cut.bag"
    data = path.read_bytes()
    cut.write_bytes(data[: int(0.6 * len(data))])
    got = []
    with open_recording(cut) as rec:
        assert abs(rec.laser_mount.x - 0.1) < 1e-9
        with pytest.raises(RecordingError) as e:
            for f in rec.frames():
                got.append(f)
    assert str(cut) in str(e.value) and "truncated" in str(e.value)
    assert any("index" in n for n in rec.stats.notes)
    assert 50 < len(got) < 300
    # what was yielded is intact
    for f, s in zip(got, scans, strict=False):
        np.testing.assert_array_equal(f.scan.ranges, s.ranges)
        assert_pose(f.odom, interp(odom, s.stamp))
    # an unfinished recording (no index yet) reads the same way
    active = tmp_path / "rec.bag.active"
    cut.rename(active)
    with open_recording(active) as rec, pytest.raises(RecordingError, match="truncated"):
        assert sum(1 for _ in rec.frames()) == len(got)


def test_damaged_mcap_data_is_noted(tmp_path):
    scans = make_scans([10.0 + 0.1 * k for k in range(100)], n=720, inc=0.008, angle_min=-2.8)
    path = write_rosbag(tmp_path / "b", scans, make_odom(9.9, 0.02, 520), None, fmt="mcap")
    storage = next(path.glob("*.mcap"))
    data = bytearray(storage.read_bytes())
    off = len(data) // 2
    data[off:off + 2000] = np.random.default_rng(0).integers(0, 256, 2000, np.uint8).tobytes()
    storage.write_bytes(bytes(data))
    try:
        with open_recording(path) as rec:
            n = sum(1 for _ in rec.frames())
    except RecordingError:
        return  # damage detected while reading: fine too
    assert n < 100  # rosbags drops the damaged chunk's messages without an error ...
    assert any("could be read" in x for x in rec.stats.notes)  # ... which we report


def test_truncated_mcap_bag(tmp_path):
    path = write_rosbag(tmp_path / "b", make_scans([10.05, 10.15]), make_odom(), None,
                        fmt="mcap")
    storage = next(path.glob("*.mcap"))
    data = storage.read_bytes()
    storage.write_bytes(data[: int(0.6 * len(data))])
    # issue 11: what is before the cut is read, and the loss is said (stats notes -> summary)
    with open_recording(path) as rec:
        frames = list(rec.frames())
    assert frames
    notes = " ".join(rec.stats.notes)
    assert "ends early" in notes and "lost" in notes, notes


def test_garbage_bag(tmp_path):
    p = tmp_path / "junk.bag"
    p.write_bytes(b"this is not a bag\n" * 10)
    with pytest.raises(RecordingError, match="junk.bag"):
        open_recording(p)


# --------------------------------------------------------------------------- dispatch


def test_nonexistent_and_unsupported_paths(tmp_path):
    with pytest.raises(RecordingError, match="recording .*nope.bag does not exist"):
        open_recording(tmp_path / "nope.bag")
    other = tmp_path / "data.csv"
    other.write_text("1,2\n")
    with pytest.raises(RecordingError, match="supported.*\\.bag.*CARMEN"):
        open_recording(other)
    empty = tmp_path / "empty_dir"
    empty.mkdir()
    with pytest.raises(RecordingError, match="supported"):
        open_recording(empty)


@pytest.mark.parametrize("name", ["run.clf", "run.log.gz", "x.carmen", "a.TXT", "b.clf.bz2"])
def test_carmen_dispatch(tmp_path, monkeypatch, name):
    calls = []
    fake = types.ModuleType("mcl.io.carmen")
    fake.open_carmen = lambda path, cfg: calls.append((path, cfg)) or "carmen-recording"
    monkeypatch.setitem(sys.modules, "mcl.io.carmen", fake)
    p = tmp_path / name
    p.write_text("")
    assert open_recording(p) == "carmen-recording"
    assert calls[0][0] == p and isinstance(calls[0][1], RecordingConfig)


def test_import_is_light():
    import subprocess

    code = ("import sys, mcl.io; bad = [m for m in sys.modules if m.startswith('rosbags')]; "
            "sys.exit(1 if bad else 0)")
    assert subprocess.run([sys.executable, "-c", code],
                          cwd=Path(__file__).resolve().parents[2]).returncode == 0


# --------------------------------------------------------------------------- the lab recording


def test_lab_recording():
    if not LAB_BAG.exists():
        pytest.skip(f"{LAB_BAG} not available")
    with open_recording(LAB_BAG) as rec:
        assert rec.source == "ros1" and rec.scan_topic == "/scan"
        m = rec.laser_mount
        assert abs(m.x - 0.135) < 1e-6 and abs(m.y) < 1e-9
        assert abs(m.yaw - 0.0581) < 1e-3 and not m.upside_down
        frames = list(rec.frames())
        stats = rec.stats
    assert 1600 <= len(frames) <= 1666
    assert stats.scans_read == 1666 and stats.odom_read > 20000
    assert all(f.scan.n_beams == 720 for f in frames)
    stamps = np.array([f.scan.stamp for f in frames])
    assert np.all(np.diff(stamps) > 0)
    poses = np.array([f.odom.as_array() for f in frames])
    assert np.all(np.isfinite(poses))
    # a test drive: it moves, but stays within a lab
    assert np.ptp(poses[:, 0]) > 0.5 and np.abs(poses[:, :2]).max() < 100
