"""Step 5 of the method, the endpoint update: observed segments are never longer than the
true mirror (the beams at the frame bounce unpredictably), so a track's ends grow toward the
true extent; here, robustly (see mirror_pre.tracking.Track.ends):

* :func:`robust_end`: one end from the inner and outer end observations (its balance point
  _balance); :func:`sort_projections`, :func:`robust_end_ordered`: the same with the
  projections kept sorted between calls (:class:`EndSightings`);

The direction of an end is ``along = (tx, ty, sign)``: the line's unit tangent and +1 for the
end at larger s, -1 for the other; the rule's options are :class:`EndOptions`.
* :func:`end_weight`: the weight of an end observation (range and incidence);
  :func:`cos_incidence`.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from .common import sort_small

#: the rule's options: the k-th most extreme inner end bounds the mirror; outer points more
#: than mid_near inside that bound are not ends; observations weighing less than w_rel of the
#: best are left out unless they weigh at least w_good
EndOptions = namedtuple("EndOptions", ["k", "mid_near", "w_good", "w_rel"])
#: one side's end observations (m, 3) (x, y, weight), the permutation ``order`` that sorted
#: them last and over how many of them (n_sorted; new ones at the end)
EndSightings = namedtuple("EndSightings", ["points", "order", "n_sorted"])


@njit(cache=True)
def robust_end(q: np.ndarray, p: np.ndarray, along, fallback: float, opt) -> float:
    """One end of a track along sign * (tx, ty) (``along``) from its inner (q) and outer (p)
    end observations (x, y, weight), opt: EndOptions; see mirror_pre.tracking.Track.ends.
    f(e) = #(q > e) - #(p < e) is evaluated on the gaps between the distinct sorted values
    (one merge sweep: f only falls along it). Not beyond both the k-th most extreme inner
    point and every outer one: inner points beyond the k-th extreme are strays unless an
    outer point lies beyond them too (a lone stray and a lone outer point short of it
    would otherwise balance half way out)."""
    tx, ty, sign = along
    k, mid_near, w_good, w_rel = opt.k, opt.mid_near, opt.w_good, opt.w_rel
    nq = q.shape[0]
    if nq == 0:
        return fallback
    w_best = 0.0
    for a in range(nq):
        w_best = max(w_best, q[a, 2])
    for a in range(p.shape[0]):
        w_best = max(w_best, p[a, 2])
    w_min = min(w_good, w_rel * w_best)
    qv = np.empty(nq)
    m = 0
    for a in range(nq):
        if q[a, 2] >= w_min:
            qv[m] = sign * (tx * q[a, 0] + ty * q[a, 1])
            m += 1
    if m == 0:
        return fallback
    qs = qv[:m]
    sort_small(qs)
    kk = min(k, m)
    bound = qs[m - kk]
    pv = np.empty(max(p.shape[0], 1))
    npv = 0
    for a in range(p.shape[0]):
        if p[a, 2] >= w_min:
            v = sign * (tx * p[a, 0] + ty * p[a, 1])
            if v >= bound - mid_near:
                pv[npv] = v
                npv += 1
    if npv == 0:
        return bound
    ps = pv[:npv]
    sort_small(ps)
    return min(_balance(qs, m, ps, npv), max(bound, ps[npv - 1]))


@njit(cache=True)
def _balance(qs: np.ndarray, m: int, ps: np.ndarray, npv: int) -> float:
    """robust_end's crossing of f(e) = #(q > e) - #(p < e) for sorted qs[:m], ps[:npv]
    (both non-empty)."""
    # sweep the merged values; after each run of equal values x (the value below the gap)
    # f = (m - q's consumed) - p's consumed
    iq = 0
    ip = 0
    have_zero = False
    lo = 0.0
    hi = 0.0
    first = min(qs[0], ps[0])
    while iq < m or ip < npv:
        if ip >= npv or (iq < m and qs[iq] <= ps[ip]):
            x = qs[iq]
        else:
            x = ps[ip]
        while iq < m and qs[iq] == x:
            iq += 1
        while ip < npv and ps[ip] == x:
            ip += 1
        f = (m - iq) - ip
        if f == 0:
            if not have_zero:
                have_zero = True
                lo = x
            # the value above this gap (the last value above the last gap)
            if iq < m or ip < npv:
                if ip >= npv or (iq < m and qs[iq] <= ps[ip]):
                    hi = qs[iq]
                else:
                    hi = ps[ip]
            else:
                hi = x
        elif f < 0:
            if have_zero:
                break
            return x
    if have_zero:
        return 0.5 * (lo + hi)
    return first


@njit(cache=True)
def sort_projections(sightings, along, vals: np.ndarray) -> None:
    """vals[:n] = the sorted sign * (t . pts[a]) of the n = len(pts) points of ``sightings``
    (EndSightings), order[:n] the permutation: the one of the previous call (over its
    n_sorted points; new points at the end) insertion-sorted, which is O(n) when the line
    moved little since."""
    pts = sightings.points
    order = sightings.order
    n_prev = sightings.n_sorted
    tx, ty, sign = along
    n = pts.shape[0]
    for a in range(min(n_prev, n), n):
        order[a] = a
    for i in range(n):
        a = order[i]
        vals[i] = sign * (tx * pts[a, 0] + ty * pts[a, 1])
    for i in range(1, n):
        v = vals[i]
        o = order[i]
        j = i - 1
        while j >= 0 and vals[j] > v:
            vals[j + 1] = vals[j]
            order[j + 1] = order[j]
            j -= 1
        vals[j + 1] = v
        order[j + 1] = o


@njit(cache=True)
def robust_end_ordered(inner, outer, along, fallback: float, opt) -> float:
    """robust_end with the points kept sorted between calls: ``inner``, ``outer``
    (EndSightings) the inner and outer end observations with their permutations as last
    sorted (sort_projections). The same result."""
    q = inner.points
    oq = inner.order
    p = outer.points
    op = outer.order
    k, mid_near, w_good, w_rel = opt.k, opt.mid_near, opt.w_good, opt.w_rel
    nq = q.shape[0]
    npp = p.shape[0]
    if nq == 0:
        return fallback
    w_best = 0.0
    for a in range(nq):
        w_best = max(w_best, q[a, 2])
    for a in range(npp):
        w_best = max(w_best, p[a, 2])
    w_min = min(w_good, w_rel * w_best)
    vq = np.empty(nq)
    sort_projections(inner, along, vq)
    m = 0
    for i in range(nq):
        if q[oq[i], 2] >= w_min:
            vq[m] = vq[i]
            m += 1
    if m == 0:
        return fallback
    bound = vq[m - min(k, m)]
    vp = np.empty(max(npp, 1))
    sort_projections(outer, along, vp)
    npv = 0
    for i in range(npp):
        if p[op[i], 2] >= w_min and vp[i] >= bound - mid_near:
            vp[npv] = vp[i]
            npv += 1
    if npv == 0:
        return bound
    return min(_balance(vq, m, vp, npv), max(bound, vp[npv - 1]))


@njit(cache=True)
def end_weight(range_m: float, cos_inc: float) -> float:
    """tracking.end_weight: 1 / (2 cm^2 + (range * 1 deg / cos(incidence))^2)."""
    a = range_m * 0.0175 / max(abs(cos_inc), 0.1)
    return 1.0 / (0.02 ** 2 + a * a)


@njit(cache=True)
def cos_incidence(nx, ny, px, py, lx, ly) -> float:
    """|cos| of the angle between the ray laser -> (px, py) and the normal (nx, ny)."""
    d = math.sqrt((px - lx) ** 2 + (py - ly) ** 2)
    return abs(nx * (px - lx) + ny * (py - ly)) / d if d > 0 else 1.0
