"""The cells of a batch (run x config x seed x job), their output folders and content keys.

A cell writes exactly what the single command writes into ``DIR/<name>/<config>/seed<seed>/
<job>/``. The batch's own bookkeeping lives apart in ``DIR/.batch/``: per cell a record
``DIR/.batch/<name>/<config>/seed<seed>/<job>.json`` with the cell's key and its results row,
written when the cell has finished, and ``digests.json`` (file digests by path, size and
modification time, so a rerun does not hash unchanged recordings again).

A cell's key is a SHA-256 over what decides its outputs: the job, the content of the
recording (every file of a bag folder), of the map (YAML and image), of the ground truth and
of a ``mirror.known_mirrors`` file, the initial pose, the effective config (seed included) and
the mcl version. Paths are not part of it: moving the data does not rerun the batch, changing
a byte of it or of the config does. A rerun skips a cell whose record has the same key, says
ok, and whose output files are all there and readable (:meth:`CellStore.complete`).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from ..config import Config
from .manifest import Manifest, RunSpec

# what each job leaves in its folder when it has finished (the JSON ones are parsed)
OUTPUTS = {
    "localize": ("summary.json", "trajectory.tum", "config.yaml"),
    "ab": ("ab.json", "report.md", "with_mirror/summary.json", "without_mirror/summary.json"),
    "diagnose": ("diagnosis.json", "report.md", "profile.yaml"),
}
STATE_DIR = ".batch"


@dataclass(frozen=True)
class Cell:
    run: RunSpec
    config_name: str
    seed: int
    job: str
    config: Config  # effective (seed set)
    config_path: Path | None  # the config file it came from, if any

    @property
    def rel(self) -> Path:
        """The output folder relative to the batch folder."""
        return Path(self.run.name) / self.config_name / f"seed{self.seed}" / self.job

    @property
    def id(self) -> str:
        return f"{self.run.name}/{self.config_name}/seed{self.seed}/{self.job}"

    def payload(self, out_dir: Path) -> dict:
        """What the worker needs, as plain data (see mcl.jobs.batch.run_cell)."""
        r = self.run
        return {"id": self.id, "job": self.job, "recording": str(r.recording),
                "map": str(r.map), "gt": str(r.gt) if r.gt is not None else None,
                "initial_pose": list(r.initial_pose) if r.initial_pose is not None else None,
                "config": self.config.to_dict(),
                "config_path": str(self.config_path) if self.config_path else None,
                "out_dir": str(Path(out_dir) / self.rel),
                "name": r.name, "config_name": self.config_name, "seed": self.seed}


def expand(manifest: Manifest) -> list[Cell]:
    """All cells, in manifest order: runs, then configs, seeds, jobs."""
    return [Cell(run, c.name, seed, job, c.with_seed(seed), c.path)
            for run in manifest.runs for c in manifest.configs for seed in manifest.seeds
            for job in manifest.jobs]


class Digests:
    """SHA-256 of files and folders, cached by (path, size, mtime) in a JSON file."""

    def __init__(self, cache_file: Path | None = None) -> None:
        self.cache_file = cache_file
        self.cache: dict[str, list] = {}
        if cache_file is not None and cache_file.is_file():
            try:
                self.cache = json.loads(cache_file.read_text())
            except (OSError, ValueError):
                self.cache = {}

    def _file(self, p: Path) -> str:
        st = p.stat()
        k = str(p.resolve())
        hit = self.cache.get(k)
        if hit and hit[0] == st.st_size and hit[1] == st.st_mtime_ns:
            return hit[2]
        h = hashlib.sha256()
        with open(p, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        d = h.hexdigest()
        self.cache[k] = [st.st_size, st.st_mtime_ns, d]
        return d

    def of(self, path: Path | str | None) -> str | None:
        """The digest of a file, or of a folder's files (names and contents); ``"missing"``
        or ``"unreadable"`` when it cannot be read (the cell then fails on its own)."""
        if path is None:
            return None
        p = Path(path)
        try:
            if p.is_dir():
                h = hashlib.sha256()
                for f in sorted(q for q in p.rglob("*") if q.is_file()):
                    h.update(str(f.relative_to(p)).encode() + b"\0")
                    h.update(self._file(f).encode())
                return h.hexdigest()
            if not p.exists():
                return "missing"
            return self._file(p)
        except OSError:
            return "unreadable"

    def of_map(self, path: Path) -> str | None:
        """The map YAML and the image it names."""
        own = self.of(path)
        image = None
        try:
            import yaml

            doc = yaml.safe_load(Path(path).read_text())
            if isinstance(doc, dict) and isinstance(doc.get("image"), str):
                img = Path(doc["image"])
                image = self.of(img if img.is_absolute() else Path(path).parent / img)
        except (OSError, ValueError, yaml.YAMLError):
            pass
        return f"{own}+{image}"

    def save(self) -> None:
        if self.cache_file is None:
            return
        self.cache_file.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.cache_file.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.cache))
        os.replace(tmp, self.cache_file)


def cell_key(cell: Cell, digests: Digests) -> str:
    from .. import __version__

    r = cell.run
    known = cell.config.mirror.get("known_mirrors")
    doc = {"mcl": __version__, "job": cell.job, "recording": digests.of(r.recording),
           "map": digests.of_map(r.map), "gt": digests.of(r.gt),
           "initial_pose": list(r.initial_pose) if r.initial_pose is not None else None,
           "config": cell.config.to_dict(),
           "known_mirrors": digests.of(known) if isinstance(known, str) else None}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


class CellStore:
    """The per-cell records in ``DIR/.batch/`` (see the module docstring)."""

    def __init__(self, out_dir: Path) -> None:
        self.out = Path(out_dir)
        self.state = self.out / STATE_DIR

    def _record(self, cell: Cell) -> Path:
        return self.state / cell.rel.parent / f"{cell.job}.json"

    def complete(self, cell: Cell, key: str) -> dict | None:
        """The recorded row of a finished ok cell with this key whose outputs are all
        there, else None."""
        try:
            rec = json.loads(self._record(cell).read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(rec, dict) or rec.get("key") != key:
            return None
        row = rec.get("row")
        if not isinstance(row, dict) or row.get("status") != "ok":
            return None
        folder = self.out / cell.rel
        for name in OUTPUTS[cell.job]:
            f = folder / name
            if not f.is_file() or f.stat().st_size == 0:
                return None
            if name.endswith(".json"):
                try:
                    json.loads(f.read_text())
                except (OSError, ValueError):
                    return None
        return row

    def forget(self, cell: Cell) -> None:
        """Drop a cell's record (before it is run again)."""
        try:
            self._record(cell).unlink()
        except FileNotFoundError:
            pass

    def record(self, cell: Cell, key: str, row: dict) -> None:
        from ..jsonutil import jsonable

        f = self._record(cell)
        f.parent.mkdir(parents=True, exist_ok=True)
        tmp = f.with_suffix(".tmp")
        tmp.write_text(json.dumps(jsonable({"key": key, "row": row}), indent=1,
                                  allow_nan=False))
        os.replace(tmp, f)
