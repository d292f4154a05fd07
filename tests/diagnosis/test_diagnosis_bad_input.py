"""Bad input gives typed errors (library) and one line with exit code 2 (CLI)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mcl.errors import MapError, TrajectoryError
from mcl.io.tum import read_tum, write_tum
from mcl.jobs.diagnose import diagnose

REPO = Path(__file__).resolve().parents[2]


def test_poses_not_overlapping(case, tmp_path):
    sim = case("control")["sim"]
    ref = read_tum(sim / "truth.tum")
    shifted = tmp_path / "shifted.tum"
    write_tum(shifted, ref.stamps + 1000.0, ref.poses)
    with pytest.raises(TrajectoryError, match="overlap"):
        diagnose(sim / "recording", REPO / "maps" / "control.yaml", tmp_path / "o",
                 poses=shifted)


def test_map_not_covering(case, tmp_path):
    sim = case("control")["sim"]
    ref = read_tum(sim / "truth.tum")
    far = tmp_path / "far.tum"
    write_tum(far, ref.stamps, ref.poses + np.array([500.0, 0.0, 0.0]))
    with pytest.raises(MapError, match="does not cover"):
        diagnose(sim / "recording", REPO / "maps" / "control.yaml", tmp_path / "o", poses=far)


def test_cli_bad_input_one_line(case, tmp_path):
    sim = case("control")["sim"]
    ref = read_tum(sim / "truth.tum")
    shifted = tmp_path / "shifted.tum"
    write_tum(shifted, ref.stamps + 1000.0, ref.poses)
    p = subprocess.run([sys.executable, "-m", "mcl.cli", "diagnose", str(sim / "recording"),
                        "--map", str(REPO / "maps" / "control.yaml"), "--poses", str(shifted),
                        "--out", str(tmp_path / "o"), "--quiet"],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "overlap" in p.stderr


def test_no_odometry_skips_motion_effects(case):
    from mcl.config import Config
    from mcl.diagnosis import diagnose_arrays
    from mcl.diagnosis.residuals import make_observations
    from mcl.jobs.diagnose import read_scans
    from mcl.maps import load_map

    sim = case("control")["sim"]
    sc = read_scans(sim / "recording", Config())
    ref = read_tum(sim / "truth.tum")
    obs = make_observations(sc["stamps"][:120], sc["ranges"][:120], sc["bearings"], sc["mount"],
                            sc["range_min"], sc["range_max"], ref.stamps, ref.poses,
                            has_odometry=False)
    doc = diagnose_arrays(obs, load_map(REPO / "maps" / "control.yaml"))["doc"]
    assert any("no odometry" in n for n in doc["notes"])
    assert not {"latency", "motion_distortion"} & {r["effect"] for r in doc["rejected"]}


def test_scan_only_bag_with_poses(case, tmp_path):
    """A bag without odometry: reading it alone still fails clearly; with --poses the
    diagnosis reads its scans alone and skips the motion-dependent effects."""
    from mcl.config import Config, RecordingConfig
    from mcl.errors import RecordingError
    from mcl.io import open_recording, write_rosbag

    sim = case("control")["sim"]
    with open_recording(sim / "recording", RecordingConfig()) as rec:
        scans = [f.scan for f in rec.frames()][:120]
        mount = rec.laser_mount
    bag = write_rosbag(tmp_path / "scan_only", scans, [], mount, fmt="mcap", write_tf=False,
                       write_odometry=False)
    with pytest.raises(RecordingError, match="no odometry"):
        open_recording(bag)
    with pytest.raises(RecordingError, match="give --poses"):
        diagnose(bag, REPO / "maps" / "control.yaml", tmp_path / "o0")
    for cfg in (None, Config().replace(recording={"odom_source": "none"})):
        out = tmp_path / f"o_{cfg is None}"
        doc = diagnose(bag, REPO / "maps" / "control.yaml", out, poses=sim / "truth.tum",
                       config=cfg)
        assert (out / "diagnosis.json").is_file()
        assert any("motion-dependent effects" in n and "skipped" in n for n in doc["notes"])
        assert not {"latency", "motion_distortion"} & {f["effect"] for f in doc["findings"]}
        assert not {"latency", "motion_distortion"} & {r["effect"] for r in doc["rejected"]}
