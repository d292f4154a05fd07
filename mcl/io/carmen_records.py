"""CARMEN log records: the file (plain, gzip, bzip2) line by line, the laser and ODOM record
parsers, the no-return rule and the odometry re-integration for logs that lose the sign of
backing-up increments. The rules are in :mod:`mcl.io.carmen`'s docstring."""

from __future__ import annotations

import bz2
import gzip
import io
import math
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ..types import Pose2D, wrap_angle

LASER_TYPES = ("ROBOTLASER1", "FLASER", "RLASER")  # in order of preference
SICK_NO_RETURN = 81.83  # start of the SICK LMS 80 m-mode error-code band (8183..8191 cm)
_SICK_CODE_BAND = (81.83, 81.92)
RANGE_MIN = 1e-3
DEFAULT_FOV = math.pi

PARAMS = {
    "FLASER": {
        "offset": "robot_frontlaser_offset",
        "side": "robot_frontlaser_side_offset",
        "angular": "robot_frontlaser_angular_offset",
        "max": ("robot_front_laser_max",),
        "fov": ("laser_front_laser_fov", "laser_laser1_fov"),
    },
    "RLASER": {
        "offset": "robot_rearlaser_offset",
        "side": None,
        "angular": None,
        "max": ("robot_rear_laser_max",),
        "fov": ("laser_rear_laser_fov", "laser_laser2_fov"),
    },
}

_MOUNT_TOL_XY = 0.01
_MOUNT_TOL_YAW = 0.01

_DECOMPRESS_ERRORS = (EOFError, OSError, zlib.error)

REVERSE_TV = 0.01  # m/s: an ODOM tv below minus this is driving backwards
MIN_STEP = 1e-4  # m: smaller pose increments do not count as evidence
MIN_REVERSING = 5  # backing-up increments needed before "auto" decides the poses lose the sign


# --------------------------------------------------------------------------------------------
# File access


def _open(path: Path, binary: bool):
    """Open a plain, gzip or bzip2 file (chosen by its magic bytes), as bytes or latin-1 text."""
    try:
        with open(path, "rb") as fh:
            magic = fh.read(3)
        if magic[:3] == b"BZh":
            raw = bz2.open(path, "rb")
        elif magic[:2] == b"\x1f\x8b":
            raw = gzip.open(path, "rb")
        else:
            raw = open(path, "rb")  # closed by the caller
    except OSError as e:
        raise RecordingError(f"cannot open CARMEN log {path}: {e.strerror or e}") from None
    if binary:
        return raw
    return io.TextIOWrapper(raw, encoding="latin-1", newline=None)


def log_lines(path: Path, binary: bool = False) -> Iterator[tuple[int, str | bytes]]:
    """(1-based line number, line) for each line; a broken compressed stream -> RecordingError."""
    fh = _open(path, binary)
    lineno = 0
    try:
        try:
            for line in fh:
                lineno += 1
                yield lineno, line
        except _DECOMPRESS_ERRORS as e:
            raise RecordingError(
                f"{path}:{lineno + 1}: compressed stream is truncated or corrupt "
                f"after line {lineno} ({e})") from None
    finally:
        fh.close()


# --------------------------------------------------------------------------------------------
# Record parsing


@dataclass
class _Record:
    stamp: float
    ranges: np.ndarray
    odom: Pose2D  # base in odom
    laser: Pose2D  # laser in odom (as logged)
    angle_min: float | None = None  # ROBOTLASER1 only
    angle_increment: float | None = None
    max_range: float | None = None


def _bad(path: Path, lineno: int, tag: str, why: str) -> RecordingError:
    return RecordingError(f"{path}:{lineno}: malformed {tag} record: {why}")


def _parse_flaser(parts: list, path: Path, lineno: int) -> _Record:
    tag = parts[0]
    try:
        n = int(parts[1])
    except (IndexError, ValueError):
        raise _bad(path, lineno, tag, "the beam count is missing or not an integer") from None
    if n < 0:
        raise _bad(path, lineno, tag, f"negative beam count {n}")
    # n ranges, 6 pose values, ipc_timestamp [host [logger_timestamp]]
    if not n + 9 <= len(parts) <= n + 11:
        raise _bad(path, lineno, tag, f"{len(parts)} fields, expected {n + 11} for {n} beams "
                   "(truncated line?)")
    try:
        ranges = np.array(parts[2:2 + n], dtype=np.float32)
        x, y, th, ox, oy, oth, stamp = (float(v) for v in parts[2 + n:9 + n])
    except ValueError as e:
        raise _bad(path, lineno, tag, str(e)) from None
    return _Record(stamp, ranges, Pose2D(ox, oy, oth), Pose2D(x, y, th))


