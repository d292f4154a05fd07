"""Issue 3's accuracy target on the shipped real log: fr079 tracked from its first reference
pose with the default configuration, scored against the GMapping reference poses: translation
RMSE <= 0.05 m, heading RMSE <= 1 deg, no failure (> 0.5 m or > 10 deg). What it takes is in
the README (odometry that loses the sign of backing up, the hit margin of the map builder,
the scan-change gate and the slip term)."""

from __future__ import annotations

from pathlib import Path

import pytest

from mcl import runs
from mcl.io import open_recording
from mcl.io.poses import read_poses
from mcl.types import Pose2D

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "data" / "radish" / "fr079.clf.bz2"
REF = ROOT / "data" / "radish" / "fr079_reference_poses.txt"
MAP = ROOT / "maps" / "fr079.yaml"


@pytest.fixture(scope="module")
def fr079_tracking(tmp_path_factory):
    with open_recording(LOG) as rec:
        first = read_poses(REF, rec.laser_mount).poses[0]
    out = tmp_path_factory.mktemp("fr079")
    return runs.localize(LOG, MAP, out, gt=REF, mirror=False, initial_pose=Pose2D(*first))


def test_fr079_tracking_meets_the_target(fr079_tracking):
    a = fr079_tracking.summary["ate"]
    assert a["matched"] == 4791
    assert a["ate_m"] <= 0.05, a["ate_m"]
    assert a["ate_deg"] <= 1.0, a["ate_deg"]
    assert a["fail_share"] == 0.0, a["fail_share"]


def test_fr079_odometry_repair_is_reported(fr079_tracking):
    notes = " ".join(fr079_tracking.summary["counts"]["notes"])
    assert "increments are reversed" in notes
