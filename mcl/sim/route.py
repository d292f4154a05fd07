"""The route a scene drives: ground-truth base poses over time (straight legs, turns in place
or rounded corners), their interpolation, and the check that the route keeps clear of
obstacles."""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from ..kernels.edt import distance_transform
from ..maps import OccupancyMap
from ..types import wrap_angle
from .scene import RouteSpec


def _corner_keys(route: RouteSpec, wps: np.ndarray, yaw0: float) -> tuple[list, list]:
    """Keyframes for a route with arcs of corner_radius at the interior waypoints."""
    legs = wps[1:] - wps[:-1]
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    heads = np.arctan2(legs[:, 1], legs[:, 0])
    n = len(wps)
    cut = np.zeros(n)  # tangent distance of the arc at each waypoint
    radius = np.zeros(n)
    phis = np.zeros(n)
    for i in range(1, n - 1):
        phi = wrap_angle(heads[i] - heads[i - 1])
        phis[i] = phi
        if abs(phi) < 1e-9 or abs(phi) > math.radians(150.0):
            continue
        half = math.tan(abs(phi) / 2.0)
        cut_i = min(route.corner_radius * half, 0.5 * lengths[i - 1], 0.5 * lengths[i])
        if cut_i > 1e-6:
            cut[i] = cut_i
            radius[i] = cut_i / half
    keys_t, keys_p = [0.0], [(wps[0, 0], wps[0, 1], yaw0)]
    t, yaw = route.pause_s, yaw0
    keys_t.append(t)
    keys_p.append((wps[0, 0], wps[0, 1], yaw))
    turn = wrap_angle(heads[0] - yaw)
    if abs(turn) > 1e-9:
        t += abs(turn) / route.turn_rate
        yaw += turn
        keys_t.append(t)
        keys_p.append((wps[0, 0], wps[0, 1], yaw))
    for i in range(n - 1):
        u = legs[i] / max(lengths[i], 1e-12)
        start = wps[i] + cut[i] * u
        end = wps[i + 1] - cut[i + 1] * u
        t += float(np.hypot(*(end - start))) / route.speed
        keys_t.append(t)
        keys_p.append((end[0], end[1], yaw))
        if i + 1 == n - 1:
            break
        phi = phis[i + 1]
        if radius[i + 1] > 0:
            r = radius[i + 1]
            side = 1.0 if phi > 0 else -1.0
            centre = end + side * r * np.array([-u[1], u[0]])
            rel = end - centre
            v = min(route.speed, route.turn_rate * r)
            dur = r * abs(phi) / v
            m = max(2, int(math.ceil(abs(phi) / math.radians(1.0))))
            for k in range(1, m + 1):
                th = phi * k / m
                c, s = math.cos(th), math.sin(th)
                p = centre + np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]])
                keys_t.append(t + dur * k / m)
                keys_p.append((p[0], p[1], yaw + th))
            t += dur
            yaw += phi
        elif abs(phi) > 1e-9:
            t += abs(phi) / route.turn_rate
            yaw += phi
            keys_t.append(t)
            keys_p.append((wps[i + 1, 0], wps[i + 1, 1], yaw))
    return keys_t, keys_p


def plan_route(route: RouteSpec, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth base poses (K, 3) at times (K,) every ``dt``: pause, then for each leg a
    turn in place towards the next waypoint and a straight drive at constant speed (with
    ``corner_radius`` > 0: arcs at the interior waypoints, at most turn_rate rad/s)."""
    wps = np.asarray(route.waypoints, dtype=np.float64)
    yaw0 = route.start_yaw
    if yaw0 is None:
        d = wps[1] - wps[0]
        yaw0 = math.atan2(d[1], d[0])
    if route.corner_radius > 0:
        keys_t, keys_p = _corner_keys(route, wps, yaw0)
    else:
        keys_t, keys_p = [0.0], [(wps[0, 0], wps[0, 1], yaw0)]
        t, yaw = route.pause_s, yaw0
        keys_t.append(t)
        keys_p.append((wps[0, 0], wps[0, 1], yaw))
        for a, b in zip(wps[:-1], wps[1:]):
            d = b - a
            heading = math.atan2(d[1], d[0])
            turn = wrap_angle(heading - yaw)
            if abs(turn) > 1e-9:
                t += abs(turn) / route.turn_rate
                yaw = yaw + turn  # unwrapped, interpolated linearly
                keys_t.append(t)
                keys_p.append((a[0], a[1], yaw))
            t += float(np.hypot(*d)) / route.speed
            keys_t.append(t)
            keys_p.append((b[0], b[1], yaw))
    kt = np.array(keys_t)
    kp = np.array(keys_p)
    times = np.arange(0.0, kt[-1] + 1e-9, dt)
    poses = np.column_stack([np.interp(times, kt, kp[:, i]) for i in range(3)])
    poses[:, 2] = (poses[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    return times, poses


def interpolate_poses(times: np.ndarray, poses: np.ndarray, t) -> np.ndarray:
    """Poses (3,) or (n, 3) at time(s) ``t``: linear in x, y and unwrapped yaw, clamped to the
    ends (the robot stands still before the start and after the end)."""
    t = np.asarray(t, dtype=np.float64)
    tt = np.atleast_1d(t)
    out = np.column_stack([np.interp(tt, times, poses[:, 0]),
                           np.interp(tt, times, poses[:, 1]),
                           np.interp(tt, times, np.unwrap(poses[:, 2]))])
    out[:, 2] = (out[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    return out if t.ndim else out[0]


def check_route_free(omap: OccupancyMap, poses: np.ndarray, clearance: float = 0.2) -> None:
    """ConfigError naming the first pose of the route that is off the map or too close to an
    obstacle."""
    g = omap.world_to_grid(poses[:, :2])
    ix = np.floor(g[:, 0]).astype(np.int64)
    iy = np.floor(g[:, 1]).astype(np.int64)
    off = (ix < 0) | (iy < 0) | (ix >= omap.width) | (iy >= omap.height)
    if off.any():
        k = int(np.argmax(off))
        raise ConfigError(f"route leaves the map at ({poses[k, 0]:.2f}, {poses[k, 1]:.2f})")
    dist = distance_transform(omap.occupied) * omap.resolution if omap.occupied.any() else None
    if dist is not None:
        bad = dist[iy, ix] < clearance
        if bad.any():
            k = int(np.argmax(bad))
            raise ConfigError(f"route passes within {clearance} m of an obstacle at "
                              f"({poses[k, 0]:.2f}, {poses[k, 1]:.2f})")