def _parse_robotlaser(parts: list, path: Path, lineno: int) -> _Record:
    tag = parts[0]
    if len(parts) < 10:
        raise _bad(path, lineno, tag, f"only {len(parts)} fields (truncated line?)")
    try:
        n = int(parts[8])
        if n < 0:
            raise _bad(path, lineno, tag, f"negative beam count {n}")
        if len(parts) < 10 + n:
            raise _bad(path, lineno, tag, f"{len(parts)} fields, too few for {n} beams "
                       "(truncated line?)")
        m = int(parts[9 + n])
    except ValueError:
        raise _bad(path, lineno, tag, "a beam or remission count is not an integer") from None
    if m < 0:
        raise _bad(path, lineno, tag, f"negative remission count {m}")
    tail = 10 + n + m  # 6 poses, tv rv forward_safety side_safety turn_axis, ipc [host [logger]]
    if not tail + 12 <= len(parts) <= tail + 14:
        raise _bad(path, lineno, tag, f"{len(parts)} fields, expected {tail + 14} for {n} beams "
                   f"and {m} remissions (truncated line?)")
    try:
        start, _fov, res, max_range = (float(v) for v in parts[2:6])
        ranges = np.array(parts[9:9 + n], dtype=np.float32)
        lx, ly, lth, rx, ry, rth = (float(v) for v in parts[tail:tail + 6])
        stamp = float(parts[tail + 11])
    except ValueError as e:
        raise _bad(path, lineno, tag, str(e)) from None
    return _Record(stamp, ranges, Pose2D(rx, ry, rth), Pose2D(lx, ly, lth),
                   angle_min=start, angle_increment=res, max_range=max_range)


PARSERS = {"FLASER": _parse_flaser, "RLASER": _parse_flaser, "ROBOTLASER1": _parse_robotlaser}


def no_return_range(value: float | None) -> float | None:
    """The range_max for a declared no-return value (None if unusable)."""
    if value is None or not math.isfinite(value) or value <= RANGE_MIN:
        return None
    if _SICK_CODE_BAND[0] <= value < _SICK_CODE_BAND[1]:
        value = SICK_NO_RETURN
    return float(np.float32(value))


def relative_pose(laser: Pose2D, base: Pose2D) -> Pose2D:
    rel = laser.relative_to(base)
    return Pose2D(round(rel.x, 4) + 0.0, round(rel.y, 4) + 0.0, round(rel.yaw, 4) + 0.0)


def mount_differs(a: Pose2D, b: Pose2D) -> bool:
    return (math.hypot(a.x - b.x, a.y - b.y) > _MOUNT_TOL_XY
            or abs(wrap_angle(a.yaw - b.yaw)) > _MOUNT_TOL_YAW)


def parse_odom(parts: list) -> tuple[Pose2D, float] | None:
    """(pose, tv) of an ODOM line, None if it does not parse (ODOM lines are not required)."""
    try:
        x, y, th, tv = (float(v) for v in parts[1:5])
    except (ValueError, IndexError):
        return None
    pose = Pose2D(x, y, th)
    return (pose, tv) if pose.is_finite() and math.isfinite(tv) else None


class OdomSign:
    """Re-integrates logged odometry with the translation of backing-up increments reversed
    (``carmen_odom_sign: tv``): the logged rotation is kept, the increment's translation
    (forward and sideways, in the frame of its start) changes sign where tv < 0 but the logged
    pose moved forward."""

    def __init__(self) -> None:
        self.logged: Pose2D | None = None  # last ODOM pose as logged
        self.fixed: Pose2D | None = None  # the same pose, re-integrated
        self.tv = 0.0
        self.reversed = 0

    def _step(self, pose: Pose2D, tv: float) -> tuple[Pose2D, bool]:
        d = pose.relative_to(self.logged)
        if tv < -REVERSE_TV and d.x > 0.0:
            return self.fixed.compose(Pose2D(-d.x, -d.y, d.yaw)), True
        return self.fixed.compose(d), False

    def odom(self, pose: Pose2D, tv: float) -> None:
        if self.logged is None:
            self.fixed = pose
        else:
            self.fixed, flipped = self._step(pose, tv)
            self.reversed += flipped
        self.logged, self.tv = pose, tv

    def at(self, pose: Pose2D) -> Pose2D:
        """A laser record's logged odometry, re-integrated from the last ODOM record."""
        if self.logged is None:
            return pose
        return self._step(pose, self.tv)[0]
