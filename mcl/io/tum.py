"""TUM RGB-D trajectory files: one pose per line, ``t x y z qx qy qz qw``.

``t`` is the stamp in seconds, ``x y z`` the position in metres and ``qx qy qz qw`` the
orientation quaternion (Hamilton, scalar last) of the body in the fixed frame (Sturm et al.
2012; the format read by evo and the TUM benchmark tools). Lines starting with ``#`` and blank
lines are comments. Planar poses are written with z = 0 and a pure yaw quaternion
(qx = qy = 0, qz = sin(yaw/2), qw = cos(yaw/2)); reading takes the yaw (rotation about +z,
counter-clockwise, REP 103) of the full quaternion and ignores z.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TextIO

import numpy as np

from ..errors import TrajectoryError
from ..trajectory import Trajectory, wrap_angles

__all__ = ["read_tum", "write_tum", "write_tum_line", "format_tum_line", "yaw_from_quaternion"]

_COLUMNS = "t x y z qx qy qz qw"


def yaw_from_quaternion(qx, qy, qz, qw):
    """Yaw (rotation about +z, ZYX convention) of a quaternion, in [-pi, pi). Works on scalars
    and arrays, and does not need a unit quaternion (the expression is scale-invariant)."""
    siny = 2.0 * (np.multiply(qw, qz) + np.multiply(qx, qy))
    cosy = (np.square(qw) + np.square(qx)) - (np.square(qy) + np.square(qz))
    return wrap_angles(np.arctan2(siny, cosy))


def read_tum(path: str | os.PathLike) -> Trajectory:
    """Read a TUM file into a :class:`Trajectory` (planar: x, y and the quaternion's yaw).

    Every non-comment line needs exactly 8 numeric, finite columns and a non-zero quaternion;
    otherwise TrajectoryError names the file and line number. Lines are sorted by stamp (stable);
    of lines with exactly the same stamp only the first in the file is kept.
    """
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.readlines()
    except OSError as e:
        raise TrajectoryError(f"cannot read trajectory {path}: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise TrajectoryError(f"trajectory {path} is not a text file: {e.reason}") from None

    rows: list[list[float]] = []
    for lineno, line in enumerate(lines, start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        cols = text.split()
        if len(cols) != 8:
            raise TrajectoryError(
                f"{path} line {lineno}: expected 8 columns ({_COLUMNS}), got {len(cols)}"
            )
        vals: list[float] = []
        for name, c in zip(_COLUMNS.split(), cols, strict=True):
            try:
                v = float(c)
            except ValueError:
                raise TrajectoryError(
                    f"{path} line {lineno}: column {name} is not a number ({c!r})"
                ) from None
            if not math.isfinite(v):
                raise TrajectoryError(
                    f"{path} line {lineno}: column {name} is not finite ({c!r})"
                )
            vals.append(v)
        if vals[4] == vals[5] == vals[6] == vals[7] == 0.0:
            raise TrajectoryError(f"{path} line {lineno}: quaternion is all zeros")
        rows.append(vals)

    if not rows:
        raise TrajectoryError(f"trajectory {path} contains no poses")
    a = np.asarray(rows, dtype=np.float64)
    order = np.argsort(a[:, 0], kind="stable")
    a = a[order]
    keep = np.concatenate([[True], np.diff(a[:, 0]) > 0.0])
    a = a[keep]
    yaw = yaw_from_quaternion(a[:, 4], a[:, 5], a[:, 6], a[:, 7])
    poses = np.stack([a[:, 1], a[:, 2], yaw], axis=1)
    return Trajectory(a[:, 0], poses, source=str(path))


def format_tum_line(stamp: float, x: float, y: float, yaw: float) -> str:
    """One TUM line (with newline) for a planar pose: ``%.9f`` stamp, ``%.6f`` for the rest."""
    vals = (float(stamp), float(x), float(y), float(yaw))
    if not all(math.isfinite(v) for v in vals):
        raise TrajectoryError(
            f"cannot write a non-finite pose to a TUM file: t={vals[0]}, x={vals[1]}, "
            f"y={vals[2]}, yaw={vals[3]}"
        )
    half = 0.5 * float(wrap_angles(vals[3]))
    return (f"{vals[0]:.9f} {vals[1]:.6f} {vals[2]:.6f} 0.000000 0.000000 0.000000 "
            f"{math.sin(half):.6f} {math.cos(half):.6f}\n")


def write_tum_line(fh: TextIO, stamp: float, x: float, y: float, yaw: float,
                   flush: bool = True) -> None:
    """Append one pose to an open text file, as a single complete line.

    For streaming a long run: with ``flush`` (default) the line reaches the OS at once, so the
    file holds every pose written so far if the process stops. Raises TrajectoryError for a
    non-finite pose (nothing is written then).
    """
    fh.write(format_tum_line(stamp, x, y, yaw))
    if flush:
        fh.flush()


def write_tum(path: str | os.PathLike, stamps, poses=None) -> Path:
    """Write poses (n, 3) ``[x, y, yaw]`` at ``stamps`` (n,) as a TUM file, one line per pose
    (no header). ``stamps`` may instead be a :class:`Trajectory` (then leave ``poses`` out).
    Returns the path."""
    path = Path(path)
    if isinstance(stamps, Trajectory):
        if poses is not None:
            raise TrajectoryError("write_tum: pass either a Trajectory or stamps and poses")
        stamps, poses = stamps.stamps, stamps.poses
    if poses is None:
        raise TrajectoryError("write_tum: poses are missing")
    s = np.asarray(stamps, dtype=np.float64).ravel()
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] != s.shape[0]:
        raise TrajectoryError(
            f"write_tum: need stamps (n,) and poses (n, 3), got {s.shape} and {p.shape}"
        )
    bad = ~(np.isfinite(s) & np.isfinite(p).all(axis=1))
    if bad.any():
        k = int(np.argmax(bad))
        raise TrajectoryError(
            f"write_tum {path}: pose {k} is not finite (t={s[k]}, pose={p[k].tolist()})"
        )
    lines = [format_tum_line(t, *row) for t, row in zip(s, p, strict=True)]
    try:
        with open(path, "w", encoding="utf-8") as fh:
            fh.writelines(lines)
    except OSError as e:
        raise TrajectoryError(f"cannot write trajectory {path}: {e.strerror or e}") from None
    return path
