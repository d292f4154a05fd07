"""``mcl node`` and ``mcl play`` end to end over DDS on loopback (issue 12).

Node and player run as separate processes (the CLI) on an isolated domain id, Cyclone DDS
restricted to the loopback interface; this process listens (and calls the services) as a third
participant. Every wait is bounded and every process is killed in teardown.

- the poses on /amcl_pose equal ``mcl localize`` of the same recording with the same seed
  (in order, same count); so does the node's ``--record`` trajectory;
- map -> odom on /tf composes with the recording's odom -> base to the published pose;
- every payload type the node publishes deserializes with rosbags' ROS 2 typestore to the
  same values, and rosbags serializes those values to the same bytes;
- services over rmw_cyclonedds's request header; bad input: one log line, a count in the
  health report, the node keeps running; SIGTERM / SIGINT: exit 0 within 2 s.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds")


from mcl.io import open_recording  # noqa: E402
from mcl.jobs.localize import localize  # noqa: E402
from mcl.ros2 import convert as cv  # noqa: E402
from mcl.ros2 import msgs as m  # noqa: E402
from mcl.ros2 import qos as Q  # noqa: E402
from mcl.ros2.transport import Participant  # noqa: E402
from mcl.types import Pose2D  # noqa: E402

DEMO_MAP = Path(__file__).resolve().parents[1] / "maps" / "demo_office.yaml"


def mcl_command() -> list[str]:
    """The console script when installed, else the module (as tests/conftest.py)."""
    import shutil
    import sys

    exe = shutil.which("mcl")
    return [exe] if exe else [sys.executable, "-m", "mcl.cli"]

LOOPBACK = ("<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\"/>"
            "</Interfaces><AllowMulticast>true</AllowMulticast></General></Domain></CycloneDDS>")
READY_TIMEOUT = 240.0  # cold numba cache on a busy 2-core runner
_NEXT_DOMAIN = [100 + os.getpid() % 60]


def _domain() -> int:
    _NEXT_DOMAIN[0] += 1
    return _NEXT_DOMAIN[0]


@pytest.fixture(scope="module", autouse=True)
def loopback_env():
    old = os.environ.get("CYCLONEDDS_URI")
    os.environ["CYCLONEDDS_URI"] = LOOPBACK
    yield
    if old is None:
        os.environ.pop("CYCLONEDDS_URI", None)
    else:
        os.environ["CYCLONEDDS_URI"] = old


class Proc:
    """A CLI process with its output in files; killed (group) when the test ends."""

    def __init__(self, args: list[str], d: Path, name: str) -> None:
        self.out, self.err = d / f"{name}.out", d / f"{name}.err"
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        with open(self.out, "w") as fo, open(self.err, "w") as fe:
            self.p = subprocess.Popen([*mcl_command(), *map(str, args)], stdout=fo, stderr=fe,
                                      env=env, start_new_session=True)

    def text(self) -> str:
        return self.out.read_text()

    def errors(self) -> str:
        return self.err.read_text()

    def wait_for(self, needle: str, timeout: float, where: str = "out") -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if needle in (self.text() if where == "out" else self.errors()):
                return True
            if self.p.poll() is not None:
                return False
            time.sleep(0.05)
        return False

    def kill(self) -> None:
        if self.p.poll() is None:
            try:
                os.killpg(self.p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.p.wait(timeout=10)


class Listener:
    """This process as a ROS 2 peer: records what the node publishes, in a thread."""

    def __init__(self, domain: int) -> None:
        self.p = Participant(domain)
        self.got: dict[str, list] = {k: [] for k in ("pose", "tf", "cloud", "health", "diag",
                                                      "reply")}
        self.lock = threading.Lock()
        deep = Q.latched(2000)
        for key, topic, typ, qos in (
                ("pose", "amcl_pose", m.PoseWithCovarianceStamped, deep),
                ("tf", "/tf", m.TFMessage, Q.reliable(2000)),
                ("cloud", "particle_cloud", m.ParticleCloud, Q.sensor_data(100)),
                ("health", "amcl/health", m.String, deep),
                ("diag", "/diagnostics", m.DiagnosticArray, Q.reliable(100))):
            self.p.subscribe(topic, typ, qos, self._add(key))
        self.got["graph"] = []
        self.p._reader("ros_discovery_info", m.ParticipantEntitiesInfo, Q.latched(10),
                       self._add("graph"))
        self.stop = threading.Event()
        self.t = threading.Thread(target=self._spin, daemon=True)
        self.t.start()

    def _add(self, key):
        def cb(msg):
            with self.lock:
                self.got[key].append(msg)
        return cb

    def _spin(self) -> None:
        while not self.stop.is_set():
            self.p.spin_once(0.02)

    def take(self, key: str) -> list:
        with self.lock:
            return list(self.got[key])

    def wait(self, key: str, pred, timeout: float = 10.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for msg in reversed(self.take(key)):
                if pred(msg):
                    return msg
            time.sleep(0.05)
        return None

    def close(self) -> None:
        self.stop.set()
        self.t.join(timeout=5)
        self.p.close()


def _interrupt(proc: Proc, sig=signal.SIGINT) -> tuple[int, float]:
    t0 = time.monotonic()
    proc.p.send_signal(sig)
    try:
        rc = proc.p.wait(timeout=10)
    except subprocess.TimeoutExpired:
        rc = None
    return rc, time.monotonic() - t0


# ------------------------------------------------------------------------ the replay run


def _has_rerun() -> bool:
    import importlib.util

    return importlib.util.find_spec("rerun") is not None


@pytest.fixture(scope="module")
def replay(small_bag, tmp_path_factory):
    """`mcl localize` of the small bag, and the same bag played to `mcl node` (lock step)."""
    d = tmp_path_factory.mktemp("node_e2e")
    pose = small_bag.drive.initial_pose
    ref = localize(small_bag.bag, DEMO_MAP, d / "localize", initial_pose=pose)
    domain = _domain()
    # --viz rerun where rerun-sdk is installed (the 'rerun' extra): run.rrd beside run.mcap
    viz = ["--viz", "rerun"] if _has_rerun() else []
    node = Proc(["node", "--map", DEMO_MAP, "--initial-pose", small_bag.initial_pose_arg,
                 "--domain-id", domain, "--record", d / "rec", *viz], d, "node")
    player = listener = None
    try:
        assert node.wait_for("ready", READY_TIMEOUT), node.errors()[-2000:]
        listener = Listener(domain)
        player = Proc(["play", small_bag.bag, "--domain-id", domain, "--sync", "--quiet"], d,
                      "play")
        player.p.wait(timeout=120)
        n = len(ref.stamps)
        listener.wait("pose", lambda msg: len(listener.take("pose")) >= n, timeout=10)
        time.sleep(0.3)
        rc, dt = _interrupt(node, signal.SIGINT)
        got = {k: listener.take(k) for k in listener.got}
        yield {"ref": ref, "got": got, "rc": rc, "stop_s": dt, "dir": d, "node": node,
               "player": player, "bag": small_bag.bag}
    finally:
        for p in (player, node):
            if p is not None:
                p.kill()
        if listener is not None:
            listener.close()


def test_node_poses_equal_localize(replay):
    ref, poses = replay["ref"], replay["got"]["pose"]
    assert replay["player"].p.returncode == 0, replay["player"].errors()
    assert len(poses) == len(ref.stamps) > 100
    stamps = np.array([cv.ns_to_s(cv.time_to_ns(p.header.stamp)) for p in poses])
    xyz = np.array([[p.pose.pose.position.x, p.pose.pose.position.y,
                     cv.yaw_of(p.pose.pose.orientation)] for p in poses])
    assert np.all(np.diff(stamps) > 0)  # in order
    np.testing.assert_allclose(stamps, ref.stamps, atol=1e-9)
    d = xyz - ref.poses
    d[:, 2] = (d[:, 2] + math.pi) % (2 * math.pi) - math.pi
    assert np.abs(d).max() < 1e-9
    assert all(p.header.frame_id == "map" for p in poses)
    # the covariance is the best cluster's 3x3 in ROS's 6x6 layout
    c = np.array(poses[-1].pose.covariance).reshape(6, 6)
    assert c[0, 0] > 0 and c[5, 5] > 0 and c[2, 2] == 0 and c[3, 3] == 0
    # --record wrote the files of `mcl localize`, the same trajectory
    rec = replay["dir"] / "rec"
    tum = np.loadtxt(rec / "trajectory.tum")
    assert np.array_equal(tum, np.loadtxt(replay["dir"] / "localize" / "trajectory.tum"))
    for f in ("health.csv", "summary.json", "config.yaml"):
        assert (rec / f).is_file(), f
    assert (replay["dir"] / "localize" / "mirrors.json").is_file() == \
        (rec / "mirrors.json").is_file()
    s = json.loads((rec / "summary.json").read_text())
    assert s["counts"]["frames"] == len(ref.stamps)
    assert len((rec / "health.csv").read_text().splitlines()) == len(ref.stamps) + 1


def test_node_stops_cleanly_on_sigint(replay):
    assert replay["rc"] == 0, replay["node"].errors()[-2000:]
    assert replay["stop_s"] < 2.0
    assert "stopped" in replay["node"].text()


def test_map_odom_composes_with_odometry_to_the_pose(replay):
    with open_recording(replay["bag"]) as rec:
        odom = {cv.s_to_ns(f.scan.stamp): f.odom for f in rec.frames()}
    tol_ns = int(1e9)  # transform_tolerance: map -> odom is future-dated by 1 s
    tfs = {}
    for msg in replay["got"]["tf"]:
        for ts in msg.transforms:
            if ts.header.frame_id != "map":
                continue  # the player's odom -> base_link
            assert ts.child_frame_id == "odom"
            tfs[cv.time_to_ns(ts.header.stamp) - tol_ns] = ts.transform
    poses = replay["got"]["pose"]
    assert len(tfs) == len(poses)
    worst = 0.0
    for p in poses:
        ns = cv.time_to_ns(p.header.stamp)
        t = tfs[ns]
        map_odom = Pose2D(t.translation.x, t.translation.y, cv.yaw_of(t.rotation))
        base = map_odom.compose(odom[ns])
        pose = cv.pose2d_of(p.pose.pose)
        worst = max(worst, abs(base.x - pose.x), abs(base.y - pose.y),
                    abs(math.remainder(base.yaw - pose.yaw, 2 * math.pi)))
    assert worst < 1e-9


def _rosbags_store():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)  # rmw_dds_common's 16-byte Gid (Iron and later)
    ts.register(get_types_from_msg("geometry_msgs/Pose pose\nfloat64 weight",
                                   "nav2_msgs/msg/Particle"))
    ts.register(get_types_from_msg("std_msgs/Header header\nnav2_msgs/Particle[] particles",
                                   "nav2_msgs/msg/ParticleCloud"))
    return ts


def _same(ours, theirs, path="msg") -> None:
    """Field by field: an IdlStruct and a rosbags message hold the same values."""
    if hasattr(ours, "__dataclass_fields__"):
        for name in ours.__dataclass_fields__:
            _same(getattr(ours, name), getattr(theirs, name), f"{path}.{name}")
    elif isinstance(ours, (list, tuple)) or isinstance(theirs, np.ndarray):
        assert len(ours) == len(theirs), path
        for i, (a, b) in enumerate(zip(ours, theirs)):
            _same(a, b, f"{path}[{i}]")
    else:
        assert ours == theirs, f"{path}: {ours!r} != {theirs!r}"


def test_record_run_mcap_after_sigint(replay):
    """--record also leaves run.mcap, finished on SIGINT: the poses of `mcl localize`'s."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    path = replay["dir"] / "rec" / "run.mcap"
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.statistics is not None  # footer written
    ref = replay["ref"]
    with Reader(path) as r:
        assert r.topics["/scan"].msgcount == len(ref.stamps)
        assert r.topics["/map"].msgcount == 1 and r.topics["/particlecloud"].msgcount > 0
        poses = [ts.deserialize_cdr(raw, c.msgtype) for c, _, raw in
                 r.messages(connections=[c for c in r.connections if c.topic == "/amcl_pose"])]
    xy = np.array([[p.pose.pose.position.x, p.pose.pose.position.y] for p in poses])
    assert np.abs(xy - ref.poses[:, :2]).max() < 1e-9


