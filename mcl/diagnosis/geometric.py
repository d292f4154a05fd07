"""The geometric effects: ``range_bias``, ``latency``, ``mount_offset`` and
``motion_distortion`` (names and parameters as in :mod:`mcl.sim`). They are parameters of the
simulation itself (:class:`mcl.diagnosis.residuals.SimState`), fitted jointly by Gauss-Newton
on the ranges (:func:`mcl.diagnosis.model.fit_geometric`) and combined greedily: each round
cross-validates every remaining effect on top of the model, the largest accepted held-out gain
joins it; the accepted ones are refitted jointly at the end. ``latency`` and
``motion_distortion`` need motion (odometry) and are skipped without it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .map_error import band_note, band_profile, drawn_as_bands
from .model import (
    SLOTS,
    Candidate,
    Context,
    Model,
    accept,
    fit_map_offsets,
    fit_mixture,
    fit_scans,
    fit_sigma,
    heldout_range,
    jackknife,
    map_shift,
    offset_gain,
    project_cells,
    range_loglik,
    residuals,
    rmse,
)

GN_ITERS = 5
LINE_STEPS = (1.0, 2.0, 4.0, 8.0)  # step multiples tried while the likelihood improves
LINE_BACK = (0.5, 0.25)  # and when the full step does not
CONVERGED_NATS_PER_BEAM = 1e-6


def _mixture_score(ctx: Context, m: Model, idx: np.ndarray) -> tuple[float, tuple]:
    """The range log-likelihood of model ``m`` on scans ``idx`` with its hit mixture (w,
    sigma) fitted: the quantity every candidate is scored by held out. Returns (loglik,
    (r, mask, sim, w, sigma))."""
    r, mask, sim = residuals(ctx, m, idx)
    rs = r[mask]
    if m.map_error is not None:
        rs = _profiled(m, r, mask, sim)
    w, s = fit_mixture(rs, ctx.obs.range_max)
    return range_loglik(rs, w, s, ctx.obs.range_max), (r, mask, sim, w, s)


def _profiled(m: Model, r: np.ndarray, mask: np.ndarray, sim: dict) -> np.ndarray:
    """The residuals ``r[mask]`` with the map's per-cell surface offsets profiled out (what
    the fit of the geometry with a map error moves: the ridge projection of
    :func:`project_cells` over the inliers, 3.5 robust sigma) instead of held at the model's
    offsets, so that the line search scores the geometry as the step was computed."""
    rs = r[mask].copy()
    face = sim["face"][mask]
    ok = np.isfinite(rs) & (face >= 0)
    if ok.sum() < 50:
        return rs
    raw = rs[ok] + map_shift(m.map_error["offsets"], {"face": face[ok][None, :],
                                                      "incidence": sim["incidence"][mask][
                                                          ok][None, :]})[0]
    s_rob = max(1.4826 * float(np.median(np.abs(rs[ok] - np.median(rs[ok])))), 0.003)
    wts = (np.abs(rs[ok] - np.median(rs[ok])) < 3.5 * s_rob).astype(np.float64)
    g = offset_gain(sim["incidence"][mask][ok])
    _, cell = np.unique(face[ok], return_inverse=True)
    rs[ok] = project_cells(raw, cell, g, wts, m.map_error["lam"])
    return rs


def _moved(m: Model, slots: list, step: np.ndarray, lims: np.ndarray) -> Model:
    g = {k: dict(v) for k, v in m.geometric.items()}
    for (name, p), d in zip(slots, np.clip(step, -lims, lims)):
        if np.isfinite(d):
            g[name][p] += float(d)
    if "motion_distortion" in g:
        md = g["motion_distortion"]
        md["scan_time_s"] = float(np.clip(md["scan_time_s"], 0.0, 0.5))
    return Model(g, m.stamp_beam, m.raydrop, map_error=m.map_error, held=m.held,
                 before_map=m.before_map)


def _line_search(ctx: Context, m: Model, slots: list, step: np.ndarray, lims: np.ndarray,
                 ll: float, idx: np.ndarray) -> tuple | None:
    """The best of ``m`` moved by multiples of the Gauss-Newton ``step`` (LINE_STEPS while the
    likelihood keeps improving, else LINE_BACK), by the mixture likelihood; None when none
    improves on ``ll``. The Gauss-Newton step is short on a map built from noisy scans: the
    range derivatives come from wall normals estimated from a few cells, and their noise
    dilutes the least-squares slope (errors in the regressors), by a factor two for the
    mount yaw on fr079 (0.0093 rad for 0.02 in one step, the likelihood peaking at 0.020)."""
    best = None
    for a in LINE_STEPS:
        mm = _moved(m, slots, a * step, lims)
        l2, aux = _mixture_score(ctx, mm, idx)
        if l2 > (best[0] if best else ll):
            best = (l2, mm, aux)
        else:
            break
    if best is None:
        for a in LINE_BACK:
            mm = _moved(m, slots, a * step, lims)
            l2, aux = _mixture_score(ctx, mm, idx)
            if l2 > ll:
                return l2, mm, aux
    return best


def fit_geometric(ctx: Context, model: Model, free: list[str], idx: np.ndarray,
                  stamp_beam: str | None = None, held: frozenset | None = None) -> Model:
    """Gauss-Newton over the parameters of the ``free`` geometric effects on scans ``idx``
    (at most MAX_FIT_SCANS of them, evenly spread), starting from ``model``; the slots of
    ``held`` (default: the model's own) stay where they are. The fit maximizes the range
    likelihood every candidate is scored by: each Gauss-Newton step is taken by a line search
    on that likelihood (:func:`_line_search`), until it improves by less than
    CONVERGED_NATS_PER_BEAM (at most GN_ITERS steps). Without a map error the steps are
    weighted by the hit mixture's responsibilities; with one (per-cell surface offsets, a
    nuisance) by the robust inliers, the offsets projected out of every step and profiled
    out of the likelihood the line search compares (:func:`_profiled`). The free effects in
    the model's ``before_map`` are fitted first on the map as drawn (the offsets left out),
    then held while the rest is fitted with the offsets profiled out (one round of block
    coordinate ascent); the offsets are refitted at the result."""
    idx = fit_scans(idx)
    held = model.held if held is None else frozenset(held)
    m = Model({k: dict(v) for k, v in model.geometric.items()},
              stamp_beam or model.stamp_beam, model.raydrop, map_error=model.map_error,
              held=held, before_map=model.before_map)
    for name in free:
        m.geometric.setdefault(name, default_params(name))
    hold = held
    pre = ({(n, p) for n in free for p in SLOTS[n] if (n, p) in m.before_map} - held
           if m.map_error is not None else set())
    if pre:
        names = sorted({n for n, _ in pre})
        rest = {(n, p) for n in names for p in SLOTS[n]} - pre
        bare = fit_geometric(ctx, replace(m, map_error=None), names, idx, stamp_beam,
                             held | rest)
        for n, p in pre:
            m.geometric[n][p] = bare.geometric[n][p]
        hold = held | pre
    slots = [(name, p) for name in free for p in SLOTS[name] if (name, p) not in hold]
    if not slots:
        if m.map_error is not None:  # the offsets of these scans at the geometry
            m.map_error = fit_map_offsets(ctx, m, idx)
        return m
    lims = np.array([{"delay_s": 0.05, "scan_time_s": 0.05, "x_m": 0.1, "y_m": 0.1,
                      "yaw_rad": 0.05, "offset_m": 0.2, "scale": 0.05}[p] for _, p in slots])
    rmax = ctx.obs.range_max
    ll, cur = _mixture_score(ctx, m, idx)
    for _ in range(GN_ITERS):
        r, mask, sim, w_hit, s_hit = cur
        use = mask & np.isfinite(r)
        if use.sum() < 50:
            break
        rr = r[use]
        if m.map_error is None:  # the hit mixture's responsibilities (EM weights of the score)
            g = w_hit * np.exp(-0.5 * (rr / s_hit) ** 2) / (s_hit * math.sqrt(2 * math.pi))
            wts = g / (g + (1 - w_hit) / rmax)
        else:
            s_rob = max(1.4826 * float(np.median(np.abs(rr - np.median(rr)))), 0.003)
            wts = (np.abs(rr - np.median(rr)) < 3.0 * s_rob).astype(np.float64)
        st = m.state()
        cols = []
        for name, p in slots:
            if name == "range_bias":
                cols.append(sim["z_geom"][use] if p == "scale" else np.ones(rr.size))
            elif name == "latency":
                cols.append(st.scale * sim["jac_delay"][use])
            elif name == "mount_offset":
                cols.append(st.scale * sim["jac_mount"][..., ("x_m", "y_m", "yaw_rad"
                                                              ).index(p)][use])
            else:
                cols.append(st.scale * sim["jac_sweep"][use])
        jac = np.column_stack(cols)
        if m.map_error is not None:
            # the map's per-cell surface offsets are free nuisance parameters: only what they
            # cannot explain (along the ray rather than the surface normal, varying between
            # scans) moves the geometry
            cell, g = sim["face"][use], offset_gain(sim["incidence"][use])
            rr = project_cells(rr, cell, g, wts, m.map_error["lam"])
            jac = np.column_stack([project_cells(c, cell, g, wts, m.map_error["lam"])
                                   for c in jac.T])
        jw = jac * wts[:, None]
        hess = jw.T @ jac
        hess += np.eye(len(slots)) * 1e-9 * max(np.trace(hess), 1e-12)
        try:
            step = np.linalg.solve(hess, jw.T @ rr)
        except np.linalg.LinAlgError:
            break
        step = np.where(np.isfinite(step), step, 0.0)
        found = _line_search(ctx, m, slots, step, lims, ll, idx)
        if found is None:
            break
        gain = found[0] - ll
        ll, m, cur = found
        if gain < CONVERGED_NATS_PER_BEAM * max(int(mask.sum()), 1):
            break
    if m.map_error is not None:
        m.map_error = fit_map_offsets(ctx, m, idx)
    return m


def default_params(name: str) -> dict:
    return {"range_bias": {"scale": 1.0, "offset_m": 0.0}, "latency": {"delay_s": 0.0},
            "mount_offset": {"x_m": 0.0, "y_m": 0.0, "yaw_rad": 0.0},
            "motion_distortion": {"scan_time_s": 0.0}}[name]


def with_map_offsets(ctx: Context, model: Model, idx: np.ndarray) -> Model:
    """A copy of ``model`` with its map offsets refitted on scans ``idx`` only (what the held-
    out folds are scored with); the model itself when it has none."""
    if model.map_error is None:
        return model
    from dataclasses import replace

    m = replace(model)
    m.map_error = fit_map_offsets(ctx, model, idx)
    return m


def base_fits(ctx: Context, base: Model) -> list:
    out = []
    for k in range(len(ctx.folds)):
        train = ctx.train_of(k)
        if base.geometric:
            m = fit_geometric(ctx, base, list(base.geometric), train,
                              held=base.held | base.before_map)
        else:
            m = with_map_offsets(ctx, base, train)
        out.append((m, fit_sigma(ctx, m, train)))
    return out


EFFECTS = ("range_bias", "latency", "mount_offset", "motion_distortion")
#: the mount offset fitted as a yaw alone (:meth:`Geometric.cv_mount`)
MOUNT_YAW_ONLY = frozenset({("mount_offset", "x_m"), ("mount_offset", "y_m")})
#: the mount yaw: fitted before the map's per-cell offsets when they are in the model
MOUNT_YAW = frozenset({("mount_offset", "yaw_rad")})
MOTION = ("latency", "motion_distortion")  # need motion (odometry / a moving reference)

#: smallest effect that matters (practical significance, on top of the held-out gain)
PRACTICAL = {"range_bias": {"scale": 0.002, "offset_m": 0.005}, "latency": {"delay_s": 0.003},
             "mount_offset": {"x_m": 0.01, "y_m": 0.01, "yaw_rad": 0.002},
             "motion_distortion": {"scan_time_s": 0.02}}
PROFILE_KEYS = {"range_bias": ("scale", "offset_m"), "latency": ("delay_s",),
                "mount_offset": ("x_m", "y_m", "yaw_rad"),
                "motion_distortion": ("scan_time_s", "stamp_beam")}


def cv_geometric(ctx: Context, base: Model, base_fits: list, name: str,
                  stamp_beam: str | None = None, held: frozenset = frozenset(),
                  before_map: frozenset = frozenset()) -> Candidate:
    """The candidate ``name`` on top of ``base``, cross-validated (fitted with the base's
    effects on the training folds, scored on the held-out one against ``base_fits``);
    ``held``: slots of ``name`` held at their default (0) in every fit; ``before_map``:
    slots of ``name`` fitted before the base's map offsets (``Model.before_map``)."""
    gains, fold_params, n_beams = [], [], 0
    free = list(base.geometric) + [name]
    # the base's slots fitted before the map offsets stay at its value (fitted on all scans)
    # in the folds, as in the base's own (:func:`base_fits`): the block the rest is fitted on
    held = frozenset(base.held) | frozenset(held)
    in_folds = held | {s for s in base.before_map if s[0] != name}
    base = replace(base, before_map=base.before_map | frozenset(before_map))
    for k, test in enumerate(ctx.folds):
        train = ctx.train_of(k)
        m = fit_geometric(ctx, base, free, train, stamp_beam, held=in_folds)
        ws = fit_sigma(ctx, m, train)
        ll_new, _ = heldout_range(ctx, m, ws, test)
        bm, bws = base_fits[k]
        ll_old, _ = heldout_range(ctx, bm, bws, test)
        gains.append(ll_new - ll_old)
        fold_params.append(m.geometric[name])
        n_beams += int(ctx.obs.z[test].size)
    allidx = np.arange(ctx.obs.n_scans)
    full = fit_geometric(ctx, base, free, allidx, stamp_beam, held=held)
    params = dict(full.geometric[name])
    unc = jackknife(fold_params, [p for p in SLOTS[name] if (name, p) not in held])
    if name == "motion_distortion":
        params["stamp_beam"] = full.stamp_beam
    return Candidate(name, params, unc, gains, n_beams, float(sum(gains)) / max(n_beams, 1),
                     model=full)


