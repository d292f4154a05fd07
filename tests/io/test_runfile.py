"""run.mcap (mcl.io.rosbag.runfile): read back with the ``mcap`` package and with rosbags (the
reader evo's ``bag2`` uses): the CDR bytes against rosbags' serializer, message counts per topic,
decoded fields, the TF chain map -> odom -> base_link -> laser against /amcl_pose and the
recording's mount, monotonic stamps, the ground truth, the mirrors' 2-sigma band, and a
localize run stopped by a real SIGINT (the file still has its summary and footer)."""

from __future__ import annotations

import math
import signal

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from mcl.io.rosbag import cdr
from mcl.io.rosbag.runfile import TOPICS, RunFileWriter
from mcl.io.tum import read_tum
from mcl.recorder import RunRecorder
from mcl.runview import (
    FoldedBeams,
    MirrorView,
    RunFrame,
    mirror_band,
    stage_view,
    subsample_particles,
)
from mcl.types import Estimate, Health, LaserMount, Pose2D, Scan

TS = get_typestore(Stores.ROS2_HUMBLE)
NS = 1_700_000_000_123_456_789


def _yaw(q) -> float:
    return 2.0 * math.atan2(q.z, q.w) if abs(q.x) < 1e-12 else math.nan


def _compose(a, b):
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1],
            (a[2] + b[2] + math.pi) % (2 * math.pi) - math.pi)


def _read(path, topics=None):
    """{topic: [(log time ns, decoded message)]} through rosbags (``topics``: only those)."""
    out: dict[str, list] = {}
    with Reader(path) as r:
        cons = [c for c in r.connections if topics is None or c.topic in topics]
        for con, t, raw in r.messages(connections=cons):
            out.setdefault(con.topic, []).append((t, TS.deserialize_cdr(raw, con.msgtype)))
    return out


def _log_times(path):
    """({topic: [log time ns]}, [all log times in the reader's order]) without decoding."""
    out: dict[str, list] = {}
    every = []
    with Reader(path) as r:
        for con, t, _ in r.messages():
            out.setdefault(con.topic, []).append(t)
            every.append(t)
    return out, every


def _mcap_summary(path):
    with open(path, "rb") as fh:
        r = make_reader(fh, validate_crcs=True)
        header = r.get_header()
        summary = r.get_summary()
        meta = {m.name: m.metadata for m in r.iter_metadata()}
    assert header.profile == "ros2"
    assert summary is not None and summary.statistics is not None  # closed: summary written
    topics = {c.topic: c for c in summary.channels.values()}
    counts = {summary.channels[k].topic: v
              for k, v in summary.statistics.channel_message_counts.items()}
    for c in topics.values():
        s = summary.schemas[c.schema_id]
        assert c.message_encoding == "cdr" and s.encoding == "ros2msg"
        assert s.data.decode().startswith(TS.generate_msgdef(s.name, ros_version=2)[0][:40])
        assert "offered_qos_profiles" in c.metadata
    assert "rosbag2" in meta and "serialized_metadata" in meta["rosbag2"]
    return topics, counts


# --------------------------------------------------------------------------- CDR bytes

def _health(status="ok"):
    return Health(status, reason="" if status == "ok" else "fit 0.2 < 0.5", fit=0.8, ess=120.0,
                  cluster_weight=0.9, cov_xx=0.01, cov_yy=0.02, cov_aa=0.003,
                  details={"beams_valid": 300})


