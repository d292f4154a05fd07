"""The world a scene runs in: its map (a map_server file or the rasterized segments), and the
segments, circles and grid compiled for the ray kernel (:class:`SimWorld`), with the
``mirror`` / ``glass`` effects' segments added (:func:`effective_world`)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..errors import ConfigError
from ..kernels.edt import distance_transform
from ..kernels.segments import cast_world_rays, cast_world_rays_parallel
from ..maps import FREE, OCCUPIED, UNKNOWN, OccupancyMap, load_map
from .effects import MixedPixels
from .scene import MATERIAL_CODES, Scene, Segment, WorldSpec
from .schema import point

PARALLEL_RAYS = 20_000  # ray batches from this size on are cast on all threads


def segment_distance(px: np.ndarray, py: np.ndarray, a, b) -> tuple[np.ndarray, np.ndarray]:
    """Distance of points to segment a-b and the projection parameter (clipped to [0, 1])."""
    ex, ey = b[0] - a[0], b[1] - a[1]
    u = ((px - a[0]) * ex + (py - a[1]) * ey) / (ex * ex + ey * ey)
    uc = np.clip(u, 0.0, 1.0)
    return np.hypot(px - (a[0] + uc * ex), py - (a[1] + uc * ey)), u


def mark_segment(mask: np.ndarray, omap_origin, res: float, a, b, radius: float,
                  interior_only: bool = False) -> None:
    """Set mask cells whose centre lies within ``radius`` of segment a-b."""
    h, w = mask.shape
    ox, oy = omap_origin
    lo_x = int(math.floor((min(a[0], b[0]) - radius - ox) / res)) - 1
    hi_x = int(math.ceil((max(a[0], b[0]) + radius - ox) / res)) + 1
    lo_y = int(math.floor((min(a[1], b[1]) - radius - oy) / res)) - 1
    hi_y = int(math.ceil((max(a[1], b[1]) + radius - oy) / res)) + 1
    ix = np.arange(max(lo_x, 0), min(hi_x, w))
    iy = np.arange(max(lo_y, 0), min(hi_y, h))
    if ix.size == 0 or iy.size == 0:
        return
    cx = ox + (ix + 0.5) * res
    cy = oy + (iy + 0.5) * res
    gx, gy = np.meshgrid(cx, cy)
    d, u = segment_distance(gx, gy, a, b)
    sel = d <= radius
    if interior_only:
        sel &= (u >= 0.0) & (u <= 1.0)
    sub = mask[iy[0]:iy[-1] + 1, ix[0]:ix[-1] + 1]
    sub |= sel


def rasterize_world(world: WorldSpec, free_seeds=(), resolution: float | None = None,
                    margin_m: float | None = None) -> OccupancyMap:
    """The architectural map of a segment world: every segment (walls, mirrors and glass)
    marks the cells whose centre lies within 0.75 cells of it as occupied (a one-cell line,
    4-connected on diagonals, so no ray slips through). The origin puts cell centres on
    multiples of the resolution, so axis-aligned walls at such coordinates lie on cell centres.
    Cells reachable from ``free_seeds`` (map points, e.g. the waypoints) are free, the other
    cells unknown (nothing behind mirrors); without seeds all non-occupied cells are free."""
    from scipy.ndimage import label

    res = float(resolution or world.resolution)
    margin = float(world.margin_m if margin_m is None else margin_m)
    if not world.segments:
        raise ConfigError("world has no segments to rasterize a map from")
    pts = np.array([p for s in world.segments for p in (s.p1, s.p2)], dtype=np.float64)
    lo = pts.min(axis=0) - margin
    hi = pts.max(axis=0) + margin
    origin = np.floor(lo / res) * res - res / 2.0
    w = int(math.ceil((hi[0] - origin[0]) / res)) + 1
    h = int(math.ceil((hi[1] - origin[1]) / res)) + 1
    occ = np.zeros((h, w), dtype=bool)
    for s in world.segments:
        mark_segment(occ, origin, res, s.p1, s.p2, 0.75 * res)
    data = np.full((h, w), FREE, dtype=np.int8)
    if len(free_seeds):
        labels, _ = label(~occ)
        keep = set()
        for x, y in free_seeds:
            ix = int(math.floor((x - origin[0]) / res))
            iy = int(math.floor((y - origin[1]) / res))
            if 0 <= ix < w and 0 <= iy < h and labels[iy, ix] > 0:
                keep.add(int(labels[iy, ix]))
        data[~np.isin(labels, sorted(keep))] = UNKNOWN
    data[occ] = OCCUPIED
    return OccupancyMap(data, res, (float(origin[0]), float(origin[1]), 0.0),
                        source="rasterized scene segments")


def scene_map(scene: Scene) -> OccupancyMap:
    """The scene's map: its map file, else the rasterized world (free from the waypoints)."""
    p = scene.map_path()
    if p is not None:
        return load_map(p)
    return rasterize_world(scene.world, scene.route.waypoints)


