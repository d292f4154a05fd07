"""End to end: the shipped demo recording (simulated once per session from
configs/scenes/demo_office.yaml) and the real quickmcl lab bag, through the library job
(mcl.jobs.localize.localize) and the command line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcl.config import Config, load_config
from mcl.io import open_recording
from mcl.jobs.localize import localize as run_localize
from mcl.localizer import Localizer
from mcl.maps import load_map
from mcl.types import Pose2D

# ------------------------------------------------------------------------------- demo: tracking


def check_tracking(summary: dict) -> None:
    assert summary["ate_m"] < 0.06
    assert summary["ate_deg"] < 1.0
    assert summary["fail_share"] == 0.0
    assert summary["final"]["converged"]
    assert summary["counts"]["frames"] == summary["ate"]["matched"]


def test_library_tracks_the_demo_recording_from_its_initial_pose(demo, tmp_path, helpers):
    res = run_localize(demo.recording, helpers.DEMO_MAP, tmp_path / "out",
                        initial_pose=demo.initial_pose, gt=demo.truth_tum)
    assert res.error is None
    check_tracking(res.summary)
    assert res.summary["init"] == "pose"
    assert len(res.stamps) == res.summary["counts"]["frames"] == demo.info["scans"]
    assert np.all(np.isfinite(res.poses))


def test_cli_tracks_the_demo_recording_from_its_initial_pose(demo_cli_run, helpers):
    assert demo_cli_run.returncode == 0, demo_cli_run.stderr
    assert demo_cli_run.stderr == ""  # --quiet: no progress, no warnings
    check_tracking(helpers.read_summary(demo_cli_run.out))
    assert "ATE" in demo_cli_run.stdout and "converged" in demo_cli_run.stdout


# ------------------------------------------------------------------------------- demo: global

GLOBAL_SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def global_runs(demo, tmp_path_factory, helpers):
    out = {}
    for seed in GLOBAL_SEEDS:
        res = run_localize(demo.recording, helpers.DEMO_MAP,
                            tmp_path_factory.mktemp(f"global{seed}"),
                            config=load_config(None, {"particle_filter": {"random_seed": seed}}),
                            gt=demo.truth_tum)
        out[seed] = res.summary
    return out


def test_global_runs_start_global_and_stay_finite(global_runs):
    for s in global_runs.values():
        assert s["init"] == "global"
        assert s["counts"]["frames"] == s["ate"]["matched"] > 1000
        assert all(math.isfinite(v) for v in s["final"]["pose"].values())


def test_global_localization_converges_for_every_seed(global_runs):
    results = {seed: (s["ate"]["time_to_converge_s"], s["ate"]["ate_after_converge_m"])
               for seed, s in global_runs.items()}
    ok = [seed for seed, (t, e) in results.items()
          if t is not None and math.isfinite(t) and e is not None and e < 0.1]
    assert len(ok) >= 3, results


def test_global_localization_converges_for_at_least_one_seed(global_runs):
    """A guard while the 3-of-3 requirement above fails: the mechanism works at all."""
    good = [s for s in global_runs.values()
            if s["ate"]["time_to_converge_s"] is not None
            and s["ate"]["ate_after_converge_m"] < 0.1]
    assert good
    for s in good:
        assert s["ate"]["time_to_converge_s"] < 60.0


# ------------------------------------------------------------------------------- real lab bag


@pytest.fixture(scope="module")
def lab(helpers, tmp_path_factory):
    bag = helpers.LAB_DIR / "test_drive.bag"
    lab_map = helpers.LAB_DIR / "lab.yaml"
    if not (bag.is_file() and lab_map.is_file()):
        pytest.skip(f"quickmcl lab data not found in {helpers.LAB_DIR}")
    out = tmp_path_factory.mktemp("lab") / "out"
    p = helpers.run_mcl(["localize", bag, "--map", lab_map, "--out", out, "--quiet"])
    return bag, lab_map, out, p


def test_lab_bag_global_localization_converges(lab, helpers):
    bag, lab_map, out, p = lab
    assert p.returncode == 0, p.stderr
    s = helpers.read_summary(out)
    assert s["init"] == "global" and s["source"] == "ros1"
    assert s["counts"]["frames"] == 1666 and s["counts"]["updates"] > 100
    assert s["final"]["converged"]
    cov = np.array(s["final"]["covariance"])
    assert math.sqrt(max(cov[0, 0], cov[1, 1])) < 0.3


def test_lab_bag_trajectory_is_finite_tum(lab, helpers):
    _, _, out, _ = lab
    rows = helpers.tum_rows(out / "trajectory.tum")
    assert len(rows) == helpers.read_summary(out)["counts"]["frames"]
    vals = np.array(rows, dtype=np.float64)
    assert vals.shape[1] == 8 and np.all(np.isfinite(vals))
    assert np.all(np.diff(vals[:, 0]) > 0)


def test_lab_bag_final_scan_aligns_with_the_map(lab, helpers):
    bag, lab_map, out, _ = lab
    s = helpers.read_summary(out)
    with open_recording(bag) as rec:
        frames = list(rec.frames())
        mount = rec.laser_mount
    last = frames[-1]
    assert last.scan.stamp == pytest.approx(s["final"]["stamp"])
    loc = Localizer(load_map(lab_map), load_config(out / "config.yaml"), mount)
    f = s["final"]["pose"]
    pose = Pose2D(f["x"], f["y"], f["yaw"])
    scan = last.scan
    r = scan.ranges.astype(np.float64)
    ok = np.isfinite(r) & (r >= scan.range_min) & (r < scan.range_max)
    assert ok.sum() > 100
    b = mount.yaw + scan.bearings()[ok]
    pts_base = np.column_stack([mount.x + r[ok] * np.cos(b), mount.y + r[ok] * np.sin(b)])
    c, sn = math.cos(pose.yaw), math.sin(pose.yaw)
    pts = np.column_stack([pose.x + c * pts_base[:, 0] - sn * pts_base[:, 1],
                           pose.y + sn * pts_base[:, 0] + c * pts_base[:, 1]])
    score = float(np.mean(loc.field.score_points(pts)))
    assert score > 0.5, score
    # the same scan 1 m and 30 deg off scores clearly worse: the score discriminates
    off = Pose2D(pose.x + 1.0, pose.y, pose.yaw + math.radians(30))
    c, sn = math.cos(off.yaw), math.sin(off.yaw)
    pts_off = np.column_stack([off.x + c * pts_base[:, 0] - sn * pts_base[:, 1],
                               off.y + sn * pts_base[:, 0] + c * pts_base[:, 1]])
    assert float(np.mean(loc.field.score_points(pts_off))) < score - 0.2


def test_lab_effective_config_is_the_default(lab):
    _, _, out, _ = lab
    assert load_config(out / "config.yaml") == Config()
