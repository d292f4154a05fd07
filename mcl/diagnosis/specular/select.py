"""Step 3 of the specular fit: proposals and fits repeated on the training scans of every fold,
scored on the held-out ones; greedy: the first accepted segment joins the model and the search
goes on with it in place; one finding per kind."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model import Candidate, fit_mixture, jackknife_std, rmse
from ..residuals import edge_distance
from ..segments import Beams, SpecularCaster, apply_to_sim, beams_of, loglik, nearest, overlay
from .propose import MAX_SEGMENTS, MIN_BEAMS, MIN_LENGTH_M, MIN_SCANS, propose
from .segment_fit import SegmentFit

MAX_ROUNDS = 7
MAX_PER_KIND = {"mirror": MAX_SEGMENTS, "glass": 6}  # glass fronts come in several panes


def _mixture(b: Beams, za, zb, pa, first) -> tuple[float, float]:
    z = np.where(first >= 0, nearest(b.zr, za, zb), b.z0)
    with np.errstate(invalid="ignore"):
        r = np.where(np.isfinite(z), b.zr - np.where(np.isfinite(z), z, 0), np.nan)
    return fit_mixture(r, b.rmax)


def _same(a: dict, b: dict) -> bool:
    """Two segments on about the same line, overlapping."""
    pa1, pa2 = np.asarray(a["p1"]), np.asarray(a["p2"])
    pb1, pb2 = np.asarray(b["p1"]), np.asarray(b["p2"])
    ua = (pa2 - pa1) / np.linalg.norm(pa2 - pa1)
    ub = (pb2 - pb1) / np.linalg.norm(pb2 - pb1)
    if abs(float(ua @ ub)) < math.cos(math.radians(15)):
        return False
    na = np.array([-ua[1], ua[0]])
    mb = 0.5 * (pb1 + pb2)
    if abs(float((mb - pa1) @ na)) > 0.8:
        return False
    ta = sorted([0.0, float((pa2 - pa1) @ ua)])
    tb = sorted([float((pb1 - pa1) @ ua), float((pb2 - pa1) @ ua)])
    return min(ta[1], tb[1]) - max(ta[0], tb[0]) > -0.2


def _oriented(seg: dict, ref: dict) -> list:
    p1, p2 = np.asarray(seg["p1"]), np.asarray(seg["p2"])
    r1, r2 = np.asarray(ref["p1"]), np.asarray(ref["p2"])
    if np.hypot(*(p1 - r1)) + np.hypot(*(p2 - r2)) > np.hypot(*(p2 - r1)) + np.hypot(*(p1 - r2)):
        p1, p2 = p2, p1
    return [float(p1[0]), float(p1[1]), float(p2[0]), float(p2[1])]


@dataclass
class _State:
    sc: SpecularCaster
    beams: Beams  # all scans, current model
    segs: list  # accepted, in order


def _refresh(st: _State) -> None:
    b = st.beams
    b.za, b.zb, b.pa, b.first = overlay(st.sc, st.segs, b)


def _fit_on(st: _State, train: np.ndarray, kind: str, target: dict | None, seed: int
            ) -> dict | None:
    """Propose and fit a segment of ``kind`` on the beams of scans ``train``; with
    ``target`` the proposal on about the same line as target."""
    bt = st.beams.take(np.isin(st.beams.scan, train))
    w, s = _mixture(bt, bt.za, bt.zb, bt.pa, bt.first)
    mapped = bool(target is not None and target.get("mapped", False))
    props = propose(bt, kind, s, seed, mapped=mapped)
    if target is not None:
        props = [p for p in props if _same(target, p)]
    if not props:
        return None
    prop = props[0]
    f = SegmentFit(st.sc, st.segs, bt, prop, w, s).run()
    if f is not None:
        f["proposal_beams"] = prop["n_beams"]
    return f


def _score(st: _State, seg: dict, train: np.ndarray, test: np.ndarray) -> float:
    """Held-out log-likelihood gain (nats) of adding ``seg`` on scans ``test``."""
    b = st.beams
    mtr, mte = np.isin(b.scan, train), np.isin(b.scan, test)
    segs = st.segs + [seg]
    bt = b.take(mtr)
    cur_tr = (bt.za, bt.zb, bt.pa, bt.first)
    new_tr = overlay(st.sc, segs, bt)
    w0, s0 = _mixture(bt, *cur_tr)
    w1, s1 = _mixture(bt, *new_tr)
    be = b.take(mte)
    ll0 = loglik(be.zr, be.za, be.zb, be.pa, w0, s0, be.rmax).sum()
    za, zb, pa, _ = overlay(st.sc, segs, be)
    ll1 = loglik(be.zr, za, zb, pa, w1, s1, be.rmax).sum()
    return float(ll1 - ll0)


def _cv(ctx, st: _State, kind: str, full: dict) -> Candidate:
    gains, fold_fits, n_beams, seen = [], [], 0, []
    b = st.beams
    for k, test in enumerate(ctx.folds):
        train = ctx.train_of(k)
        f = _fit_on(st, train, kind, full, seed=k + 1)
        gains.append(float(_score(st, f, train, test)) if f is not None else 0.0)
        if f is not None:
            fold_fits.append(f)
        n_beams += int(ctx.obs.z[test].size)
        # does the held-out fold see the segment at all (beams meeting the full fit)?
        be = b.take(np.isin(b.scan, test))
        seen.append(int((overlay(st.sc, st.segs + [full], be)[3] == len(st.segs)).sum()))
        ctx.tick()
    seg = [round(v, 4) for v in _oriented(full, full)]
    params = {"segments": [seg], "length_m": float(math.dist(full["p1"], full["p2"]))}
    unc: dict = {}
    if len(fold_fits) >= 2:
        arr = np.array([_oriented(f, full) for f in fold_fits])
        unc["segments"] = [[round(float(v), 5) for v in jackknife_std(arr)]]
    if kind == "glass":
        params["transmission"] = round(float(full["transmission"]), 4)
        params["mapped"] = bool(full.get("mapped", False))
        if len(fold_fits) >= 2:
            tv = np.array([f["transmission"] for f in fold_fits])
            unc["transmission"] = round(jackknife_std(tv), 4)
    c = Candidate(kind, params, unc, gains, n_beams, float(sum(gains)) / max(n_beams, 1))
    c.fold_found = len(fold_fits)
    c.fold_seen = seen
    c.segment = full
    return c


def significant(params: dict) -> bool:
    """A segment (in all) long enough to matter."""
    return params["length_m"] >= MIN_LENGTH_M


def _accept(ctx, c) -> None:
    """The shared rule (:func:`mcl.diagnosis.model.accept`), over the held-out folds that see
    the segment (a fold whose scans never look at it holds no evidence either way): gain per
    beam above the margin, positive in all but at most one of them (at least two), the segment
    long enough to matter, and found in all but at most one training set."""
    gains = [g for g, n in zip(c.gains, c.fold_seen) if n >= MIN_BEAMS // 4]
    n_pos = sum(g > 0 for g in gains)
    c.accepted = False
    if c.gain_per_beam <= ctx.margin:
        c.reason = (f"held-out gain {c.gain_per_beam:.4f} nats/beam is below the margin "
                    f"{ctx.margin}")
    elif len(gains) < 2:
        c.reason = f"seen by {len(gains)} of {len(c.gains)} held-out folds; need 2"
    elif n_pos < len(gains) - 1:
        c.reason = f"improves only {n_pos} of the {len(gains)} held-out folds that see it"
    elif not significant(c.params):
        c.reason = "the segment is too short to matter"
    elif c.fold_found < len(ctx.folds) - 1:
        c.reason = f"found in only {c.fold_found} of {len(ctx.folds)} training sets"
    else:
        c.accepted = True


def select_specular(ctx, model) -> tuple[list, list]:
    """Greedy search for mirror and glass segments on top of ``model`` (its geometric effects
    held). Sets ``model.specular`` and returns (accepted findings, rejected candidates): at
    most one finding per kind, holding all its accepted segments."""
    sc = ctx.segment_caster
    sim = ctx.simulate(model.state())
    ctx.tick()
    b = beams_of(ctx, model, sim)
    st = _State(sc, b, [])
    _refresh(st)
    allidx = np.arange(ctx.obs.n_scans)
    accepted: list = []
    rejected: list = []
    tried: list = []  # rejected segments: not proposed again (as the same kind)

    def same_try(t: dict, p: dict) -> bool:
        return (t["kind"] == p["kind"] and bool(t.get("mapped")) == bool(p.get("mapped"))
                and _same(t, p))

    for _ in range(MAX_ROUNDS):
        fulls = []  # the full-data fit of the best proposal of each kind
        # mirrors, panes the map lacks, panes the map draws as walls
        for kind, mapped in (("mirror", False), ("glass", False), ("glass", True)):
            if sum(s["kind"] == kind for s in st.segs) >= MAX_PER_KIND[kind]:
                continue
            w, s = _mixture(b, b.za, b.zb, b.pa, b.first)
            # not again where a segment was tried, nor on a segment of the model (a mirror
            # and a pane can not share a place)
            props = [p for p in propose(b, kind, s, mapped=mapped)
                     if not any(same_try(t, p) for t in tried)
                     and not any(_same(sg, p) for sg in st.segs)]
            for prop in props[:2]:
                full = SegmentFit(sc, st.segs, b, prop, w, s).run()
                ctx.tick()
                if full is not None:
                    fulls.append((kind, full))
                    break
                tried.append(prop)
        # cross-validate in the order of the in-sample gain; the first accepted joins the
        # model and the proposals are made again with it (a mirror's own near-normal
        # returns look like an opaque pane until the mirror is in)
        added = False
        for kind, full in sorted(fulls, key=lambda kf: -kf[1]["gain"]):
            c = _cv(ctx, st, kind, full)
            _accept(ctx, c)
            if not c.accepted:
                tried.append(full)
                rejected.append(c)
                continue
            st.segs.append({k: full[k] for k in ("kind", "p1", "p2", "transmission",
                                                 "mapped") if k in full})
            c.seg_index = len(st.segs) - 1
            accepted.append(c)
            _refresh(st)
            added = True
            break
        if not added:
            break
    for kind in ("mirror", "glass"):
        if not any(c.name == kind for c in accepted + rejected):
            c = Candidate(kind, {"segments": []}, {}, [], 0, 0.0)
            c.reason = ("no persistent cluster of " + (
                "longer-than-simulated returns whose simulated surface points lie on a line"
                if kind == "mirror" else
                "shorter-than-simulated returns whose end points lie on a line") + " (at least "
                f"{MIN_BEAMS} beams from {MIN_SCANS} scans) that the model does not explain")
            rejected.append(c)
    model.specular = [dict(s) for s in st.segs]
    findings = _merge(ctx, st, accepted, apply_to_sim(ctx, model, sim, allidx, "pass")["z"]
                      ) if accepted else []
    return findings, rejected


def _merge(ctx, st: _State, accepted: list, z_after: np.ndarray) -> list:
    """One finding per kind. Its residual RMSE (before: the model without the segments,
    after: with them) is over the beams that meet its segments and lie at least 2 beams from
    a depth edge of the simulation with them (``z_after``, (S, B); reflected rays graze
    corners, where the grid and the real geometry disagree by a cell); its explained share is
    the part of the squared mismatch of all scored beams (each residual clipped at 1 m) that
    it removes."""
    b = st.beams
    out = []
    calm = edge_distance(z_after).reshape(-1)[b.flat] >= 2
    # total squared mismatch (clipped at 1 m) of all scored beams, before any segment
    with np.errstate(invalid="ignore"):
        r0 = np.where(np.isfinite(b.z0), b.zr - np.where(np.isfinite(b.z0), b.z0, 0), 1.0)
    sse0 = float((np.clip(r0, -1, 1) ** 2).sum())
    for kind in ("mirror", "glass"):
        cs = [c for c in accepted if c.name == kind]
        if not cs:
            continue
        idxs = [c.seg_index for c in cs]
        gains = [float(g) for g in np.sum([c.gains for c in cs], axis=0)]
        segs = [[round(v, 4) for v in c.params["segments"][0]] for c in cs]
        params = {"segments": segs, "length_m": [c.params["length_m"] for c in cs]}
        unc = {"segments": [c.uncertainty.get("segments", [[float("nan")] * 4])[0]
                            for c in cs]}
        if kind == "glass":
            params["transmission"] = [c.params["transmission"] for c in cs]
            unc["transmission"] = [c.uncertainty.get("transmission", float("nan")) for c in cs]
            # per pane: does the map draw it as a wall (its passing beams return longer)?
            params["mapped"] = [bool(c.params.get("mapped", False)) for c in cs]
            if len(cs) == 1:
                params["transmission"] = params["transmission"][0]
                unc["transmission"] = unc["transmission"][0]
        m = Candidate(kind, params, unc, gains, cs[0].n_beams,
                           float(sum(c.gain_per_beam for c in cs)), accepted=True)
        hit = np.isin(b.first, idxs)
        met = hit.copy()
        hit &= calm
        zm = np.where(b.first >= 0, nearest(b.zr, b.za, b.zb), b.z0)
        with np.errstate(invalid="ignore"):
            rb = np.where(np.isfinite(b.z0), b.zr - np.where(np.isfinite(b.z0), b.z0, 0),
                          np.nan)
            ra = np.where(np.isfinite(zm), b.zr - np.where(np.isfinite(zm), zm, 0), np.nan)
        m.rmse_before, m.rmse_after = rmse(rb[hit], np.inf), rmse(ra[hit], np.inf)
        m.residuals_before, m.residuals_after = rb[hit], ra[hit]
        rb1 = np.where(np.isfinite(rb), rb, 1.0)
        ra1 = np.where(np.isfinite(ra), ra, 1.0)
        d = float((np.clip(rb1[met], -1, 1) ** 2).sum() - (np.clip(ra1[met], -1, 1) ** 2).sum())
        m.explained_share = max(0.0, d / sse0) if sse0 > 0 else 0.0
        m.where = {"frame": "world", "segments": segs, "beams": int(met.sum()),
                   "scans_seen": int(np.unique(b.scan[met]).size),
                   "look_at": "; ".join(
                       f"the {kind} from ({s[0]:.2f}, {s[1]:.2f}) to ({s[2]:.2f}, {s[3]:.2f})"
                       for s in segs) + " (map frame, m); the residual RMSE is over the "
                       "beams that meet it, away from simulated depth edges"}
        out.append(m)
    return out