class SimWorld:
    """A world compiled for the ray kernel, in the grid frame of ``omap``.

    ``cast`` is the public entry (map frame in, metres out); the diagnosis reuses it to get
    per-beam bounces, materials, incidence and segment ids at given poses.
    """

    def __init__(self, world: WorldSpec, omap: OccupancyMap) -> None:
        self.spec = world
        self.omap = omap
        res = omap.resolution
        segs = world.segments
        self.segments_m = np.array([[*s.p1, *s.p2] for s in segs], dtype=np.float64
                                   ).reshape(-1, 4)
        self.materials = np.array([MATERIAL_CODES[s.material] for s in segs], dtype=np.int64)
        cells = np.empty((len(segs), 6), dtype=np.float64)
        if len(segs):
            cells[:, 0:2] = omap.world_to_grid(self.segments_m[:, 0:2])
            cells[:, 2:4] = omap.world_to_grid(self.segments_m[:, 2:4])
            cells[:, 4] = self.materials
            cells[:, 5] = [s.transmission for s in segs]
        self.seg_cells = cells
        self.has_glass = bool((self.materials == MATERIAL_CODES["glass"]).any())
        if world.uses_grid:
            occ = omap.occupied.copy()
            carve = np.zeros_like(occ)
            for s in segs:
                if s.material in ("mirror", "glass") and world.carve_m > 0:
                    mark_segment(carve, omap.origin[:2], res, s.p1, s.p2, world.carve_m,
                                  interior_only=True)
            if abs(omap.origin[2]) > 1e-12 and carve.any():
                raise ConfigError("carving mirror/glass cells needs a map with origin yaw 0")
            occ &= ~carve
            self.blocked = occ.astype(np.uint8)
            self.skip = (np.minimum(distance_transform(occ), 1e6).astype(np.float32)
                         if occ.any() else np.full(occ.shape, 1e6, np.float32))
        else:
            self.blocked = np.zeros((1, 1), dtype=np.uint8)
            self.skip = np.full((1, 1), 1e6, dtype=np.float32)

    def params(self, mixed: MixedPixels | None = None) -> np.ndarray:
        p = np.array([math.radians(self.spec.normal_return_deg), self.spec.max_bounces,
                      0.0, 1.0, 0.0])
        if mixed is not None:
            p[2:5] = mixed.beam_width_rad, mixed.sub_rays, mixed.edge_tol_m / self.omap.resolution
        return p

    def circles_to_cells(self, circles_m: np.ndarray | None) -> np.ndarray:
        if circles_m is None or len(circles_m) == 0:
            return np.zeros((0, 3), dtype=np.float64)
        c = np.asarray(circles_m, dtype=np.float64).reshape(-1, 3)
        out = np.empty_like(c)
        out[:, :2] = self.omap.world_to_grid(c[:, :2])
        out[:, 2] = c[:, 2] / self.omap.resolution
        return out

    def cast_cells(self, origins: np.ndarray, angles: np.ndarray, max_cells: float,
                   uniforms: np.ndarray, circles: np.ndarray, params: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        n = origins.shape[0]
        out_f = np.empty((n, 4), dtype=np.float64)
        out_i = np.empty((n, 4), dtype=np.int64)
        kernel = cast_world_rays_parallel if n >= PARALLEL_RAYS else cast_world_rays
        kernel(np.ascontiguousarray(origins, dtype=np.float64),
               np.ascontiguousarray(angles, dtype=np.float64), float(max_cells),
               self.seg_cells, circles, self.blocked, self.skip, params,
               np.ascontiguousarray(uniforms, dtype=np.float64), out_f, out_i)
        return out_f, out_i

    def cast(self, origins_xy: np.ndarray, angles: np.ndarray, max_range: float,
             uniforms: np.ndarray | None = None, circles_m: np.ndarray | None = None,
             mixed: MixedPixels | None = None) -> dict:
        """Cast rays from map points ``origins_xy`` (R, 2) along map-frame ``angles`` (R,).

        ``uniforms`` (R, K) in [0, 1) decide glass (None: a seeded draw would be the caller's
        job, so glass is then opaque); ``circles_m`` (C, 3) unmapped circles x, y, radius.
        Returns arrays (R,): range_m (inf = no return), incidence_rad (last surface met),
        hit_xy (R, 2) true map point of the return, bounces, first_material, first_segment
        (index into ``segments_m``, -1 grid/object/none), final_material.
        """
        origins_xy = np.atleast_2d(np.asarray(origins_xy, dtype=np.float64))
        angles = np.asarray(angles, dtype=np.float64).reshape(-1)
        if origins_xy.shape[0] == 1 and angles.size > 1:
            origins_xy = np.repeat(origins_xy, angles.size, axis=0)
        res = self.omap.resolution
        if uniforms is None:
            uniforms = np.zeros((angles.size, 0))
        out_f, out_i = self.cast_cells(self.omap.world_to_grid(origins_xy),
                                       angles - self.omap.origin[2], max_range / res,
                                       uniforms, self.circles_to_cells(circles_m),
                                       self.params(mixed))
        return {"range_m": out_f[:, 0] * res, "incidence_rad": out_f[:, 1],
                "hit_xy": self.omap.grid_to_world(out_f[:, 2:4]), "bounces": out_i[:, 0],
                "first_material": out_i[:, 1], "first_segment": out_i[:, 2],
                "final_material": out_i[:, 3]}


def _carve_wall(wall: Segment, seg: tuple, carve_m: float, max_angle_deg: float = 20.0
                ) -> list[Segment]:
    """The parts of ``wall`` farther than ``carve_m`` from the interior of ``seg`` (x1, y1,
    x2, y2) when the two are nearly parallel (the added surface replaces the wall there, as
    carving does on the grid); a wall crossing it at a larger angle is kept whole."""
    a, b = np.asarray(wall.p1, float), np.asarray(wall.p2, float)
    s1, e = np.asarray(seg[0:2], float), np.asarray(seg[2:4], float) - np.asarray(seg[0:2],
                                                                                  float)
    d = b - a
    le, ld = float(np.linalg.norm(e)), float(np.linalg.norm(d))
    if abs(float(d @ e)) / (le * ld) < math.cos(math.radians(max_angle_deg)):
        return [wall]
    n = np.array([-e[1], e[0]]) / le
    # wall point a + u d is carved when 0 <= v(u) <= 1 (projection on seg) and |h(u)| <= c
    lo, hi = 0.0, 1.0
    for c0, c1, vmin, vmax in ((float((a - s1) @ e) / le ** 2, float(d @ e) / le ** 2, 0.0, 1.0),
                               (float((a - s1) @ n), float(d @ n), -carve_m, carve_m)):
        if abs(c1) < 1e-15:
            if not vmin <= c0 <= vmax:
                return [wall]
            continue
        u1, u2 = sorted(((vmin - c0) / c1, (vmax - c0) / c1))
        lo, hi = max(lo, u1), min(hi, u2)
    if hi - lo <= 1e-12:
        return [wall]
    out = []
    for u_a, u_b in ((0.0, lo), (hi, 1.0)):
        if (u_b - u_a) * ld > 1e-6:
            pa, pb = a + u_a * d, a + u_b * d
            out.append(Segment((float(pa[0]), float(pa[1])), (float(pb[0]), float(pb[1])),
                               wall.material, wall.transmission))
    return out


def effective_world(scene: Scene) -> WorldSpec:
    """The scene's world with the ``mirror`` and ``glass`` effects' segments added (after the
    scene's own). Wall segments nearly parallel to an added segment and within
    ``world.carve_m`` of it are cut there, as the grid cells are carved, so an added mirror
    hung on a wall replaces the wall instead of hiding behind it."""
    fx = scene.effects
    extra: list[Segment] = []
    if fx.mirror is not None:
        extra += [Segment(point(s[0:2], "effects.mirror"), point(s[2:4], "effects.mirror"),
                          "mirror") for s in fx.mirror.segments]
    if fx.glass is not None:
        extra += [Segment(point(s[0:2], "effects.glass"), point(s[2:4], "effects.glass"),
                          "glass", t)
                  for s, t in zip(fx.glass.segments, fx.glass.transmissions())]
    if not extra:
        return scene.world
    segs = list(scene.world.segments)
    if scene.world.carve_m > 0:
        for x in extra:
            seg = (*x.p1, *x.p2)
            segs = [piece for w in segs for piece in
                    (_carve_wall(w, seg, scene.world.carve_m) if w.material == "wall"
                     else [w])]
    return replace(scene.world, segments=tuple(segs + extra))


def build_world(scene: Scene, omap: OccupancyMap) -> SimWorld:
    return SimWorld(effective_world(scene), omap)
