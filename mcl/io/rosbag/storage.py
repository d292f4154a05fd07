"""Which bag a path names (a ROS 1 file, a ROS 2 folder or storage file, with or without a
usable metadata.yaml) and the rosbags reader behind :class:`~.reader.RosbagRecording`."""

from __future__ import annotations

import re
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from ...errors import RecordingError
from ...textfiles import parse_yaml, read_text


class AnyBackend:
    def __init__(self, paths: list[Path], is2: bool) -> None:
        default = get_typestore(Stores.ROS2_HUMBLE) if is2 else None
        self.reader = AnyReader(paths, default_typestore=default)
        self.reader.open()
        self.connections = list(self.reader.connections)

    def messages(self, connections):
        return self.reader.messages(connections=connections)

    def deserialize(self, raw: bytes, msgtype: str):
        return self.reader.deserialize(raw, msgtype)

    def close(self) -> None:
        if self.reader.stack is not None:
            self.reader.close()



def resolve_bag(path: Path) -> tuple[Path, list[Path], str, bool]:
    """(the bag, paths for the reader, source name, ros1_sequential)."""
    if not path.exists():
        raise RecordingError(f"recording {path} does not exist")
    name = path.name.lower()
    if path.is_file() and name.endswith(".bag"):
        return path, [path], "ros1", False
    if path.is_file() and name.endswith(".bag.active"):
        return path, [path], "ros1", True
    if path.is_file() and path.suffix.lower() in (".db3", ".mcap"):
        if (path.parent / "metadata.yaml").exists():
            return resolve_bag(path.parent)
        return path, [path], "ros2-sqlite3" if path.suffix.lower() == ".db3" else "ros2-mcap", False
    if path.is_dir():
        meta = path / "metadata.yaml"
        storage = ""
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in (".db3", ".mcap"))
        if meta.exists():
            try:
                text = read_text(meta, "ROS 2 bag metadata", RecordingError).text
                parse_yaml(text, f"ROS 2 bag metadata {meta}", RecordingError)  # the guards
                m = re.search(r"storage_identifier:\s*['\"]?(\w+)", text)
            except RecordingError:
                if not files:
                    raise
                m = None  # unreadable metadata.yaml: the storage files are read directly
            storage = m.group(1) if m else ""
            if storage:
                return path, [path], f"ros2-{storage}", False
            if not files:
                raise RecordingError(f"{meta} has no storage_identifier: not a ROS 2 bag?")
        if files:  # a bag folder without metadata.yaml (e.g. an interrupted recording)
            kinds = {p.suffix.lower() for p in files}
            if len(kinds) > 1:
                raise RecordingError(f"bag folder {path} mixes .db3 and .mcap files and has no "
                                     f"metadata.yaml")
            return path, files, "ros2-sqlite3" if ".db3" in kinds else "ros2-mcap", False
        raise RecordingError(f"{path} is a folder without metadata.yaml, .db3 or .mcap files: "
                             f"not a ROS 2 bag")
    raise RecordingError(f"{path} is not a ROS bag (expected a .bag file, a ROS 2 bag folder, "
                         f"or a .db3 / .mcap file)")