def offset_interval(ctx: Context, model: Model, c: Candidate) -> None:
    """Fold where the map's surfaces lie inside their cells into the range offset's
    uncertainty. A range offset moves every return along its ray; a surface the map draws off
    its true place moves the returns along the surface normal (by d / cos(incidence)). With a
    map_error in the model the offset is already fitted on what per-cell surface offsets
    cannot explain; without one, it is fitted once more that way, and the difference between
    the two fits (``map_placement_m``) is added to the jackknife spread in quadrature.
    Sets ``offset_m`` of ``c.uncertainty``, ``map_placement_m`` and ``offset_interval_m`` of
    ``c.params``: the 99 % interval, Student t with K - 1 degrees of freedom for the K-fold
    jackknife (with 5 folds: +-4.6 standard deviations; the spread of 5 fold fits is itself
    uncertain, and a per-cell surface offset leaves the range offset a few per cent of a cell
    of model error, e.g. 1.4 mm on 5 cm cells, tests/diagnosis/test_diagnosis_map_error.py).

    Where the surface lies inside its occupied cell: a map drawn as a floor plan puts it on
    the cell (its per-cell offsets along the normal take where, the range offset along the ray
    is told from them by incidence); a map built from scans marks the cells its end points fall
    in, so a surface lies somewhere in its cell, or deep in a band of cells where the end
    points scatter, and part of that placement goes along the ray (a ray entering a cell by
    its side), into the offset. Such a map is told by its band profile (the residual grows
    with the depth of the band a beam meets, :func:`mcl.diagnosis.map_error.drawn_as_bands`);
    then the surface may lie anywhere up to one cell behind the face a ray meets, and the
    interval's lower end moves down by the cell (``surface_in_cell_m``): fr079 and intel
    (5 cm, GMapping), untouched, give +18 / +7 mm, and +47 mm with 30 mm injected."""
    from scipy.stats import t as student_t

    b = model.geometric["range_bias"]["offset_m"]
    sys_m = 0.0
    if model.map_error is None:
        free = replace(model, map_error={"offsets": np.zeros(2 * ctx.caster.blocked.size),
                                         "lam": 1.0})
        m = fit_geometric(ctx, free, list(model.geometric), np.arange(ctx.obs.n_scans))
        sys_m = abs(m.geometric["range_bias"]["offset_m"] - b)
    u = math.hypot(float(c.uncertainty.get("offset_m", 0.0)), sys_m)
    c.uncertainty["offset_m"] = u
    c.params["map_placement_m"] = sys_m
    q = float(student_t.ppf(0.995, max(len(ctx.folds) - 1, 1)))
    cell = 0.0
    # against the map as drawn (its per-cell offsets would take the band profile up)
    drawn = replace(model, map_error=None)
    if drawn_as_bands(band_profile(ctx, drawn, fit_scans(np.arange(ctx.obs.n_scans)))):
        cell = float(ctx.caster.res)
    c.params["surface_in_cell_m"] = cell
    c.params["offset_interval_m"] = [b - q * u - cell, b + q * u]