CASES = {
    "sensor_msgs/msg/LaserScan": lambda: cdr.encode_laser_scan(
        NS, "laser", -1.5, 1.5, 0.01, 1e-4, 0.1, 0.05, 30.0,
        np.array([1.0, np.nan, np.inf, 2.5], dtype=np.float32)),
    "geometry_msgs/msg/PoseWithCovarianceStamped": lambda: (
        cdr.encode_pose_with_covariance_stamped(NS, "map", Pose2D(1, 2, -3),
                                                np.arange(9.0).reshape(3, 3))),
    "geometry_msgs/msg/PoseStamped": lambda: cdr.encode_pose_stamped(NS, "m", Pose2D(1, 2, 3)),
    "geometry_msgs/msg/PoseArray": lambda: cdr.encode_pose_array(
        NS, "map", np.random.default_rng(1).normal(size=(7, 3))),
    "tf2_msgs/msg/TFMessage": lambda: cdr.encode_tf(
        [(NS, "map", "odom", 1.0, 2.0, 0.0, cdr.quat_yaw(0.3)),
         (NS + 5, "base_link", "laser_x", 0.1, 0.0, 0.2, cdr.quat_yaw(0.1, True))]),
    "diagnostic_msgs/msg/DiagnosticArray": lambda: cdr.encode_diagnostic_array(
        NS, [(2, "mcl: localization", "lost: x", "mcl", [("fit", "0.1"), ("ab", "")])]),
    "nav_msgs/msg/OccupancyGrid": lambda: cdr.encode_occupancy_grid(
        NS, "map", 0.05, 3, 2, (-1.0, 2.0, 0.5), np.array([-1, 0, 100, 50, 0, 0])),
    "visualization_msgs/msg/MarkerArray": lambda: cdr.encode_marker_array(NS, "map", [
        cdr.Marker(action=cdr.DELETEALL),
        cdr.Marker("a", 3, cdr.LINE_STRIP, points=np.ones((3, 2)), color=(1, 0, 0, 0.5)),
        cdr.Marker("abc", 4, cdr.TEXT_VIEW_FACING, text="mirror 4", pose=Pose2D(1, 2, 0)),
        cdr.Marker("ab", 5, cdr.POINTS, points=np.zeros((1, 3)), frame="base_link")]),
}


@pytest.mark.parametrize("msgtype", sorted(CASES))
def test_cdr_bytes_are_rosbags_bytes(msgtype):
    raw = CASES[msgtype]()
    msg = TS.deserialize_cdr(raw, msgtype)
    assert TS.serialize_cdr(msg, msgtype) == raw


# --------------------------------------------------------------------------- the writer

def _est(t, pose, updated=True, status="ok"):
    return Estimate(t, pose, np.diag([0.01, 0.02, 0.003]), pose, np.eye(3), True, 120.0, 500,
                    updated, health=_health(status), preprocess={"mirror_beams": 2})


class _Track:
    def __init__(self, d):
        self.d = d

    def to_dict(self, mode):
        return self.d


class _Stage:
    """What stage_view reads of mirror_pre.MirrorStage: ``last`` and ``tracker.tracks``."""

    def __init__(self):
        self.tracker = type("T", (), {"tracks": []})()
        self.last = {}


def test_stage_view_folded_beams_and_tracks():
    st = _Stage()
    b = np.array([0.0, 0.5, 1.0])
    st.last = {"stamp": 2.0, "ranges": np.array([1.0, 4.0, np.nan]),
               "out": np.array([1.0, 2.0, np.nan]), "bearings": b, "laser_xy": (0.2, 0.0),
               "folded": np.array([False, True, True])}
    st.tracker.tracks = [_Track({"id": 7, "p1": [0.0, 1.0], "p2": [2.0, 1.0],
                                 "alpha": math.pi / 2, "rho": 1.0,
                                 "cov": [[1e-4, 0.0], [0.0, 4e-4]], "confirmed": True})]
    folded, mirrors = stage_view(st, 2.0)
    # the folded beam with a return, before and after; the one without: neither
    np.testing.assert_allclose(folded.before, [[0.2 + 4 * math.cos(0.5), 4 * math.sin(0.5)]])
    np.testing.assert_allclose(folded.after, [[0.2 + 2 * math.cos(0.5), 2 * math.sin(0.5)]])
    assert mirrors[0].id == 7 and mirrors[0].confirmed
    assert stage_view(st, 2.1)[0] is None  # the stage's last scan is another one
    assert stage_view(object(), 2.0) == (None, None)  # the null stage


def test_mirror_band_is_two_sigma_of_the_line():
    # horizontal line y = 1 (alpha = 90 deg, rho = 1) from x = -1 to 3; s along the line = -x
    m = MirrorView(1, (-1.0, 1.0), (3.0, 1.0), math.pi / 2, 1.0,
                   np.array([[1e-4, 0.0], [0.0, 4e-4]]), True)
    left, right = mirror_band(m, 2.0, n=5)
    x = left[:, 0]
    sd = np.sqrt(4e-4 + x * x * 1e-4)
    np.testing.assert_allclose(left[:, 1] - 1.0, 2 * sd, atol=1e-12)
    np.testing.assert_allclose(right[:, 1] - 1.0, -2 * sd, atol=1e-12)
    # widest at the end farthest from the foot point (x = 0)
    assert np.argmax(left[:, 1]) == 4


def test_subsample_particles_bounded_and_deterministic():
    p = np.random.default_rng(0).normal(size=(2000, 3))
    a = subsample_particles(p, 200)
    assert a.shape == (200, 3) and np.array_equal(a, subsample_particles(p, 200))
    assert subsample_particles(p[:50], 200).shape == (50, 3)


