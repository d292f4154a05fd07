"""The scene schema's parsing rules, shared by the scene and the effects sections: numbers
must be YAML numbers, unknown keys are errors that list the valid ones."""

from __future__ import annotations

from ..errors import ConfigError


def plain(v):
    """Tuples to lists, recursively (JSON / YAML friendly)."""
    if isinstance(v, dict):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    return v


def tuples(v):
    if isinstance(v, list):
        return tuple(tuples(x) for x in v)
    return v


def section(doc: dict, name: str) -> dict:
    vals = doc.get(name) or {}
    if not isinstance(vals, dict):
        raise ConfigError(f"scene section '{name}' must be a mapping")
    return vals


def _coerce(name: str, kind: str, v, where: str):
    """Numbers must be YAML numbers (ints where the field is an int), flags booleans."""
    if v is None and kind.endswith("| None"):
        return v
    base = kind.split("|")[0].strip()
    if base in ("float", "int"):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"{where}: {name} must be a number, got {v!r}")
        if base == "int":
            if not float(v).is_integer():
                raise ConfigError(f"{where}: {name} must be an integer, got {v!r}")
            return int(v)
        return float(v)
    if base == "bool" and not isinstance(v, bool):
        raise ConfigError(f"{where}: {name} must be true or false, got {v!r}")
    return v


def make_spec(cls, vals: dict, where: str, also_valid: tuple = ()):
    fields = cls.__dataclass_fields__
    bad = sorted(set(vals) - set(fields))
    if bad:
        raise ConfigError(f"unknown key(s) {', '.join(bad)} in {where} "
                          f"(valid: {', '.join(sorted([*fields, *also_valid]))})")
    vals = {k: _coerce(k, str(fields[k].type), v, where) for k, v in vals.items()}
    try:
        return cls(**vals)
    except TypeError as e:
        raise ConfigError(f"{where}: {e}") from None


def point(v, where: str) -> tuple:
    try:
        x, y = (float(c) for c in v)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: a point is [x, y], got {v!r}") from None
    return (x, y)


def numbers(v, where: str) -> list[float]:
    try:
        return [float(c) for c in v]
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected a list of numbers, got {v!r}") from None