def placement_only(c: Candidate) -> bool:
    """A range bias whose offset interval (:func:`offset_interval`) holds zero and whose scale
    is within its practical size: where the map puts its surfaces explains it, the sensor
    need not have it."""
    lo, hi = c.params.get("offset_interval_m", (0.0, 0.0))
    return lo <= 0.0 <= hi and abs(c.params["scale"] - 1.0) <= PRACTICAL["range_bias"]["scale"]


class Geometric:
    """The family object: greedy selection of the geometric effects, their explanation,
    profile section and practical significance."""

    effects = EFFECTS

    def significant(self, name: str, params: dict, nominal_sigma: float) -> bool:
        if name == "range_bias":
            return (abs(params["scale"] - 1.0) > PRACTICAL[name]["scale"]
                    or abs(params["offset_m"]) > PRACTICAL[name]["offset_m"])
        return any(abs(params[k]) > v for k, v in PRACTICAL[name].items())

    def explain(self, name: str, p: dict) -> str:
        """One sentence naming the physics of a fitted effect."""
        if name == "range_bias":
            iv = p.get("offset_interval_m")
            within = (f" ({1000 * iv[0]:+.1f} .. {1000 * iv[1]:+.1f} mm, 99 %, where the map "
                      f"puts its surfaces included)" if iv else "")
            return (f"The ranges are scaled by {p['scale']:.4f} and offset by "
                    f"{1000 * p['offset_m']:+.1f} mm{within} everywhere, independent of motion: "
                    f"a range calibration error of the scanner (time-of-flight zero point and "
                    f"clock).")
        if name == "latency":
            return (f"Each scan was measured {1000 * p['delay_s']:.1f} ms before its stamp, so the"
                    f" whole scan is shifted by the robot's motion over that delay (rotated in "
                    f"turns): a timestamp latency between the scanner and the robot clock.")
        if name == "mount_offset" and str(p.get("fitted", "")).startswith("yaw"):
            first = ("; the yaw fitted before the map's per-cell offsets, which take up a yaw "
                     "cell by cell" if "map" in p["fitted"] else "")
            return (f"The laser is turned {math.degrees(p['yaw_rad']):+.2f} deg on its declared "
                    f"mount (fitted as a yaw alone: freeing its x and y as well gained less "
                    f"than the margin held out{first}): an extrinsic calibration error that "
                    f"rotates every scan.")
        if name == "mount_offset":
            return (f"The laser sits {100 * p['x_m']:+.1f} cm / {100 * p['y_m']:+.1f} cm and "
                    f"{math.degrees(p['yaw_rad']):+.2f} deg off its declared mount: an extrinsic "
                    f"calibration error that rotates every scan and swings it on a lever arm.")
        # motion_distortion
        return (f"Beams are measured over a {1000 * p['scan_time_s']:.0f} ms sweep (stamp at "
                f"the {p['stamp_beam']} beam) while the robot moves: rolling-shutter motion "
                f"distortion of a rotating scanner.")

    def profile(self, name: str, p: dict, unc: dict) -> dict:
        """The effect's ``effects:`` section (uncertainties as ``*_std`` keys)."""
        out = {k: p[k] for k in PROFILE_KEYS[name]}
        for k, v in unc.items():
            out[f"{k}_std"] = v
        return out

    def cv_mount(self, ctx: Context, model: Model, bf: list) -> Candidate:
        """The mount offset, in full (x, y, yaw) and in yaw alone (the laser turned on its
        declared mount, x and y held at 0); the full one only when its held-out gain beats
        the yaw alone by the margin. On a map built from the recording's own scans a few cm
        of lateral and forward offset trade against the yaw (and against the range offset:
        ahead of a 180 deg scanner, x moves the returns along their rays), so two more free
        parameters fit the map's error and pull the yaw short (fr079, laser yawed 0.02 rad:
        x -1.1 cm, y +1.2 cm, 10.5 mrad), while a real lever-arm offset gains held out by
        far more than the margin. The yaw-alone fit is made only when the full one gains at
        all (it costs a cross-validation).

        With the map's per-cell offsets in the model the yaw (alone, or with x and y) is
        fitted before them (on the map as drawn, the offsets refitted on top; x and y then
        with the offsets profiled out, ``Model.before_map``). A yaw turns each scan
        about the laser; the offsets, thousands of free parameters fitted on those very
        scans, take up the part of it that is the same for a cell from where it is seen (the
        yaw times the cell's distance across the beam, nearly constant over a room's
        viewpoints), and leave the yaw only the spread of viewpoints per cell (injected
        0.02 rad, 1500 scans: fr079 15.2 mrad profiled, intel not found; before the offsets
        21.7 / 21.3 mrad). Fitted first, the yaw is set by every scan at once; the offsets
        on top still take the map's own error (its held-out score is re-checked after the
        geometric effects, :meth:`mcl.diagnosis.map_error.MapErrorFamily.recheck`), and on a
        control the yaw before the offsets stays under its practical size."""
        first = MOUNT_YAW if model.map_error is not None else frozenset()
        how = " (yaw before the map offsets)" if first else ""
        full = cv_geometric(ctx, model, bf, "mount_offset", before_map=first)
        if full.gain_per_beam <= 0 and not first:
            return full
        yaw = cv_geometric(ctx, model, bf, "mount_offset", held=MOUNT_YAW_ONLY,
                           before_map=first)
        if full.gain_per_beam > yaw.gain_per_beam + ctx.margin:
            full.params["fitted"] = "x, y, yaw" + how
            return full
        yaw.params["fitted"] = "yaw" + how
        yaw.params["full_fit_gain_per_beam"] = full.gain_per_beam
        return yaw

    def recheck_mount(self, ctx: Context, model: Model, accepted: list, notes: list
                      ) -> Model:
        """A mount offset accepted in full (x, y, yaw) before other geometric effects joined
        is cross-validated again, full against yaw alone, on top of them (a range offset
        accepted later takes back what the forward offset x stood for); the yaw alone
        replaces it when the full one no longer beats it by the margin. Returns the model."""
        mo = next((c for c in accepted if c.name == "mount_offset"), None)
        if (mo is None or not str(mo.params.get("fitted")).startswith("x, y, yaw")
                or accepted[-1] is mo):
            return model
        others = Model({k: dict(v) for k, v in model.geometric.items() if k != "mount_offset"},
                       model.stamp_beam, map_error=model.map_error,
                       held=model.held - MOUNT_YAW_ONLY,
                       before_map=model.before_map - MOUNT_YAW)
        c = self.cv_mount(ctx, others, base_fits(ctx, others))
        if not str(c.params.get("fitted")).startswith("yaw"):
            return model
        accept(ctx, c, self.significant(c.name, c.params, ctx.nominal_sigma))
        if not c.accepted:
            return model
        notes.append(f"mount_offset: refitted as a yaw alone on top of the other geometric "
                     f"effects (held-out gain {c.gain_per_beam:.4f} nats/beam; x, y and yaw "
                     f"together {c.params['full_fit_gain_per_beam']:.4f})")
        for k in ("params", "uncertainty", "gains", "n_beams", "gain_per_beam"):
            setattr(mo, k, getattr(c, k))
        m = c.model
        return Model({k: dict(v) for k, v in m.geometric.items()}, m.stamp_beam,
                     map_error=m.map_error, held=m.held, before_map=m.before_map)

    def refit(self, ctx: Context, model: Model, accepted: list, rejected: list) -> Model:
        """The accepted effects of ``model`` refitted jointly on all scans without its map
        error (taken back, :meth:`mcl.diagnosis.map_error.MapErrorFamily.recheck`); the
        selection and the held-out gains stay those made with the map error as a nuisance."""
        from dataclasses import replace

        model = fit_geometric(ctx, replace(model, map_error=None), list(model.geometric),
                              np.arange(ctx.obs.n_scans))
        for c in accepted:
            c.params.update({k: v for k, v in model.geometric[c.name].items()})
            if c.name == "range_bias":
                offset_interval(ctx, model, c)
        return self.take_back_placement(ctx, model, accepted, rejected)

    def fit(self, ctx: Context, model: Model, found: list) -> tuple[Model, list, list, list]:
        """Greedy selection on top of ``model`` (no geometric effects yet). Returns (the model
        with the accepted effects, jointly refitted; accepted candidates in order; rejected;
        notes)."""
        notes: list[str] = []
        geo = list(EFFECTS)
        if ctx.skip_motion:
            geo = [g for g in geo if g not in MOTION]
            notes.append("latency and motion_distortion were not fitted: the recording has "
                         "no odometry, so scan-to-motion timing cannot be checked")
        accepted: list[Candidate] = []
        last: dict[str, Candidate] = {}
        for _ in range(len(geo)):
            remaining = [g for g in geo if g not in model.geometric]
            if not remaining:
                break
            bf = base_fits(ctx, model)
            cands = []
            for name in remaining:
                if name == "motion_distortion":
                    best = None
                    for sb in ("first", "middle", "last"):
                        c = cv_geometric(ctx, model, bf, name, sb)
                        if best is None or c.gain_per_beam > best.gain_per_beam:
                            best = c
                    c = best
                elif name == "mount_offset":
                    c = self.cv_mount(ctx, model, bf)
                else:
                    c = cv_geometric(ctx, model, bf, name)
                accept(ctx, c, self.significant(c.name, c.params, ctx.nominal_sigma))
                cands.append(c)
                last[name] = c
            good = [c for c in cands if c.accepted]
            if not good:
                break
            best = max(good, key=lambda c: c.gain_per_beam)
            newm = best.model
            allidx = np.arange(ctx.obs.n_scans)
            ws_old = fit_sigma(ctx, model, allidx)
            ws_new = fit_sigma(ctx, newm, allidx)
            _, r_old = heldout_range(ctx, model, ws_old, allidx)
            _, r_new = heldout_range(ctx, newm, ws_new, allidx)
            best.residuals_before, best.residuals_after = r_old, r_new
            best.rmse_before, best.rmse_after = rmse(r_old), rmse(r_new)
            accepted.append(best)
            last.pop(best.name)
            model = Model({k: dict(v) for k, v in newm.geometric.items()}, newm.stamp_beam,
                          map_error=newm.map_error, held=newm.held,
                          before_map=newm.before_map)
        model = self.recheck_mount(ctx, model, accepted, notes)
        # final geometric parameters, jointly refitted
        if model.geometric:
            model = fit_geometric(ctx, model, list(model.geometric),
                                  np.arange(ctx.obs.n_scans))
            for c in accepted:
                c.params.update({k: v for k, v in model.geometric[c.name].items()})
                if c.name == "range_bias":
                    offset_interval(ctx, model, c)
                    note = band_note(ctx, replace(model, map_error=None),
                                     fit_scans(np.arange(ctx.obs.n_scans)))
                    if note:
                        notes.append(note)
        rejected = list(last.values())
        model = self.take_back_placement(ctx, model, accepted, rejected)
        return model, accepted, rejected, notes

    def take_back_placement(self, ctx: Context, model: Model, accepted: list,
                            rejected: list) -> Model:
        """An accepted range bias that is the map's placement (:func:`placement_only`) is
        taken back (moved to ``rejected``) and the other accepted effects refitted without
        it. Returns the model."""
        rb = next((c for c in accepted if c.name == "range_bias"), None)
        if rb is None or not placement_only(rb):
            return model
        lo, hi = rb.params["offset_interval_m"]
        accepted.remove(rb)
        rb.accepted = False
        rb.reason = (f"the range offset {1000 * rb.params['offset_m']:+.1f} mm "
                     f"({1000 * lo:+.1f} .. {1000 * hi:+.1f} mm, 99 %, where the map puts its "
                     f"surfaces in their cells included) holds zero: the map's placement of "
                     f"its surfaces explains it")
        rejected.append(rb)
        geo = {k: dict(v) for k, v in model.geometric.items() if k != "range_bias"}
        model = replace(model, geometric=geo)
        if geo:
            model = fit_geometric(ctx, model, list(geo), np.arange(ctx.obs.n_scans))
            for c in accepted:
                if c.name in geo:
                    c.params.update(model.geometric[c.name])
        elif model.map_error is not None:
            model = with_map_offsets(ctx, model, np.arange(ctx.obs.n_scans))
        return model


GEOMETRIC = Geometric()
