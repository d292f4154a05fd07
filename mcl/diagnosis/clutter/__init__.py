"""Mixed pixels at depth edges and objects the map lacks (effects ``mixed_pixels`` and
``unmapped_objects`` of :mod:`mcl.sim`): fitted at the current model (its geometric
effects and mirror / glass segments held) and scored on held-out scans like every effect.

The two likelihood terms are over disjoint beam sets: mixed pixels over the beams within one
beam of a simulated depth edge (which the range part of :mod:`mcl.diagnosis.model` leaves out),
unmapped objects over the beams at least two beams from one. So the greedy combination reduces
to accepting each on its own held-out gain; accepted ones are listed largest gain first.

The two effects are the modules :mod:`.mixed_pixels` and :mod:`.unmapped`.

Glass (:mod:`..specular`) competes for the same returns; :func:`select_clutter` takes a glass
finding back when its panes lie in a moving region, or in persistent ones that gain more alone
or let no more than ``OPAQUE_T`` of the beams through (an opaque object's faces).
"""

from __future__ import annotations

import math

import numpy as np

from ..model import Candidate, Context, Model, accept, full_simulation
from .mixed_pixels import MIN_EDGE_BEAMS, cv_mixed_pixels
from .unmapped import PAD_M, cv_unmapped

OPAQUE_T = 0.1  # a "glass pane" passing fewer beams than this is an opaque surface


def significant(name: str, p: dict) -> bool:
    if name == "mixed_pixels":  # a footprint of at least a tenth of the beam spacing
        return p["beam_width_rad"] >= max(0.1 * p.get("beam_spacing_rad", 0.0), 5e-4)
    return bool(p["where"]) or p["short_weight"] >= 0.005


def _inside(seg, regions: list, margin: float = 0.2) -> bool:
    """Both end points of segment [x1, y1, x2, y2] within ``margin`` of one region's box."""
    for r in regions:
        u = np.array([math.cos(r["yaw_rad"]), math.sin(r["yaw_rad"])])
        v = np.array([-u[1], u[0]])
        p = np.array([seg[0:2], seg[2:4]], dtype=np.float64) - np.asarray(r["center_xy"])
        if (np.all(np.abs(p @ u) <= r["half_size_m"][0] + margin)
                and np.all(np.abs(p @ v) <= r["half_size_m"][1] + margin)):
            return True
    return False


def select_clutter(ctx, model, found: list | None = None) -> tuple[list, list]:
    """Fit, score and accept ``mixed_pixels`` and ``unmapped_objects`` on top of ``model``;
    sets ``model.clutter`` ({effect: parameters, with ``loglik_gain``: in-sample nats over the
    model without it}) and returns (accepted candidates, rejected ones).

    ``found``: the findings accepted so far, edited in place. Glass and an unmapped object
    both explain returns shorter than the map; an object's faces fit as glass panes that let
    (almost) nothing through. So when a glass finding has been accepted, unmapped objects are
    also fitted without it; when every pane lies in one of their regions, in a moving one or
    in a persistent one that either lets through less than OPAQUE_T of the beams (is there a
    return from behind? no) or whose objects alone gain more on held-out scans than the glass
    with unmapped objects on top, the glass finding is taken back (rejected, its panes out of
    ``model.specular``). A glass finding with panes elsewhere is kept whole."""
    sim = full_simulation(ctx, model)
    accepted, rejected = [], []
    cm, _ = cv_mixed_pixels(ctx, model, sim)
    if cm is None:
        cm = Candidate("mixed_pixels", {"beam_width_rad": 0.0}, {}, [], 0, 0.0)
        cm.reason = f"fewer than {MIN_EDGE_BEAMS} beams next to a depth edge"
    else:
        accept(ctx, cm, significant("mixed_pixels", cm.params))
    cu = cv_unmapped(ctx, sim)
    accept(ctx, cu, significant("unmapped_objects", cu.params))
    glass = [f for f in (found if found is not None else []) if f.name == "glass"]
    if glass:
        m0 = Model({k: dict(v) for k, v in model.geometric.items()}, model.stamp_beam,
                        model.raydrop, specular=[dict(s) for s in model.specular
                                                 if s.get("kind") != "glass"])
        ca = cv_unmapped(ctx, full_simulation(ctx, m0))
        accept(ctx, ca, significant("unmapped_objects", ca.params))
        g_glass = sum(g.gain_per_beam for g in glass)
        g_top = cu.gain_per_beam if cu.accepted else 0.0
        regs = ca.params["where"]
        pers = [r for r in regs if r["persistent"]]
        moving = [r for r in regs if not r["persistent"]]
        better = ca.gain_per_beam > g_glass + g_top
        why = []  # per pane: why it is an object's (None: it may be glass)
        for g in glass:
            segs = g.params.get("segments", [])
            ts = np.broadcast_to(np.atleast_1d(g.params.get("transmission", 1.0)), (len(segs),))
            mp = np.broadcast_to(np.atleast_1d(g.params.get("mapped", False)), (len(segs),))
            for sg, t, on_map in zip(segs, ts, mp):
                if on_map:  # a pane the map draws as a wall passes beams longer: no object
                    why.append(None)
                elif _inside(sg, moving):
                    why.append("a moving object's returns (runs of neighbouring beams that "
                               "leave the place free most of the time)")
                elif _inside(sg, pers) and (t < OPAQUE_T or better):
                    why.append(f"an opaque object's face (transmission {t:.2f})" if t < OPAQUE_T
                               else "a persistent object's face")
                else:
                    why.append(None)
        if ca.accepted and why and all(w is not None for w in why):
            for g in glass:
                found.remove(g)
                g.accepted = False
                g.reason = (f"its panes are unmapped objects the map lacks, not glass: "
                            f"{'; '.join(sorted(set(why)))} (held-out gain of the unmapped "
                            f"objects alone {ca.gain_per_beam:.4f} nats/beam, glass with "
                            f"unmapped objects on top {g_glass + g_top:.4f})")
                rejected.append(g)
            model.specular = m0.specular
            cu = ca
    clutter = {}
    for c in (cm, cu):
        if c.accepted:
            accepted.append(c)
            clutter[c.name] = {**c.params, "loglik_gain": c.loglik_gain}
        else:
            rejected.append(c)
    accepted.sort(key=lambda c: -c.gain_per_beam)
    model.clutter = clutter
    return accepted, rejected


