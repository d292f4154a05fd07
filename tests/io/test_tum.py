"""Tests of mcl.io.tum."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcl.errors import TrajectoryError
from mcl.io.tum import read_tum, write_tum, write_tum_line, yaw_from_quaternion
from mcl.trajectory import Trajectory, wrap_angles


def _random_poses(n: int, seed: int = 3):
    rng = np.random.default_rng(seed)
    stamps = 1.7e9 + np.cumsum(rng.uniform(0.01, 0.2, n))
    poses = np.column_stack([rng.uniform(-50, 50, n), rng.uniform(-50, 50, n),
                             rng.uniform(-math.pi, math.pi, n)])
    return stamps, poses


def test_roundtrip(tmp_path):
    stamps, poses = _random_poses(500)
    p = write_tum(tmp_path / "est.tum", stamps, poses)
    lines = p.read_text().splitlines()
    assert len(lines) == 500
    assert all(len(line.split()) == 8 for line in lines)
    tr = read_tum(p)
    assert len(tr) == 500
    assert tr.source == str(p)
    np.testing.assert_allclose(tr.stamps, stamps, rtol=0, atol=1e-6)
    np.testing.assert_allclose(tr.poses[:, :2], poses[:, :2], rtol=0, atol=1e-6)
    # the quaternion is written with 6 decimals: yaw is exact to 2 * sqrt(2) * 5e-7 rad
    dyaw = wrap_angles(tr.poses[:, 2] - poses[:, 2])
    assert np.max(np.abs(dyaw)) < 1.5e-6


def test_write_format_and_trajectory_argument(tmp_path):
    tr = Trajectory(np.array([1.5]), np.array([[1.0, -2.0, math.pi / 2]]))
    p = write_tum(tmp_path / "one.tum", tr)
    line = p.read_text()
    assert line == ("1.500000000 1.000000 -2.000000 0.000000 0.000000 0.000000 "
                    "0.707107 0.707107\n")
    with pytest.raises(TrajectoryError, match="pose 1 is not finite"):
        write_tum(tmp_path / "bad.tum", [0.0, 1.0], [[0, 0, 0], [np.nan, 0, 0]])
    with pytest.raises(TrajectoryError, match=r"poses \(n, 3\)"):
        write_tum(tmp_path / "bad.tum", [0.0, 1.0], [[0, 0, 0]])


def test_comments_and_blank_lines(tmp_path):
    p = tmp_path / "c.tum"
    p.write_text(
        "# timestamp tx ty tz qx qy qz qw\n"
        "\n"
        "1.0 1 2 0.5 0 0 0 1\n"
        "   # indented comment\n"
        "2.0\t3 4 0 0 0 0 1\n"
        "\n"
    )
    tr = read_tum(p)
    np.testing.assert_allclose(tr.stamps, [1.0, 2.0])
    np.testing.assert_allclose(tr.poses, [[1, 2, 0], [3, 4, 0]])


@pytest.mark.parametrize("bad_line, what", [
    ("3.0 1 2 0 0 0 1", "expected 8 columns"),
    ("3.0 1 2 0 0 0 0 1 9", "expected 8 columns"),
    ("3.0 1 abc 0 0 0 0 1", "column y is not a number"),
    ("3.0 1 2 0 0 0 nan 1", "column qz is not finite"),
    ("3.0 inf 2 0 0 0 0 1", "column x is not finite"),
    ("3.0 1 2 0 0 0 0 0", "quaternion is all zeros"),
])
def test_malformed_line_names_file_and_line(tmp_path, bad_line, what):
    p = tmp_path / "m.tum"
    p.write_text("# header\n1.0 0 0 0 0 0 0 1\n\n" + bad_line + "\n5.0 0 0 0 0 0 0 1\n")
    with pytest.raises(TrajectoryError) as exc:
        read_tum(p)
    msg = str(exc.value)
    assert "line 4" in msg
    assert str(p) in msg
    assert what in msg


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(TrajectoryError, match="cannot read"):
        read_tum(tmp_path / "nope.tum")
    p = tmp_path / "empty.tum"
    p.write_text("# only a comment\n\n")
    with pytest.raises(TrajectoryError, match="no poses"):
        read_tum(p)


def test_quaternion_yaw_sign(tmp_path):
    h = math.sqrt(0.5)
    p = tmp_path / "q.tum"
    p.write_text(
        f"1.0 0 0 0 0 0 {h} {h}\n"       # +90 deg about +z: counter-clockwise
        f"2.0 0 0 0 0 0 {-h} {h}\n"      # -90 deg
        f"3.0 0 0 0 0 0 {h} {-h}\n"      # -q of the first... with qw < 0: -90 deg
        f"4.0 0 0 0 0 0 {-h} {-h}\n"     # -q of the first: +90 deg
        "5.0 0 0 0 0 0 0.2588190 0.9659258\n"  # +30 deg
        "6.0 0 0 0 0 0 1 0\n"            # 180 deg -> wrapped to -pi
        "7.0 0 0 0 0 0 0 2\n"            # not normalised: still 0
    )
    yaw = read_tum(p).yaw
    np.testing.assert_allclose(
        yaw, [math.pi / 2, -math.pi / 2, -math.pi / 2, math.pi / 2, math.radians(30), -math.pi,
              0.0], atol=1e-6)


def test_yaw_from_quaternion_with_roll_pitch():
    # yaw 0.7 composed with roll 0.1 and pitch -0.2 (ZYX): yaw is recovered
    y, p, r = 0.7, -0.2, 0.1
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    cp, sp = math.cos(p / 2), math.sin(p / 2)
    cr, sr = math.cos(r / 2), math.sin(r / 2)
    qw = cr * cp * cy + sr * sp * sy
    qx = sr * cp * cy - cr * sp * sy
    qy = cr * sp * cy + sr * cp * sy
    qz = cr * cp * sy - sr * sp * cy
    assert float(yaw_from_quaternion(qx, qy, qz, qw)) == pytest.approx(0.7, abs=1e-12)


def test_unsorted_sorted_and_duplicates_keep_first(tmp_path):
    p = tmp_path / "u.tum"
    p.write_text(
        "3.0 3 0 0 0 0 0 1\n"
        "1.0 1 0 0 0 0 0 1\n"
        "2.0 2 0 0 0 0 0 1\n"
        "1.0 99 0 0 0 0 0 1\n"   # exact duplicate stamp: dropped, the first one wins
        "2.5 2.5 0 0 0 0 0 1\n"
    )
    tr = read_tum(p)
    np.testing.assert_allclose(tr.stamps, [1.0, 2.0, 2.5, 3.0])
    np.testing.assert_allclose(tr.poses[:, 0], [1.0, 2.0, 2.5, 3.0])


def test_streaming_lines_survive_without_close(tmp_path):
    p = tmp_path / "stream.tum"
    fh = open(p, "w", encoding="utf-8")  # left open on purpose
    try:
        for k in range(5):
            write_tum_line(fh, 10.0 + 0.1 * k, 0.1 * k, 0.0, 0.2 * k)
        # not closed: the lines are flushed already and readable by another reader
        tr = read_tum(p)
        assert len(tr) == 5
        np.testing.assert_allclose(tr.poses[:, 2], 0.2 * np.arange(5), atol=2e-6)
        with pytest.raises(TrajectoryError, match="non-finite"):
            write_tum_line(fh, 11.0, float("nan"), 0.0, 0.0)
        assert len(read_tum(p)) == 5  # nothing partial was written
    finally:
        fh.close()
