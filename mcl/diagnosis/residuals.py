"""Simulate every real scan at its pose in the map and build the per-beam residual table.

The simulation is the project's grid ray caster (:func:`mcl.kernels.sensor.cast_rays`) on the
map's occupied cells. A grid cast stops where a ray *enters* the first occupied cell, half a
cell (more at oblique incidence) before the surface the cell stands for; left alone that
simulator artefact reads as a range bias of about resolution / 2. So every hit is refined to
the line through the centre of the hit cell along the local wall direction (structure tensor
of the occupied cells around it), which also gives the incidence angle and the derivatives of
the range with respect to the ray origin and direction (used by the Gauss-Newton fits of
latency, mount offset and motion distortion).

Arrays are (scans, beams); ranges in metres with ``inf`` for "no return"; map frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import MapError, TrajectoryError
from ..kernels.edt import distance_transform
from ..kernels.sensor import cast_rays
from ..maps import OccupancyMap

EDGE_JUMP_M = 0.3  # a depth edge: neighbouring simulated ranges differ by more than this
EDGE_MAX_BEAMS = 6


def wall_normals(occ: np.ndarray, radius: int = 2) -> np.ndarray:
    """Per-cell normal angle (grid frame, rad) of the wall through each occupied cell, from the
    second moments of the occupied cells within ``radius`` (the smallest-spread direction)."""
    from scipy.ndimage import correlate

    r = np.arange(-radius, radius + 1, dtype=np.float64)
    dx, dy = np.meshgrid(r, r)
    o = occ.astype(np.float64)
    sxx = correlate(o, dx * dx, mode="constant")
    syy = correlate(o, dy * dy, mode="constant")
    sxy = correlate(o, dx * dy, mode="constant")
    along = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    return (along + 0.5 * math.pi).astype(np.float64)


class MapCaster:
    """Casts map-frame rays on the occupancy grid with sub-cell surface refinement."""

    def __init__(self, omap: OccupancyMap) -> None:
        occ = omap.occupied
        if not occ.any():
            raise MapError("the map has no occupied cell: nothing to simulate scans against")
        self.omap = omap
        self.res = omap.resolution
        self.blocked = occ.astype(np.uint8)
        self.skip = np.minimum(distance_transform(occ), 1e6).astype(np.float32)
        self.normal = wall_normals(occ)
        self.normal_cos = np.ascontiguousarray(np.cos(self.normal))  # looked up per hit
        self.normal_sin = np.ascontiguousarray(np.sin(self.normal))
        self.oyaw = float(omap.origin[2])

    def cast(self, origins_xy: np.ndarray, angles: np.ndarray, max_range: float,
             keep_cells: bool = False) -> dict:
        """Rays from map points (R, 2) along map angles (R,). Returns range_m (R,) (inf: no
        return within max_range), incidence_rad, normal (R, 2) map frame, dz_do (R, 2) and
        dz_dphi (R,) (m per rad), hit_xy (R, 2), cell (R,) the hit cell's flat index
        ``row * width + column`` (-1: no return), face (R,) ``2 * cell + side`` (which side of
        the cell's wall line the ray comes from); ``keep_cells``: also ``cells`` (R,), the grid
        cast's own ranges (cells, ``max_range / res``: none; :func:`rescaled`)."""
        o = np.asarray(origins_xy, dtype=np.float64).reshape(-1, 2)
        a = np.asarray(angles, dtype=np.float64).reshape(-1)
        og = self.omap.world_to_grid(o)
        ag = a - self.oyaw
        max_cells = max_range / self.res
        zc = cast_rays(self.blocked, self.skip, np.ascontiguousarray(og),
                       np.ascontiguousarray(ag), float(max_cells))
        out = self._surface(o, a, og, zc, max_range)
        if keep_cells:
            out["cells"] = zc
        return out

    def surface(self, origins_xy: np.ndarray, angles: np.ndarray, zc: np.ndarray,
                max_range) -> dict:
        """:meth:`cast`'s result from grid ranges ``zc`` (cells to where each ray enters its
        first blocked cell, ``max_range / res``: none), e.g. those of another caster on the
        same grid (mcl.diagnosis.specular): the hit refined to the wall line of that cell.
        ``max_range``: one for all rays or one per ray."""
        o = np.asarray(origins_xy, dtype=np.float64).reshape(-1, 2)
        return self._surface(o, np.asarray(angles, dtype=np.float64).reshape(-1),
                             self.omap.world_to_grid(o), zc, max_range)

    def _surface(self, o: np.ndarray, a: np.ndarray, og: np.ndarray, zc: np.ndarray,
                 max_range) -> dict:
        """:meth:`surface` of map points ``o`` (R, 2), grid points ``og`` (the same points in
        cells) and map angles ``a`` (R,)."""
        ag = a - self.oyaw
        max_cells = max_range / self.res
        zc = np.asarray(zc, dtype=np.float64).reshape(-1)
        hit = zc < max_cells - 1e-6
        dgx, dgy = np.cos(ag), np.sin(ag)
        h, w = self.blocked.shape
        zp = zc + 1e-3
        px = og[:, 0] + zp * dgx
        py = og[:, 1] + zp * dgy
        ix = np.clip(np.floor(px).astype(np.int64), 0, w - 1)
        iy = np.clip(np.floor(py).astype(np.int64), 0, h - 1)
        flat = iy * w + ix
        ngx, ngy = self.normal_cos.ravel()[flat], self.normal_sin.ravel()[flat]
        dn = dgx * ngx + dgy * ngy
        flip = dn < 0
        ngx = np.where(flip, -ngx, ngx)
        ngy = np.where(flip, -ngy, ngy)
        dn = np.abs(dn)
        dn_safe = np.maximum(dn, 0.1)
        zs = ((ix + 0.5 - og[:, 0]) * ngx + (iy + 0.5 - og[:, 1]) * ngy) / dn_safe
        zs = np.clip(zs, zc - 0.5, zc + 1.5)
        z = np.where(hit, zs * self.res, np.inf)
        z = np.where(z < max_range, z, np.inf)
        hit = np.isfinite(z)
        miss = ~hit
        if self.oyaw == 0.0:  # the grid's axes are the map's (c = 1, s = 0 below)
            nx, ny, dx, dy = ngx, ngy, dgx, dgy
        else:
            c, s = math.cos(self.oyaw), math.sin(self.oyaw)
            nx, ny = c * ngx - s * ngy, s * ngx + c * ngy
            dx, dy = np.cos(a), np.sin(a)
        dz_do = np.column_stack([-nx / dn_safe, -ny / dn_safe])
        perp_n = -dy * nx + dx * ny
        zz = np.where(hit, z, 0.0)
        dz_dphi = -zz * perp_n / dn_safe
        hit_xy = o + np.column_stack([dx, dy]) * zz[:, None]
        inc = np.arccos(np.clip(dn, 0.0, 1.0))
        dz_do[miss] = 0.0
        dz_dphi[miss] = 0.0
        return {"range_m": z, "incidence_rad": np.where(hit, inc, np.nan),
                "normal": np.column_stack([nx, ny]), "dz_do": dz_do, "dz_dphi": dz_dphi,
                "hit_xy": hit_xy, "cell": np.where(hit, flat, -1),
                "face": np.where(hit, 2 * flat + flip, -1)}


@dataclass
class Observations:
    """Real scans with the reference poses of the base (map frame) around them."""

    stamps: np.ndarray  # (S,) header stamps
    z: np.ndarray  # (S, B) real ranges, inf = no return
    bearings: np.ndarray  # (B,) laser frame
    mount: tuple  # declared laser pose in base (x, y, yaw)
    range_min: float
    range_max: float
    traj_t: np.ndarray  # reference stamps
    traj_p: np.ndarray  # reference base poses (T, 3)
    has_odometry: bool = True
    time_increment: float = 0.0
    notes: list = field(default_factory=list)

    @property
    def n_scans(self) -> int:
        return int(self.z.shape[0])

    @property
    def n_beams(self) -> int:
        return int(self.z.shape[1])

    @property
    def _yaw_unwrapped(self) -> np.ndarray:
        """The reference's heading, unwrapped (computed once per trajectory)."""
        cached = self.__dict__.get("_yaw_cache")
        if cached is None or cached[0] is not self.traj_p:
            cached = (self.traj_p, np.unwrap(self.traj_p[:, 2]))
            self.__dict__["_yaw_cache"] = cached
        return cached[1]

    def poses_at(self, t: np.ndarray) -> np.ndarray:
        """Base poses at times ``t`` (any shape) -> (..., 3), clamped to the reference span."""
        t = np.asarray(t, dtype=np.float64)
        flat = t.reshape(-1)
        yaw = self._yaw_unwrapped
        out = np.column_stack([np.interp(flat, self.traj_t, self.traj_p[:, 0]),
                               np.interp(flat, self.traj_t, self.traj_p[:, 1]),
                               np.interp(flat, self.traj_t, yaw)])
        return out.reshape(*t.shape, 3)

    def velocities_at(self, t: np.ndarray, h: float = 0.05) -> np.ndarray:
        """Map-frame rates (vx, vy, w) of the base at times ``t`` (central differences)."""
        p1, p0 = self.poses_at(np.asarray(t) + h), self.poses_at(np.asarray(t) - h)
        return (p1 - p0) / (2.0 * h)


def make_observations(stamps, ranges, bearings, mount, range_min, range_max, traj_t, traj_p,
                      has_odometry: bool = True, time_increment: float = 0.0) -> Observations:
    """Observations from arrays; keeps the scans inside the reference's time span and raises
    TrajectoryError when fewer than 10 remain."""
    stamps = np.asarray(stamps, dtype=np.float64)
    z = np.asarray(ranges, dtype=np.float64)
    z = np.where(np.isfinite(z) & (z >= range_min) & (z < range_max), z, np.inf)
    traj_t = np.asarray(traj_t, dtype=np.float64)
    traj_p = np.asarray(traj_p, dtype=np.float64)
    if traj_t.size < 2:
        raise TrajectoryError("the reference poses hold fewer than two poses")
    inside = (stamps >= traj_t[0]) & (stamps <= traj_t[-1])
    if inside.sum() < 10:
        raise TrajectoryError(
            f"the poses ({traj_t[0]:.3f} .. {traj_t[-1]:.3f} s) overlap only {int(inside.sum())}"
            f" of the recording's {stamps.size} scans ({stamps[0]:.3f} .. {stamps[-1]:.3f} s);"
            f" need at least 10")
    notes = []
    if inside.sum() < stamps.size:
        notes.append(f"{int(stamps.size - inside.sum())} scans outside the poses' time span "
                     f"were left out")
    return Observations(stamps[inside], z[inside], np.asarray(bearings, dtype=np.float64),
                        tuple(float(v) for v in mount), float(range_min), float(range_max),
                        traj_t, traj_p, has_odometry, float(time_increment), notes)


@dataclass
class SimState:
    """Parameters of the geometric effects the simulation is run with."""

    mount_offset: tuple = (0.0, 0.0, 0.0)  # x_m, y_m, yaw_rad (added to the declared mount)
    delay_s: float = 0.0  # latency: measured at stamp - delay_s
    scan_time_s: float = 0.0  # motion distortion sweep (0: off)
    stamp_beam: str = "first"
    scale: float = 1.0  # range_bias
    offset_m: float = 0.0

    def copy(self, **kw) -> SimState:
        from dataclasses import replace

        return replace(self, **kw)


def beam_offsets(n: int, scan_time_s: float, stamp_beam: str) -> np.ndarray:
    ref = {"first": 0.0, "last": n - 1.0, "middle": (n - 1) / 2.0}[stamp_beam]
    return (np.arange(n) - ref) / n


def cast_range(obs: Observations, scale: float) -> float:
    """The ray casts' max range (m) of a simulation with range scale ``scale``: a geometric
    range beyond it is scaled beyond range_max."""
    return obs.range_max * 1.0 / max(scale, 1e-3) + 1.0


#: smallest range scale whose simulation :func:`rescaled` takes from one cast of the geometry
#: (:class:`mcl.diagnosis.model.Context`): those casts reach cast_range(obs, WIDE_SCALE)
WIDE_SCALE = 0.9


def simulate(obs: Observations, caster: MapCaster, state: SimState,
             scans: np.ndarray | None = None, max_range: float | None = None) -> dict:
    """Simulated ranges (S', B) of ``scans`` (indices; None: all) under ``state``, with the
    per-beam geometry and the derivatives of the geometric range (before range_bias) with
    respect to the mount offset (3), the delay and the sweep time. ``max_range``: the ray
    casts' (default :func:`cast_range` of the state's scale); a longer one keeps the grid
    casts' own ranges (``cells``) for :func:`rescaled`."""
    idx = np.arange(obs.n_scans) if scans is None else np.asarray(scans)
    s_n, b_n = idx.size, obs.n_beams
    mx, my, myaw = (obs.mount[i] + state.mount_offset[i] for i in range(3))
    frac = beam_offsets(b_n, 1.0, state.stamp_beam)  # (j - j_ref) / n
    t_meas = obs.stamps[idx] - state.delay_s
    if state.scan_time_s > 0:
        t = t_meas[:, None] + frac[None, :] * state.scan_time_s
    else:  # one pose per scan (the same values as per beam), broadcast over its beams
        t = t_meas[:, None]
    base = obs.poses_at(t)  # (S', B, 3), or (S', 1, 3) without a sweep
    vel = obs.velocities_at(t)
    c, s = np.cos(base[..., 2]), np.sin(base[..., 2])
    rmx, rmy = c * mx - s * my, s * mx + c * my  # R(yaw) m
    ox, oy = base[..., 0] + rmx, base[..., 1] + rmy
    ang = base[..., 2] + myaw + obs.bearings[None, :]
    ox, oy = np.broadcast_to(ox, ang.shape), np.broadcast_to(oy, ang.shape)
    wide = max_range is not None
    out = caster.cast(np.column_stack([ox.ravel(), oy.ravel()]), ang.ravel(),
                      max_range if wide else cast_range(obs, state.scale), keep_cells=wide)
    shape = (s_n, b_n)
    zg = out["range_m"].reshape(shape)
    dzo = out["dz_do"].reshape(s_n, b_n, 2)
    dzp = out["dz_dphi"].reshape(shape)
    # d z / d mount offset (base frame)
    j_mx = dzo[..., 0] * c + dzo[..., 1] * s
    j_my = -dzo[..., 0] * s + dzo[..., 1] * c
    j_myaw = dzp
    # d z / d (base moved by (vx, vy, w) * dt)
    lever_x, lever_y = -rmy, rmx  # d(R m)/dyaw
    move = (dzo[..., 0] * (vel[..., 0] + vel[..., 2] * lever_x)
            + dzo[..., 1] * (vel[..., 1] + vel[..., 2] * lever_y) + dzp * vel[..., 2])
    j_delay = -move
    j_sweep = move * frac[None, :]
    sim = {"z": _scaled(obs, zg, state), "z_geom": zg,
           "incidence": out["incidence_rad"].reshape(shape),
           "hit_xy": out["hit_xy"].reshape(s_n, b_n, 2), "normal": out["normal"].reshape(
               s_n, b_n, 2), "origin": np.stack([ox, oy], axis=-1), "angle": ang,
           "jac_mount": np.stack([j_mx, j_my, j_myaw], axis=-1), "jac_delay": j_delay,
           "jac_sweep": j_sweep, "vel": np.broadcast_to(vel, (s_n, b_n, 3)),
           "base": np.broadcast_to(base, (s_n, b_n, 3)), "cell": out["cell"].reshape(shape),
           "face": out["face"].reshape(shape)}
    if wide:
        sim["cells"] = out["cells"].reshape(shape)
        sim["max_range"] = float(max_range)
    return sim


def _scaled(obs: Observations, zg: np.ndarray, state: SimState) -> np.ndarray:
    """The simulated ranges from the geometric ones: range_bias applied, cut at range_max."""
    z = state.scale * zg + state.offset_m
    return np.where(np.isfinite(z) & (z < obs.range_max), z, np.inf)


def rescaled(obs: Observations, caster: MapCaster, geo: dict, state: SimState) -> dict:
    """:func:`simulate` under ``state`` from ``geo``, the simulation of the same scans and
    geometric state with scale 1 and offset 0 cast to a longer max range (``geo["max_range"]``
    at least the state's :func:`cast_range`). Exact: a grid cast meets the same cell whatever
    its max range once it meets one within it, so the rays the state's shorter cast would not
    return are those ``geo`` returns from beyond it (its ``cells`` or its range): they get the
    values of a ray without return (no range, incidence nan, end point at the origin, cell and
    face -1, zero derivatives; the normal of the cell at the shorter cast's end)."""
    max_range = cast_range(obs, state.scale)
    if max_range > geo["max_range"]:
        raise ValueError(f"a cast to {geo['max_range']} m cannot stand for one to {max_range} m")
    max_cells = max_range / caster.res
    zc = geo["cells"]
    zg = geo["z_geom"]
    gone = ((zc >= max_cells - 1e-6) | ~(zg < max_range)) & np.isfinite(zg)
    sim = {k: v for k, v in geo.items() if k not in ("cells", "max_range")}
    renormal = zc >= max_cells  # the shorter cast ends elsewhere: another end cell's normal
    if gone.any():
        zg = np.where(gone, np.inf, zg)
        sim["z_geom"] = zg
        sim["incidence"] = np.where(gone, np.nan, geo["incidence"])
        sim["hit_xy"] = np.where(gone[..., None], geo["origin"], geo["hit_xy"])
        for k in ("cell", "face"):
            sim[k] = np.where(gone, -1, geo[k])
        for k in ("jac_mount", "jac_delay", "jac_sweep"):
            sim[k] = np.where(gone[..., None] if geo[k].ndim == 3 else gone, 0.0, geo[k])
    if renormal.any():
        nrm = geo["normal"].copy()
        nrm[renormal] = caster.surface(geo["origin"][renormal], geo["angle"][renormal],
                                       np.full(int(renormal.sum()), max_cells),
                                       max_range)["normal"]
        sim["normal"] = nrm
    sim["z"] = _scaled(obs, zg, state)
    return sim


def edge_distance(z_sim: np.ndarray, jump: float = EDGE_JUMP_M,
                  max_beams: int = EDGE_MAX_BEAMS) -> np.ndarray:
    """Beams (0..max_beams) from each beam to the nearest simulated depth edge along the scan
    (a jump of more than ``jump`` m, or a change between return and no return)."""
    zz = np.where(np.isfinite(z_sim), z_sim, 1e3)
    d = np.abs(np.diff(zz, axis=1)) > jump  # edge between j and j+1
    s_n, b_n = z_sim.shape
    out = np.full((s_n, b_n), max_beams, dtype=np.int16)
    edge_l = np.zeros((s_n, b_n), bool)  # edge just left of j
    edge_l[:, 1:] = d
    edge_r = np.zeros((s_n, b_n), bool)
    edge_r[:, :-1] = d
    for k in range(max_beams - 1, -1, -1):
        near = np.zeros((s_n, b_n), bool)
        if k == 0:
            near = edge_l | edge_r
        else:
            near[:, k:] |= edge_l[:, :-k] | edge_r[:, :-k]
            near[:, :-k] |= edge_l[:, k:] | edge_r[:, k:]
        out[near] = k
    return out


def residual_table(obs: Observations, sim: dict, scans: np.ndarray | None = None) -> dict:
    """The per-beam table: flat arrays over (scan, beam) of real, simulated, residual, flags,
    incidence, bearing, beam time, scan index, robot speed and turn rate, world end points of
    the real and the simulated return and the distance to the nearest simulated depth edge."""
    idx = np.arange(obs.n_scans) if scans is None else np.asarray(scans)
    zr = obs.z[idx]
    zs = sim["z"]
    s_n, b_n = zr.shape
    real_hit, sim_hit = np.isfinite(zr), np.isfinite(zs)
    both = real_hit & sim_hit
    r = np.where(both, zr - np.where(sim_hit, zs, 0.0), np.nan)
    ang = sim["angle"]
    org = sim["origin"]
    zr0 = np.where(real_hit, zr, 0.0)
    real_xy = org + np.stack([np.cos(ang), np.sin(ang)], axis=-1) * zr0[..., None]
    vel = sim["vel"]
    speed = np.hypot(vel[..., 0], vel[..., 1])
    frac = beam_offsets(b_n, 1.0, "first")
    return {
        "scan": np.repeat(idx, b_n), "beam": np.tile(np.arange(b_n), s_n),
        "stamp": np.repeat(obs.stamps[idx], b_n),
        "beam_time": (obs.stamps[idx][:, None] + frac[None, :] * obs.time_increment * b_n
                      ).ravel(),
        "bearing": np.tile(obs.bearings, s_n), "z_real": zr.ravel(), "z_sim": zs.ravel(),
        "residual": r.ravel(), "real_no_return": (~real_hit).ravel(),
        "sim_no_return": (~sim_hit).ravel(), "incidence_rad": sim["incidence"].ravel(),
        "speed": speed.ravel(), "turn_rate": vel[..., 2].ravel(),
        "real_xy": real_xy.reshape(-1, 2), "sim_xy": sim["hit_xy"].reshape(-1, 2),
        "edge_beams": edge_distance(zs).ravel(),
    }
