"""Numba's on-disk cache checks a kernel's own source file, not the modules it calls: after a
change to a callee in another file (a ``git pull``, an edit), a caller's cached machine code
still runs the old callee. :func:`drop_stale` closes that gap per package: it hashes the
package's numba modules and, when the hash differs from the one its cache was written with,
deletes the package's numba cache files (``*.nbi`` / ``*.nbc``) so they are compiled afresh.

Called when ``mcl`` is imported, for ``mcl`` and for ``mirror_pre`` (found, not imported:
``mirror_pre`` imports nothing of ``mcl``, so on its own it is not checked); a few ms.
``MCL_KEEP_JIT_CACHE=1`` skips it. Cache folders handled: ``__pycache__`` beside the sources
and, with ``NUMBA_CACHE_DIR`` set, numba's mirror of the source folders under it.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

STAMP = "numba-sources.sha1"


def _digest(py_files: list[Path], root: Path) -> str:
    h = hashlib.sha1()
    for p in py_files:
        data = p.read_bytes()
        if b"numba" in data:
            h.update(str(p.relative_to(root)).encode() + b"\0" + data + b"\0")
    return h.hexdigest()


def cache_dirs(package_dir: Path) -> list[Path]:
    """The folders numba may keep this package's cache files in (existing or not)."""
    src_dirs = sorted({p.parent for p in package_dir.rglob("*.py")})
    out = [d / "__pycache__" for d in src_dirs]
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        out += [Path(user) / Path(*d.resolve().parts[1:]) for d in src_dirs]
    return out


def drop_stale(package_dir: str | Path) -> int:
    """Delete ``package_dir``'s numba cache files if its numba sources changed since they
    were written; returns how many were deleted. Never raises: a cache it cannot read or
    write is left to numba."""
    if os.environ.get("MCL_KEEP_JIT_CACHE"):
        return 0
    try:
        root = Path(package_dir).resolve()
        digest = _digest(sorted(root.rglob("*.py")), root)
        stamp = root / "__pycache__" / STAMP
        if stamp.is_file() and stamp.read_text().strip() == digest:
            return 0
        n = 0
        for d in cache_dirs(root):
            if d.is_dir():
                for f in [*d.glob("*.nbi"), *d.glob("*.nbc")]:
                    f.unlink(missing_ok=True)
                    n += 1
        stamp.parent.mkdir(exist_ok=True)
        tmp = stamp.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(digest + "\n")
        os.replace(tmp, stamp)
        return n
    except OSError:
        return 0


def drop_stale_of(package: str) -> int:
    """:func:`drop_stale` for an installed top-level package, found without importing it."""
    import importlib.util

    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        return 0
    if spec is None or not spec.origin:
        return 0
    return drop_stale(Path(spec.origin).parent)
