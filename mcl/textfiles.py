"""Reading the project's small text inputs (map YAML, configs, scenes, effects profiles, ROS 2
``metadata.yaml``): one place that turns every way a file can be unreadable into the caller's
typed error naming the file.

* Encoding: UTF-8 (a BOM is dropped). A file that is not valid UTF-8 is decoded as Latin-1
  instead of failing: hand-edited YAML with a Latin-1 comment ("# Büro, 2. Stock") is common,
  the keys and numbers that matter are ASCII either way, and every byte sequence is valid
  Latin-1. ``TextFile.encoding`` says which one was used.
* Size: text inputs are small; one larger than ``MAX_TEXT_BYTES`` (a wrong file given as a
  config) is an error before it is read.
* YAML: parsed with ``yaml.SafeLoader`` (plus YAML 1.2 floats like ``1e-3``) after an event
  scan that rejects nesting deeper than ``MAX_YAML_DEPTH`` (PyYAML's recursive constructor
  would raise RecursionError) and aliases
  that expand to more than ``MAX_YAML_NODES`` nodes (the "billion laughs": harmless to load,
  but anything that walks the result, e.g. writing the effective config, would not end).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .errors import MclError

MAX_TEXT_BYTES = 16 * 1024 * 1024
MAX_YAML_DEPTH = 64
MAX_YAML_NODES = 1_000_000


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


def _flow_depth_exceeds(text: str, limit: int) -> int | None:
    """Line number (1-based) where flow brackets (``[``/``{``, outside quotes and comments)
    nest deeper than ``limit``, else None. A cheap lexical pass: PyYAML's scanner needs
    quadratic time on thousands of nested flow brackets before any event comes out."""
    if text.count("[") + text.count("{") <= limit:
        return None
    depth = 0
    quote = ""
    line = 1
    prev = "\n"
    comment = False
    for ch in text:
        if ch == "\n":
            line += 1
            comment = False
            if quote == "'" or quote == '"':
                pass  # quoted scalars may span lines
        elif comment:
            pass
        elif quote:
            if ch == quote:
                quote = ""
        elif ch in "'\"" and prev in " \t\n[{,:":
            quote = ch
        elif ch == "#" and prev in " \t\n":
            comment = True
        elif ch in "[{":
            depth += 1
            if depth > limit:
                return line
        elif ch in "]}":
            depth = max(depth - 1, 0)
        prev = ch
    return None


def _check_yaml_shape(text: str, where: str, error: type[MclError]) -> None:
    """Reject nesting deeper than MAX_YAML_DEPTH and alias bombs (documents whose aliases
    expand to more than MAX_YAML_NODES nodes), before constructing anything."""
    import yaml

    line = _flow_depth_exceeds(text, MAX_YAML_DEPTH)
    if line is not None:
        raise error(f"{where} is nested deeper than {MAX_YAML_DEPTH} levels (line {line}): "
                    f"not a config/map file?")
    depth = 0
    expanded = 0  # nodes of the document with every alias expanded
    sizes: dict[str, int] = {}  # anchor -> expanded size of its node
    stack: list[list] = [[None, 0]]
    for ev in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(ev, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > MAX_YAML_DEPTH:
                mark = ev.start_mark
                raise error(f"{where} is nested deeper than {MAX_YAML_DEPTH} levels (line "
                            f"{mark.line + 1}): not a config/map file?")
            stack.append([ev.anchor, 1])
            continue
        if isinstance(ev, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1
            anchor, n = stack.pop()
            if anchor:
                sizes[anchor] = n
        elif isinstance(ev, yaml.ScalarEvent):
            n = 1
            if ev.anchor:
                sizes[ev.anchor] = 1
            expanded += 1
        elif isinstance(ev, yaml.AliasEvent):
            n = sizes.get(ev.anchor, 1)
            expanded += n
            if expanded > MAX_YAML_NODES:
                raise error(f"{where}: its YAML aliases expand to more than "
                            f"{MAX_YAML_NODES:,} nodes (an alias bomb?)")
        else:
            continue
        stack[-1][1] += n


_LOADER = None


def _loader():
    """yaml.SafeLoader that also reads YAML 1.2 / yaml-cpp floats such as ``1e-3`` and
    ``1.0e300`` as numbers (PyYAML's YAML 1.1 rules make them strings; ROS files use them)."""
    global _LOADER
    if _LOADER is None:
        import re

        import yaml

        class Loader(yaml.SafeLoader):
            pass

        Loader.add_implicit_resolver(
            "tag:yaml.org,2002:float",
            re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
            list("-+0123456789."))
        _LOADER = Loader
    return _LOADER


def parse_yaml(text: str, where: str, error: type[MclError] = MclError):
    """``yaml.safe_load(text)`` with the shape guards; ``where`` names the source in errors
    (e.g. "config /path/x.yaml")."""
    import yaml

    try:
        _check_yaml_shape(text, where, error)
        return yaml.load(text, Loader=_loader())  # noqa: S506 - a SafeLoader subclass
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
