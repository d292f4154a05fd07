"""Effects injected into a REAL recording: everything else stays as recorded (range noise,
people, clutter, odometry, stamps); only the effect's beams change.

* :func:`inject_mirror`: a straight mapped wall segment becomes a mirror. For every scan, at
  the scan's reference pose (``poses``: per-scan base poses in the map frame, or a
  :class:`mcl.trajectory.Trajectory` interpolated at the scan stamps), each beam whose ray
  crosses the segment and whose measured range says it returned from that wall (``|z - t| <=
  hit_tol_m``, t the distance to the segment along the ray) is re-ranged as a mirror would: the
  ray is reflected at the segment (r = d - 2 (d.n) n) and cast on through the real map (the
  map built from the log; cells within ``carve_m`` of the segment are cleared so the reflected
  ray leaves the wall, as the simulator carves its mirrors), with the simulator's physics
  (:class:`mcl.sim.SimWorld`: the grid caster, bit-identical to the filter's map). The new
  range is ``z + L``: the measured range to the wall (its real noise and the reference pose's
  error kept) plus the reflected leg L. A total path >= the scan's range_max is no return,
  written as the recording writes its own no-return beams (:func:`no_return_value`). Beams
  meeting the mirror below ``normal_return_deg`` of incidence keep their measured range (a
  mirror returns its own surface there, as in the simulator), and are reported as
  ``surface``. Beams the wall's return did not explain (a person in front of it: z < t -
  tol; a beam through an open door: z > t + tol; no return) are kept as measured.
  Limitations: the image is of the static map only (people in the reflected half-space are not
  mirrored); the reference poses' error (a few cm for GMapping's) enters the image's geometry.
* :func:`inject_range_bias`: ``z' = scale * z + bias_m`` for every valid return (the
  simulator's ``range_bias`` effect on real data); a result >= range_max becomes no return,
  one below range_min stays as it is (invalid for the filter, as the sensor would write it).
* :func:`inject_yaw_offset`: the laser mounted rotated by ``yaw_rad`` (counter-clockwise, seen
  from above, about the laser's z) against the declared mount. Such a scanner still writes its
  own bearings ``b_k = angle_min + k * increment``, but beam k looks along ``b_k + yaw`` in the
  declared laser frame; the recorded scan measured the direction b at bearing b, so the
  injected beam k gets the recorded range at bearing ``b_k + yaw`` (angle_min, the increment
  and the beam count unchanged). Exactly: the source index is ``s = k + yaw / increment``
  (for an upside-down scanner the declared bearings turn clockwise, so ``s = k - yaw /
  increment``); a whole-beam s takes that beam's range; otherwise the two neighbours are
  interpolated linearly when both return and differ by at most ``edge_tol_m`` (a surface),
  else the nearer one's range is taken (no mixed pixel invented across a depth edge). A
  source outside the recorded field of view wraps round for a full-circle scanner and is no
  return otherwise (the rotated sensor sees something there we have no record of).
  No re-cast is needed: the rotation moves which direction each beam samples, not what the
  world returns along a direction.

All three return ``(InjectedRecording, truth)``: the recording yields the same frames
(indices, stamps, odometry) with the new scans; ``truth`` says what was done (the
parameters and, for the mirror, the per-beam masks).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ConfigError
from ..maps import OccupancyMap
from ..recording import Frame, Recording
from ..trajectory import Trajectory
from ..types import Scan
from .scene import Segment, WorldSpec
from .world import SimWorld

__all__ = ["InjectedRecording", "MirrorTruth", "inject_mirror", "inject_range_bias",
           "inject_yaw_offset", "fit_wall_segment", "laser_origins", "no_return_value",
           "scan_poses"]


class InjectedRecording(Recording):
    """A recording held in memory: the source's frames with injected scans; the source's
    path, format, mount, topic and stats are copied."""

    def __init__(self, frames: list[Frame], like: Recording, note: str = "") -> None:
        super().__init__()
        self._frames = list(frames)
        self.path = like.path
        self.source = like.source
        self.laser_mount = like.laser_mount
        self.scan_topic = like.scan_topic
        self.has_odometry = like.has_odometry
        self.n_scans_hint = len(self._frames)
        self.stats = replace(like.stats, notes=list(like.stats.notes) + ([note] if note else []))

    def frames(self) -> Iterator[Frame]:
        yield from self._frames

    def __len__(self) -> int:
        return len(self._frames)

    @property
    def scans(self) -> list[Scan]:
        return [f.scan for f in self._frames]


@dataclass(frozen=True)
class MirrorTruth:
    """What :func:`inject_mirror` did. ``segment`` (x1, y1, x2, y2) map frame; per scan
    (rows as the recording yields them): ``rerange`` (scans, beams) beams re-ranged as
    mirror images, ``surface`` beams that met the mirror near normal incidence (kept: the
    mirror's own surface), ``no_return`` re-ranged beams whose path exceeded range_max;
    ``posed`` scans that had a reference pose (the others are untouched)."""

    segment: tuple
    rerange: np.ndarray
    surface: np.ndarray
    no_return: np.ndarray
    posed: np.ndarray
    params: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        x1, y1, x2, y2 = self.segment
        return {"mirrors": [{"p1": [x1, y1], "p2": [x2, y2]}],
                "rerange_beams": int(self.rerange.sum()),
                "scans_with_rerange": int(self.rerange.any(axis=1).sum()),
                "surface_beams": int(self.surface.sum()),
                "no_return_beams": int(self.no_return.sum()),
                "scans": int(self.posed.size), "posed_scans": int(self.posed.sum()),
                **self.params}


def _frames(recording: Recording | Iterable[Frame]) -> tuple[list[Frame], Recording]:
    if isinstance(recording, Recording):
        return list(recording.frames()), recording
    frames = list(recording)
    return frames, Recording()


def no_return_value(scans: Iterable[Scan]) -> float:
    """The value a recording writes for a beam without return: the most frequent invalid
    value (non-finite, >= range_max or < range_min) in its scans; +inf (REP 117) if none."""
    counts: dict = {}
    for s in scans:
        r = s.ranges
        bad = ~np.isfinite(r) | (r >= s.range_max) | (r < s.range_min)
        if not bad.any():
            continue
        vals, n = np.unique(np.where(np.isnan(r[bad]), np.float32(np.nan), r[bad]),
                            return_counts=True, equal_nan=True)
        for v, c in zip(vals.tolist(), n.tolist()):
            key = "nan" if v != v else v
            counts[key] = counts.get(key, 0) + c
    if not counts:
        return math.inf
    best = max(counts, key=counts.get)
    return math.nan if best == "nan" else float(best)


def scan_poses(frames: list[Frame], poses, max_gap_s: float = 0.5) -> np.ndarray:
    """Per-scan base poses (n, 3) in the map frame: an (n, 3) array as given, or a
    Trajectory interpolated at the scan stamps (NaN rows outside its span or where the
    nearest trajectory pose is more than ``max_gap_s`` away)."""
    stamps = np.array([f.scan.stamp for f in frames], dtype=np.float64)
    if isinstance(poses, Trajectory):
        out = poses.interpolate(stamps).reshape(-1, 3)
        if len(poses):
            i = np.clip(np.searchsorted(poses.stamps, stamps), 1, len(poses) - 1) \
                if len(poses) > 1 else np.zeros(len(stamps), dtype=np.int64)
            gap = np.minimum(np.abs(poses.stamps[i] - stamps),
                             np.abs(poses.stamps[np.maximum(i - 1, 0)] - stamps))
            out[gap > max_gap_s] = np.nan
        return out
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape != (len(frames), 3):
        raise ConfigError(f"poses must be a Trajectory or an array of shape ({len(frames)}, 3) "
                          f"(one base pose per scan), got shape {p.shape}")
    return p


def laser_origins(poses: np.ndarray, mount) -> tuple[np.ndarray, np.ndarray]:
    """Laser positions (n, 2) and laser yaws (n,) in the map frame for base poses (n, 3)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    xy = np.stack([poses[:, 0] + c * mount.x - s * mount.y,
                   poses[:, 1] + s * mount.x + c * mount.y], axis=1)
    return xy, poses[:, 2] + mount.yaw


def _beam_angles(scan: Scan, mount, laser_yaw: float) -> np.ndarray:
    b = scan.bearings().astype(np.float64)
    return laser_yaw - b if mount.upside_down else laser_yaw + b


def _segment_hits(o: np.ndarray, ang: np.ndarray, a: np.ndarray, b: np.ndarray
                  ) -> np.ndarray:
    """Distance along each ray (from o (2,), angles (m,)) to the segment a-b; inf if none."""
    d = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    e = b - a
    den = d[:, 0] * e[1] - d[:, 1] * e[0]
    w = a - o
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[0] * e[1] - w[1] * e[0]) / den
        v = (w[0] * d[:, 1] - w[1] * d[:, 0]) / den
    ok = (np.abs(den) > 1e-12) & (t > 1e-9) & (v >= 0.0) & (v <= 1.0)
    return np.where(ok, t, np.inf)


