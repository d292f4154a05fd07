"""Mirrors and glass panes the map lacks (effects ``mirror`` and ``glass`` of
:mod:`mcl.sim`): propose them from the residuals, fit them with the simulator's segment
ray caster and score them on held-out scans like every other effect.

Signatures in r = z_real - z_sim (at the current model, reliable beams, both returning):

- mirror: persistent r >> 0 (the real beam was reflected and travelled farther), on beams whose
  *simulated* surface points lie on a line: a mirror hung on a mapped wall puts them on the
  wall, a free-standing one puts them on what stands behind it;
- glass: persistent r << 0 on beams whose *real* end points lie on a line in free space (a
  share of the beams returns from the pane, the others pass it and agree with the map);
- glass the map draws as a wall (``mapped`` panes: glass fronts and partitions on a floor
  plan): persistent r >> 0 at a rate on beams whose simulated surface points lie on the
  mapped wall (the beams that pass the pane return from the room behind, the others from the
  pane, where the map says). Proposed like a mirror, fitted like a pane with the wall cells
  under it carved (the passing beams go on through the map behind it), its ends on the
  mapped wall's occupied cells; mirror and pane fits of one cluster compete by their gain.
  A beam that passes one pane and meets another is scored with the first pane's two outcomes
  only (the second pane's return is an outlier), so a pane in front of another one comes out
  with a transmission biased low (0.84 for 0.9 in front of a 0.6 partition).

Method (the steps are the modules :mod:`.propose`, :mod:`.segment_fit`, :mod:`.select`;
the caster and the beam table are the shared :mod:`mcl.diagnosis.segments`):

1. Propose: RANSAC lines through those points, split into runs along the line (gaps over
   ``GAP_M``); a run holding at least ``MIN_BEAMS`` beams from ``MIN_SCANS`` scans is a
   candidate segment.
2. Fit: a candidate line (offset along its normal, angle) is scored by re-casting the beams
   that pass near it with the project's segment caster
   (:func:`mcl.kernels.segments.cast_world_rays`: specular reflection with the simulator's
   normal-return rule, glass passing with a probability) against the map grid, with the wall
   cells within ``CARVE_M`` of the segment (and along it) cleared as the simulator clears
   them; the last leg of a
   reflected ray and the leg behind a pane are refined to the wall line like every simulated
   range of the diagnosis (:class:`mcl.diagnosis.residuals.MapCaster`). For one line the
   log-likelihood gain of each beam for "the beam meets the segment" over "it does not" is
   ordered by where the beam crosses the line; the endpoints are the maximum-sum interval of
   that sequence, the exact profile likelihood over the endpoints. Glass transmission is
   maximized in the same loop (its likelihood: the pane return with probability 1 - t, the
   map behind with t); a pane ends where the map is occupied (it can not be told from a
   mapped wall it lies on). Offset and angle: a coarse grid (mirrors: up to
   ``MIRROR_FRONT_M`` in front of the simulated surface and turned by up to 20 deg, for one
   that stands free), then Nelder-Mead.
3. Score: proposal and fit are repeated on the training scans of every fold and the fit is
   scored on the held-out scans against the model without it, with the hit-mixture nuisance (w,
   sigma) of each model fitted on the training scans (:mod:`mcl.diagnosis.model`). Acceptance is
   the shared rule over the held-out folds whose scans see the segment (a surface seen from one
   stretch of the route holds no evidence in the others): gain per beam above the margin,
   positive in all but one of them. Candidates are cross-validated in the order of their
   in-sample gain; the first accepted joins the model and the search goes on with it in place
   (greedy). Uncertainties are the jackknife spread of the fold fits.

The range likelihood is that of :mod:`mcl.diagnosis.model` (``w N(r; 0, sigma) + (1 - w) /
range_max`` over the reliable beams where the real scan returns); a beam whose first surface is
a fitted pane has the two-component prediction above (residual tables and fit summaries use the
component nearest the real range). Geometric effects are held at the model's values (fitted on
all scans). Beams the real sensor returned nothing for are not scored (a mirror that sends a
beam into the void is seen only through the beams that do return). Beams are gathered for a
candidate along their straight first leg, so a candidate met only after a reflection at an
accepted mirror is not fitted on those beams (they are scored, though).
"""

