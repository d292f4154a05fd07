"""Tests of the CARMEN log reader (mcl.io.carmen) on synthetic logs and the radish logs."""

from __future__ import annotations

import bz2
import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from mcl.config import RecordingConfig
from mcl.errors import RecordingError, TrajectoryError
from mcl.io.carmen import (
    SICK_NO_RETURN,
    CarmenRecording,
    ReferencePoses,
    open_carmen,
    read_reference_poses,
)
from mcl.recording import Frame

RADISH = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "radish"

HEADER = """# CARMEN Logfile
# message formats defined: PARAM SYNC ODOM FLASER RLASER TRUEPOS
# FLASER num_readings [range_readings] x y theta odom_x odom_y odom_theta
"""


# --------------------------------------------------------------------------------------------
# Synthetic log writers


def flaser(ranges, stamp, odom=(0.0, 0.0, 0.0), laser=None, tag="FLASER") -> str:
    laser = odom if laser is None else laser
    r = " ".join(f"{v:.3f}" for v in ranges)
    pose = " ".join(f"{v:.6f}" for v in (*laser, *odom))
    return f"{tag} {len(ranges)} {r} {pose} {stamp:.6f} host {stamp - 100.0:.6f}\n"


ONE_DEG = math.radians(1.0)


def robotlaser(ranges, stamp, start=-math.pi / 2, fov=math.pi, res=ONE_DEG,
               max_range=81.9, robot=(0.0, 0.0, 0.0), laser=None, remissions=()) -> str:
    laser = robot if laser is None else laser
    r = " ".join(f"{v:.3f}" for v in ranges)
    rem = " ".join(f"{v:.1f}" for v in remissions)
    pose = " ".join(f"{v:.6f}" for v in (*laser, *robot))
    return (f"ROBOTLASER1 0 {start:.6f} {fov:.6f} {res:.6f} {max_range:.6f} 0.010000 0 "
            f"{len(ranges)} {r} {len(remissions)} {rem} {pose} 0.1 0.0 0.5 0.3 1000000.0 "
            f"{stamp:.6f} host {stamp - 100.0:.6f}\n").replace("  ", " ")


def odom_line(x, y, th, stamp, tv=0.0) -> str:
    return f"ODOM {x:.6f} {y:.6f} {th:.6f} {tv:.4f} 0.0 0.0 {stamp:.6f} host {stamp:.6f}\n"


def write(path: Path, text: str) -> Path:
    data = text.encode("latin-1")
    if path.suffix == ".gz":
        path.write_bytes(gzip.compress(data))
    elif path.suffix == ".bz2":
        path.write_bytes(bz2.compress(data))
    else:
        path.write_bytes(data)
    return path