def inject_mirror(recording: Recording | Iterable[Frame], grid_map: OccupancyMap, poses,
                  segment, hit_tol_m: float = 0.3, carve_m: float = 0.15,
                  normal_return_deg: float = 2.0, max_gap_s: float = 0.5
                  ) -> tuple[InjectedRecording, MirrorTruth]:
    """Make the wall ``segment`` (x1, y1, x2, y2; map frame, on the wall's face) a mirror in
    a real recording (see the module docstring for exactly what is done).

    ``grid_map``: the map the images are cast in (the map built from the log); ``poses``: one
    base pose per scan ((n, 3) array) or a Trajectory (interpolated; scans without a pose are
    left as recorded). Returns the new recording and a :class:`MirrorTruth`.
    """
    seg = tuple(float(v) for v in np.asarray(segment, dtype=np.float64).reshape(-1))
    if len(seg) != 4 or not all(math.isfinite(v) for v in seg):
        raise ConfigError(f"segment must be 4 finite numbers x1, y1, x2, y2, got {segment!r}")
    if math.dist(seg[:2], seg[2:]) < 2 * grid_map.resolution:
        raise ConfigError(f"segment {seg} is shorter than two map cells")
    if not hit_tol_m > 0 or carve_m < 0 or not 0.0 <= normal_return_deg < 90.0:
        raise ConfigError("inject_mirror: hit_tol_m > 0, carve_m >= 0, normal_return_deg in "
                          "[0, 90) required")
    frames, like = _frames(recording)
    if not frames:
        raise ConfigError("inject_mirror: the recording has no scans")
    p = scan_poses(frames, poses, max_gap_s)
    mount = like.laser_mount
    world = SimWorld(WorldSpec(segments=(Segment(seg[:2], seg[2:], "mirror"),),
                               normal_return_deg=normal_return_deg, max_bounces=1,
                               cast_grid=True, carve_m=carve_m), grid_map)
    nr = no_return_value(f.scan for f in frames)
    posed = np.isfinite(p).all(axis=1)
    xy, lyaw = laser_origins(np.where(posed[:, None], p, 0.0), mount)
    a, b = np.asarray(seg[:2]), np.asarray(seg[2:])
    n_beams = max(f.scan.n_beams for f in frames)
    rer = np.zeros((len(frames), n_beams), dtype=bool)
    surf = np.zeros_like(rer)
    lost = np.zeros_like(rer)
    # collect the candidate beams of all scans, cast them in one call
    rows, cols, origins, angles, t_hit = [], [], [], [], []
    for i, f in enumerate(frames):
        if not posed[i]:
            continue
        sc = f.scan
        ang = _beam_angles(sc, mount, lyaw[i])
        t = _segment_hits(xy[i], ang, a, b)
        z = sc.ranges.astype(np.float64)
        valid = np.isfinite(z) & (z >= sc.range_min) & (z < sc.range_max)
        k = np.nonzero(np.isfinite(t) & valid & (np.abs(z - t) <= hit_tol_m))[0]
        if k.size:
            rows.append(np.full(k.size, i))
            cols.append(k)
            origins.append(np.repeat(xy[i][None], k.size, axis=0))
            angles.append(ang[k])
            t_hit.append(t[k])
    new_ranges = [f.scan.ranges.copy() for f in frames]
    if rows:
        rows_a, cols_a = np.concatenate(rows), np.concatenate(cols)
        ang_a, t_a = np.concatenate(angles), np.concatenate(t_hit)
        rmax = max(f.scan.range_max for f in frames)
        out = world.cast(np.concatenate(origins), ang_a, rmax + hit_tol_m)
        first_mirror = (out["first_material"] == 2) & (out["first_segment"] == 0)
        # the analytic crossing and the kernel's first surface agree (a map cell in front of
        # the mirror within the carved band would be met first: such a beam returned from it)
        for j in np.nonzero(first_mirror)[0]:
            i, k = int(rows_a[j]), int(cols_a[j])
            sc = frames[i].scan
            z = float(sc.ranges[k])
            if out["bounces"][j] == 0:
                surf[i, k] = True  # near normal incidence: the mirror's own surface
                continue
            leg = float(out["range_m"][j]) - float(t_a[j])
            total = z + leg
            rer[i, k] = True
            if not math.isfinite(total) or total >= sc.range_max:
                new_ranges[i][k] = nr
                lost[i, k] = True
            else:
                new_ranges[i][k] = total
    new_frames = [Frame(f.index, replace(f.scan, ranges=r), f.odom)
                  for f, r in zip(frames, new_ranges)]
    truth = MirrorTruth(seg, rer, surf, lost, posed,
                        {"hit_tol_m": hit_tol_m, "carve_m": carve_m,
                         "normal_return_deg": normal_return_deg, "no_return_value": nr})
    x1, y1, x2, y2 = seg
    note = (f"inject_mirror: ({x1:.3f}, {y1:.3f})-({x2:.3f}, {y2:.3f}) made a mirror, "
            f"{int(rer.sum())} beams re-ranged")
    return InjectedRecording(new_frames, like, note), truth