def test_record_viz_rerun_writes_run_rrd(replay):
    """--record DIR --viz rerun also leaves run.rrd, finished on SIGINT: one robot pose and
    one scan per processed scan, the map once (read back with rerun's RRD reader)."""
    if not _has_rerun():
        pytest.skip("rerun-sdk not installed (the 'rerun' extra): the node ran without --viz")
    import rerun_bindings as rb

    if not hasattr(rb, "RrdReaderInternal"):
        pytest.skip("this rerun-sdk has no RRD reader binding to read the file back")
    rec = replay["dir"] / "rec"
    s = json.loads((rec / "summary.json").read_text())
    assert s["rerun_file"]["path"] == "run.rrd" and "error" not in s["rerun_file"], s
    rows: dict[str, int] = {}
    static = set()
    for c in rb.RrdReaderInternal(str(rec / "run.rrd")).stream().to_chunks():
        p = str(c.entity_path)
        rows[p] = rows.get(p, 0) + c.num_rows
        if c.is_static:
            static.add(p)
    n = len(replay["ref"].stamps)
    for e in ("/world/robot", "/world/robot/laser/scan", "/health/fit"):
        assert rows.get(e) == n, (e, rows.get(e), n)
    assert "/world/map" in static


def test_node_viz_without_record_is_a_usage_error(capsys):
    from mcl.cli.main import main

    rc = main(["node", "--map", str(DEMO_MAP), "--viz", "rerun"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "--record" in err


def test_wire_every_published_type_reads_in_rosbags(replay):
    ts = _rosbags_store()
    got = replay["got"]
    ours = [t for t in got["tf"] if t.transforms[0].header.frame_id == "map"]
    samples = {"pose": got["pose"][-1], "tf": ours[-1], "health": got["health"][-1],
               "diag": got["diag"][-1]}
    if got["cloud"]:
        samples["cloud"] = got["cloud"][-1]
    graph = [g for g in got["graph"] if g.node_entities_info_seq
             and g.node_entities_info_seq[0].node_name == "amcl"]
    assert graph, "no ros_discovery_info of the node"
    samples["graph"] = graph[-1]
    node = graph[-1].node_entities_info_seq[0]
    assert node.node_namespace == "/" and len(node.reader_gid_seq) >= 8 \
        and len(node.writer_gid_seq) >= 7
    assert set(samples) >= {"pose", "tf", "health", "diag"}
    assert got["cloud"], "no /particle_cloud received"
    for key, msg in samples.items():
        typename = m.ROS_TYPES[type(msg)]
        raw = msg.serialize()
        assert raw[:4] == b"\x00\x01\x00\x00"  # plain CDR, little endian
        theirs = ts.deserialize_cdr(raw, typename)
        _same(msg, theirs, key)
        assert bytes(ts.serialize_cdr(theirs, typename)) == raw, key
    # the health report: the localizer's status and the node's counters
    # (the counter grows over the run; the last report received may predate the last scans
    # when the machine is loaded: 93 of the replay's scans once in CI, so no fixed count)
    hs = [json.loads(x.data) for x in got["health"]]
    h = hs[-1]
    counts = [x["scans_processed"] for x in hs]
    assert h["status"] in ("ok", "uncertain", "lost") and counts[-1] > 0
    assert counts == sorted(counts) and counts[-1] <= len(replay["ref"].stamps) + 1
    diag = got["diag"][-1]
    assert [s.name for s in diag.status] == ["amcl: localization", "amcl: input"]
    # the inputs the player sends read back in rosbags too (scan, tf, odom)
    scan = m.LaserScan(header=m.Header(stamp=cv.ns_to_time(5), frame_id="laser"),
                       angle_min=-1.0, angle_max=1.0, angle_increment=0.5, range_min=0.1,
                       range_max=10.0, ranges=[1.0, 2.0, float("inf"), 3.0, 4.0])
    for msg in (scan, m.Odometry(child_frame_id="base_link"),
                m.OccupancyGrid(data=[0, 100, -1]),
                m.TFMessage(transforms=[cv.transform_msg("a", "b", Pose2D(1, 2, 3), 7)])):
        raw = msg.serialize()
        assert bytes(ts.serialize_cdr(ts.deserialize_cdr(raw, m.ROS_TYPES[type(msg)]),
                                      m.ROS_TYPES[type(msg)])) == raw


# ------------------------------------------------------------------------ bad input, services


def _scan(stamp_ns: int, frame: str = "laser", n: int = 90, **kw) -> m.LaserScan:
    inc = 2 * math.pi / n
    fields = dict(angle_min=-math.pi, angle_max=-math.pi + (n - 1) * inc, angle_increment=inc,
                  range_min=0.05, range_max=12.0, ranges=[3.0] * n)
    fields.update(kw)
    return m.LaserScan(header=m.Header(stamp=cv.ns_to_time(stamp_ns), frame_id=frame),
                       **fields)


def _initial(x: float, y: float, frame: str = "map") -> m.PoseWithCovarianceStamped:
    msg = m.PoseWithCovarianceStamped(header=m.Header(frame_id=frame))
    msg.pose.pose = cv.pose_msg(Pose2D(x, y, 0.0))
    msg.pose.covariance = cv.covariance6(np.diag([0.1, 0.1, 0.05]))
    return msg


def test_bad_input_services_and_sigterm(tmp_path, demo_map):
    """Map from the topic, unknown params keys, malformed / unknown-frame / backwards scans,
    bad initial poses, a new map resolution; the nav2 services; SIGTERM."""
    params = tmp_path / "nav2.yaml"
    params.write_text("amcl:\n  ros__parameters:\n    max_particles: 500\n    min_particles: 100\n"
                      "    random_seed: -1\n    freespace_downsampling: true\n"
                      "    base_frame_id: base_link\n    no_such_key: 3\n")
    domain = _domain()
    node = Proc(["node", "--params", params, "--domain-id", domain, "--no-mirror"], tmp_path,
                "node")
    lis = None
    try:
        assert node.wait_for("ready", READY_TIMEOUT), node.errors()[-2000:]
        err = node.errors()
        assert "no_such_key" in err and "freespace_downsampling" in err
        assert "seeded from entropy" in err
        lis = Listener(domain)
        p = lis.p
        w_map = p.writer("map", m.OccupancyGrid, Q.latched())
        w_scan = p.writer("scan", m.LaserScan, Q.reliable(10))
        w_tf = p.writer("/tf", m.TFMessage, Q.reliable(100))
        w_static = p.writer("/tf_static", m.TFMessage, Q.latched())
        w_init = p.writer("initialpose", m.PoseWithCovarianceStamped, Q.reliable(10))
        replies: list = []
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        req_t = Topic(p.dp, "rq/set_initial_poseRequest", m.SetInitialPoseRequestWire)
        rep_t = Topic(p.dp, "rr/set_initial_poseReply", m.SetInitialPoseResponseWire)
        w_req = DataWriter(p.dp, req_t, qos=Q.reliable(10))
        r_rep = DataReader(p.dp, rep_t, qos=Q.reliable(10))
        g_req = DataWriter(p.dp, Topic(p.dp, "rq/reinitialize_global_localizationRequest",
                                       m.EmptyRequestWire), qos=Q.reliable(10))
        g_rep = DataReader(p.dp, Topic(p.dp, "rr/reinitialize_global_localizationReply",
                                       m.EmptyResponseWire), qos=Q.reliable(10))

        def wait_err(needle: str, timeout: float = 10.0) -> bool:
            return node.wait_for(needle, timeout, where="err")

        w_static.write(m.TFMessage(transforms=[cv.transform_msg("base_link", "laser",
                                                                Pose2D(0.1, 0, 0), 0)]))
        w_map.write(cv.map_msg(demo_map))
        assert wait_err("map from /map")
        t0 = 1_000 * cv.NS

        def step(k: int, frame: str = "laser", **kw) -> None:
            ns = t0 + k * 100_000_000
            w_tf.write(m.TFMessage(transforms=[cv.transform_msg("odom", "base_link",
                                                                Pose2D(0.01 * k, 0, 0), ns)]))
            w_scan.write(_scan(ns, frame, **kw))

        time.sleep(0.5)
        step(0)
        assert wait_err("no initial pose yet")
        w_init.write(_initial(2.0, 9.5, frame="odom"))
        assert wait_err("initial pose in frame 'odom'")
        w_init.write(_initial(500.0, 9.5))
        assert wait_err("outside the map")
        # the nav2 service, with rmw_cyclonedds's request header (client id, sequence)
        end = time.monotonic() + 10
        while not w_req.get_publication_matched_status().current_count or \
                not r_rep.get_subscription_matched_status().current_count:
            assert time.monotonic() < end, "set_initial_pose service not discovered"
            time.sleep(0.05)
        w_req.write(m.SetInitialPoseRequestWire(client_id=0xABCDEF12345, sequence=7,
                                                pose=_initial(2.0, 9.5)))
        end = time.monotonic() + 10
        while not replies and time.monotonic() < end:
            replies += [r for r in r_rep.take(N=10)
                        if isinstance(r, m.SetInitialPoseResponseWire)]
            time.sleep(0.05)
        assert replies and (replies[0].client_id, replies[0].sequence) == (0xABCDEF12345, 7)
        for k in range(1, 4):
            step(k)
        assert lis.wait("pose", lambda msg: True) is not None
        # malformed: 90 ranges where angle_min/max/increment imply 10
        step(4, angle_max=-math.pi + 9 * 2 * math.pi / 90)
        assert wait_err("malformed scan")
        step(5, frame="ghost")
        step(6, frame="ghost")
        assert wait_err("dropping a scan in frame 'ghost'")
        step(7)
        w_scan.write(_scan(t0 + 6 * 100_000_000 + 1))  # older than the last scan
        assert wait_err("not after the previous scan")
        # global localization by the service; the node answers and keeps going
        g_req.write(m.EmptyRequestWire(client_id=5, sequence=1))
        assert wait_err("global localization", 10) or node.wait_for("global", 1, "err")
        got = []
        end = time.monotonic() + 10
        while not got and time.monotonic() < end:
            got = [r for r in g_rep.take(N=10) if isinstance(r, m.EmptyResponseWire)]
            time.sleep(0.05)
        assert got and got[0].sequence == 1
        # a map of another resolution mid-run
        coarse = type(demo_map)(demo_map.data[::2, ::2], demo_map.resolution * 2,
                                demo_map.origin)
        w_map.write(cv.map_msg(coarse))
        assert wait_err("map changed mid-run: resolution")
        for k in range(8, 11):
            step(k)
        # one line per problem per 10 s; each counted in the health report
        err = node.errors()
        assert err.count("dropping a scan in frame 'ghost'") == 1
        h = lis.wait("health", lambda msg: "map_changed" in json.loads(msg.data)
                     ["input_issues"] and json.loads(msg.data)["scans_processed"] >= 4)
        assert h is not None
        issues = json.loads(h.data)["input_issues"]
        assert issues["missing_transform"]["count"] == 2
        for key in ("bad_scan", "stamp_backwards", "initialpose_frame",
                    "initialpose_off_map", "unknown_params", "map_changed"):
            assert key in issues, key
        assert node.p.poll() is None  # still running
        rc, dt = _interrupt(node, signal.SIGTERM)
        assert rc == 0 and dt < 2.0, node.errors()[-2000:]
    finally:
        node.kill()
        if lis is not None:
            lis.close()


def test_node_cli_errors(tmp_path):
    """Bad command lines: one line, exit 2, nothing started."""
    p = subprocess.run([*mcl_command(), "node", "--map", str(DEMO_MAP), "--initial-pose",
                        "1,2,3", "--global"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "not both" in p.stderr
    p = subprocess.run([*mcl_command(), "node", "--map", str(DEMO_MAP), "--domain-id", "999"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "domain id" in p.stderr
    p = subprocess.run([*mcl_command(), "play", str(tmp_path / "none.bag"), "--domain-id", "3"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "does not exist" in p.stderr


def test_nav2_params_defaults_and_extras(tmp_path):
    from mcl.nav2_params import NAV2_KEYS, from_nav2_params

    nav = from_nav2_params({"amcl": {"ros__parameters": {
        "max_particles": 3000, "random_seed": 5, "set_initial_pose": True,
        "initial_pose": {"x": 1.5, "y": -2.0, "z": 0.0, "yaw": 0.5},
        "freespace_downsampling": True}}})
    pf, laser, motion = nav.config.particle_filter, nav.config.laser, nav.config.motion
    # nav2's defaults for what the file leaves out, not mcl's
    assert (pf.update_min_d, pf.update_min_a, laser.sigma_hit) == (0.25, 0.2, 0.2)
    assert pf.max_particles == 3000 and pf.random_seed == 5
    # mcl's result-changing extras are off with a nav2 file
    assert pf.update_min_scan_change == 0.0 and motion.slip_ratio == 0.0
    if hasattr(nav.config, "health"):
        assert nav.config.health.recovery is False
    assert laser.combination == "nav2"
    assert nav.initial_pose == (1.5, -2.0, 0.5)
    assert "freespace_downsampling" in nav.ignored and not nav.unknown
    # ... unless it sets them
    nav = from_nav2_params({"amcl": {"ros__parameters": {"slip_ratio": 0.1,
                                                         "random_seed": -1}}})
    assert nav.config.motion.slip_ratio == 0.1 and nav.seed_from_entropy
    assert nav.config.particle_filter.random_seed >= 0
    # every nav2 main parameter is known
    for key in ("initialize_at_saved_pose", "freespace_downsampling", "random_seed",
                "saved_pose_filepath", "initial_pose.yaw", "map_topic", "first_map_only"):
        assert key in NAV2_KEYS


def test_particle_cloud_fast_serializer_matches_cyclone():
    """The NumPy ParticleCloud payload equals Cyclone's own serialization of the structs."""
    rng = np.random.default_rng(4)
    poses, w = rng.normal(size=(37, 3)), rng.random(37)
    for frame in ("", "m", "map", "mapx"):
        h = m.Header(stamp=m.Time(sec=12, nanosec=345), frame_id=frame)
        slow = m.ParticleCloud(header=h, particles=[
            m.Particle(pose=cv.pose_msg(Pose2D(float(p[0]), float(p[1]), float(p[2]))),
                       weight=float(wt)) for p, wt in zip(poses, w)]).serialize()
        fast = cv.particle_cloud_msg(h, poses, w).serialize()
        assert fast == slow, frame
