"""mirrors.json: the tracked mirrors of a run, and the prior a run can start from.

Layout (what ``mcl localize`` writes as DIR/mirrors.json): a JSON list of objects, map frame,
metres / radians::

    [{"p1": [x, y], "p2": [x, y], "alpha": a, "rho": r, "cov": [[.., ..], [.., ..]],
      "confirmed": true, "n_scans": 120}, ...]

``alpha``/``rho`` are the line ``cos(alpha) x + sin(alpha) y = rho``; for tracked mirrors the
normal (cos alpha, sin alpha) points away from where the robot saw the mirror, i.e. toward
its phantom side (``mcl map clean`` uses that). ``cov`` is the 2x2 covariance of (alpha,
rho).

Reading also accepts ``{"mirrors": [...]}`` (e.g. a simulator's truth.json) and items with
only ``p1`` and ``p2`` (alpha / rho are then computed, cov taken from the options). Every
problem is a :class:`MirrorConfigError` naming the file and what is wrong.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from .geometry import line_from_points, wrap
from .options import MirrorConfigError


@dataclass(frozen=True)
class MirrorSpec:
    p1: tuple[float, float]
    p2: tuple[float, float]
    alpha: float
    rho: float
    cov: tuple[tuple[float, float], tuple[float, float]] | None
    confirmed: bool = True
    n_scans: int = 0

    def to_dict(self) -> dict:
        return {"p1": list(self.p1), "p2": list(self.p2), "alpha": self.alpha, "rho": self.rho,
                "cov": [list(r) for r in self.cov] if self.cov is not None else None,
                "confirmed": self.confirmed, "n_scans": self.n_scans}


def _point(v, where: str) -> tuple[float, float]:
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)
            or not all(math.isfinite(c) for c in v)):
        raise ValueError(f"{where} must be [x, y] with two finite numbers, got {v!r}")
    return float(v[0]), float(v[1])


def parse_mirrors(doc, source: str = "<mirrors>") -> list[MirrorSpec]:
    """Validate a parsed mirrors document (list or {"mirrors": list})."""
    if isinstance(doc, dict):
        if "mirrors" not in doc:
            raise MirrorConfigError(f"mirrors file {source}: expected a list of mirrors or an "
                                    f"object with a 'mirrors' list, got keys "
                                    f"{sorted(map(str, doc))}")
        doc = doc["mirrors"]
    if not isinstance(doc, list):
        raise MirrorConfigError(f"mirrors file {source}: expected a list of mirrors, got "
                                f"{type(doc).__name__}")
    out = []
    for k, item in enumerate(doc):
        where = f"mirror {k}"
        try:
            if isinstance(item, (list, tuple)) and len(item) == 4:
                item = {"p1": list(item[:2]), "p2": list(item[2:])}
            if not isinstance(item, dict):
                raise ValueError(f"{where} must be an object with p1 and p2, got "
                                 f"{type(item).__name__}")
            for key in ("p1", "p2"):
                if key not in item:
                    raise ValueError(f"{where} has no '{key}'")
            p1 = _point(item["p1"], f"{where} p1")
            p2 = _point(item["p2"], f"{where} p2")
            if math.hypot(p2[0] - p1[0], p2[1] - p1[1]) < 1e-6:
                raise ValueError(f"{where}: p1 and p2 coincide ({p1})")
            alpha, rho = line_from_points(*p1, *p2)
            if item.get("alpha") is not None or item.get("rho") is not None:
                a, r = item.get("alpha"), item.get("rho")
                if not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                           and math.isfinite(v) for v in (a, r)):
                    raise ValueError(f"{where}: alpha and rho must be finite numbers")
                # the stored line must be the line through p1 and p2 (either orientation)
                for p in (p1, p2):
                    if abs(math.cos(a) * p[0] + math.sin(a) * p[1] - r) > 0.05:
                        raise ValueError(f"{where}: p1/p2 do not lie on the line alpha={a}, "
                                         f"rho={r}")
                alpha, rho = wrap(float(a)), float(r)
            cov = item.get("cov")
            if cov is not None:
                if (not isinstance(cov, (list, tuple)) or len(cov) != 2
                        or not all(isinstance(row, (list, tuple)) and len(row) == 2
                                   for row in cov)):
                    raise ValueError(f"{where}: cov must be a 2x2 list, got {cov!r}")
                c = [[float(v) for v in row] for row in cov]
                if not all(math.isfinite(v) for row in c for v in row):
                    raise ValueError(f"{where}: cov has non-finite entries")
                if (c[0][0] <= 0 or c[1][1] <= 0 or abs(c[0][1] - c[1][0]) > 1e-9 *
                        max(1.0, abs(c[0][1])) or c[0][0] * c[1][1] - c[0][1] ** 2 < 0):
                    raise ValueError(f"{where}: cov is not a symmetric positive definite "
                                     f"matrix: {c}")
                cov = ((c[0][0], c[0][1]), (c[1][0], c[1][1]))
            confirmed = item.get("confirmed", True)
            if not isinstance(confirmed, bool):
                raise ValueError(f"{where}: confirmed must be true or false")
            n_scans = item.get("n_scans", 0)
            if not isinstance(n_scans, int) or isinstance(n_scans, bool) or n_scans < 0:
                raise ValueError(f"{where}: n_scans must be an integer >= 0")
        except (TypeError, ValueError) as e:
            if isinstance(e, MirrorConfigError):
                raise
            raise MirrorConfigError(f"mirrors file {source}: {e}") from None
        out.append(MirrorSpec(p1, p2, alpha, rho, cov, confirmed, n_scans))
    return out


def load_mirrors(path: str | Path, confirmed_only: bool = False) -> list[MirrorSpec]:
    """Read and validate a mirrors.json (see the module docstring)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise MirrorConfigError(f"mirrors file {p}: cannot read it ({e.strerror or e})") \
            from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise MirrorConfigError(f"mirrors file {p}: not valid JSON ({e.msg} at line "
                                f"{e.lineno}, column {e.colno})") from None
    mirrors = parse_mirrors(doc, str(p))
    return [m for m in mirrors if m.confirmed] if confirmed_only else mirrors


def save_mirrors(mirrors: list, path: str | Path) -> Path:
    """Write mirrors (MirrorSpec or dicts as in the layout above) as JSON."""
    rows = [m.to_dict() if isinstance(m, MirrorSpec) else dict(m) for m in mirrors]
    p = Path(path)
    p.write_text(json.dumps(rows, indent=2, allow_nan=False))
    return p
