"""CARMEN log reader (``.clf`` / ``.log`` text, optionally gzip or bzip2 compressed).

``open_carmen(path, cfg)`` returns a :class:`CarmenRecording` whose ``frames()`` streams one
:class:`mcl.recording.Frame` per laser record, in file order, line by line (the file is never
held in memory). ``read_reference_poses(path)`` loads the radish ``*_reference_poses.txt`` files.

Record formats read (fields separated by white space; ``ipc_timestamp`` is the scan stamp)::

    FLASER n r_1..r_n x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp
    RLASER (same fields as FLASER)
    ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r_1..r_n
        n_rem rem_1..rem_m laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv
        forward_safety side_safety turn_axis ipc_timestamp host logger_timestamp
    ODOM x y theta tv rv accel ipc_timestamp host logger_timestamp   (pose and tv: see Odometry)
    PARAM name value [ipc_timestamp host logger_timestamp]

Rules (the choices this reader makes):

* **Which laser.** One laser stream per recording: ``ROBOTLASER1`` if the log has any (it carries
  its own angles, range limit and laser pose), else ``FLASER``, else ``RLASER`` -- the rear laser
  is read only when it is the only laser record type in the file. ``cfg.scan_topic`` set to one
  of those names picks it explicitly. Laser records of the other types are not parsed; they are
  counted in ``stats.other_laser_records`` (``RLASER`` lines, used or not, also in
  ``stats.rlaser_records``). ``ROBOTLASER2`` / ``RAWLASER*`` and all other record types (TRUEPOS,
  NMEA, SYNC, ...) count as ``stats.unknown_records``; ``#`` comment and blank lines are ignored.
* **PARAM lines and the first pass.** ``open_carmen`` makes one cheap pass over the whole file
  that only looks at each line's first word: it collects every PARAM line (wherever it is, so
  PARAMs logged after the first scans still count; the first value of a name wins, later changes
  are listed in ``stats.notes``), finds which laser types occur, and keeps the first record of
  each. This costs one extra decompression of the file (about 0.4 s for intel.clf.bz2). A
  compressed stream that breaks during this pass is not an error yet: ``frames()`` raises when it
  reaches the same place, so the frames before it remain usable.
* **Bearings.** ``FLASER``/``RLASER`` have no angles; with ``fov`` = 180 deg (or the PARAM
  ``laser_front_laser_fov`` / ``laser_laser1_fov``, rear: ``laser_rear_laser_fov`` /
  ``laser_laser2_fov``; values above 2 pi are degrees): ``cfg.carmen_beam_convention``
  ``"gmapping"`` (default) gives beam k at ``-fov/2 + k * fov/n`` (for 180 beams: -90 .. +89 deg),
  ``"centered"`` gives ``-fov/2 + k * fov/(n-1)`` (-90 .. +90 deg, CARMEN's own robot module).
  ``ROBOTLASER1``: ``angle_min = start_angle``, ``angle_increment = resolution`` per record.
* **No return.** SICK LMS scanners report "no return" as a code near 81.9 m. Each scan's
  ``range_max`` is set to the no-return value, so those beams are invalid (``>= range_max``):
  ``ROBOTLASER1``'s ``max_range``, else PARAM ``robot_front_laser_max`` (rear:
  ``robot_rear_laser_max``), else 81.83 m. SICK's error-code band is 81.83 .. 81.91 m (8183 ..
  8191 cm; intel.clf writes 81.83, fr079 and fr-clinic 81.91, fr-clinic also 81.83), so a declared
  value inside that band becomes 81.83 m. ``range_max`` is rounded to float32 like the ranges, so
  a reading equal to it compares ``>=``. ``range_min`` is 1 mm (a 0 reading is not a hit). The
  readings themselves are kept as logged.
* **Odometry.** ``FLASER``/``RLASER``: the record's ``odom_x odom_y odom_theta`` (the base pose in
  the odometry frame at the scan); ``ROBOTLASER1``: ``robot_x robot_y robot_theta``.
  **Reversing.** Some logs integrate the translation's magnitude only: fr079's poses move
  forward in all 416 ODOM increments whose ``tv`` says the robot backed up (tv < -0.01 m/s),
  while their rotation is right; every place it reverses then reads as up to 2 m of forward
  motion the scans contradict. ``cfg.carmen_odom_sign``: ``"tv"`` re-integrates the odometry
  with such increments (ODOM to ODOM, and from the last ODOM to each laser record) reversed;
  ``"logged"`` keeps the poses as written; ``"auto"`` (default) uses ``"tv"`` when the first
  pass finds at least 5 backing-up increments and none of them moving backwards (a log whose
  poses do move backwards, or without negative tv, such as intel, is read as logged). The
  choice and the count are in ``stats.notes``.
* **Laser mount** (pose of the laser in the base frame), unless ``cfg.laser_pose`` overrides it:
  ``FLASER``: PARAM ``robot_frontlaser_offset`` (forward; ``robot_frontlaser_side_offset`` and
  ``robot_frontlaser_angular_offset`` if present), yaw 0. ``RLASER``: CARMEN puts the rear laser
  at ``offset`` along the reversed heading, so the mount is ``(-robot_rearlaser_offset, 0, pi)``.
  Without the PARAM, the mount is the first record's laser pose ``x y theta`` relative to its
  odometry pose (CARMEN's robot module wrote the laser pose there; fr079 has x = odom - 0.04 m
  along the heading, matching its PARAM offset of -0.04). A PARAM and a record pose that
  disagree by more than 1 cm / 0.01 rad are noted in ``stats.notes``. ``ROBOTLASER1``: the laser
  pose relative to the robot pose in the first record; records whose relative pose differs from
  it by more than 1 cm / 0.01 rad are counted in a note. ``cfg.laser_upside_down`` sets the flip.
* **Stamps.** A scan whose stamp is not after the last yielded scan's is skipped
  (``stats.skipped_non_monotonic``): the stream's stamps are strictly increasing. intel.clf's
  clock jumps back 631 times (by up to 0.9 s) while its file order is the true order; this skips
  1612 of its 13631 scans. ``open_carmen(..., skip_non_monotonic=False)`` yields every scan in
  file order instead (stamps may then go backwards). ``CarmenRecording.indexed_frames()`` also
  gives each frame's laser record index (0 = the first record of the laser type read), which is
  the radish reference files' ``raw_flaser_index``.
* **Errors.** Every error is a :class:`RecordingError` naming ``file:line``: a missing or
  unreadable file, a log without laser records, a malformed or truncated laser record (too few
  or too many fields, non-numeric values) -- raised mid-stream, when ``frames()`` reaches it --
  and a truncated or corrupt gzip / bzip2 stream. A laser record that parses but cannot form a
  valid scan (0 beams, non-finite stamp or pose, bad angles) is skipped and counted in
  ``stats.skipped_bad_scan``.

``frames()`` may be called again; each call re-reads the file and restarts the counters.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import RecordingConfig
from ..errors import RecordingError, ScanError, TrajectoryError
from ..recording import Frame, Recording, RecordingStats
from ..types import LaserMount, Pose2D, Scan
from .carmen_records import (
    DEFAULT_FOV,
    LASER_TYPES,
    MIN_REVERSING,
    MIN_STEP,
    PARAMS,
    PARSERS,
    RANGE_MIN,
    REVERSE_TV,
    SICK_NO_RETURN,
    OdomSign,
    log_lines,
    mount_differs,
    no_return_range,
    parse_odom,
    relative_pose,
)

__all__ = [
    "CarmenRecording",
    "CarmenStats",
    "ReferencePoses",
    "open_carmen",
    "read_reference_poses",
]

@dataclass
class CarmenStats(RecordingStats):
    """RecordingStats plus the CARMEN-specific counters."""

    laser_record: str = ""  # the laser record type yielded (FLASER, RLASER, ROBOTLASER1)
    rlaser_records: int = 0  # RLASER lines seen, whether read or not
    other_laser_records: int = 0  # laser lines of a type other than laser_record (not read)
    params_read: int = 0  # PARAM lines


# --------------------------------------------------------------------------------------------
# The recording


class CarmenRecording(Recording):
    """A CARMEN log. Build it with :func:`open_carmen`."""

    source = "carmen"

    def __init__(self, path: str | Path, cfg: RecordingConfig | None = None, *,
                 skip_non_monotonic: bool = True) -> None:
        super().__init__()
        self.cfg = cfg if cfg is not None else RecordingConfig()
        self._path = Path(path)
        self.path = str(path)
        self.skip_non_monotonic = bool(skip_non_monotonic)
        self.params: dict[str, str] = {}
        self.laser_counts: dict[str, int] = {}  # laser lines per type, from the first pass
        self._notes: list[str] = []
        self._first: dict[str, tuple[int, list]] = {}
        self._active: weakref.WeakSet = weakref.WeakSet()
        if not self._path.exists():
            raise RecordingError(f"CARMEN log {self._path} does not exist")
        if self._path.is_dir():
            raise RecordingError(f"CARMEN log {self._path} is a directory, not a file")
        broken_at = self._first_pass()
        self.laser_record = self._choose_laser(broken_at)
        self.scan_topic = self.laser_record
        self.n_scans_hint = self.laser_counts.get(self.laser_record) or None
        self.has_odometry = True
        self._setup_geometry()
        self._choose_odom_sign()
        self.stats = self._new_stats()

    # ---- first pass ---------------------------------------------------------------------

    def _first_pass(self) -> int | None:
        """Collect PARAMs, laser types and their first records. Returns the line number where
        a compressed stream broke, or None."""
        laser_tags = {t.encode(): t for t in LASER_TYPES}
        counts = dict.fromkeys(LASER_TYPES, 0)
        changed: dict[str, int] = {}
        last_odom: Pose2D | None = None
        self._reversing = self._reversing_backwards = 0
        try:
            for lineno, line in log_lines(self._path, binary=True):
                head = line[:16].split(None, 1)
                if not head:
                    continue
                tag = head[0]
                name = laser_tags.get(tag)
                if tag == b"ODOM":
                    got = parse_odom(line.split())
                    if got is not None:
                        pose, tv = got
                        if last_odom is not None and tv < -REVERSE_TV:
                            step = pose.relative_to(last_odom).x
                            if abs(step) > MIN_STEP:
                                self._reversing += 1
                                self._reversing_backwards += step < 0.0
                        last_odom = pose
                elif name is not None:
                    counts[name] += 1
                    if name not in self._first:
                        self._first[name] = (lineno, line.decode("latin-1").split())
                elif tag == b"PARAM":
                    parts = line.decode("latin-1").split()
                    if len(parts) < 2:
                        continue
                    key, value = parts[1], (parts[2] if len(parts) > 2 else "")
                    if key not in self.params:
                        self.params[key] = value
                    elif self.params[key] != value:
                        changed[key] = changed.get(key, 0) + 1
        except RecordingError as e:
            self._notes.append(f"first pass stopped: {e}")
            broken_at = self._broken_line(e)
        else:
            broken_at = None
        self.laser_counts = {k: v for k, v in counts.items() if v}
        for key, k in changed.items():
            self._notes.append(f"PARAM {key} changes {k} time(s) in the log; the first value "
                               f"{self.params[key]!r} is used")
        return broken_at

    @staticmethod
    def _broken_line(e: RecordingError) -> int | None:
        msg = str(e)
        marker = ": compressed stream"
        head = msg.split(marker, 1)[0]
        try:
            return int(head.rsplit(":", 1)[1])
        except (IndexError, ValueError):
            return None

    def _choose_laser(self, broken_at: int | None) -> str:
        want = (self.cfg.scan_topic or "").strip().upper()
        if want in LASER_TYPES:
            if want not in self.laser_counts:
                raise RecordingError(
                    f"CARMEN log {self._path} has no {want} records (scan_topic); it has: "
                    f"{', '.join(self.laser_counts) or 'no laser records'}")
            return want
        if want:
            self._notes.append(f"scan_topic {self.cfg.scan_topic!r} is not a CARMEN laser record "
                               f"type ({', '.join(LASER_TYPES)}); ignored")
        for t in LASER_TYPES:
            if t in self.laser_counts:
                return t
        where = f" before its compressed stream broke at line {broken_at}" if broken_at else ""
        raise RecordingError(f"CARMEN log {self._path} has no laser records "
                             f"({', '.join(LASER_TYPES)}){where}")

    def _param_float(self, *names: str | None) -> tuple[str, float] | None:
        for name in names:
            if name is None or name not in self.params:
                continue
            try:
                v = float(self.params[name])
            except ValueError:
                raise RecordingError(f"{self._path}: PARAM {name} is not a number: "
                                     f"{self.params[name]!r}") from None
            if not math.isfinite(v):
                raise RecordingError(f"{self._path}: PARAM {name} is not finite: {v}")
            return name, v
        return None

    def _setup_geometry(self) -> None:
        tag = self.laser_record
        lineno, parts = self._first[tag]
        first = PARSERS[tag](parts, self._path, lineno)
        logged = relative_pose(first.laser, first.odom)
        if not logged.is_finite():
            self._notes.append(f"line {lineno}: the first {tag} record's poses are not finite; "
                               "its laser pose is not used for the mount")
            logged = Pose2D(0.0, 0.0, 0.0)
        self._fov = DEFAULT_FOV
        self._no_return_value = no_return_range(SICK_NO_RETURN)
        self._beams_cache: dict[int, tuple[float, float]] = {}
        if tag == "ROBOTLASER1":
            mount = logged
            origin = f"ROBOTLASER1 laser pose relative to robot pose (line {lineno})"
        else:
            names = PARAMS[tag]
            fov = self._param_float(*names["fov"])
            if fov is not None:
                v = fov[1] if fov[1] <= 2.0 * math.pi + 1e-6 else math.radians(fov[1])
                if not 0.0 < v <= 2.0 * math.pi + 1e-6:
                    raise RecordingError(f"{self._path}: PARAM {fov[0]} = {fov[1]} is not a "
                                         "usable field of view")
                self._fov = v
            mx = self._param_float(*names["max"])
            if mx is not None and no_return_range(mx[1]) is not None:
                self._no_return_value = no_return_range(mx[1])
            off = self._param_float(names["offset"])
            if off is not None:
                side = self._param_float(names["side"])
                ang = self._param_float(names["angular"])
                if tag == "FLASER":
                    mount = Pose2D(off[1], side[1] if side else 0.0, ang[1] if ang else 0.0)
                else:
                    mount = Pose2D(-off[1], 0.0, -math.pi)
                origin = f"PARAM {off[0]}"
                if mount_differs(mount, logged) and not (logged.x == logged.y == logged.yaw == 0.0):
                    self._notes.append(
                        f"PARAM {off[0]} gives laser mount ({mount.x:g}, {mount.y:g}, "
                        f"{mount.yaw:g}) but the first {tag} record's laser pose is at "
                        f"({logged.x:g}, {logged.y:g}, {logged.yaw:g}) from its odometry; "
                        "the PARAM is used")
            else:
                mount = logged
                origin = f"first {tag} record's laser pose relative to its odometry (line {lineno})"
        upside = False
        if self.cfg.laser_pose is not None:
            mount = Pose2D(*self.cfg.laser_pose)
            origin = "cfg.laser_pose"
        if self.cfg.laser_upside_down is not None:
            upside = bool(self.cfg.laser_upside_down)
        self.laser_mount = LaserMount(mount.x, mount.y, mount.yaw, upside)
        self._first_mount = logged
        self._notes.append(f"laser {tag}, mount ({mount.x:g}, {mount.y:g}, {mount.yaw:g}) from "
                           f"{origin}")

    def _choose_odom_sign(self) -> None:
        mode = self.cfg.carmen_odom_sign
        n, back = self._reversing, self._reversing_backwards
        defect = n >= MIN_REVERSING and back == 0
        self.odom_sign_fixed = mode == "tv" or (mode == "auto" and defect)
        if self.odom_sign_fixed:
            self._notes.append(
                f"odometry: the logged poses move forward in {n - back} of {n} ODOM increments "
                "driven backwards (tv < 0); those increments are reversed "
                f"(carmen_odom_sign: {mode})")
        elif defect:
            self._notes.append(
                f"odometry: the logged poses move forward in all {n} ODOM increments driven "
                "backwards (tv < 0); kept as logged (carmen_odom_sign: logged)")

    def _new_stats(self) -> CarmenStats:
        return CarmenStats(laser_record=self.laser_record, notes=list(self._notes))

    # ---- streaming ----------------------------------------------------------------------

    def _beams(self, n: int) -> tuple[float, float]:
        """angle_min, angle_increment of an n-beam FLASER/RLASER scan."""
        got = self._beams_cache.get(n)
        if got is None:
            fov = self._fov
            if n == 0:
                got = (0.0, fov)  # rejected by Scan as an empty scan
            elif self.cfg.carmen_beam_convention == "centered":
                got = (-0.5 * fov, fov / (n - 1)) if n > 1 else (0.0, fov)
            else:
                got = (-0.5 * fov, fov / n)
            self._beams_cache[n] = got
        return got

    def frames(self) -> Iterator[Frame]:
        for _, frame in self.indexed_frames():
            yield frame

    def indexed_frames(self) -> Iterator[tuple[int, Frame]]:
        """``(record_index, frame)``: record_index counts the records of ``laser_record`` from 0
        (radish's ``raw_flaser_index``), frame.index counts the yielded frames."""
        gen = self._stream()
        self._active.add(gen)
        return gen

    def _stream(self) -> Iterator[tuple[int, Frame]]:
        stats = self.stats = self._new_stats()
        sel = self.laser_record
        parse = PARSERS[sel]
        robot = sel == "ROBOTLASER1"
        default_max = self._no_return_value
        first_mount = self._first_mount
        last_stamp = -math.inf
        back_jump = 0.0
        record_index = -1
        index = 0
        mount_varies = 0
        bad_first: str | None = None
        sign = OdomSign() if self.odom_sign_fixed else None
        for lineno, line in log_lines(self._path):
            parts = line.split()
            if not parts:
                continue
            tag = parts[0]
            if tag == sel:
                record_index += 1
                stats.scans_read += 1
                if tag == "RLASER":
                    stats.rlaser_records += 1
                rec = parse(parts, self._path, lineno)
                if robot:
                    angle_min, inc = rec.angle_min, rec.angle_increment
                    range_max = no_return_range(rec.max_range) or default_max
                    if mount_differs(relative_pose(rec.laser, rec.odom), first_mount):
                        mount_varies += 1
                else:
                    angle_min, inc = self._beams(rec.ranges.size)
                    range_max = default_max
                odom = rec.odom
                if not (math.isfinite(rec.stamp) and odom.is_finite()):
                    stats.skipped_bad_scan += 1
                    bad_first = bad_first or f"line {lineno}: non-finite stamp or pose"
                    continue
                if sign is not None:
                    odom = sign.at(odom)
                try:
                    n = rec.ranges.size
                    scan = Scan(stamp=rec.stamp, ranges=rec.ranges, angle_min=angle_min,
                                angle_increment=inc, range_min=RANGE_MIN, range_max=range_max,
                                angle_max=(angle_min + (n - 1) * inc) if n else None)
                except ScanError as e:
                    stats.skipped_bad_scan += 1
                    bad_first = bad_first or f"line {lineno}: {e}"
                    continue
                if rec.stamp <= last_stamp:
                    back_jump = max(back_jump, last_stamp - rec.stamp)
                    if self.skip_non_monotonic:
                        stats.skipped_non_monotonic += 1
                        continue
                last_stamp = max(last_stamp, rec.stamp)
                yield record_index, Frame(index, scan, odom)
                index += 1
            elif tag == "ODOM":
                stats.odom_read += 1
                if sign is not None:
                    got = parse_odom(parts)
                    if got is not None:
                        sign.odom(*got)
            elif tag == "PARAM":
                stats.params_read += 1
            elif tag[0] == "#":
                continue
            elif tag in PARSERS:
                stats.other_laser_records += 1
                if tag == "RLASER":
                    stats.rlaser_records += 1
            else:
                stats.unknown_records += 1
        if bad_first:
            stats.notes.append(f"{stats.skipped_bad_scan} bad scan(s) skipped, first at "
                               f"{bad_first}")
        if back_jump > 0.0:
            what = (f"{stats.skipped_non_monotonic} scan(s) skipped" if self.skip_non_monotonic
                    else "scans kept in file order")
            stats.notes.append(f"stamps go backwards (by up to {back_jump:.3f} s): {what}")
        if sign is not None:
            stats.notes.append(f"odometry: {sign.reversed} backing-up ODOM increment(s) "
                               "reversed")
        if mount_varies:
            stats.notes.append(f"{mount_varies} ROBOTLASER1 record(s) have a laser pose relative "
                               "to the robot that differs from the first record's by more than "
                               "1 cm / 0.01 rad")

    def close(self) -> None:
        for gen in list(self._active):
            gen.close()


def open_carmen(path: str | Path, cfg: RecordingConfig | None = None, *,
                skip_non_monotonic: bool = True) -> CarmenRecording:
    """Open a CARMEN log (plain, ``.gz`` or ``.bz2``). See the module docstring for the rules."""
    return CarmenRecording(path, cfg, skip_non_monotonic=skip_non_monotonic)


# --------------------------------------------------------------------------------------------
# Reference poses


@dataclass(frozen=True)
class ReferencePoses:
    """Reference poses of a radish log (read-only arrays, one row per referenced scan).

    ``flaser_index``: index of the scan among the log's FLASER records (0 = the first);
    ``stamps``: its ipc_timestamp (equal to the scan's stamp); ``logger_stamps``: the logger
    timestamp; ``odom``: the raw pose (x, y, theta) logged with it -- in the radish files this is
    the FLASER record's laser pose ``x y theta``, not ``odom_x odom_y odom_theta`` (equal in intel;
    in fr079 it is the odometry moved by the -0.04 m laser offset); ``poses``: the reference pose
    (x, y, theta) in the reference frame (a rigid transform away from the raw frame), most likely
    of the same (laser) point as ``odom``: mind the mount when scoring base poses to the cm.
    """

    path: str
    flaser_index: np.ndarray
    stamps: np.ndarray
    logger_stamps: np.ndarray
    odom: np.ndarray
    poses: np.ndarray

    def __len__(self) -> int:
        return int(self.flaser_index.size)


_REF_COLUMNS = ("raw_flaser_index logger_ts ipc_ts raw_odom_x raw_odom_y raw_odom_theta "
                "ref_x ref_y ref_theta")


def read_reference_poses(path: str | Path) -> ReferencePoses:
    """Read a radish ``*_reference_poses.txt`` file (``#`` lines are comments).

    Columns: ``raw_flaser_index logger_ts ipc_ts raw_odom_x raw_odom_y raw_odom_theta ref_x ref_y
    ref_theta``. A malformed line raises :class:`TrajectoryError` naming ``file:line``.
    """
    path = Path(path)
    idx: list[int] = []
    vals: list[list[float]] = []
    try:
        for lineno, line in log_lines(path):
            s = line.strip()
            if not s or s[0] == "#":
                continue
            parts = s.split()
            if len(parts) != 9:
                raise TrajectoryError(f"{path}:{lineno}: expected 9 columns ({_REF_COLUMNS}), "
                                      f"got {len(parts)}")
            try:
                i = int(parts[0])
                row = [float(v) for v in parts[1:]]
            except ValueError as e:
                raise TrajectoryError(f"{path}:{lineno}: malformed reference pose: {e}") from None
            if i < 0:
                raise TrajectoryError(f"{path}:{lineno}: negative raw_flaser_index {i}")
            if not all(math.isfinite(v) for v in row):
                raise TrajectoryError(f"{path}:{lineno}: non-finite value in reference pose")
            idx.append(i)
            vals.append(row)
    except RecordingError as e:
        raise TrajectoryError(str(e).replace("CARMEN log", "reference pose file")) from None
    if not idx:
        raise TrajectoryError(f"reference pose file {path} has no poses")
    a = np.array(vals, dtype=np.float64)
    arrays = {
        "flaser_index": np.array(idx, dtype=np.int64),
        "stamps": a[:, 1].copy(),
        "logger_stamps": a[:, 0].copy(),
        "odom": a[:, 2:5].copy(),
        "poses": a[:, 5:8].copy(),
    }
    for v in arrays.values():
        v.flags.writeable = False
    return ReferencePoses(path=str(path), **arrays)
