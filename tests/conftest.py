"""Session-scoped fixtures shared by the localizer, filter, simulator, end-to-end, bad-input and
CLI tests.

Expensive artefacts are made once per session:

* ``demo``: the shipped demo recording (configs/scenes/demo_office.yaml simulated with
  mcl.jobs.simulate.simulate into a temporary folder), with its ground truth;
* ``demo_frames``: that recording read back once (scans + odometry at the scan stamps);
* ``demo_cli_run``: one ``mcl localize`` run of it (subprocess) whose outputs several tests read;
* ``small``: a short drive through the same map, simulated in memory (cheap library tests), and
  ``small_bag``: the same drive written as a ROS 1 bag (cheap CLI tests).

Everything is seeded; nothing here asserts.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from mcl.config import Config
from mcl.io import open_recording, write_rosbag
from mcl.io.tum import read_tum, write_tum
from mcl.jobs.simulate import simulate as simulate_scene
from mcl.likelihood import LikelihoodField
from mcl.maps import OccupancyMap, load_map
from mcl.sim import SimulatedRun, scene_from_dict, simulate
from mcl.trajectory import Trajectory
from mcl.types import LaserMount, Pose2D, Scan

REPO = Path(__file__).resolve().parents[1]
DEMO_SCENE = REPO / "configs" / "scenes" / "demo_office.yaml"
DEMO_MAP = REPO / "maps" / "demo_office.yaml"
NAV2_PARAMS = REPO / "configs" / "nav2_amcl_params.yaml"
LAB_DIR = REPO.parent / "shared" / "data" / "quickmcl_lab"

# A short drive along the demo office's main corridor with one turn (about 18 s, 180 scans).
SMALL_ROUTE = [[2.0, 9.5], [9.0, 9.5], [10.5, 10.2]]


def small_scene_doc(**sections) -> dict:
    """A scene mapping on the demo map with the short route; ``sections`` replace or extend
    sections (``route``, ``sensor``, ``odometry``, ``seed``)."""
    doc: dict = {"map": str(DEMO_MAP), "seed": 3,
                 "route": {"waypoints": SMALL_ROUTE, "speed": 0.5, "turn_rate": 0.8},
                 "sensor": {"n_beams": 360, "range_max": 12.0, "noise_sigma": 0.01}}
    for k, v in sections.items():
        if isinstance(v, dict) and isinstance(doc.get(k), dict):
            doc[k] = {**doc[k], **v}
        else:
            doc[k] = v
    return doc


@dataclass
class Step:
    """One localizer input: odometry pose (odom frame) and scan, with the true base pose."""

    odom: Pose2D
    scan: Scan
    truth: np.ndarray  # (3,) map frame


@dataclass
class SmallDrive:
    run: SimulatedRun
    steps: list[Step]
    mount: LaserMount

    @property
    def truth(self) -> np.ndarray:
        return np.array([s.truth for s in self.steps])

    @property
    def initial_pose(self) -> Pose2D:
        return Pose2D.from_array(self.steps[0].truth)


def steps_from_run(run: SimulatedRun) -> list[Step]:
    """Pair each simulated scan with the odometry sample at its stamp (odometry runs at an
    integer multiple of the scan rate, so a sample falls on every scan stamp)."""
    ot = np.array([o.stamp for o in run.odom])
    out = []
    for scan, truth in zip(run.scans, run.truth_poses):
        i = int(np.argmin(np.abs(ot - scan.stamp)))
        assert abs(ot[i] - scan.stamp) < 1e-6  # a fixture sanity check, not a test
        out.append(Step(run.odom[i].pose, scan, np.asarray(truth, dtype=np.float64)))
    return out


@dataclass
class DemoRecording:
    dir: Path
    recording: Path
    truth_tum: Path
    info: dict
    truth: Trajectory

    @property
    def initial_pose(self) -> Pose2D:
        return Pose2D(*self.info["initial_pose"])

    @property
    def initial_pose_arg(self) -> str:
        x, y, yaw = self.info["initial_pose"]
        return f"{x!r},{y!r},{yaw!r}"


@dataclass
class DemoFrames:
    frames: list  # mcl.recording.Frame
    mount: LaserMount
    truth: np.ndarray  # (n, 3) at the frames' stamps


@dataclass
class CliRun:
    args: list[str]
    returncode: int
    stdout: str
    stderr: str
    out: Path


@dataclass
class SmallBag:
    bag: Path  # ROS 1 .bag
    truth_tum: Path
    drive: SmallDrive

    @property
    def initial_pose_arg(self) -> str:
        p = self.drive.initial_pose
        return f"{p.x!r},{p.y!r},{p.yaw!r}"


def mcl_command() -> list[str]:
    """The console script when installed, else the module."""
    exe = shutil.which("mcl")
    return [exe] if exe else [sys.executable, "-m", "mcl.cli"]


def run_mcl(args: list[str], timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([*mcl_command(), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, check=False)


# --------------------------------------------------------------------------------- maps


@pytest.fixture(scope="session")
def demo_map() -> OccupancyMap:
    return load_map(DEMO_MAP)


@pytest.fixture(scope="session")
def demo_field(demo_map) -> LikelihoodField:
    """The likelihood field of the demo map for the default laser section (shared by
    localizers whose laser config differs only in model type / combination)."""
    return LikelihoodField(demo_map, Config().laser)


# --------------------------------------------------------------------------------- demo


@pytest.fixture(scope="session")
def demo(tmp_path_factory) -> DemoRecording:
    out = tmp_path_factory.mktemp("demo")
    info = simulate_scene(DEMO_SCENE, out)
    return DemoRecording(out, Path(info["recording"]), out / "truth.tum", info,
                         read_tum(out / "truth.tum"))


@pytest.fixture(scope="session")
def demo_frames(demo) -> DemoFrames:
    with open_recording(demo.recording) as rec:
        frames = list(rec.frames())
        mount = rec.laser_mount
    stamps = np.array([f.scan.stamp for f in frames])
    idx = np.searchsorted(demo.truth.stamps, stamps)
    idx = np.clip(idx, 0, len(demo.truth.stamps) - 1)
    assert np.allclose(demo.truth.stamps[idx], stamps, atol=1e-6)
    return DemoFrames(frames, mount, demo.truth.poses[idx])


@pytest.fixture(scope="session")
def demo_cli_run(demo, tmp_path_factory) -> CliRun:
    """``mcl localize`` of the demo recording from its initial pose, with --gt."""
    out = tmp_path_factory.mktemp("demo_cli") / "out"
    args = ["localize", str(demo.recording), "--map", str(DEMO_MAP), "--out", str(out),
            "--initial-pose", demo.initial_pose_arg, "--gt", str(demo.truth_tum), "--quiet"]
    p = run_mcl(args)
    return CliRun(args, p.returncode, p.stdout, p.stderr, out)


# --------------------------------------------------------------------------------- small


@pytest.fixture(scope="session")
def small(demo_map) -> SmallDrive:
    scene = scene_from_dict(small_scene_doc())
    run = simulate(scene, demo_map)
    return SmallDrive(run, steps_from_run(run), run.mount)


@pytest.fixture(scope="session")
def small_bag(small, tmp_path_factory) -> SmallBag:
    d = tmp_path_factory.mktemp("small_bag")
    bag = write_rosbag(d / "small.bag", small.run.scans, small.run.odom, small.mount,
                       fmt="ros1")
    truth = write_tum(d / "truth.tum", small.run.truth_stamps, small.run.truth_poses)
    return SmallBag(bag, truth, small)


# --------------------------------------------------------------------------------- bags


def _rewrite_ros1(src: Path, dst: Path, edit_scan) -> Path:
    """Copy a ROS 1 bag message by message; ``edit_scan(k, msg) -> msg`` may change the k-th
    LaserScan (rosbags message dataclasses: use dataclasses.replace). Log times are kept."""
    from rosbags.rosbag1 import Reader, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    with Reader(src) as reader, Writer(dst) as writer:
        conns = {}
        for c in reader.connections:
            conns[c.id] = writer.add_connection(
                c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest,
                callerid=getattr(c.ext, "callerid", None) or "/mcl_tests",
                latching=getattr(c.ext, "latching", None))
        k = 0
        for c, t, raw in reader.messages():
            if c.msgtype == "sensor_msgs/msg/LaserScan":
                msg = edit_scan(k, ts.deserialize_ros1(raw, c.msgtype))
                raw = ts.serialize_ros1(msg, c.msgtype)
                k += 1
            writer.write(conns[c.id], t, raw)
    return dst


@pytest.fixture(scope="session")
def rewrite_ros1_bag():
    """``rewrite(src, dst, edit_scan)``: copy a ROS 1 bag editing its LaserScan messages."""
    return _rewrite_ros1


@pytest.fixture(scope="session")
def replace_msg():
    return dataclasses.replace


def read_summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def tum_rows(path: Path) -> list[list[str]]:
    return [ln.split() for ln in path.read_text().splitlines() if ln.strip()]


def ate(poses: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """RMS translation (m) and heading (deg) errors of (n, 3) poses against (n, 3) truth."""
    e = np.hypot(poses[:, 0] - truth[:, 0], poses[:, 1] - truth[:, 1])
    dyaw = (poses[:, 2] - truth[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    return float(np.sqrt(np.mean(e * e))), float(np.degrees(np.sqrt(np.mean(dyaw ** 2))))


@pytest.fixture(scope="session")
def helpers():
    """Small pure helpers, as a namespace (tests import nothing from conftest)."""
    import types

    return types.SimpleNamespace(read_summary=read_summary, tum_rows=tum_rows, ate=ate,
                                 run_mcl=run_mcl, small_scene_doc=small_scene_doc,
                                 steps_from_run=steps_from_run, Step=Step,
                                 DEMO_MAP=DEMO_MAP, DEMO_SCENE=DEMO_SCENE,
                                 NAV2_PARAMS=NAV2_PARAMS, LAB_DIR=LAB_DIR, REPO=REPO)