def inject_range_bias(recording: Recording | Iterable[Frame], bias_m: float,
                      scale: float = 1.0) -> tuple[InjectedRecording, dict]:
    """``z' = scale * z + bias_m`` for every valid return (module docstring)."""
    if not (math.isfinite(bias_m) and math.isfinite(scale) and scale > 0):
        raise ConfigError("inject_range_bias: bias_m finite and scale > 0 required")
    frames, like = _frames(recording)
    nr = no_return_value(f.scan for f in frames)
    out = []
    n_lost = 0
    for f in frames:
        sc = f.scan
        z = sc.ranges.astype(np.float64)
        valid = np.isfinite(z) & (z >= sc.range_min) & (z < sc.range_max)
        znew = np.where(valid, scale * z + bias_m, z)
        lost = valid & (znew >= sc.range_max)
        n_lost += int(lost.sum())
        znew[lost] = nr
        out.append(Frame(f.index, replace(sc, ranges=znew.astype(np.float32)), f.odom))
    truth = {"range_bias": {"offset_m": float(bias_m), "scale": float(scale)},
             "beams_lost": n_lost, "no_return_value": nr}
    return (InjectedRecording(out, like, f"inject_range_bias: z' = {scale} z + {bias_m} m"),
            truth)


def _shift_ranges(z: np.ndarray, valid: np.ndarray, shift: float, wrap: bool,
                  edge_tol_m: float, nr: float) -> np.ndarray:
    """ranges'[k] = the range at fractional source index k + shift (module docstring)."""
    n = z.size
    src = np.arange(n, dtype=np.float64) + shift
    lo = np.floor(src).astype(np.int64)
    frac = src - lo
    hi = lo + 1
    if wrap:
        lo_i, hi_i = lo % n, hi % n
        in_lo = in_hi = np.ones(n, dtype=bool)
    else:
        in_lo, in_hi = (lo >= 0) & (lo < n), (hi >= 0) & (hi < n)
        lo_i, hi_i = np.clip(lo, 0, n - 1), np.clip(hi, 0, n - 1)
    exact = frac < 1e-9
    out = np.full(n, nr, dtype=np.float64)
    zl, zh = z[lo_i], z[hi_i]
    vl, vh = valid[lo_i] & in_lo, valid[hi_i] & in_hi
    # whole-beam shift: that beam's value as recorded (also its own no-return encoding)
    out[exact & in_lo] = zl[exact & in_lo]
    both = ~exact & vl & vh & (np.abs(zl - zh) <= edge_tol_m)
    out[both] = (1.0 - frac[both]) * zl[both] + frac[both] * zh[both]
    near_lo = ~exact & ~both & (frac < 0.5) & in_lo
    near_hi = ~exact & ~both & (frac >= 0.5) & in_hi
    out[near_lo] = zl[near_lo]
    out[near_hi] = zh[near_hi]
    return out


