"""The switchable sensor effects of a scene (``effects:``; models in :mod:`mcl.sim`): their
specifications, the parsing of an effects section or profile (:func:`apply_effects`, ``mcl
simulate --effects``) and the motion of unmapped objects."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import ConfigError
from .schema import make_spec, plain, tuples


@dataclass(frozen=True)
class RangeBias:
    scale: float = 1.0
    offset_m: float = 0.0

    def __post_init__(self) -> None:
        if not self.scale > 0:
            raise ConfigError("effects.range_bias.scale must be > 0")


@dataclass(frozen=True)
class MountOffset:
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class Latency:
    delay_s: float = 0.0


@dataclass(frozen=True)
class MotionDistortion:
    scan_time_s: float | None = None  # None: 1 / sensor.rate_hz
    stamp_beam: str = "first"

    def __post_init__(self) -> None:
        if self.stamp_beam not in ("first", "last", "middle"):
            raise ConfigError("effects.motion_distortion.stamp_beam must be first, last or "
                              "middle")
        if self.scan_time_s is not None and not self.scan_time_s > 0:
            raise ConfigError("effects.motion_distortion.scan_time_s must be > 0")


@dataclass(frozen=True)
class RayDrop:
    incidence_deg: float = 75.0
    width_deg: float = 5.0
    segments: tuple = ()  # ((x1, y1, x2, y2), ...) surfaces that return nothing
    tolerance_m: float = 0.05

    def __post_init__(self) -> None:
        if not self.width_deg > 0 or self.tolerance_m < 0:
            raise ConfigError("effects.raydrop: width_deg must be > 0, tolerance_m >= 0")
        if any(len(s) != 4 for s in self.segments):
            raise ConfigError("effects.raydrop.segments: each is [x1, y1, x2, y2]")

    def drop_probability(self, incidence_rad: np.ndarray) -> np.ndarray:
        """P(no return) at the incidence (rad) of the returning surface; NaN -> 0."""
        x = (np.degrees(np.asarray(incidence_rad, dtype=np.float64)) - self.incidence_deg)
        with np.errstate(over="ignore", invalid="ignore"):
            p = 1.0 / (1.0 + np.exp(-x / self.width_deg))
        return np.nan_to_num(p, nan=0.0)


@dataclass(frozen=True)
class MixedPixels:
    beam_width_rad: float = 0.005
    sub_rays: int = 9
    edge_tol_m: float = 0.1

    def __post_init__(self) -> None:
        if not self.beam_width_rad > 0 or self.sub_rays < 3 or self.edge_tol_m < 0:
            raise ConfigError("effects.mixed_pixels: beam_width_rad > 0, sub_rays >= 3, "
                              "edge_tol_m >= 0")


@dataclass(frozen=True)
class Person:
    path: tuple = ()  # ((x, y), ...): walked back and forth
    position: tuple | None = None  # standing
    radius: float = 0.25
    speed: float | None = None  # default: unmapped_objects.speed

    def __post_init__(self) -> None:
        if (len(self.path) >= 2) == (self.position is not None):
            raise ConfigError("effects.unmapped_objects.people: each needs either a path "
                              "(>= 2 points) or a position")
        if not self.radius > 0:
            raise ConfigError("effects.unmapped_objects.people: radius must be > 0")


@dataclass(frozen=True)
class UnmappedObjects:
    short_weight: float = 0.0
    short_rate: float = 0.5  # 1/m
    where: tuple = ()  # ((x, y, radius), ...)
    people: tuple = ()  # Person
    persistent: bool = True
    wander_m: float = 1.0
    speed: float = 0.8

    def __post_init__(self) -> None:
        if not 0.0 <= self.short_weight <= 1.0 or not self.short_rate > 0:
            raise ConfigError("effects.unmapped_objects: short_weight in [0, 1], "
                              "short_rate > 0")
        if any(len(w) != 3 or not w[2] > 0 for w in self.where):
            raise ConfigError("effects.unmapped_objects.where: each is [x, y, radius > 0]")
        if self.wander_m < 0 or self.speed < 0:
            raise ConfigError("effects.unmapped_objects: wander_m and speed must be >= 0")


@dataclass(frozen=True)
class MirrorEffect:
    """Mirror segments the scene lacks (``effects.mirror``), added to the world as mirrors."""

    segments: tuple = ()  # ((x1, y1, x2, y2), ...) map frame

    def __post_init__(self) -> None:
        if any(len(s) != 4 for s in self.segments):
            raise ConfigError("effects.mirror.segments: each is [x1, y1, x2, y2]")


@dataclass(frozen=True)
class GlassEffect:
    """Glass panes the scene lacks (``effects.glass``); ``transmission``: one probability
    for all panes or one per pane."""

    segments: tuple = ()  # ((x1, y1, x2, y2), ...) map frame
    transmission: tuple | float = 0.7

    def __post_init__(self) -> None:
        if any(len(s) != 4 for s in self.segments):
            raise ConfigError("effects.glass.segments: each is [x1, y1, x2, y2]")
        t = self.transmissions()
        if len(t) != len(self.segments) or not all(0.0 <= v <= 1.0 for v in t):
            raise ConfigError("effects.glass.transmission: a number in [0, 1] or one per "
                              "segment")

    def transmissions(self) -> tuple:
        t = self.transmission
        if isinstance(t, (int, float)) and not isinstance(t, bool):
            return (float(t),) * len(self.segments)
        try:
            return tuple(float(v) for v in t)
        except (TypeError, ValueError):
            raise ConfigError(f"effects.glass.transmission: expected a number or a list of "
                              f"numbers, got {t!r}") from None


@dataclass(frozen=True)
class Noise:
    sigma_m: float = 0.01

    def __post_init__(self) -> None:
        if self.sigma_m < 0:
            raise ConfigError("effects.noise.sigma_m must be >= 0")


EFFECT_TYPES = {"range_bias": RangeBias, "mount_offset": MountOffset, "latency": Latency,
                "motion_distortion": MotionDistortion, "raydrop": RayDrop,
                "mixed_pixels": MixedPixels, "unmapped_objects": UnmappedObjects,
                "noise": Noise, "mirror": MirrorEffect, "glass": GlassEffect}


@dataclass(frozen=True)
class EffectsSpec:
    """Switchable sensor effects; None = off (see the module docstring for the models)."""

    range_bias: RangeBias | None = None
    mount_offset: MountOffset | None = None
    latency: Latency | None = None
    motion_distortion: MotionDistortion | None = None
    raydrop: RayDrop | None = None
    mixed_pixels: MixedPixels | None = None
    unmapped_objects: UnmappedObjects | None = None
    noise: Noise | None = None
    mirror: MirrorEffect | None = None
    glass: GlassEffect | None = None

    def enabled(self) -> dict:
        """{effect name: its parameters} of the effects that are on (JSON-ready)."""
        out = {}
        for name in EFFECT_TYPES:
            v = getattr(self, name)
            if v is not None:
                out[name] = plain(asdict(v))
        return out


def _parse_effect(name: str, vals) -> object | None:
    if vals is None:
        vals = {}
    if not isinstance(vals, dict):
        raise ConfigError(f"effects.{name} must be a mapping of its parameters")
    vals = {k: v for k, v in vals.items()
            if k != "note" and not str(k).endswith(("_std", "_stderr"))}
    if not vals.pop("enabled", True):
        return None
    vals = {k: tuples(v) for k, v in vals.items()}
    if name == "unmapped_objects" and "people" in vals:
        people = []
        for i, p in enumerate(vals["people"]):
            if not isinstance(p, dict):
                raise ConfigError(f"effects.unmapped_objects.people[{i}]: a mapping with "
                                  f"path or position, radius")
            people.append(make_spec(Person, p, f"effects.unmapped_objects.people[{i}]"))
        vals["people"] = tuple(people)
    return make_spec(EFFECT_TYPES[name], vals, f"effects.{name}")


def parse_effects(doc: dict | None) -> EffectsSpec:
    """EffectsSpec from an ``effects:`` mapping {name: {parameters}}; unknown names are an
    error that lists the choices."""
    doc = doc or {}
    if not isinstance(doc, dict):
        raise ConfigError("effects must be a mapping {effect name: parameters}")
    bad = sorted(set(doc) - set(EFFECT_TYPES))
    if bad:
        raise ConfigError(f"unknown effect(s) {', '.join(bad)} "
                          f"(choices: {', '.join(EFFECT_TYPES)})")
    return EffectsSpec(**{k: _parse_effect(k, v) for k, v in doc.items()})



# -- unmapped objects -----------------------------------------------------------------------
def _ping_pong(path: np.ndarray, s: float) -> np.ndarray:
    seg = np.hypot(*np.diff(path, axis=0).T)
    total = float(seg.sum())
    if total <= 0:
        return path[0]
    s = s % (2.0 * total)
    if s > total:
        s = 2.0 * total - s
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    return np.array([np.interp(s, cum, path[:, 0]), np.interp(s, cum, path[:, 1])])


class ObjectMotion:
    """Positions of the unmapped circles over time (map frame, metres)."""

    def __init__(self, spec: UnmappedObjects, rng: np.random.Generator) -> None:
        self.spec = spec
        self.where = np.asarray(spec.where, dtype=np.float64).reshape(-1, 3)
        self.phase = rng.uniform(0.0, 2.0 * math.pi, len(self.where)) \
            if not spec.persistent and len(self.where) else np.zeros(len(self.where))

    def circles(self, t: float) -> np.ndarray:
        spec = self.spec
        out = self.where.copy()
        if not spec.persistent and spec.wander_m > 0 and len(out):
            a = self.phase + spec.speed * t / spec.wander_m
            out[:, 0] += spec.wander_m * np.cos(a)
            out[:, 1] += spec.wander_m * np.sin(a)
        rows = [out]
        for p in spec.people:
            if p.position is not None:
                xy = np.asarray(p.position, dtype=np.float64)
            else:
                path = np.asarray(p.path, dtype=np.float64)
                speed = spec.speed if p.speed is None else p.speed
                xy = path[0] if spec.persistent else _ping_pong(path, speed * t)
            rows.append(np.array([[xy[0], xy[1], p.radius]]))
        return np.concatenate(rows, axis=0)
