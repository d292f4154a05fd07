"""NumPy reference for the tests: the nearest hit of a ray on line segments."""

from __future__ import annotations

import math

import numpy as np


def ray_hit(o, d, segs) -> tuple[float, int]:
    """(distance, segment index) of the nearest hit of the ray from ``o`` along ``d`` (a unit
    vector, or an angle in radians) on ``segs`` [(x1, y1, x2, y2), ...]; (inf, -1) if none."""
    if np.ndim(d) == 0:
        d = np.array([math.cos(d), math.sin(d)])
    best, idx = math.inf, -1
    for k, (x1, y1, x2, y2) in enumerate(segs):
        e = np.array([x2 - x1, y2 - y1])
        den = d[0] * e[1] - d[1] * e[0]
        if abs(den) < 1e-12:
            continue
        w = np.array([x1, y1]) - o
        t = (w[0] * e[1] - w[1] * e[0]) / den
        v = (w[0] * d[1] - w[1] * d[0]) / den
        if 1e-9 < t < best and 0.0 <= v <= 1.0:
            best, idx = t, k
    return best, idx