def inject_yaw_offset(recording: Recording | Iterable[Frame], yaw_rad: float,
                      edge_tol_m: float = 0.1) -> tuple[InjectedRecording, dict]:
    """The laser mounted rotated by ``yaw_rad`` against its declared mount (module
    docstring): bearings as declared, each beam's range resampled from the direction it
    now looks along."""
    if not math.isfinite(yaw_rad) or abs(yaw_rad) >= math.pi:
        raise ConfigError("inject_yaw_offset: yaw_rad must be finite and within (-pi, pi)")
    frames, like = _frames(recording)
    nr = no_return_value(f.scan for f in frames)
    sign = -1.0 if like.laser_mount.upside_down else 1.0
    out = []
    for f in frames:
        sc = f.scan
        z = sc.ranges.astype(np.float64)
        valid = np.isfinite(z) & (z >= sc.range_min) & (z < sc.range_max)
        n = z.size
        wrap = abs(n * sc.angle_increment - 2 * math.pi) <= 1.01 * abs(sc.angle_increment)
        shift = sign * yaw_rad / sc.angle_increment
        if abs(shift - round(shift)) < 1e-6:
            shift = float(round(shift))
        znew = _shift_ranges(z, valid, shift, wrap, edge_tol_m, nr)
        out.append(Frame(f.index, replace(sc, ranges=znew.astype(np.float32)), f.odom))
    truth = {"mount_offset": {"x_m": 0.0, "y_m": 0.0, "yaw_rad": float(yaw_rad)},
             "edge_tol_m": edge_tol_m, "no_return_value": nr}
    return (InjectedRecording(out, like, f"inject_yaw_offset: laser rotated {yaw_rad} rad"),
            truth)