from __future__ import annotations

import numpy as np

from ..model import Context, Model
from ..segments import beams_of, nearest, overlay
from .select import select_specular, significant


class Specular:
    """The family object of ``mirror`` and ``glass``."""

    effects = ("mirror", "glass")

    def significant(self, name: str, params: dict, nominal_sigma: float) -> bool:
        return significant(params)

    def explain(self, name: str, p: dict) -> str:
        segs = p.get("segments", [])
        n = len(segs)
        tot = sum(p.get("length_m", [])) if isinstance(p.get("length_m"), list) else p.get(
            "length_m", 0.0)
        if name == "mirror":
            return (f"{n} mirror segment(s) ({tot:.2f} m in all) that the map lacks: beams "
                    f"meeting them are reflected and return from the mirrored structure, longer "
                    f"than the map says (a specular surface, e.g. a mirror or polished panel).")
        t = p.get("transmission")
        tl = t if isinstance(t, list) else [t]
        mp = p.get("mapped", [False] * len(tl))
        mp = mp if isinstance(mp, list) else [mp] * len(tl)
        out = []
        lens = p.get("length_m", [])
        lens = lens if isinstance(lens, list) else [lens]
        for on_map in (False, True):
            ts = [v for v, m in zip(tl, mp) if m == on_map]
            if not ts:
                continue
            ln = sum(v for v, m in zip(lens, mp) if m == on_map)
            tt = ", ".join(f"{v:.2f}" for v in ts)
            if on_map:
                out.append(f"{len(ts)} glass pane(s) ({ln:.2f} m in all) that the map draws as "
                           f"walls: a beam meeting one passes with probability {tt} and returns "
                           f"from what lies behind, longer than the map says, otherwise from "
                           f"the pane (transparent glass fronts or partitions).")
            else:
                out.append(f"{len(ts)} glass pane(s) ({ln:.2f} m in all) that the map lacks: a "
                           f"beam meeting one passes with probability {tt} and otherwise "
                           f"returns from the pane, shorter than the map says (transparent "
                           f"glass).")
        return " ".join(out) if out else (f"{n} glass pane(s) ({tot:.2f} m in all).")

    def profile(self, name: str, p: dict, unc: dict) -> dict:
        out = {"segments": [list(map(float, s)) for s in p["segments"]]}
        if "segments" in unc:
            out["segments_std"] = unc["segments"]
        if name == "glass":
            out["transmission"] = p["transmission"]
            if "transmission" in unc:
                out["transmission_std"] = unc["transmission"]
        return out

    def fit(self, ctx: Context, model: Model, found: list) -> tuple[Model, list, list, list]:
        """Mirror and glass segments on top of the geometric model (sets ``model.specular``;
        :func:`.select.select_specular`)."""
        accepted, rejected = select_specular(ctx, model)
        return model, accepted, rejected, []

    def plot_data(self, ctx, model) -> dict | None:
        """End points (map frame) of the beams meeting the model's segments: real, simulated
        without and with them, for the before/after figure."""
        if not model.specular:
            return None
        sc = ctx.segment_caster
        b = beams_of(ctx, model)  # the geometry only: z0 is without the segments
        za, zb, pa, first = overlay(sc, model.specular, b)
        hit = np.flatnonzero(first >= 0)
        if hit.size > 20000:
            hit = hit[np.linspace(0, hit.size - 1, 20000).astype(int)]
        d = np.column_stack([np.cos(b.angle[hit]), np.sin(b.angle[hit])])
        za_n = nearest(b.zr[hit], za[hit], zb[hit])
        fin0, fin1 = np.isfinite(b.z0[hit]), np.isfinite(za_n)
        return {"real": b.real_xy[hit],
                "before": (b.origin[hit] + d * np.nan_to_num(b.z0[hit], posinf=0)[:, None])[fin0],
                "after": (b.origin[hit] + d * np.nan_to_num(za_n, posinf=0)[:, None])[fin1],
                "segments": [dict(s) for s in model.specular]}


SPECULAR = Specular()
