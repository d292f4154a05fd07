"""The command-line contract: ``mcl localize`` and ``mcl simulate`` outputs, options and
help (through the console script in a subprocess, or mcl.cli.main in-process)."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from mcl.cli import build_parser, main
from mcl.config import Config, load_config
from mcl.io import open_recording
from mcl.io.tum import read_tum
from mcl.maps import OccupancyMap, save_map

LOCALIZE_OPTIONS = ("--map", "--out", "--initial-pose", "--global", "--no-mirror", "--gt",
                    "--config")


def cli(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


DEMO_MAP = Path(__file__).resolve().parents[1] / "maps" / "demo_office.yaml"


def small_localize(small_bag, out, *extra) -> list:
    """``mcl localize`` arguments for the small drive's ROS 1 bag."""
    return ["localize", small_bag.bag, "--map", DEMO_MAP, "--out", out, "--quiet", *extra]


def tum_values(path) -> np.ndarray:
    rows = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
    assert all(len(r) == 8 for r in rows)
    return np.array(rows, dtype=np.float64)


# ------------------------------------------------------------------------------- localize


def test_localize_writes_the_four_result_files(demo_cli_run):
    assert demo_cli_run.returncode == 0, demo_cli_run.stderr
    for name in ("trajectory.tum", "summary.json", "config.yaml", "trajectory.png"):
        assert (demo_cli_run.out / name).is_file(), name
    png = (demo_cli_run.out / "trajectory.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 1000
    assert str(demo_cli_run.out) in demo_cli_run.stdout


def test_localize_trajectory_tum_one_line_per_scan(demo_cli_run, demo, helpers):
    vals = tum_values(demo_cli_run.out / "trajectory.tum")
    s = helpers.read_summary(demo_cli_run.out)
    assert len(vals) == s["counts"]["frames"] == demo.info["scans"]
    with open_recording(demo.recording) as rec:
        scan_stamps = np.array([f.scan.stamp for f in rec.frames()])
    np.testing.assert_allclose(vals[:, 0], scan_stamps, rtol=0.0, atol=1e-6)
    assert np.all(vals[:, 3] == 0.0)  # z
    assert np.all(vals[:, 4] == 0.0) and np.all(vals[:, 5] == 0.0)  # qx, qy: planar
    np.testing.assert_allclose(vals[:, 6] ** 2 + vals[:, 7] ** 2, 1.0, atol=1e-5)
    traj = read_tum(demo_cli_run.out / "trajectory.tum")
    f = s["final"]["pose"]
    np.testing.assert_allclose(traj.poses[-1], [f["x"], f["y"], f["yaw"]], atol=1e-5)


def test_localize_summary_json(demo_cli_run, helpers):
    s = helpers.read_summary(demo_cli_run.out)
    c = s["counts"]
    assert c["frames"] > 0 and 0 < c["updates"] <= c["frames"]
    assert c["scans_read"] == c["frames"]
    for k in ("skipped_non_monotonic", "skipped_no_odom", "skipped_bad_scan"):
        assert c[k] == 0
    t = s["timing"]
    assert 0.0 < t["update_ms_median"] <= t["update_ms_p99"]
    assert set(t["stage_ms_median"]) >= {"predict", "preprocess", "weigh", "estimate",
                                         "resample", "total"}
    f = s["final"]
    assert set(f["pose"]) == {"x", "y", "yaw"}
    assert all(math.isfinite(v) for v in f["pose"].values())
    assert np.array(f["covariance"]).shape == (3, 3)
    assert isinstance(f["converged"], bool) and f["n_particles"] > 0
    assert s["config_path"] == str(demo_cli_run.out / "config.yaml")
    assert s["config_source"] is None
    assert s["init"] == "pose"
    assert s["ate_m"] == s["ate"]["ate_m"] and s["ate_deg"] == s["ate"]["ate_deg"]
    assert "ATE" in demo_cli_run.stdout
    json.dumps(s, allow_nan=False)  # strict JSON: no NaN anywhere


def test_localize_config_yaml_is_the_effective_config(demo_cli_run):
    assert load_config(demo_cli_run.out / "config.yaml") == Config()


def test_localize_without_gt_has_no_ate(small_bag, tmp_path, capsys, helpers):
    out = tmp_path / "out"
    code, stdout, err = cli(capsys, *small_localize(small_bag, out, "--initial-pose",
                                                    small_bag.initial_pose_arg))
    assert code == 0 and err == ""
    s = helpers.read_summary(out)
    assert "ate_m" not in s and "ate_deg" not in s and "ATE" not in stdout
    assert s["final"]["converged"]


def test_localize_overrides_reach_the_written_config(small_bag, tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = cli(capsys, *small_localize(small_bag, out, "--initial-pose",
                                               small_bag.initial_pose_arg, "--seed", "7",
                                               "--threads", "1", "--scan-topic", "/scan"))
    assert code == 0, err
    cfg = load_config(out / "config.yaml")
    assert cfg == load_config(None, {"particle_filter": {"random_seed": 7, "num_threads": 1},
                                     "recording": {"scan_topic": "/scan"}})


def test_localize_with_a_config_file_writes_it_back(small_bag, tmp_path, capsys, helpers):
    c = tmp_path / "mine.yaml"
    c.write_text("particle_filter: {max_particles: 1500, min_particles: 300}\n"
                 "laser: {laser_model_type: beam, max_beams: 40}\n")
    out = tmp_path / "out"
    code, _, err = cli(capsys, *small_localize(small_bag, out, "--initial-pose",
                                               small_bag.initial_pose_arg, "--config", c,
                                               "--gt", small_bag.truth_tum))
    assert code == 0, err
    s = helpers.read_summary(out)
    assert s["config_source"] == str(c)
    assert load_config(out / "config.yaml") == load_config(c)
    assert s["ate_m"] < 0.1


def test_localize_is_deterministic_per_seed(small_bag, tmp_path, capsys):
    texts = []
    for k, seed in enumerate((3, 3, 4)):
        out = tmp_path / f"o{k}"
        code, _, err = cli(capsys, *small_localize(small_bag, out, "--initial-pose",
                                                   small_bag.initial_pose_arg, "--seed",
                                                   str(seed)))
        assert code == 0, err
        texts.append((out / "trajectory.tum").read_text())
    assert texts[0] == texts[1] != texts[2]


def test_localize_global_and_no_mirror(small_bag, tmp_path, capsys, helpers):
    out = tmp_path / "out"
    code, _, err = cli(capsys, *small_localize(small_bag, out, "--global", "--no-mirror"))
    assert code == 0, err
    s = helpers.read_summary(out)
    assert s["init"] == "global" and s["preprocessing"] == "none"
    assert np.all(np.isfinite(tum_values(out / "trajectory.tum")))
    # no --initial-pose means global localization as well
    out2 = tmp_path / "out2"
    assert cli(capsys, *small_localize(small_bag, out2))[0] == 0
    assert helpers.read_summary(out2)["init"] == "global"


def test_localize_rejects_initial_pose_with_global(small_bag, tmp_path, capsys):
    code, _, err = cli(capsys, *small_localize(small_bag, tmp_path / "o", "--global",
                                               "--initial-pose", small_bag.initial_pose_arg))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--global" in err


def test_localize_with_nav2_amcl_params(small_bag, tmp_path, capsys, helpers):
    out = tmp_path / "out"
    code, _, err = cli(capsys, *small_localize(small_bag, out, "--initial-pose",
                                               small_bag.initial_pose_arg, "--config",
                                               helpers.NAV2_PARAMS, "--gt",
                                               small_bag.truth_tum))
    assert code == 0, err
    s = helpers.read_summary(out)
    assert s["config_source"] == str(helpers.NAV2_PARAMS)
    cfg = load_config(out / "config.yaml")
    assert cfg == load_config(helpers.NAV2_PARAMS)
    assert cfg.laser.combination == "nav2" and cfg.motion.kind == "differential"
    assert cfg.recording.scan_topic == "scan"
    assert s["ate_m"] < 0.15 and s["fail_share"] == 0.0


def test_localize_with_a_user_nav2_file_and_node_only_keys(small_bag, tmp_path, capsys,
                                                           helpers):
    c = tmp_path / "amcl.yaml"
    c.write_text("amcl:\n  ros__parameters:\n    use_sim_time: true\n"
                 "    robot_model_type: nav2_amcl::OmniMotionModel\n"
                 "    laser_model_type: likelihood_field_prob\n    max_particles: 1000\n"
                 "    min_particles: 200\n    tf_broadcast: false\n")
    out = tmp_path / "out"
    code, _, err = cli(capsys, *small_localize(small_bag, out, "--initial-pose",
                                               small_bag.initial_pose_arg, "--config", c,
                                               "--gt", small_bag.truth_tum))
    assert code == 0, err
    cfg = load_config(out / "config.yaml")
    assert cfg.motion.kind == "omni" and cfg.particle_filter.max_particles == 1000
    assert helpers.read_summary(out)["ate_m"] < 0.15


def test_localize_accepts_a_negative_initial_x(small_bag, demo_map, tmp_path, capsys):
    # the demo map moved by (-30, -30) m, so the drive starts at a negative x
    shifted = OccupancyMap(demo_map.data, demo_map.resolution,
                           (demo_map.origin[0] - 30.0, demo_map.origin[1] - 30.0, 0.0))
    map_path = save_map(shifted, tmp_path / "shifted.yaml")
    p = small_bag.drive.initial_pose
    out = tmp_path / "out"
    code, _, err = cli(capsys, "localize", small_bag.bag, "--map", map_path, "--out", out,
                       "--quiet", "--initial-pose", f"{p.x - 30.0},{p.y - 30.0},{p.yaw}")
    assert code == 0, err


def test_localize_negative_initial_pose_with_equals_sign(small_bag, demo_map, tmp_path,
                                                         capsys, helpers):
    shifted = OccupancyMap(demo_map.data, demo_map.resolution,
                           (demo_map.origin[0] - 30.0, demo_map.origin[1] - 30.0, 0.0))
    map_path = save_map(shifted, tmp_path / "shifted.yaml")
    p = small_bag.drive.initial_pose
    out = tmp_path / "out"
    code, _, err = cli(capsys, "localize", small_bag.bag, "--map", map_path, "--out", out,
                       "--quiet", f"--initial-pose={p.x - 30.0},{p.y - 30.0},{p.yaw}")
    assert code == 0, err
    f = helpers.read_summary(out)["final"]["pose"]
    truth = small_bag.drive.steps[-1].truth
    assert math.hypot(f["x"] - (truth[0] - 30.0), f["y"] - (truth[1] - 30.0)) < 0.1


# ------------------------------------------------------------------------------- help


def _localize_parser():
    sub = next(a for a in build_parser()._actions if a.__class__.__name__ ==
               "_SubParsersAction")
    return sub.choices["localize"], sub.choices["simulate"]


def test_localize_help_lists_every_option(helpers):
    p = helpers.run_mcl(["localize", "--help"])
    assert p.returncode == 0 and p.stderr == ""
    text = p.stdout
    parser, _ = _localize_parser()
    options = [s for a in parser._actions for s in a.option_strings if s.startswith("--")]
    assert set(LOCALIZE_OPTIONS) <= set(options)
    for opt in options:
        assert re.search(rf"(?<![\w-]){re.escape(opt)}(?![\w-])", text), opt
    assert "recording" in text and "X,Y,YAW" in text


def test_simulate_help_lists_every_option(capsys):
    with pytest.raises(SystemExit) as e:
        main(["simulate", "--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    _, parser = _localize_parser()
    for opt in (s for a in parser._actions for s in a.option_strings if s.startswith("--")):
        assert opt in text, opt


def test_top_level_help_and_no_command(capsys, helpers):
    p = helpers.run_mcl(["--help"])
    assert p.returncode == 0 and "localize" in p.stdout and "simulate" in p.stdout
    assert main([]) == 2
    assert "localize" in capsys.readouterr().out


# ------------------------------------------------------------------------------- simulate


@pytest.fixture
def scene_file(tmp_path, helpers):
    import yaml

    doc = helpers.small_scene_doc(route={"waypoints": [[2.0, 9.5], [6.0, 9.5]]})
    p = tmp_path / "scene.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


@pytest.mark.parametrize("fmt, name", [("mcap", "recording"), ("ros1", "recording.bag")])
def test_simulate_writes_recording_and_ground_truth(scene_file, tmp_path, capsys, fmt, name):
    out = tmp_path / "sim"
    code, stdout, err = cli(capsys, "simulate", scene_file, "--out", out, "--format", fmt,
                            "--quiet")
    assert code == 0 and err == ""
    assert (out / name).exists() and (out / "truth.tum").is_file()
    info = json.loads((out / "truth.json").read_text())
    truth = read_tum(out / "truth.tum")
    assert info["scans"] == len(truth) and info["format"] == fmt
    assert info["recording"] == str(out / name)
    np.testing.assert_allclose(truth.poses[0], info["initial_pose"], atol=1e-6)
    with open_recording(out / name) as rec:
        stamps = np.array([f.scan.stamp for f in rec.frames()])
    np.testing.assert_allclose(stamps, truth.stamps, atol=1e-6)
    assert "--initial-pose" in stdout


def test_simulate_refuses_to_overwrite(scene_file, tmp_path, capsys):
    out = tmp_path / "sim"
    assert cli(capsys, "simulate", scene_file, "--out", out, "--quiet")[0] == 0
    before = (out / "truth.tum").read_text()
    code, _, err = cli(capsys, "simulate", scene_file, "--out", out, "--quiet")
    assert code == 2 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mcl simulate: error:")
    assert "--overwrite" in lines[0]
    assert (out / "truth.tum").read_text() == before
    code, _, err = cli(capsys, "simulate", scene_file, "--out", out, "--overwrite", "--quiet")
    assert code == 0, err
    assert (out / "recording").is_dir()


def test_simulate_bad_scene_is_one_line(tmp_path, capsys, helpers):
    import yaml

    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(helpers.small_scene_doc(route={
        "waypoints": [[2.0, 9.5], [2.0, 2.0]]})))  # through a wall
    code, _, err = cli(capsys, "simulate", p, "--out", tmp_path / "o", "--quiet")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "obstacle" in err


def test_simulate_then_localize_round_trip(scene_file, tmp_path, capsys, helpers):
    out = tmp_path / "sim"
    code, stdout, _ = cli(capsys, "simulate", scene_file, "--out", out, "--quiet")
    assert code == 0
    pose = re.search(r"--initial-pose (\S+)", stdout).group(1)
    res = tmp_path / "res"
    code, _, err = cli(capsys, "localize", out / "recording", "--map", helpers.DEMO_MAP,
                       "--out", res, "--initial-pose", pose, "--gt", out / "truth.tum",
                       "--quiet")
    assert code == 0, err
    assert helpers.read_summary(res)["ate_m"] < 0.1


def test_progress_lines_without_a_terminal(scene_file, tmp_path, helpers):
    p = helpers.run_mcl(["simulate", scene_file, "--out", tmp_path / "sim"])
    assert p.returncode == 0
    lines = p.stderr.strip().splitlines()
    assert 2 <= len(lines) <= 12 and all(ln.startswith("simulate:") for ln in lines)
    assert "100%" in lines[-1]
