"""Issue 3's accuracy target on the shipped real log, through the README's main job as printed:
fr079 tracked from its first reference pose with the default configuration (mirror stage on),
scored against the GMapping reference poses: translation RMSE <= 0.05 m, heading RMSE <= 1 deg,
no failure (> 0.5 m or > 10 deg). What it takes is in the README (odometry that loses the sign
of backing up, the map builder's hit margin, the scan-change gate and the slip term)."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest

from mcl.cli import main
from mcl.io import open_recording
from mcl.io.poses import read_poses

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
REF = ROOT / "data" / "radish" / "fr079_reference_poses.txt"


def main_job_args() -> list[str]:
    block = re.findall(r"```bash\n(.*?)```", README, re.S)[0]
    cmd = block.split("&&", 1)[1].strip()
    args = shlex.split(cmd)
    assert args[:2] == ["mcl", "localize"]
    return args[1:]


@pytest.fixture(scope="module")
def main_job(tmp_path_factory, monkeypatch_module):
    args = main_job_args()
    out = tmp_path_factory.mktemp("fr079") / "run"
    args[args.index("--out") + 1] = str(out)
    monkeypatch_module.chdir(ROOT)
    assert main(args + ["--quiet"]) == 0
    return args, json.loads((out / "summary.json").read_text()), out


@pytest.fixture(scope="module")
def monkeypatch_module():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()


def test_main_job_starts_at_the_first_reference_pose(main_job):
    args, _, _ = main_job
    x, y, yaw = (float(v) for v in args[args.index("--initial-pose") + 1].split(","))
    with open_recording(ROOT / "data" / "radish" / "fr079.clf.bz2") as rec:
        first = read_poses(REF, rec.laser_mount).poses[0]  # the laser pose moved to the base
    assert abs(x - first[0]) < 1e-3 and abs(y - first[1]) < 1e-3 and abs(yaw - first[2]) < 1e-3


def test_fr079_tracking_meets_the_target(main_job):
    _, summary, out = main_job
    a = summary["ate"]
    assert a["matched"] == 4791
    assert a["ate_m"] <= 0.05, a["ate_m"]
    assert a["ate_deg"] <= 1.0, a["ate_deg"]
    assert a["fail_share"] == 0.0, a["fail_share"]
    for name in ("trajectory.tum", "trajectory.png", "config.yaml", "mirrors.json"):
        assert (out / name).is_file()
    # no mirror in fr079: the stage confirms none
    assert not [m for m in json.loads((out / "mirrors.json").read_text()) if m["confirmed"]]


def test_fr079_odometry_repair_is_reported(main_job):
    notes = " ".join(main_job[1]["counts"]["notes"])
    assert "increments are reversed" in notes
