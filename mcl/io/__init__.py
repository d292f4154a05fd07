"""Recording readers and writers. ``import mcl.io`` is light: readers load on first use.

``open_recording(path, cfg)`` picks the reader from the path:

- ``*.bag`` (and ``*.bag.active``): ROS 1 bag (:mod:`mcl.io.rosbag`);
- a folder with ``metadata.yaml`` or ``.db3`` / ``.mcap`` files, or such a file: ROS 2 bag;
- ``*.clf``, ``*.log``, ``*.carmen``, ``*.txt`` (optionally ``.gz`` / ``.bz2``): CARMEN log
  (:mod:`mcl.io.carmen`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import RecordingError

if TYPE_CHECKING:
    from ..config import RecordingConfig
    from ..recording import Recording

__all__ = ["open_recording", "write_rosbag", "SUPPORTED_FORMATS"]

CARMEN_SUFFIXES = (".clf", ".log", ".carmen", ".txt")
COMPRESSION_SUFFIXES = (".gz", ".bz2")
SUPPORTED_FORMATS = (
    "ROS 1 bag (.bag)",
    "ROS 2 bag (a folder with metadata.yaml, or its .db3 / .mcap file)",
    "CARMEN log (.clf, .log, .carmen, .txt, optionally .gz / .bz2)",
)


def _is_carmen(name: str) -> bool:
    name = name.lower()
    for comp in COMPRESSION_SUFFIXES:
        if name.endswith(comp):
            name = name[: -len(comp)]
            break
    return name.endswith(CARMEN_SUFFIXES)


def _is_ros2_folder(path: Path) -> bool:
    if (path / "metadata.yaml").is_file():
        return True
    try:
        return any(p.suffix.lower() in (".db3", ".mcap") for p in path.iterdir())
    except OSError:
        return False


def recording_kind(path: str | Path) -> str:
    """"ros1", "ros2" or "carmen" for an existing recording path; RecordingError otherwise."""
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"recording {p} does not exist")
    name = p.name.lower()
    if p.is_dir():
        if _is_ros2_folder(p):
            return "ros2"
    elif name.endswith((".bag", ".bag.active")):
        return "ros1"
    elif p.suffix.lower() in (".db3", ".mcap"):
        return "ros2"
    elif _is_carmen(name):
        return "carmen"
    raise RecordingError(f"recording {p} is not in a supported format (supported: "
                         f"{'; '.join(SUPPORTED_FORMATS)})")


def open_recording(path: str | Path, cfg: RecordingConfig | None = None) -> Recording:
    """Open a ROS 1 / ROS 2 bag or a CARMEN log as a :class:`mcl.recording.Recording`.

    ``cfg`` is the ``recording`` section (a full :class:`mcl.config.Config` is accepted too);
    None means the defaults.
    """
    if cfg is None:
        from ..config import RecordingConfig

        cfg = RecordingConfig()
    elif hasattr(cfg, "recording") and not hasattr(cfg, "scan_topic"):
        cfg = cfg.recording
    kind = recording_kind(path)
    if kind == "carmen":
        from .carmen import open_carmen

        return open_carmen(path, cfg)
    from .rosbag import open_rosbag

    return open_rosbag(path, cfg)


def write_rosbag(path, scans, odom, laser_mount, fmt: str = "mcap", **kwargs) -> Path:
    """Write scans and odometry as a ROS bag; see :func:`mcl.io.rosbag.write_rosbag`."""
    from .rosbag import write_rosbag as _write

    return _write(path, scans, odom, laser_mount, fmt=fmt, **kwargs)