class Clutter:
    """The family object of ``mixed_pixels`` and ``unmapped_objects``."""

    effects = ("mixed_pixels", "unmapped_objects")

    def significant(self, name: str, params: dict, nominal_sigma: float) -> bool:
        return significant(name, params)

    def explain(self, name: str, p: dict) -> str:
        if name == "mixed_pixels":
            w = p["beam_width_rad"]
            sp = p.get("beam_spacing_rad") or float("nan")
            return (f"At depth edges the beam's footprint (half-width {1000 * w:.1f} mrad, "
                    f"{w / sp:.2f} of the beam spacing) straddles the near and the far surface and "
                    f"the scanner returns a range between the two: mixed pixels from the beam's "
                    f"divergence.")
        regs = p.get("where", [])
        parts = []
        for r in regs:
            x, y = r["center_xy"]
            if r["persistent"]:
                see = (f", but lets {1 - r['block_probability']:.0%} of the beams crossing it "
                       f"through: partly see-through, e.g. glass" if r["block_probability"] < 0.5
                       else "")
                parts.append(f"an object the map lacks stands at ({x:.2f}, {y:.2f}) through the "
                             f"recording (the map changed{see})")
            else:
                parts.append(f"something moves around ({x:.2f}, {y:.2f}) at about "
                             f"{r.get('speed_m_s', 0.0):.1f} m/s and leaves the place free most of "
                             f"the time (people)")
        if p.get("short_weight", 0.0) >= 0.005:
            parts.append(f"{100 * p['short_weight']:.1f} % of all beams return a random short "
                         f"reading (rate {p['short_rate']:.2f} /m)")
        return ("Real ranges are shorter than the map allows: " + "; ".join(parts or ["-"])
                + ": unmapped objects block the beam before the mapped surface.")

    def profile(self, name: str, p: dict, unc: dict) -> dict:
        if name == "mixed_pixels":
            out = {"beam_width_rad": float(p["beam_width_rad"]), "sub_rays": int(p["sub_rays"]),
                   "edge_tol_m": float(p["edge_tol_m"])}
            if "beam_width_rad" in unc:
                out["beam_width_rad_std"] = float(unc["beam_width_rad"])
            return out
        regs = p.get("where", [])
        out = {"short_weight": float(p["short_weight"])}
        if p.get("short_rate"):
            out["short_rate"] = float(p["short_rate"])
        for k in out.copy():
            if k in unc:
                out[f"{k}_std"] = float(unc[k])
        if regs and all(r["persistent"] for r in regs):
            out.update(persistent=True, where=[[round(v, 4) for v in r["circle"]] for r in regs])
            return out
        people = []
        for r in regs:
            if r["persistent"]:
                cx, cy, rad = r["circle"]
                people.append({"position": [round(cx, 4), round(cy, 4)], "radius": round(rad, 4)})
                continue
            c = np.asarray(r["center_xy"])
            rad = float(np.clip(r["half_size_m"][1] - PAD_M, 0.1, 0.5))
            u = np.array([math.cos(r["yaw_rad"]), math.sin(r["yaw_rad"])])
            reach = max(r["half_size_m"][0] - PAD_M - rad, 0.05)
            path = [[round(float(v), 4) for v in c - reach * u],
                    [round(float(v), 4) for v in c + reach * u]]
            people.append({"path": path, "radius": round(rad, 4),
                           "speed": round(max(r.get("speed_m_s", 0.0), 0.05), 4)})
        out.update(persistent=False, people=people)
        return out

    def fit(self, ctx: Context, model: Model, found: list) -> tuple[Model, list, list, list]:
        """Mixed pixels and unmapped objects on top of ``model`` (:func:`select_clutter`;
        may take a glass finding in ``found`` back)."""
        accepted, rejected = select_clutter(ctx, model, found)
        return model, accepted, rejected, []

    def plot_data(self, accepted: list) -> dict | None:
        """What :func:`figure` draws, from the accepted candidates."""
        data = {c.name: c.plot for c in accepted if getattr(c, "plot", None) is not None
                and c.name in ("mixed_pixels", "unmapped_objects")}
        return data or None


CLUTTER = Clutter()
