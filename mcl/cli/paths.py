"""Path checks before a command runs: a bad input or output path is one line naming it
(exit 2), not a failure minutes into a run."""

from __future__ import annotations

import os

from .common import CliError

# Paths each command reads and writes, by argparse dest: checked before the command runs, so
# a bad path is one line naming it (exit 2), not a failure minutes into a run.
# kinds: "in" an input file; "out_dir" an output folder; "out_file" an output file.
PATH_ARGS: dict[str, dict[str, tuple[str, str]]] = {
    "localize": {"map": ("in", "--map"), "config": ("in", "--config"), "gt": ("in", "--gt"),
                 "out": ("out_dir", "--out")},
    "simulate": {"scene": ("in", "scene"), "effects": ("in", "--effects"),
                 "out": ("out_dir", "--out")},
    "evaluate": {"estimate": ("in", "estimate"), "reference": ("in", "--ref"),
                 "out": ("out_file", "--out"), "plot": ("out_file", "--plot")},
    "map build": {"poses": ("in", "--poses"), "mirrors": ("in", "--mirrors"),
                  "config": ("in", "--config"), "out": ("out_file", "--out")},
    "map clean": {"map": ("in", "MAP.yaml"), "mirrors": ("in", "--mirrors"),
                  "out": ("out_file", "--out")},
    "diagnose": {"map": ("in", "--map"), "poses": ("in", "--poses"),
                 "config": ("in", "--config"), "sim_poses": ("in", "--sim-poses"),
                 "out": ("out_dir", "--out")},
    "ab": {"map": ("in", "--map"), "gt": ("in", "--gt"), "config": ("in", "--config"),
           "out": ("out_dir", "--out")},
}


def _existing_ancestor(path):
    p = path
    while not os.path.lexists(p):
        parent = p.parent
        if parent == p:
            break
        p = parent
    return p


def _check_input(path, opt: str) -> None:
    from pathlib import Path

    p = Path(path)
    if not p.exists():
        raise CliError(f"{opt} {p} does not exist")
    if p.is_dir():
        raise CliError(f"{opt} {p} is a directory, not a file")
    if not p.is_file():
        raise CliError(f"{opt} {p} is not a regular file")
    if not os.access(p, os.R_OK):
        raise CliError(f"{opt} {p} is not readable (permission denied)")


def _make_dir(p, opt: str, shown) -> None:
    """Create folder ``p`` (and its parents) or raise CliError naming ``opt shown`` and why."""
    where = f"{opt} {shown}"
    if os.path.lexists(p) and not p.is_dir():
        raise CliError(f"{where}: {p} exists and is not a directory")
    anc = _existing_ancestor(p)
    if anc != p and not anc.is_dir():
        raise CliError(f"{where}: cannot create a directory under {anc}, which is a file")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CliError(f"{where}: cannot create the directory {p} ({e.strerror or e})") \
            from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise CliError(f"{where}: the directory {p} is not writable (permission denied)")


def _check_output_dir(path, opt: str) -> None:
    from pathlib import Path

    p = Path(path)
    if os.path.lexists(p) and not p.is_dir():
        kind = "a file" if p.is_file() else "not a directory"
        raise CliError(f"{opt} {p} is {kind}; give a directory for the results")
    _make_dir(p, opt, p)


def _check_output_file(path, opt: str) -> None:
    from pathlib import Path

    p = Path(path)
    if p.is_dir():
        raise CliError(f"{opt} {p} is a directory; give a file name")
    if os.path.lexists(p) and not p.is_file():
        raise CliError(f"{opt} {p} exists and is not a regular file")
    parent = p.parent if str(p.parent) else Path(".")
    _make_dir(parent, opt, p)
    if os.path.exists(p) and not os.access(p, os.W_OK):
        raise CliError(f"{opt} {p} is not writable (permission denied)")


def check_paths(args) -> None:
    """Check the paths of a parsed command line (PATH_ARGS) before the command runs."""
    name = args.command + (f" {args.map_command}" if getattr(args, "map_command", None)
                           else "")
    checks = {"in": _check_input, "out_dir": _check_output_dir,
              "out_file": _check_output_file}
    spec = PATH_ARGS.get(name, {})
    # inputs first: a bad input must not leave a new empty output folder behind
    for kind_first in (True, False):
        for dest, (kind, opt) in spec.items():
            value = getattr(args, dest, None)
            if value is None or (kind == "in") != kind_first:
                continue
            checks[kind](value, opt)
