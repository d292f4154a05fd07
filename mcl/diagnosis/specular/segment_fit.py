"""Step 2 of the specular fit: one candidate line fitted by its profile likelihood (the
endpoints as the maximum-sum interval of the per-beam gains ordered along the line, glass
transmission alternated with it; offset and angle on a coarse grid, then Nelder-Mead)."""

from __future__ import annotations

import math

import numpy as np

from ..segments import Beams, SpecularCaster, bias, loglik, near
from .propose import MIN_LENGTH_M

MIRROR_FRONT_M = 0.7
ANGLES_DEG = (-20.0, -10.0, 0.0, 10.0, 20.0)  # mirror turned against the simulated surface


def kadane(s: np.ndarray, d: np.ndarray) -> tuple[float, float, float]:
    """(best sum, s_lo, s_hi) of the maximum-sum run of ``d`` ordered by ``s``."""
    if s.size == 0:
        return 0.0, 0.0, 0.0
    o = np.argsort(s)
    ss, dd = s[o], d[o]
    pre = np.concatenate([[0.0], np.cumsum(dd)])
    mins = np.minimum.accumulate(pre[:-1])
    vals = pre[1:] - mins
    j = int(np.argmax(vals)) + 1
    if vals[j - 1] <= 0:
        return 0.0, 0.0, 0.0
    i = int(np.argmin(pre[:j]))
    lo = 0.5 * (ss[i - 1] + ss[i]) if i > 0 else ss[i] - 0.005
    hi = 0.5 * (ss[j - 1] + ss[j]) if j < ss.size else ss[j - 1] + 0.005
    return float(vals[j - 1]), float(lo), float(hi)


T_GRID = np.linspace(0.01, 0.99, 99)


