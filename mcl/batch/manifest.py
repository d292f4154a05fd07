"""The batch manifest: which recordings, configs, seeds and jobs to run.

```yaml
runs:                          # one entry per recording
  - name: lab_monday           # optional; default from the file name
    recording: path/to/rec.bag
    map: path/to/map.yaml
    gt: path/to/gt.tum         # optional: scored when present
    initial_pose: [x, y, yaw]  # optional: global localization when absent
configs:                       # optional; default {default: {}}
  default: {}                  # inline overrides, or
  nav2: path/to/params.yaml    # a config or nav2 params file
seeds: [0, 1, 2]               # optional; default [0]
jobs: [localize, ab, diagnose] # optional; default [localize]
```

Paths are relative to the manifest's folder. Every problem is a :class:`ManifestError` whose
message starts with the key it is about (``runs[2].initial_pose: ...``). Config files and inline
overrides are checked here (they apply to every cell); recordings and maps are not opened: a
missing or broken recording is one failed cell, not a failed batch.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from ..config import Config, from_dict, load_config
from ..errors import ConfigError

JOBS = ("localize", "ab", "diagnose")
TOP_KEYS = ("runs", "configs", "seeds", "jobs")
RUN_KEYS = ("name", "recording", "map", "gt", "initial_pose")
# a name becomes a folder: letters, digits and . _ - (not starting with a dot)
NAME_RE = re.compile(r"^[A-Za-z0-9_\-][A-Za-z0-9_.\-]*$")
RECORDING_SUFFIXES = (".bag", ".clf", ".gz", ".bz2", ".log", ".mcap", ".db3")


class ManifestError(ConfigError):
    """The manifest is unreadable or a key in it is invalid (the message names the key)."""


@dataclass(frozen=True)
class RunSpec:
    """One recording of the manifest (paths resolved against the manifest's folder)."""

    name: str
    recording: Path
    map: Path
    gt: Path | None = None
    initial_pose: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class ConfigSpec:
    """One named config: ``path`` (a config or nav2 params file) or inline ``overrides`` of
    the defaults; ``config`` is the checked Config before the seed is set."""

    name: str
    config: Config
    path: Path | None = None
    overrides: dict | None = None

    def with_seed(self, seed: int) -> Config:
        """The effective config of a cell: this one with ``particle_filter.random_seed``."""
        return self.config.replace(particle_filter={"random_seed": int(seed)})


@dataclass(frozen=True)
class Manifest:
    path: Path
    runs: tuple[RunSpec, ...]
    configs: tuple[ConfigSpec, ...]
    seeds: tuple[int, ...]
    jobs: tuple[str, ...]

    @property
    def n_cells(self) -> int:
        return len(self.runs) * len(self.configs) * len(self.seeds) * len(self.jobs)


def _fail(key: str, msg: str) -> ManifestError:
    return ManifestError(f"{key}: {msg}")


def _check_name(key: str, name) -> str:
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise _fail(key, f"{name!r} is not a usable name (letters, digits, '.', '_', '-'; it "
                    f"becomes a folder)")
    return name


def default_name(recording: str) -> str:
    """The run name from the recording's file name: ``lab/monday.bag`` -> ``monday``, a bag
    folder by its name, ``fr079.clf.gz`` -> ``fr079``."""
    name = Path(recording.rstrip("/")).name
    while True:
        stem, dot, suffix = name.rpartition(".")
        if dot and stem and f".{suffix.lower()}" in RECORDING_SUFFIXES:
            name = stem
        else:
            break
    name = re.sub(r"[^A-Za-z0-9_.\-]", "_", name).lstrip(".")
    return name or "run"


def _path(base: Path, key: str, value) -> Path:
    if not isinstance(value, str) or not value.strip():
        raise _fail(key, f"must be a path (a string), got {value!r}")
    p = Path(value).expanduser()
    return p if p.is_absolute() else base / p


def _pose(key: str, value) -> tuple[float, float, float]:
    ok = (isinstance(value, (list, tuple)) and len(value) == 3
          and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value))
    if not ok or not all(math.isfinite(float(v)) for v in value):
        raise _fail(key, f"must be [x, y, yaw] (three finite numbers: m, m, rad), got "
                    f"{value!r}")
    return tuple(float(v) for v in value)