def fit_wall_segment(grid_map: OccupancyMap, p1, p2, band_m: float = 0.2,
                     min_cells: int = 10) -> tuple:
    """A straight wall segment fitted to the map's occupied cells near the rough segment
    ``p1``-``p2`` (map frame): the cells within ``band_m`` of it (between the ends' normals)
    get a total-least-squares line; the ends are the extreme cells projected onto it.
    Returns (x1, y1, x2, y2); ConfigError when fewer than ``min_cells`` cells are there."""
    a, b = np.asarray(p1, dtype=np.float64), np.asarray(p2, dtype=np.float64)
    L = float(np.linalg.norm(b - a))
    if not L > 0:
        raise ConfigError("fit_wall_segment: p1 and p2 must differ")
    u = (b - a) / L
    nrm = np.array([-u[1], u[0]])
    gy, gx = np.nonzero(grid_map.occupied)
    pts = grid_map.grid_to_world(np.stack([gx + 0.5, gy + 0.5], axis=1).astype(np.float64))
    s, d = (pts - a) @ u, (pts - a) @ nrm
    sel = pts[(np.abs(d) <= band_m) & (s >= 0.0) & (s <= L)]
    if len(sel) < min_cells:
        raise ConfigError(f"fit_wall_segment: {len(sel)} occupied cells within {band_m} m of "
                          f"{tuple(a)}-{tuple(b)} (need {min_cells})")
    c = sel.mean(axis=0)
    _, _, vt = np.linalg.svd(sel - c, full_matrices=False)
    e = vt[0] if vt[0] @ u >= 0 else -vt[0]
    proj = (sel - c) @ e
    q1, q2 = c + proj.min() * e, c + proj.max() * e
    return (float(q1[0]), float(q1[1]), float(q2[0]), float(q2[1]))