def test_writer_round_trip(tmp_path):
    from mcl.maps import OccupancyMap

    path = tmp_path / "run.mcap"
    omap = OccupancyMap(np.array([[0, 100], [-1, 0]], dtype=np.int8), 0.5, (1.0, -2.0, 0.0))
    gt = (np.array([0.5, 1.0, 1.5, 2.0, 9.0]), np.array([[i, 0.0, 0.0] for i in range(5)]))
    w = RunFileWriter(path, reference=gt)
    w.write_map(omap, 1.0)
    mount = LaserMount(0.2, 0.0, 0.0, upside_down=True)
    mir = [MirrorView(3, (0.0, 1.0), (2.0, 1.0), math.pi / 2, 1.0, np.eye(2) * 1e-4, False)]
    scan = Scan(1.0, np.array([1.0, 2.0, np.inf], dtype=np.float32), -0.1, 0.1, 0.05, 10.0)
    for i in range(4):
        t = 1.0 + 0.1 * i
        fb = FoldedBeams(np.array([[1.0, 2.0]]), np.array([[0.5, 1.0]]), (0.2, 0.0))
        w.add(RunFrame(t, _est(t, Pose2D(1.0 + i, 2.0, 0.5), updated=i != 2,
                                status="lost" if i == 3 else "ok"),
                       Scan(t, scan.ranges, -0.1, 0.1, 0.05, 10.0), Pose2D(0.5 * i, 0.0, 0.1),
                       mount, np.zeros((5, 3)) if i != 2 else None,
                       fb if i != 2 else None, mir if i != 2 else None))
    w.close()
    w.close()  # idempotent
    topics, counts = _mcap_summary(path)
    assert counts == {"/map": 1, "/tf_static": 1, "/tf": 4, "/scan": 4, "/amcl_pose": 4,
                      "/diagnostics": 4, "/particlecloud": 3, "/mirror_beams": 3,
                      "/mirrors": 1, "/ground_truth": 2}  # mirrors: on change; gt: in the span
    got = _read(path)
    times = [t for v in got.values() for t, _ in v]
    with Reader(path) as r:
        assert [t for _, t, _ in r.messages()] == sorted(times)
    g = got["/map"][0][1]
    assert (g.info.width, g.info.height, g.info.resolution) == (2, 2, 0.5)
    assert list(g.data) == [0, 100, -1, 0] and g.info.origin.position.x == 1.0
    tf = got["/tf_static"][0][1].transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("base_link", "laser")
    assert abs(tf.transform.rotation.x - 1.0) < 1e-12  # upside down: roll pi
    d = got["/diagnostics"][3][1].status[0]
    assert d.level == 2 and d.message.startswith("lost")
    assert dict((v.key, v.value) for v in d.values)["beams_valid"] == "300"
    mk = got["/mirrors"][0][1].markers
    assert mk[0].action == cdr.DELETEALL
    band = [m for m in mk if m.ns == "mirror_band_2sigma"][0]
    assert band.type == cdr.TRIANGLE_LIST and len(band.points) == 6 * 8
    assert any(m.type == cdr.TEXT_VIEW_FACING and "3" in m.text for m in mk)
    beams = got["/mirror_beams"][0][1].markers
    assert {m.ns for m in beams} >= {"folded_before", "folded_after"}
    assert all(m.header.frame_id == "base_link" for m in beams)
    assert [p.header.stamp.sec for _, p in got["/ground_truth"]] == [0, 1]
    assert got["/ground_truth"][1][1].pose.position.x == 1.0
    s = got["/scan"][1][1]
    assert s.header.frame_id == "laser" and np.isinf(s.ranges[2]) and len(s.ranges) == 3


# ------------------------------------------------------------------------ mcl localize

