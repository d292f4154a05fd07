"""Bad input: each problem is a typed error in the library (mcl.errors) and, on the command
line, one line on stderr with exit code 2 -- never a traceback, never a NaN pose. Damaged
data that can be read around (invalid beams, malformed or out-of-order scans) is dropped and
counted instead."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcl.cli import main
from mcl.config import Config, LaserConfig, ParticleFilterConfig, from_dict, load_config
from mcl.errors import ConfigError, MapError, MclError, PoseError, RecordingError, ScanError
from mcl.io import open_recording, write_rosbag
from mcl.localizer import Localizer
from mcl.maps import OccupancyMap, load_map, save_map
from mcl.types import Pose2D, Scan

# ------------------------------------------------------------------------------- helpers


def cli(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def assert_one_error_line(code: int, err: str, *needles: str, command: str = "localize",
                          exit_code: int = 2) -> str:
    assert code == exit_code, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"mcl {command}: error: "), lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def localize_args(small_bag, out, recording=None) -> list:
    """``mcl localize`` arguments for the small drive (its bag unless ``recording``), from
    its true initial pose."""
    return ["localize", recording or small_bag.bag, "--map", small_bag_map(), "--out", out,
            "--quiet", "--initial-pose", small_bag.initial_pose_arg]


def small_bag_map():
    from pathlib import Path

    return Path(__file__).resolve().parents[1] / "maps" / "demo_office.yaml"


def finite_tum(path) -> np.ndarray:
    rows = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
    vals = np.array(rows, dtype=np.float64).reshape(-1, 8)
    assert np.all(np.isfinite(vals))
    return vals


def corrupt(scan: Scan, rng: np.random.Generator, share: float = 0.3) -> Scan:
    """The scan with a share of its beams replaced by NaN, +-inf, negative, zero and
    beyond-range readings."""
    r = scan.ranges.copy()
    bad = rng.random(r.size) < share
    junk = np.array([np.nan, np.inf, -np.inf, -1.0, 0.0, 1e6], dtype=np.float32)
    r[bad] = junk[rng.integers(0, junk.size, int(bad.sum()))]
    return Scan(scan.stamp, r, scan.angle_min, scan.angle_increment, scan.range_min,
                scan.range_max, scan.time_increment, scan.scan_time)


def with_ranges(scan: Scan, r) -> Scan:
    return Scan(scan.stamp, np.asarray(r, dtype=np.float32), scan.angle_min,
                scan.angle_increment, scan.range_min, scan.range_max)


@pytest.fixture
def loc(demo_map, demo_field, small):
    lz = Localizer(demo_map, Config(), small.mount, field=demo_field)
    lz.set_pose(small.initial_pose)
    return lz


# ------------------------------------------------------------------------------- scans


def test_nan_inf_and_negative_ranges_are_dropped_and_the_pose_stays_finite(loc, small):
    rng = np.random.default_rng(0)
    est = None
    for s in small.steps:
        scan = corrupt(s.scan, rng)
        r = scan.ranges
        valid = np.isfinite(r) & (r >= scan.range_min) & (r < scan.range_max)
        est = loc.update(s.odom, scan)
        assert est.pose.is_finite() and np.all(np.isfinite(est.covariance))
        if est.updated:
            assert est.preprocess["beams_valid"] == int(valid.sum())
    assert math.hypot(est.pose.x - s.truth[0], est.pose.y - s.truth[1]) < 0.1
    assert np.all(np.isfinite(loc.particles.poses))


def test_all_beams_invalid_runs_no_sensor_update(loc, small):
    s = small.steps[0]
    weights = loc.particles.weights.copy()
    n = len(loc.particles)
    for junk in (np.nan, np.inf, -np.inf, -1.0, 0.05, 50.0):
        est = loc.update(s.odom, with_ranges(s.scan, np.full(s.scan.n_beams, junk)),
                         force=True)
        assert est.pose.is_finite()
        assert est.preprocess["beams_used"] == 0 and est.preprocess["beams_valid"] == 0
    np.testing.assert_array_equal(loc.particles.weights, weights)
    assert len(loc.particles) == n and loc.particles.updates_since_resample == 0


def test_all_invalid_scan_is_not_reported_as_a_sensor_update(loc, small):
    s0 = small.steps[0]
    assert loc.update(s0.odom, s0.scan).updated
    moved = Pose2D(s0.odom.x + 0.3, s0.odom.y, s0.odom.yaw)
    blind = loc.update(moved, with_ranges(s0.scan, np.full(s0.scan.n_beams, np.nan)))
    assert blind.pose.is_finite()
    good = loc.update(Pose2D(moved.x + 0.01, moved.y, moved.yaw), s0.scan)
    assert not blind.updated
    assert good.updated


@pytest.mark.parametrize("kwargs, match", [
    ({"ranges": np.zeros(0, np.float32)}, "empty"),
    ({"ranges": np.zeros((2, 3), np.float32)}, "1-D"),
    ({"ranges": np.array(["a", "b"])}, "numeric"),
    ({"angle_increment": 0.0}, "angle_increment is 0"),
    ({"angle_max": 3.0}, "imply"),  # 360 beams at 1 deg cannot end at 3 rad from -pi
    ({"angle_increment": 0.1}, "full turn"),  # 360 beams x 0.1 rad
    ({"angle_min": float("nan")}, "not finite"),
    ({"stamp": float("inf")}, "not finite"),
    ({"range_min": 5.0, "range_max": 1.0}, "range limits"),
    ({"range_min": -1.0}, "range limits"),
])
def test_malformed_scans_are_scan_errors(kwargs, match):
    base = {"stamp": 1.0, "ranges": np.ones(360, np.float32), "angle_min": -math.pi,
            "angle_increment": 2.0 * math.pi / 360, "range_min": 0.1, "range_max": 12.0}
    with pytest.raises(ScanError, match=match):
        Scan(**{**base, **kwargs})


def test_angle_max_one_beam_either_way_is_accepted():
    inc = 2.0 * math.pi / 360
    for angle_max in (-math.pi + 359 * inc, -math.pi + 360 * inc):
        assert Scan(1.0, np.ones(360), -math.pi, inc, 0.1, 12.0, angle_max=angle_max).n_beams


# ------------------------------------------------------------------------------- poses


@pytest.mark.parametrize("pose, match", [
    (Pose2D(math.nan, 9.5, 0.0), "not finite"),
    (Pose2D(2.0, 9.5, math.inf), "not finite"),
    (Pose2D(-100.0, -100.0, 0.0), "outside the map"),
    (Pose2D(500.0, 9.5, 0.0), "outside the map"),
])
def test_bad_initial_poses_are_pose_errors(loc, pose, match):
    with pytest.raises(PoseError, match=match):
        loc.set_pose(pose)


def test_initial_pose_inside_a_wall_is_a_pose_error(loc, demo_map):
    iy, ix = np.argwhere(demo_map.occupied)[len(np.argwhere(demo_map.occupied)) // 2]
    x, y = demo_map.grid_to_world(np.array([ix + 0.5, iy + 0.5]))
    with pytest.raises(PoseError, match="occupied"):
        loc.set_pose(Pose2D(float(x), float(y), 0.0))


def test_non_finite_odometry_is_a_pose_error(loc, small):
    s = small.steps[0]
    with pytest.raises(PoseError, match="odometry"):
        loc.update(Pose2D(math.nan, 0.0, 0.0), s.scan)
    assert np.all(np.isfinite(loc.particles.poses))  # nothing was applied
    assert loc.update(s.odom, s.scan).pose.is_finite()


# ------------------------------------------------------------------------------- maps


def write_map(tmp_path, yaml_text: str, pgm: bytes | None = None, name="m"):
    y = tmp_path / f"{name}.yaml"
    y.write_text(yaml_text)
    if pgm is not None:
        (tmp_path / f"{name}.pgm").write_bytes(pgm)
    return y


GOOD_YAML = "image: m.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\n"
GOOD_PGM = b"P5\n4 3\n255\n" + bytes([254] * 12)


@pytest.mark.parametrize("yaml_text, pgm, match", [
    ("image: m.pgm\nresolution: [0.05\n", GOOD_PGM, "not valid YAML"),
    ("- just\n- a list\n", GOOD_PGM, "mapping"),
    ("image: m.pgm\norigin: [0, 0, 0]\n", GOOD_PGM, "resolution"),
    ("image: m.pgm\nresolution: fine\norigin: [0, 0, 0]\n", GOOD_PGM, "malformed"),
    ("image: m.pgm\nresolution: 0.05\norigin: [0, 0]\n", GOOD_PGM, "origin"),
    ("image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\n", GOOD_PGM, "positive"),
    (GOOD_YAML + "mode: fancy\n", GOOD_PGM, "mode"),
    (GOOD_YAML, None, "does not exist"),
    (GOOD_YAML, GOOD_PGM[:-5], "truncated"),
    (GOOD_YAML, b"P5\n4", "truncated header|malformed"),
    (GOOD_YAML, b"P6\n4 3\n255\n" + bytes(36), "not a PGM"),
])
def test_malformed_maps_are_map_errors(tmp_path, yaml_text, pgm, match):
    with pytest.raises(MapError, match=match):
        load_map(write_map(tmp_path, yaml_text, pgm))


def test_missing_map_yaml_is_a_map_error(tmp_path):
    with pytest.raises(MapError, match="cannot read"):
        load_map(tmp_path / "nope.yaml")


@pytest.mark.parametrize("value", [100, -1])
def test_map_without_free_cell_is_a_map_error(value):
    omap = OccupancyMap(np.full((20, 20), value, np.int8), 0.05)
    with pytest.raises(MapError, match="no free cell"):
        Localizer(omap, Config())


# ------------------------------------------------------------------------------- config


@pytest.mark.parametrize("doc, match", [
    ({"laser": {"sigma_hitt": 0.2}}, "unknown key.*sigma_hitt.*valid"),
    ({"particle_filter": {"particles": 10}}, "unknown key"),
    ({"lasers": {}}, "unknown config section"),
    ({"amcl": {"ros__parameters": {"max_particle": 10}}}, "unknown nav2 amcl parameter"),
    ({"laser": {"sigma_hit": 0.0}}, "sigma_hit"),
    ({"laser": {"sigma_hit": -0.1}}, "sigma_hit"),
    ({"laser": {"z_hit": -0.5}}, "z_hit"),
    ({"laser": {"max_beams": 0}}, "max_beams"),
    ({"laser": {"laser_model_type": "ray"}}, "choices: likelihood_field"),
    ({"particle_filter": {"max_particles": 0}}, "max_particles"),
    ({"particle_filter": {"min_particles": 0}}, "min_particles"),
    ({"particle_filter": {"max_particles": 100, "min_particles": 500}}, "max_particles"),
    ({"particle_filter": {"max_particles": 1000.5}}, "integer"),
    ({"particle_filter": {"pf_z": 1.0}}, "pf_z"),
    ({"particle_filter": {"update_min_d": float("nan")}}, "update_min_d"),
    ({"particle_filter": {"selective_resampling": "yes"}}, "true or false"),
    ({"motion": {"robot_model_type": "tracked"}}, "choices"),
    ({"motion": {"alpha1": -0.2}}, "alpha1"),
    ({"laser": "strong"}, "mapping"),
])
def test_bad_configs_are_config_errors(doc, match):
    with pytest.raises(ConfigError, match=match):
        from_dict(doc)


def test_config_dataclasses_validate_directly():
    with pytest.raises(ConfigError):
        LaserConfig(sigma_hit=0.0)
    with pytest.raises(ConfigError):
        ParticleFilterConfig(max_particles=0)


def test_bad_config_files_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "none.yaml")
    p = tmp_path / "c.yaml"
    p.write_text("laser: {z_hit: [\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(p)
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(p)


def test_every_library_error_is_an_mcl_error():
    for cls in (ConfigError, MapError, PoseError, RecordingError, ScanError):
        assert issubclass(cls, MclError)


# ------------------------------------------------------------------------------- recordings


def test_nonexistent_recording_is_a_recording_error(tmp_path):
    with pytest.raises(RecordingError, match="does not exist"):
        open_recording(tmp_path / "missing.bag")


@pytest.fixture(scope="module")
def no_tf_static_bag(small, tmp_path_factory):
    d = tmp_path_factory.mktemp("no_tf_static")
    return write_rosbag(d / "rec.bag", small.run.scans, small.run.odom, small.mount,
                        fmt="ros1", write_tf_static=False)


def test_missing_transforms_are_a_recording_error_naming_the_frames(no_tf_static_bag):
    with pytest.raises(RecordingError, match="'base_link'.*'laser'.*laser_pose"):
        open_recording(no_tf_static_bag)


@pytest.fixture(scope="module")
def truncated_bag(small_bag, tmp_path_factory):
    cut = tmp_path_factory.mktemp("truncated") / "cut.bag"
    data = small_bag.bag.read_bytes()
    cut.write_bytes(data[: int(0.6 * len(data))])
    return cut


# ------------------------------------------------------------------------------- CLI


def test_cli_bag_with_invalid_beams_localizes_with_finite_poses(small, small_bag, tmp_path,
                                                               capsys, helpers):
    rng = np.random.default_rng(1)
    scans = [corrupt(s, rng) for s in small.run.scans]
    scans[20] = with_ranges(scans[20], np.full(scans[20].n_beams, np.nan))  # all invalid
    scans[21] = with_ranges(scans[21], np.full(scans[21].n_beams, -np.inf))
    bag = write_rosbag(tmp_path / "junk.bag", scans, small.run.odom, small.mount, fmt="ros1")
    out = tmp_path / "out"
    code, _, err = cli(capsys, "localize", bag, "--map", small_bag_map(), "--out", out,
                       "--initial-pose", small_bag.initial_pose_arg, "--gt",
                       small_bag.truth_tum, "--quiet")
    assert code == 0, err
    vals = finite_tum(out / "trajectory.tum")
    s = helpers.read_summary(out)
    assert len(vals) == s["counts"]["frames"] == len(scans)
    assert s["ate_m"] < 0.1


def test_cli_malformed_scans_in_a_bag_are_skipped_and_counted(small_bag, tmp_path, capsys,
                                                             rewrite_ros1_bag, replace_msg,
                                                             helpers):
    def edit(k, msg):
        if k == 30:
            return replace_msg(msg, angle_increment=0.0)
        if k == 60:
            return replace_msg(msg, ranges=np.zeros(0, np.float32))
        if k == 90:
            return replace_msg(msg, angle_max=msg.angle_max + 1.0)
        return msg

    bag = rewrite_ros1_bag(small_bag.bag, tmp_path / "bad_scans.bag", edit)
    out = tmp_path / "out"
    code, _, err = cli(capsys, *localize_args(small_bag, out, bag))
    assert code == 0, err
    s = helpers.read_summary(out)
    n = len(small_bag.drive.steps)
    assert s["counts"]["skipped_bad_scan"] == 3
    assert s["counts"]["frames"] == n - 3 == len(finite_tum(out / "trajectory.tum"))
    assert any("malformed LaserScan" in note for note in s["counts"]["notes"])


def test_cli_non_monotonic_scan_stamps_are_skipped_and_counted(small_bag, tmp_path, capsys,
                                                              rewrite_ros1_bag, replace_msg,
                                                              helpers):
    stamps: dict[int, object] = {}

    def edit(k, msg):
        stamps[k] = msg.header.stamp
        if k in (40, 80):  # the previous scan's stamp again
            return replace_msg(msg, header=replace_msg(msg.header, stamp=stamps[k - 1]))
        if k == 120:  # three scans back
            return replace_msg(msg, header=replace_msg(msg.header, stamp=stamps[k - 3]))
        return msg

    bag = rewrite_ros1_bag(small_bag.bag, tmp_path / "nonmono.bag", edit)
    out = tmp_path / "out"
    code, _, err = cli(capsys, *localize_args(small_bag, out, bag))
    assert code == 0, err
    s = helpers.read_summary(out)
    assert s["counts"]["skipped_non_monotonic"] == 3
    vals = finite_tum(out / "trajectory.tum")
    assert len(vals) == s["counts"]["frames"] == len(small_bag.drive.steps) - 3
    assert np.all(np.diff(vals[:, 0]) > 0)


def test_cli_missing_transforms_one_line_naming_frames(no_tf_static_bag, small_bag, tmp_path,
                                                      capsys):
    out = tmp_path / "out"
    code, _, err = cli(capsys, *localize_args(small_bag, out, no_tf_static_bag))
    assert_one_error_line(code, err, "'base_link'", "'laser'", "--laser-pose")


def test_cli_missing_transforms_in_a_subprocess_has_no_traceback(no_tf_static_bag, small_bag,
                                                                 tmp_path, helpers):
    p = helpers.run_mcl(localize_args(small_bag, tmp_path / "o", no_tf_static_bag))
    assert_one_error_line(p.returncode, p.stderr, "base_link", "laser")


def test_cli_missing_transforms_work_with_laser_pose(no_tf_static_bag, small_bag, tmp_path,
                                                    capsys, helpers):
    out = tmp_path / "out"
    m = small_bag.drive.mount
    code, _, err = cli(capsys, *localize_args(small_bag, out, no_tf_static_bag),
                       "--laser-pose", f"{m.x},{m.y},{m.yaw}", "--gt", small_bag.truth_tum)
    assert code == 0, err
    s = helpers.read_summary(out)
    assert s["laser_mount"]["x"] == pytest.approx(m.x)
    assert s["ate_m"] < 0.1
    assert load_config(out / "config.yaml").recording.laser_pose == (m.x, m.y, m.yaw)


@pytest.mark.parametrize("yaml_text, pgm, needle", [
    ("image: m.pgm\nresolution: [0.05\n", GOOD_PGM, "not valid YAML"),
    (GOOD_YAML, GOOD_PGM[:-5], "truncated"),
])
def test_cli_malformed_map(small_bag, tmp_path, capsys, yaml_text, pgm, needle):
    bad = write_map(tmp_path, yaml_text, pgm)
    code, _, err = cli(capsys, "localize", small_bag.bag, "--map", bad, "--out",
                       tmp_path / "out", "--quiet")
    assert_one_error_line(code, err, needle)


def test_cli_map_without_free_cell(small_bag, tmp_path, capsys):
    path = save_map(OccupancyMap(np.full((50, 50), 100, np.int8), 0.05), tmp_path / "full.yaml")
    code, _, err = cli(capsys, "localize", small_bag.bag, "--map", path, "--out",
                       tmp_path / "out", "--quiet")
    assert_one_error_line(code, err, "no free cell")


@pytest.mark.parametrize("text, needle", [
    ("particle_filter: {max_particle: 10}\n", "max_particle"),
    ("lasers: {}\n", "lasers"),
    ("laser: {sigma_hit: 0.0}\n", "sigma_hit"),
    ("laser: {sigma_hit: -0.2}\n", "sigma_hit"),
    ("laser: {z_hit: -0.5}\n", "z_hit"),
    ("particle_filter: {max_particles: 0}\n", "max_particles"),
    ("amcl:\n  ros__parameters:\n    alpha9: 0.1\n", "alpha9"),
    ("laser: {z_hit: [\n", "not valid YAML"),
])
def test_cli_bad_config_file(small_bag, tmp_path, capsys, text, needle):
    c = tmp_path / "c.yaml"
    c.write_text(text)
    code, _, err = cli(capsys, *localize_args(small_bag, tmp_path / "out"), "--config", c)
    assert_one_error_line(code, err, needle)


def test_cli_missing_config_file(small_bag, tmp_path, capsys):
    code, _, err = cli(capsys, *localize_args(small_bag, tmp_path / "out"), "--config",
                       tmp_path / "none.yaml")
    assert_one_error_line(code, err, "none.yaml")


@pytest.mark.parametrize("pose, needle", [
    ("-100,-100,0", "outside the map"),
    ("WALL", "occupied"),
])
def test_cli_initial_pose_outside_the_map_or_in_a_wall(small_bag, tmp_path, capsys, demo_map,
                                                      pose, needle):
    if pose == "WALL":
        iy, ix = np.argwhere(demo_map.occupied)[0]
        x, y = demo_map.grid_to_world(np.array([ix + 0.5, iy + 0.5]))
        pose = f"{x},{y},0"
    # "=" form: argparse takes a separate "-100,..." for an option (see test_cli.py)
    code, _, err = cli(capsys, "localize", small_bag.bag, "--map", small_bag_map(), "--out",
                       tmp_path / "out", "--quiet", f"--initial-pose={pose}")
    assert_one_error_line(code, err, needle)


@pytest.mark.parametrize("text", [
    "1,2", "a,b,c", "1,2,3,4", "1,2,nan", "1;2;3", " ",
    "",
])
def test_cli_bad_initial_pose_text(small_bag, tmp_path, capsys, text):
    code, _, err = cli(capsys, "localize", small_bag.bag, "--map", small_bag_map(), "--out",
                       tmp_path / "out", "--quiet", f"--initial-pose={text}")
    assert_one_error_line(code, err, "--initial-pose", "X,Y,YAW")


def test_cli_bad_laser_pose_text(small_bag, tmp_path, capsys):
    code, _, err = cli(capsys, *localize_args(small_bag, tmp_path / "out"),
                       "--laser-pose", "0.1,0")
    assert_one_error_line(code, err, "--laser-pose")


def test_cli_nonexistent_recording(tmp_path, capsys):
    code, _, err = cli(capsys, "localize", tmp_path / "missing.bag", "--map", small_bag_map(),
                       "--out", tmp_path / "out", "--quiet")
    assert_one_error_line(code, err, "missing.bag", "does not exist")


def test_cli_unsupported_recording(tmp_path, capsys):
    junk = tmp_path / "data.xyz"
    junk.write_text("hello\n")
    code, _, err = cli(capsys, "localize", junk, "--map", small_bag_map(), "--out",
                       tmp_path / "out", "--quiet")
    assert_one_error_line(code, err, "supported")


def test_cli_wrong_scan_topic(small_bag, tmp_path, capsys):
    code, _, err = cli(capsys, *localize_args(small_bag, tmp_path / "out"), "--scan-topic",
                       "/front_scan")
    assert_one_error_line(code, err, "/front_scan", "/scan")


def test_cli_truncated_bag_keeps_the_scans_before_the_cut(truncated_bag, small_bag, tmp_path,
                                                         capsys, helpers):
    out = tmp_path / "out"
    code, stdout, err = cli(capsys, *localize_args(small_bag, out, truncated_bag))
    assert_one_error_line(code, err, "truncated", str(truncated_bag))
    vals = finite_tum(out / "trajectory.tum")
    s = helpers.read_summary(out)
    n_full = len(small_bag.drive.steps)
    assert 10 < len(vals) < n_full
    assert s["counts"]["frames"] == len(vals)
    assert "truncated" in s["error"]
    assert s["final"]["stamp"] == pytest.approx(vals[-1, 0])
    # what was written is the first scans of the full recording, in order
    full_stamps = np.array([st.scan.stamp for st in small_bag.drive.steps])
    np.testing.assert_allclose(vals[:, 0], full_stamps[: len(vals)], atol=1e-6)
    assert (out / "config.yaml").is_file()
    assert "scans" in stdout  # the run's report line still comes