def simple_log(n_scans=5, n_beams=180, seed=0, t0=1000.0) -> tuple[str, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ranges = rng.uniform(0.5, 20.0, size=(n_scans, n_beams)).round(3)
    ranges[:, 7] = 81.83  # SICK no-return code
    odom = np.cumsum(rng.normal(0.0, 0.1, size=(n_scans, 3)), axis=0)
    lines = [HEADER, "PARAM robot_frontlaser_offset 0.0 nohost 0\n"]
    for i in range(n_scans):
        lines.append(odom_line(*odom[i], t0 + i * 0.1 - 0.05))
        lines.append(flaser(ranges[i], t0 + i * 0.1, odom=tuple(odom[i])))
    return "".join(lines), ranges, odom


# --------------------------------------------------------------------------------------------
# FLASER


@pytest.mark.parametrize("suffix", [".clf", ".clf.gz", ".clf.bz2"])
def test_flaser_parsing_plain_gz_bz2(tmp_path, suffix):
    text, ranges, odom = simple_log()
    rec = open_carmen(write(tmp_path / f"log{suffix}", text))
    assert isinstance(rec, CarmenRecording)
    assert rec.source == "carmen" and rec.laser_record == "FLASER" and rec.has_odometry
    frames = list(rec.frames())
    assert len(frames) == 5
    for i, fr in enumerate(frames):
        assert isinstance(fr, Frame) and fr.index == i
        assert fr.scan.ranges.dtype == np.float32
        np.testing.assert_array_equal(fr.scan.ranges, ranges[i].astype(np.float32))
        assert fr.scan.stamp == pytest.approx(1000.0 + i * 0.1, abs=1e-9)
        np.testing.assert_allclose(fr.odom.as_array(), odom[i], atol=1e-6)
        # The no-return code is invalid (>= range_max), the real readings are not.
        assert fr.scan.ranges[7] >= fr.scan.range_max
        assert np.all(np.delete(fr.scan.ranges, 7) < fr.scan.range_max)
        assert 0.0 <= fr.scan.range_min < 0.01
    assert rec.stats.scans_read == 5 and rec.stats.odom_read == 5
    assert rec.stats.unknown_records == 0 and rec.stats.skipped_non_monotonic == 0
    assert rec.stats.params_read == 1
    assert frames[0].scan.range_max == pytest.approx(SICK_NO_RETURN, abs=1e-5)


def test_flaser_bearings_gmapping(tmp_path):
    text, _, _ = simple_log(n_scans=1)
    rec = open_carmen(write(tmp_path / "a.clf", text))
    scan = next(iter(rec.frames())).scan
    b = np.degrees(scan.bearings())
    assert scan.n_beams == 180
    assert b[0] == pytest.approx(-90.0) and b[-1] == pytest.approx(89.0)
    assert scan.angle_increment == pytest.approx(math.pi / 180)


def test_flaser_bearings_centered(tmp_path):
    text, _, _ = simple_log(n_scans=1)
    cfg = RecordingConfig(carmen_beam_convention="centered")
    scan = next(iter(open_carmen(write(tmp_path / "a.clf", text), cfg).frames())).scan
    b = np.degrees(scan.bearings())
    assert b[0] == pytest.approx(-90.0) and b[-1] == pytest.approx(90.0)
    assert scan.angle_increment == pytest.approx(math.pi / 179)


def test_fov_param(tmp_path):
    text, _, _ = simple_log(n_scans=1, n_beams=101)
    text = text.replace("PARAM robot", "PARAM laser_front_laser_fov 100 nohost 0\nPARAM robot")
    cfg = RecordingConfig(carmen_beam_convention="centered")
    b = np.degrees(next(iter(open_carmen(write(tmp_path / "a.clf", text), cfg).frames()))
                   .scan.bearings())
    assert b[0] == pytest.approx(-50.0) and b[-1] == pytest.approx(50.0)


def test_param_offset_mount_and_late_param(tmp_path):
    # PARAM lines after the first scans still count (first pass over the whole file).
    text, _, _ = simple_log(n_scans=3)
    text = text.replace("PARAM robot_frontlaser_offset 0.0 nohost 0\n", "")
    text += "PARAM robot_frontlaser_offset 0.25 host 5.0 host 5.0\n"
    text += "PARAM robot_front_laser_max 50.0 host 5.0 host 5.0\n"
    path = write(tmp_path / "a.clf", text)
    rec = open_carmen(path)
    assert rec.laser_mount.x == pytest.approx(0.25)
    assert rec.laser_mount.y == 0.0 and rec.laser_mount.yaw == 0.0
    assert rec.params["robot_frontlaser_offset"] == "0.25"
    assert all(fr.scan.range_max == pytest.approx(50.0) for fr in rec.frames())
    over = open_carmen(path, RecordingConfig(laser_pose=(0.1, -0.2, 0.3), laser_upside_down=True))
    m = over.laser_mount
    assert (m.x, m.y, m.yaw, m.upside_down) == (0.1, -0.2, 0.3, True)


def test_mount_from_record_pose_without_param(tmp_path):
    odom = (1.0, 2.0, math.pi / 2)
    laser = (1.0, 2.0 + 0.3, math.pi / 2)  # 0.3 m ahead along the heading
    text = HEADER + flaser([1.0] * 10, 10.0, odom=odom, laser=laser)
    rec = open_carmen(write(tmp_path / "a.clf", text))
    assert rec.laser_mount.x == pytest.approx(0.3, abs=1e-4)
    assert rec.laser_mount.y == pytest.approx(0.0, abs=1e-4)
    fr = next(iter(rec.frames()))
    np.testing.assert_allclose(fr.odom.as_array(), odom, atol=1e-6)  # the base, not the laser


def test_rlaser_only_when_alone(tmp_path):
    both = (HEADER + "PARAM robot_rearlaser_offset 0.2 nohost 0\n"
            + flaser([1.0] * 10, 1.0) + flaser([2.0] * 10, 1.05, tag="RLASER")
            + flaser([1.0] * 10, 1.1) + flaser([2.0] * 10, 1.15, tag="RLASER"))
    rec = open_carmen(write(tmp_path / "both.clf", both))
    frames = list(rec.frames())
    assert rec.laser_record == "FLASER" and len(frames) == 2
    assert all(fr.scan.ranges[0] == 1.0 for fr in frames)
    assert rec.stats.rlaser_records == 2 and rec.stats.other_laser_records == 2
    assert rec.stats.unknown_records == 0
    rear = open_carmen(write(tmp_path / "rear.clf", both.replace("FLASER 10", "SYNC x 10")))
    frames = list(rear.frames())
    assert rear.laser_record == "RLASER" and len(frames) == 2
    assert all(fr.scan.ranges[0] == 2.0 for fr in frames)
    assert rear.laser_mount.x == pytest.approx(-0.2)
    assert abs(math.cos(rear.laser_mount.yaw) + 1.0) < 1e-9  # yaw pi
    assert rear.stats.rlaser_records == 2 and rear.stats.unknown_records == 2
    # scan_topic picks a laser type explicitly.
    pick = open_carmen(tmp_path / "both.clf", RecordingConfig(scan_topic="RLASER"))
    assert pick.laser_record == "RLASER" and len(list(pick.frames())) == 2


# --------------------------------------------------------------------------------------------
# ROBOTLASER1


def test_robotlaser1_angles_range_and_mount(tmp_path):
    robot = (2.0, 1.0, math.pi / 2)
    laser = (2.0, 1.0 + 0.22, math.pi / 2)  # 0.22 m ahead
    lines = [robotlaser([3.0] * 181, 5.0, robot=robot, laser=laser, remissions=(1.0, 2.0)),
             robotlaser([81.91] + [3.0] * 179, 5.1, start=-1.557706, robot=robot, laser=laser),
             robotlaser([3.0] * 50, 5.2, start=-0.5, fov=0.5, res=0.01, max_range=30.0,
                        robot=robot, laser=laser)]
    rec = open_carmen(write(tmp_path / "r.clf", "".join(lines)))
    assert rec.laser_record == "ROBOTLASER1"
    assert rec.laser_mount.x == pytest.approx(0.22) and rec.laser_mount.y == pytest.approx(0.0)
    f = list(rec.frames())
    assert len(f) == 3
    assert f[0].scan.n_beams == 181
    assert f[0].scan.angle_min == pytest.approx(-math.pi / 2, abs=1e-6)
    assert f[0].scan.angle_increment == pytest.approx(math.radians(1.0), abs=1e-6)
    # The log's 6-decimal resolution (0.017453) puts beam 180 at 89.997 deg.
    assert math.degrees(f[0].scan.bearings()[-1]) == pytest.approx(90.0, abs=0.01)
    assert f[1].scan.angle_min == pytest.approx(-1.557706)
    assert f[1].scan.ranges[0] >= f[1].scan.range_max  # 81.91 no return
    assert f[1].scan.range_max == pytest.approx(SICK_NO_RETURN, abs=1e-5)  # 81.9 -> SICK band
    assert f[2].scan.range_max == pytest.approx(30.0)
    assert f[2].scan.angle_min == pytest.approx(-0.5) and f[2].scan.angle_increment == 0.01
    np.testing.assert_allclose(f[0].odom.as_array(), robot, atol=1e-6)
    assert rec.stats.scans_read == 3


def test_robotlaser1_preferred_over_flaser(tmp_path):
    text = flaser([1.0] * 10, 1.0) + robotlaser([2.0] * 10, 1.0)
    rec = open_carmen(write(tmp_path / "a.clf", text))
    frames = list(rec.frames())
    assert rec.laser_record == "ROBOTLASER1" and len(frames) == 1
    assert rec.stats.other_laser_records == 1


# --------------------------------------------------------------------------------------------
# Other records, stamps, bad input


def test_unknown_records_skipped_and_counted(tmp_path):
    text, _, _ = simple_log(n_scans=2)
    text += ("TRUEPOS 1 2 3 1 2 3 1001.0 host 1.0\n"
             "NMEA-GGA 1 2 3 4 5 6 7 8 9 10 11 12 13 1001.1 host 1.0\n"
             "SYNC tag 1001.2 host 1.0\n"
             "# a comment\n\n#another\n")
    text += flaser([1.0] * 180, 1002.0)
    rec = open_carmen(write(tmp_path / "a.clf", text))
    frames = list(rec.frames())
    assert len(frames) == 3
    assert rec.stats.unknown_records == 3
    assert rec.stats.odom_read == 2
    d = rec.stats.to_dict()
    assert d["unknown_records"] == 3 and d["laser_record"] == "FLASER"


def test_non_monotonic_stamps_skipped(tmp_path):
    stamps = [1.0, 2.0, 1.5, 2.0, 3.0]
    text = HEADER + "".join(flaser([float(i + 1)] * 10, s) for i, s in enumerate(stamps))
    path = write(tmp_path / "a.clf", text)
    rec = open_carmen(path)
    pairs = list(rec.indexed_frames())
    assert [fr.scan.stamp for _, fr in pairs] == [1.0, 2.0, 3.0]
    assert [fr.index for _, fr in pairs] == [0, 1, 2]
    assert [i for i, _ in pairs] == [0, 1, 4]  # record indices
    assert rec.stats.skipped_non_monotonic == 2 and rec.stats.scans_read == 5
    keep = open_carmen(path, skip_non_monotonic=False)
    assert [fr.scan.stamp for fr in keep.frames()] == stamps
    assert keep.stats.skipped_non_monotonic == 0


def test_truncated_line_raises_with_line_number(tmp_path):
    text, _, _ = simple_log(n_scans=4)
    lines = text.splitlines(keepends=True)
    last = max(i for i, s in enumerate(lines) if s.startswith("FLASER"))
    lines[last] = lines[last][: len(lines[last]) // 2]  # cut mid-line (no newline)
    path = write(tmp_path / "t.clf", "".join(lines[: last + 1]))
    rec = open_carmen(path)
    got = []
    with pytest.raises(RecordingError) as exc:
        for fr in rec.frames():
            got.append(fr)
    assert len(got) == 3  # the frames before the bad line were yielded
    assert f"t.clf:{last + 1}:" in str(exc.value)
    assert "FLASER" in str(exc.value)


def test_non_numeric_field_raises(tmp_path):
    good = flaser([1.0] * 10, 1.0)
    bad = flaser([1.0] * 10, 2.0).replace(" 1.000 ", " 1.0x0 ", 1)
    rec = open_carmen(write(tmp_path / "n.clf", HEADER + good + bad))
    with pytest.raises(RecordingError, match=r"n\.clf:5: malformed FLASER"):
        list(rec.frames())


def test_robotlaser_too_few_fields_raises(tmp_path):
    line = robotlaser([1.0] * 10, 1.0).split()
    bad = " ".join(line[:-5]) + "\n"
    with pytest.raises(RecordingError, match=r"r\.clf:2: malformed ROBOTLASER1"):
        list(open_carmen(write(tmp_path / "r.clf", robotlaser([1.0] * 10, 0.5) + bad)).frames())


def test_empty_scan_counted_as_bad(tmp_path):
    text = HEADER + flaser([1.0] * 10, 1.0) + flaser([], 2.0) + flaser([1.0] * 10, 3.0)
    rec = open_carmen(write(tmp_path / "e.clf", text))
    assert len(list(rec.frames())) == 2
    assert rec.stats.skipped_bad_scan == 1


def _big_log(n_scans=600, seed=1) -> str:
    rng = np.random.default_rng(seed)
    return HEADER + "".join(flaser(rng.uniform(0.5, 20.0, 180), 100.0 + 0.1 * i)
                            for i in range(n_scans))


def test_truncated_bz2_raises(tmp_path):
    data = bz2.compress(_big_log().encode(), compresslevel=1)  # 100 kB blocks: several blocks
    path = tmp_path / "cut.clf.bz2"
    path.write_bytes(data[: int(len(data) * 0.7)])
    rec = open_carmen(path)  # the first pass notes the break but does not raise
    got = []
    with pytest.raises(RecordingError, match=r"cut\.clf\.bz2:\d+: compressed stream is truncated"):
        for fr in rec.frames():
            got.append(fr)
    assert 0 < len(got) < 600


def test_truncated_gz_raises(tmp_path):
    data = gzip.compress(_big_log(100).encode())
    path = tmp_path / "cut.clf.gz"
    path.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.raises(RecordingError, match=r"cut\.clf\.gz:\d+: compressed stream"):
        list(open_carmen(path).frames())


def test_missing_file_and_no_laser(tmp_path):
    with pytest.raises(RecordingError, match="does not exist"):
        open_carmen(tmp_path / "nope.clf")
    with pytest.raises(RecordingError, match="no laser records"):
        open_carmen(write(tmp_path / "o.clf", HEADER + odom_line(0, 0, 0, 1.0)))
    with pytest.raises(RecordingError, match="no RLASER records"):
        open_carmen(write(tmp_path / "f.clf", flaser([1.0], 1.0)),
                    RecordingConfig(scan_topic="RLASER"))


def test_frames_can_be_reiterated_and_closed(tmp_path):
    text, _, _ = simple_log(n_scans=3)
    with open_carmen(write(tmp_path / "a.clf.gz", text)) as rec:
        it = rec.frames()
        next(it)
        assert len(list(rec.frames())) == 3
        assert rec.stats.scans_read == 3
    with pytest.raises(StopIteration):
        next(it)  # closed by close()


# --------------------------------------------------------------------------------------------
# Reference poses


def test_reference_poses_synthetic(tmp_path):
    p = tmp_path / "ref.txt"
    p.write_text("# comment\n# columns: ...\n"
                 "3 0.5 1000.25 1 2 0.5 0.1 0.2 0.3\n"
                 "\n"
                 "7 0.9 1000.75 1.5 2 0.6 0.2 0.3 0.4\n")
    ref = read_reference_poses(p)
    assert isinstance(ref, ReferencePoses) and len(ref) == 2
    assert ref.flaser_index.dtype == np.int64 and list(ref.flaser_index) == [3, 7]
    np.testing.assert_array_equal(ref.stamps, [1000.25, 1000.75])
    assert ref.odom.shape == (2, 3) and ref.poses.shape == (2, 3)
    np.testing.assert_array_equal(ref.poses[1], [0.2, 0.3, 0.4])
    with pytest.raises(ValueError):
        ref.poses[0, 0] = 1.0  # read-only


@pytest.mark.parametrize("bad", ["3 0.5 1000.25 1 2 0.5 0.1 0.2\n",
                                 "3 0.5 1000.25 1 2 0.5 0.1 0.2 x\n",
                                 "3.5 0.5 1000.25 1 2 0.5 0.1 0.2 0.3\n"])
def test_reference_poses_malformed(tmp_path, bad):
    p = tmp_path / "ref.txt"
    p.write_text("# c\n1 0.5 1000.0 1 2 0.5 0.1 0.2 0.3\n" + bad)
    with pytest.raises(TrajectoryError, match=r"ref\.txt:3:"):
        read_reference_poses(p)


def test_reference_poses_missing_or_empty(tmp_path):
    with pytest.raises(TrajectoryError):
        read_reference_poses(tmp_path / "nope.txt")
    (tmp_path / "e.txt").write_text("# only comments\n")
    with pytest.raises(TrajectoryError, match="no poses"):
        read_reference_poses(tmp_path / "e.txt")


# --------------------------------------------------------------------------------------------
# The real radish logs (streamed once per session; skipped without ../shared/data/radish)


needs_radish = pytest.mark.skipif(not (RADISH / "fr079.clf.bz2").exists(),
                                  reason="radish logs not available")


def _reversing_log(lose_sign: bool, n=8, step=0.1, yaw=0.3) -> tuple[str, np.ndarray]:
    """A drive forward then backwards along heading ``yaw`` (ODOM at 10 Hz, a FLASER 0.05 s
    after each); ``lose_sign`` logs the backward half moving forward, as fr079 does. Returns
    the log and the true x positions along the heading at the scans."""
    c, s_ = math.cos(yaw), math.sin(yaw)
    text, truth, logged = HEADER, [], 0.0
    along = 0.0
    for k in range(2 * n):
        back = k >= n
        tv = -1.0 if back else 1.0
        if k > 0:
            along += -step if back else step
            logged += step if (back and lose_sign) else (-step if back else step)
        t = 100.0 + 0.1 * k
        text += odom_line(logged * c, logged * s_, yaw, t, tv=tv)
        half = (-0.5 if back else 0.5) * step
        lx = logged + (abs(half) if (back and lose_sign) else half)
        text += flaser(np.full(10, 2.0), t + 0.05, odom=(lx * c, lx * s_, yaw))
        truth.append(along + half)
    return text, np.array(truth)


@pytest.mark.parametrize("mode", ["auto", "tv", "logged"])
def test_odometry_that_loses_the_reversing_sign_is_repaired(tmp_path, mode):
    text, truth = _reversing_log(lose_sign=True)
    rec = open_carmen(write(tmp_path / "rev.clf", text), RecordingConfig(carmen_odom_sign=mode))
    odom = np.array([f.odom.as_array() for f in rec.frames()])
    along = odom[:, 0] * math.cos(0.3) + odom[:, 1] * math.sin(0.3)
    notes = " ".join(rec.stats.notes)
    if mode == "logged":
        assert np.all(np.diff(along) > 0)  # as logged: never backwards
        assert "kept as logged" in notes
    else:
        np.testing.assert_allclose(along - along[0], truth - truth[0], atol=1e-5)
        np.testing.assert_allclose(odom[:, 2], 0.3, atol=1e-6)
        assert "increments are reversed" in notes and "8 backing-up" in notes


def test_odometry_that_reverses_correctly_is_kept(tmp_path):
    text, truth = _reversing_log(lose_sign=False)
    for mode in ("auto", "tv"):
        rec = open_carmen(write(tmp_path / f"ok_{mode}.clf", text),
                          RecordingConfig(carmen_odom_sign=mode))
        odom = np.array([f.odom.as_array() for f in rec.frames()])
        along = odom[:, 0] * math.cos(0.3) + odom[:, 1] * math.sin(0.3)
        np.testing.assert_allclose(along - along[0], truth - truth[0], atol=1e-5)
        assert not any("reversed (carmen" in n for n in rec.stats.notes) or mode == "tv"


def _summarize(path: Path, **kw) -> dict:
    rec = open_carmen(path, **kw)
    idx, stamps, odom, beams, rmax = [], [], [], set(), set()
    for i, fr in rec.indexed_frames():
        idx.append(i)
        stamps.append(fr.scan.stamp)
        odom.append(fr.odom.as_array())
        beams.add(fr.scan.n_beams)
        rmax.add(fr.scan.range_max)
    return {"rec": rec, "stats": rec.stats, "index": np.array(idx), "stamps": np.array(stamps),
            "odom": np.array(odom), "beams": beams, "range_max": rmax}


def only(values: set):
    assert len(values) == 1, values
    return next(iter(values))


@pytest.fixture(scope="module")
def radish():
    return {
        "intel": _summarize(RADISH / "intel.clf.bz2"),
        "intel_keep": _summarize(RADISH / "intel.clf.bz2", skip_non_monotonic=False),
        "fr079": _summarize(RADISH / "fr079.clf.bz2"),
        "clinic": _summarize(RADISH / "fr-clinic_robotlaser.clf.bz2"),
    }


@needs_radish
def test_radish_intel(radish):
    keep, d = radish["intel_keep"], radish["intel"]
    assert len(keep["stamps"]) == 13631 and keep["beams"] == {180}
    assert keep["stats"].scans_read == 13631 and keep["stats"].odom_read == 26915
    # intel's clock jumps back: by default those scans are skipped, the rest stays in order.
    assert d["stats"].scans_read == 13631
    assert len(d["stamps"]) + d["stats"].skipped_non_monotonic == 13631
    assert d["stats"].skipped_non_monotonic > 0 and np.all(np.diff(d["stamps"]) > 0)
    assert d["rec"].laser_mount.x == 0.0
    assert only(d["range_max"]) == pytest.approx(81.83, abs=1e-5)
    ref = read_reference_poses(RADISH / "intel_reference_poses.txt")
    assert len(ref) == 910
    np.testing.assert_array_equal(keep["stamps"][ref.flaser_index], ref.stamps)
    np.testing.assert_array_equal(keep["odom"][ref.flaser_index], ref.odom)


@needs_radish
def test_radish_fr079(radish):
    d = radish["fr079"]
    assert len(d["stamps"]) == 4934 and d["beams"] == {360}
    assert d["stats"].odom_read == 8951 and d["stats"].skipped_non_monotonic == 0
    mount = d["rec"].laser_mount
    assert mount.x != 0.0 and mount.x == pytest.approx(float(d["rec"].params[
        "robot_frontlaser_offset"]))
    # PARAM robot_front_laser_max
    assert only(d["range_max"]) == pytest.approx(80.99, abs=1e-5)
    ref = read_reference_poses(RADISH / "fr079_reference_poses.txt")
    assert len(ref) == 4791
    # Pins the index convention: raw_flaser_index 0 is the first FLASER record.
    np.testing.assert_array_equal(d["index"], np.arange(4934))
    np.testing.assert_array_equal(d["stamps"][ref.flaser_index], ref.stamps)
    # fr079's odometry loses the sign of backing up; repaired, its steps agree with the
    # reference's (forward component in the frame of the step's start)
    assert any("increments are reversed" in n for n in d["stats"].notes)

    def forward_steps(p):
        dp = np.diff(p[:, :2], axis=0)
        return dp[:, 0] * np.cos(p[:-1, 2]) + dp[:, 1] * np.sin(p[:-1, 2])

    consecutive = np.diff(ref.flaser_index) == 1
    f_ref = forward_steps(ref.poses)[consecutive]
    moving = np.abs(f_ref) > 0.03
    f_fixed = forward_steps(d["odom"][ref.flaser_index])[consecutive]
    f_logged = forward_steps(ref.odom)[consecutive]
    # odometry distance driven the wrong way (what is left are steps where the odometry
    # barely moved while the reference moved: missed motion, not a lost sign)
    wrong_fixed = np.abs(f_fixed[moving & (np.sign(f_fixed) != np.sign(f_ref))]).sum()
    wrong_logged = np.abs(f_logged[moving & (np.sign(f_logged) != np.sign(f_ref))]).sum()
    assert wrong_logged > 5.0 and wrong_fixed < 0.2 * wrong_logged, (wrong_logged, wrong_fixed)


@needs_radish
def test_radish_fr_clinic_robotlaser(radish):
    d = radish["clinic"]
    assert d["rec"].laser_record == "ROBOTLASER1"
    assert len(d["stamps"]) == 6917 and d["beams"] == {180, 181}
    assert d["rec"].laser_mount.x == pytest.approx(0.22)
    assert only(d["range_max"]) == pytest.approx(81.83, abs=1e-5)