def test_localize_run_mcap(demo_cli_run, demo, helpers):
    out = demo_cli_run.out
    s = helpers.read_summary(out)
    path = out / "run.mcap"
    topics, counts = _mcap_summary(path)
    n, u = s["counts"]["frames"], s["counts"]["updates"]
    assert s["run_file"]["messages"]["scan"] == n and "error" not in s["run_file"]
    for key in ("scan", "tf", "pose", "health"):
        assert counts[TOPICS[key][0]] == n
    assert counts["/particlecloud"] == u and 0 < counts["/mirror_beams"] <= u
    assert counts["/map"] == counts["/tf_static"] == 1
    traj = read_tum(out / "trajectory.tum")
    ref = demo.truth
    span = (ref.stamps >= 0) & (ref.stamps <= traj.stamps[-1] + 1e-9)
    assert counts["/ground_truth"] == int(span.sum())

    got = _read(path, {"/scan", "/tf", "/amcl_pose", "/tf_static", "/diagnostics"})
    scan_t = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                       for _, m in got["/scan"]])
    np.testing.assert_allclose(scan_t, traj.stamps, atol=2e-9)
    assert np.all(np.diff(scan_t) > 0)
    log, every = _log_times(path)
    for v in log.values():
        assert np.all(np.diff(np.array(v)) >= 0)
    assert np.all(np.diff(np.array(every)) >= 0) and len(every) == sum(counts.values())
    # TF chain: map->odom * odom->base_link == /amcl_pose == trajectory.tum, per scan
    k = 0
    for (_, tfm), (_, pm) in zip(got["/tf"], got["/amcl_pose"]):
        a, b = tfm.transforms
        assert (a.header.frame_id, a.child_frame_id, b.header.frame_id, b.child_frame_id) == \
            ("map", "odom", "odom", "base_link")
        pa = (a.transform.translation.x, a.transform.translation.y, _yaw(a.transform.rotation))
        pb = (b.transform.translation.x, b.transform.translation.y, _yaw(b.transform.rotation))
        x, y, yaw = _compose(pa, pb)
        p = pm.pose.pose
        assert abs(x - p.position.x) < 1e-6 and abs(y - p.position.y) < 1e-6
        assert abs((yaw - _yaw(p.orientation) + math.pi) % (2 * math.pi) - math.pi) < 1e-6
        assert abs(p.position.x - traj.poses[k, 0]) < 1e-6
        assert pm.header.frame_id == "map"
        k += 1
    c = np.array(got["/amcl_pose"][-1][1].pose.covariance).reshape(6, 6)
    assert c[0, 0] > 0 and c[5, 5] > 0 and c[2, 2] == 0
    st = got["/tf_static"][0][1].transforms[0]
    assert (st.header.frame_id, st.child_frame_id) == ("base_link", "laser")
    mx, my, myaw = demo.info["laser_mount"]
    tr = st.transform.translation
    assert abs(tr.x - mx) < 1e-9 and abs(tr.y - my) < 1e-9
    assert abs(_yaw(st.transform.rotation) - myaw) < 1e-9
    with Reader(path) as r:
        last = None
        for con, _, raw in r.messages(
                connections=[c for c in r.connections if c.topic == "/particlecloud"]):
            last = (con, raw)
    pc = TS.deserialize_cdr(last[1], last[0].msgtype)
    assert 0 < len(pc.poses) <= 200 and pc.header.frame_id == "map"
    lvl = {m.status[0].level for _, m in got["/diagnostics"]}
    assert lvl <= {0, 1, 2}
    # the run is a recording too: mcl reads it back (scans, odom -> base from /tf, mount)
    from mcl.io import open_recording

    with open_recording(path) as rec:
        assert sum(1 for _ in rec.frames()) == n


def test_recorder_without_mcap_writes_no_run_file(tmp_path):
    rec = RunRecorder(tmp_path, None, plot=False)
    rec.add(1.0, _est(1.0, Pose2D(0, 0, 0)))
    s = rec.close()
    assert "run_file" not in s and not (tmp_path / "run.mcap").exists()


def test_sigint_mid_run_leaves_a_readable_run_mcap(demo, helpers, tmp_path):
    """A real SIGINT to this process after 40 scans (from the progress callback): localize
    closes its outputs and re-raises KeyboardInterrupt; run.mcap has its summary and footer."""
    import os

    from mcl.jobs.localize import localize

    out = tmp_path / "run"

    sent: list[int] = []

    def progress(n, total):  # (called per scan or less often: once at 40 scans or after)
        if n >= 40 and not sent:
            sent.append(n)
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        localize(demo.recording, helpers.DEMO_MAP, out, initial_pose=demo.initial_pose,
                 mirror=False, mcap=True, progress=progress)
    s = helpers.read_summary(out)
    assert s["interrupted"] is True and "SIGINT" in s["error"]
    n = s["counts"]["frames"]
    assert 40 <= n < demo.info["scans"]
    _, counts = _mcap_summary(out / "run.mcap")
    assert counts["/scan"] == counts["/amcl_pose"] == counts["/tf"] == n
    with Reader(out / "run.mcap") as r:
        assert r.topics["/scan"].msgcount == n
        assert sum(1 for _ in r.messages()) == sum(counts.values())