class SegmentFit:
    """Profile likelihood of one candidate line over the beams near it (training scans)."""

    def __init__(self, sc: SpecularCaster, segs: list, b: Beams, prop: dict, w: float,
                 sigma: float) -> None:
        self.sc, self.segs, self.kind = sc, segs, prop["kind"]
        self.mapped = bool(prop.get("mapped", False))
        a, e = np.asarray(prop["p1"], float), np.asarray(prop["p2"], float)
        self.m0 = 0.5 * (a + e)
        self.alpha0 = math.atan2(e[1] - a[1], e[0] - a[0])
        self.half = 0.5 * float(np.linalg.norm(e - a))
        u0 = (e - a) / (2 * self.half)
        self.n0 = np.array([-u0[1], u0[0]])
        # sensors' side of the line
        side = float(np.median((b.origin[prop["members"]] - self.m0) @ self.n0))
        if side < 0:
            self.n0 = -self.n0
        self.ext = 0.5
        lo, hi = (-0.08, MIRROR_FRONT_M + 0.1) if self.kind == "mirror" else (-0.1, 0.1)
        probe = {"p1": tuple(self.m0 - u0 * self.half), "p2": tuple(self.m0 + u0 * self.half),
                 "lo_ext": self.ext, "hi_ext": self.ext}
        # the rectangle in the probe's own normal: flip the across range if n0 was flipped
        nn = np.array([-u0[1], u0[0]])
        lo_m, hi_m = (lo, hi) if float(nn @ self.n0) > 0 else (-hi, -lo)
        self.b = b.take(near([probe], b, 0.0, lo_m, hi_m))
        self.w, self.sigma = w, sigma
        self.ll_cur = loglik(self.b.zr, self.b.za, self.b.zb, self.b.pa, w, sigma, b.rmax)
        self.n_evals = 0

    def line(self, c: float, da: float) -> tuple[np.ndarray, np.ndarray]:
        al = self.alpha0 + da
        u = np.array([math.cos(al), math.sin(al)])
        return self.m0 + c * self.n0, u

    def evaluate(self, x, sigma: float | None = None, t_fixed: float | None = None,
                 sub: np.ndarray | None = None) -> dict:
        """Best endpoints (and transmission) for the line x = (offset, angle change), over
        the beams ``sub`` of the fit's beams (None: all)."""
        self.n_evals += 1
        c, da = float(x[0]), float(x[1])
        bb = self.b if sub is None else self.b.take(sub)
        ll_cur = self.ll_cur if sub is None else self.ll_cur[sub]
        p0, u = self.line(c, da)
        s_lo, s_hi = -self.half - self.ext, self.half + self.ext
        cand = {"kind": self.kind, "p1": tuple(p0 + s_lo * u), "p2": tuple(p0 + s_hi * u),
                "transmission": 0.5}
        segs = self.segs + [cand]
        out = self.sc.cast(segs, bb.origin, bb.angle, bb.rmax / max(bb.scale, 1e-3) + 1.0)
        k = np.flatnonzero(out["first"] == len(segs) - 1)
        res = {"gain": 0.0, "s": (0.0, 0.0), "t": None, "p0": p0, "u": u}
        if k.size == 0:
            return res
        sg = self.sigma if sigma is None else sigma
        zr = bb.zr[k]
        za, zb = bias(out["z_a"][k], bb), bias(out["z_b"][k], bb)
        if sigma is None:
            cur = ll_cur[k]
        else:
            cur = loglik(zr, bb.za[k], bb.zb[k], bb.pa[k], self.w, sg, bb.rmax)
        s = (out["cross"][k] - p0) @ u
        if self.kind == "mirror":
            d = loglik(zr, za, zb, out["p_a"][k], self.w, sg, self.b.rmax) - cur
            g, lo, hi = kadane(s, d)
            res.update(gain=g, s=(lo, hi))
            return res
        # glass: alternate between the interval and the transmission. A pane the map lacks
        # can not be told from a mapped wall it lies on, so it ends where the map is
        # occupied; a pane the map draws as a wall lies on its occupied cells (within half a
        # cell across the line).
        cross = out["cross"][k]
        if self.mapped:
            nv = np.array([-u[1], u[0]]) * 0.5 * self.sc.res
            barred = ~(self.sc.occupied_at(cross) | self.sc.occupied_at(cross + nv)
                       | self.sc.occupied_at(cross - nv))
        else:
            barred = self.sc.occupied_at(cross)
        cw = self.w / (sg * math.sqrt(2 * math.pi))
        with np.errstate(invalid="ignore", over="ignore"):
            ga = np.where(np.isfinite(za), np.exp(-0.5 * ((zr - np.nan_to_num(za, posinf=0))
                                                          / sg) ** 2), 0.0)
            gb = np.where(np.isfinite(zb), np.exp(-0.5 * ((zr - np.nan_to_num(zb, posinf=0))
                                                          / sg) ** 2), 0.0)
        u0 = (1 - self.w) / self.b.rmax
        t = 0.5 if t_fixed is None else t_fixed
        g, lo, hi = 0.0, 0.0, 0.0
        for _ in range(3):
            d = np.log(cw * (t * ga + (1 - t) * gb) + u0) - cur
            d[barred] = -50.0
            g, lo, hi = kadane(s, d)
            if g <= 0 or t_fixed is not None:
                break
            inside = (s >= lo) & (s <= hi)
            tab = np.log(cw * (T_GRID[None, :] * ga[inside, None]
                               + (1 - T_GRID[None, :]) * gb[inside, None]) + u0).sum(0)
            j = int(np.argmax(tab))
            t = float(T_GRID[j])
            if 0 < j < T_GRID.size - 1:  # parabola through the grid maximum
                den = tab[j - 1] - 2 * tab[j] + tab[j + 1]
                if den < 0:
                    t += 0.5 * (tab[j - 1] - tab[j + 1]) / den * (T_GRID[1] - T_GRID[0])
        res.update(gain=g, s=(lo, hi), t=t)
        return res

    def run(self) -> dict | None:
        """The fitted segment {kind, p1, p2, transmission, gain} or None."""
        from scipy.optimize import minimize

        if self.b.zr.size == 0:
            return None
        coarse_sigma = max(self.sigma, 0.03)
        sub = np.arange(0, self.b.zr.size, 3)  # coarse stages on every third beam
        c0 = a0 = 0.0
        if self.kind == "mirror":  # it may stand up to MIRROR_FRONT_M in front, turned
            grid = [(c, a) for a in np.radians(ANGLES_DEG)
                    for c in np.arange(-0.05, MIRROR_FRONT_M + 1e-9, 0.1)]
            vals = [self.evaluate(x, max(coarse_sigma, 0.1), sub=sub)["gain"] for x in grid]
            c0, a0 = grid[int(np.argmax(vals))]
            grid = [(c, a) for a in a0 + np.radians([-3.0, 0.0, 3.0])
                    for c in c0 + np.arange(-0.06, 0.06 + 1e-9, 0.03)]
            vals = [self.evaluate(x, max(coarse_sigma, 0.05), sub=sub)["gain"] for x in grid]
            c0, a0 = grid[int(np.argmax(vals))]
        grid = c0 + np.arange(-0.04, 0.04 + 1e-9, 0.01)
        vals = [self.evaluate((c, a0), coarse_sigma, sub=sub)["gain"] for c in grid]
        c0 = float(grid[int(np.argmax(vals))])
        if max(vals) <= 0:
            return None
        best = {"x": np.array([c0, a0]), "f": -self.evaluate((c0, a0))["gain"]}

        def f(x):
            v = -self.evaluate(x)["gain"]
            if v < best["f"]:
                best.update(x=np.array(x, float), f=v)
            return v

        simplex = np.array([[c0, a0], [c0 + 0.01, a0], [c0, a0 + 0.004]])
        minimize(f, simplex[0], method="Nelder-Mead",
                 options={"initial_simplex": simplex, "xatol": 1e-3, "fatol": 0.5,
                          "maxiter": 25})
        r = self.evaluate(best["x"])
        if r["gain"] <= 0:
            return None
        lo, hi = r["s"]
        seg = {"kind": self.kind, "p1": tuple(float(v) for v in r["p0"] + lo * r["u"]),
               "p2": tuple(float(v) for v in r["p0"] + hi * r["u"]), "gain": r["gain"]}
        if self.kind == "glass":
            seg["transmission"] = r["t"]
            seg["mapped"] = self.mapped
        if hi - lo < MIN_LENGTH_M / 2:
            return None
        return seg