def _runs(base: Path, value) -> tuple[RunSpec, ...]:
    if not isinstance(value, list) or not value:
        raise _fail("runs", "must be a non-empty list of {recording, map, ...} entries")
    runs: list[RunSpec] = []
    seen: dict[str, int] = {}
    for i, entry in enumerate(value):
        key = f"runs[{i}]"
        if not isinstance(entry, dict):
            raise _fail(key, f"must be a mapping with recording and map, got {entry!r}")
        unknown = sorted(set(entry) - set(RUN_KEYS))
        if unknown:
            raise _fail(f"{key}.{unknown[0]}", f"unknown key (valid: {', '.join(RUN_KEYS)})")
        for req in ("recording", "map"):
            if req not in entry:
                raise _fail(f"{key}.{req}", "missing (required)")
        recording = _path(base, f"{key}.recording", entry["recording"])
        map_path = _path(base, f"{key}.map", entry["map"])
        gt = _path(base, f"{key}.gt", entry["gt"]) if entry.get("gt") is not None else None
        pose = (_pose(f"{key}.initial_pose", entry["initial_pose"])
                if entry.get("initial_pose") is not None else None)
        if "name" in entry:
            name = _check_name(f"{key}.name", entry["name"])
        else:
            name = default_name(entry["recording"])
        if name in seen:
            raise _fail(f"{key}.name", f"'{name}' is already the name of runs[{seen[name]}]"
                        f"; give each run its own name")
        seen[name] = i
        runs.append(RunSpec(name, recording, map_path, gt, pose))
    return tuple(runs)


def _configs(base: Path, value) -> tuple[ConfigSpec, ...]:
    if value is None:
        return (ConfigSpec("default", Config(), None, {}),)
    if not isinstance(value, dict) or not value:
        raise _fail("configs", "must be a mapping of name -> inline overrides or a config "
                    "file path")
    out = []
    for name, spec in value.items():
        key = f"configs.{name}"
        _check_name(key, name)
        try:
            if isinstance(spec, str):
                path = _path(base, key, spec)
                if not path.is_file():
                    raise _fail(key, f"config file {path} not found")
                out.append(ConfigSpec(name, load_config(path), path, None))
            elif spec is None or isinstance(spec, dict):
                out.append(ConfigSpec(name, from_dict(spec or {}), None, dict(spec or {})))
            else:
                raise _fail(key, f"must be inline overrides (a mapping) or a config file path,"
                            f" got {spec!r}")
        except ManifestError:
            raise
        except ConfigError as e:
            raise _fail(key, str(e)) from None
    for c in out:  # a bad mirror section would fail every cell: say so now
        try:
            from mirror_pre import make_stage
        except ImportError:
            break
        try:
            make_stage(c.config.mirror)
        except ValueError as e:  # MirrorConfigError
            raise _fail(f"configs.{c.name}", f"mirror section: {e}") from None
    return tuple(out)


def _seeds(value) -> tuple[int, ...]:
    if value is None:
        return (0,)
    if isinstance(value, int) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or not value:
        raise _fail("seeds", f"must be a non-empty list of integers, got {value!r}")
    for i, s in enumerate(value):
        if not isinstance(s, int) or isinstance(s, bool) or s < 0:
            raise _fail(f"seeds[{i}]", f"must be an integer >= 0, got {s!r}")
    if len(set(value)) != len(value):
        raise _fail("seeds", f"lists a seed twice: {value}")
    return tuple(value)


def _jobs(value) -> tuple[str, ...]:
    if value is None:
        return ("localize",)
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value:
        raise _fail("jobs", f"must be a non-empty list out of {', '.join(JOBS)}")
    for i, j in enumerate(value):
        if j not in JOBS:
            raise _fail(f"jobs[{i}]", f"unknown job {j!r} (valid: {', '.join(JOBS)})")
    if len(set(value)) != len(value):
        raise _fail("jobs", f"lists a job twice: {value}")
    return tuple(value)


def parse_manifest(doc, path: str | Path) -> Manifest:
    """Check a loaded manifest mapping; ``path`` is the manifest file (relative paths in it
    are taken from its folder)."""
    path = Path(path)
    if not isinstance(doc, dict):
        raise ManifestError(f"{path}: a manifest must be a mapping with 'runs' (got "
                            f"{type(doc).__name__})")
    unknown = sorted(set(doc) - set(TOP_KEYS))
    if unknown:
        raise _fail(unknown[0], f"unknown key (valid: {', '.join(TOP_KEYS)})")
    if "runs" not in doc:
        raise _fail("runs", "missing (required)")
    base = path.resolve().parent
    return Manifest(path, _runs(base, doc["runs"]), _configs(base, doc.get("configs")),
                    _seeds(doc.get("seeds")), _jobs(doc.get("jobs")))


def load_manifest(path: str | Path) -> Manifest:
    """Read and check a manifest YAML file."""
    import yaml

    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as e:
        raise ManifestError(f"cannot read manifest {path}: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise ManifestError(f"manifest {path} is not valid YAML: "
                            f"{str(e).splitlines()[0]}") from None
    return parse_manifest(doc, path)
