"""Reading the project's small text inputs (map YAML, configs, scenes, effects profiles, ROS 2
``metadata.yaml``): one place that turns every way a file can be unreadable into the caller's
typed error naming the file.

* Encoding: UTF-8 (a BOM is dropped). A file that is not valid UTF-8 is decoded as Latin-1
  instead of failing: hand-edited YAML with a Latin-1 comment ("# Büro, 2. Stock") is common,
  the keys and numbers that matter are ASCII either way, and every byte sequence is valid
  Latin-1. ``TextFile.encoding`` says which one was used.
* Size: text inputs are small; one larger than ``MAX_TEXT_BYTES`` (a wrong file given as a
  config) is an error before it is read.
* YAML: parsed with ``yaml.safe_load`` after an event scan that rejects nesting deeper than
  ``MAX_YAML_DEPTH`` (PyYAML's recursive constructor would raise RecursionError) and more than
  ``MAX_YAML_ALIASES`` aliases (the "billion laughs" expansion).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .errors import MclError

MAX_TEXT_BYTES = 16 * 1024 * 1024
MAX_YAML_DEPTH = 64
MAX_YAML_ALIASES = 10_000


@dataclass(frozen=True)
class TextFile:
    path: Path
    text: str
    encoding: str  # "utf-8" or "latin-1"


def read_text(path: str | Path, what: str, error: type[MclError] = MclError,
              max_bytes: int = MAX_TEXT_BYTES) -> TextFile:
    """Read a small text file; ``error(f"... {what} {path} ...")`` on any problem."""
    path = Path(path)
    try:
        if path.is_dir():
            raise error(f"{what} {path} is a directory, not a file")
        size = path.stat().st_size
        if size > max_bytes:
            raise error(f"{what} {path} is {size / 1e6:.1f} MB; a {what} is a small text "
                        f"file (at most {max_bytes / 1e6:.0f} MB): wrong file?")
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except OSError as e:
        raise error(f"cannot read {what} {path}: {e.strerror or e}") from None
    if len(raw) > max_bytes:  # a device or a growing file
        raise error(f"{what} {path} is larger than {max_bytes / 1e6:.0f} MB: wrong file?")
    if b"\x00" in raw:
        raise error(f"{what} {path} is a binary file (it has NUL bytes), not text")
    try:
        return TextFile(path, raw.decode("utf-8-sig"), "utf-8")
    except UnicodeDecodeError:
        return TextFile(path, raw.decode("latin-1"), "latin-1")


def _check_yaml_shape(text: str, where: str, error: type[MclError]) -> None:
    """Reject nesting deeper than MAX_YAML_DEPTH and alias bombs, before constructing."""
    import yaml

    depth = 0
    aliases = 0
    for ev in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(ev, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > MAX_YAML_DEPTH:
                mark = ev.start_mark
                raise error(f"{where} is nested deeper than {MAX_YAML_DEPTH} levels (line "
                            f"{mark.line + 1}): not a config/map file?")
        elif isinstance(ev, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1
        elif isinstance(ev, yaml.AliasEvent):
            aliases += 1
            if aliases > MAX_YAML_ALIASES:
                raise error(f"{where} has more than {MAX_YAML_ALIASES} YAML aliases")


def parse_yaml(text: str, where: str, error: type[MclError] = MclError):
    """``yaml.safe_load(text)`` with the shape guards; ``where`` names the source in errors
    (e.g. "config /path/x.yaml")."""
    import yaml

    try:
        _check_yaml_shape(text, where, error)
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise error(f"{where} is not valid YAML: {str(e).splitlines()[0]}"
                    f"{_mark(e)}") from None
    except RecursionError:  # the event scan should make this impossible; belt and braces
        raise error(f"{where} is nested too deeply to parse") from None


def _mark(e) -> str:
    mark = getattr(e, "problem_mark", None)
    return f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""


def load_yaml(path: str | Path, what: str, error: type[MclError] = MclError):
    """Read and parse a YAML file: ``what`` ("config", "map YAML", "scene", ...) names it in
    every error, raised as ``error``."""
    f = read_text(path, what, error)
    return parse_yaml(f.text, f"{what} {f.path}", error)
