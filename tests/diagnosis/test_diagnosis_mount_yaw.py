"""The geometric fit on a map whose wall normals are noisy (a map built from noisy scans): the
range derivatives are taken from those normals, so one Gauss-Newton step falls short (errors
in the regressors dilute the least-squares slope); the line search on the range likelihood
(:func:`mcl.diagnosis.geometric.fit_geometric`) reaches the likelihood's peak, and a mount
offset fitted as a yaw alone holds x and y at 0 (:data:`mcl.diagnosis.geometric.
MOUNT_YAW_ONLY`). Twenty scans on the control map, no recording: a few seconds."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mcl.diagnosis import geometric as gn
from mcl.diagnosis import model as dm
from mcl.diagnosis.geometric import MOUNT_YAW_ONLY, fit_geometric
from mcl.diagnosis.model import Context, Model, fit_mixture, range_loglik
from mcl.diagnosis.residuals import MapCaster, SimState, make_observations, simulate
from mcl.maps import load_map

CONTROL_MAP = Path(__file__).resolve().parents[2] / "maps" / "control.yaml"
YAW = 0.02


@pytest.fixture(scope="module")
def noisy_ctx():
    rng = np.random.default_rng(7)
    caster = MapCaster(load_map(CONTROL_MAP))
    # wall normals off by 0.3 rad RMS from cell to cell, as on a map drawn from noisy scans
    caster.normal = caster.normal + rng.normal(0.0, 0.3, caster.normal.shape)
    n = 20
    t = np.arange(n) * 0.1
    poses = np.column_stack([np.linspace(1.5, 8.5, n), np.full(n, 1.2),
                             0.3 * np.sin(np.linspace(0.0, 6.0, n))])
    bearings = np.linspace(-math.pi, math.pi, 240, endpoint=False)
    blank = make_observations(t, np.zeros((n, bearings.size)), bearings, (0.0, 0.0, 0.0),
                              0.05, 20.0, t, poses, False, 0.0)
    truth = simulate(blank, caster, SimState(mount_offset=(0.0, 0.0, YAW)))
    z = truth["z"] + rng.normal(0.0, 0.01, truth["z"].shape)
    obs = make_observations(t, z, bearings, (0.0, 0.0, 0.0), 0.05, 20.0, t, poses, False, 0.0)
    return Context(obs, caster, skip_motion=True)


@pytest.fixture(scope="module")
def yaw_alone(noisy_ctx):
    idx = np.arange(noisy_ctx.obs.n_scans)
    return fit_geometric(noisy_ctx, Model(), ["mount_offset"], idx, held=MOUNT_YAW_ONLY)


def loglik(ctx, m):
    idx = np.arange(ctx.obs.n_scans)
    r, mask, _ = dm.residuals(ctx, m, idx)
    w, s = fit_mixture(r[mask], ctx.obs.range_max)
    return range_loglik(r[mask], w, s, ctx.obs.range_max) / max(int(mask.sum()), 1)


def test_yaw_alone_reaches_the_likelihood_peak(noisy_ctx, yaw_alone, monkeypatch):
    idx = np.arange(noisy_ctx.obs.n_scans)
    m = yaw_alone
    p = m.geometric["mount_offset"]
    assert p["x_m"] == 0.0 and p["y_m"] == 0.0
    assert m.held == MOUNT_YAW_ONLY
    assert abs(p["yaw_rad"] - YAW) < 1e-3
    # one plain Gauss-Newton step (no line search) falls short of it, and scores lower
    monkeypatch.setattr(gn, "LINE_STEPS", (1.0,))
    monkeypatch.setattr(gn, "GN_ITERS", 1)
    one = fit_geometric(noisy_ctx, Model(), ["mount_offset"], idx, held=MOUNT_YAW_ONLY)
    assert abs(one.geometric["mount_offset"]["yaw_rad"] - YAW) > abs(p["yaw_rad"] - YAW)
    assert loglik(noisy_ctx, m) > loglik(noisy_ctx, one)


def test_held_slots_stay_through_later_fits(noisy_ctx, yaw_alone):
    """A model holding x and y keeps them held when refitted with another effect free."""
    idx = np.arange(noisy_ctx.obs.n_scans)
    m2 = fit_geometric(noisy_ctx, yaw_alone, ["mount_offset", "range_bias"], idx)
    assert m2.geometric["mount_offset"]["x_m"] == 0.0
    assert m2.geometric["mount_offset"]["y_m"] == 0.0
    assert abs(m2.geometric["range_bias"]["offset_m"]) < 0.005
    assert abs(m2.geometric["mount_offset"]["yaw_rad"] - YAW) < 1e-3


def test_yaw_before_the_map_offsets(noisy_ctx):
    """With the map's per-cell offsets in the model, a mount yaw in ``before_map`` is fitted
    on the map as drawn (held at that value by the rest of the fit) and the offsets are
    refitted on top of it: on this exact map they come out near zero."""
    from dataclasses import replace

    from mcl.diagnosis.geometric import MOUNT_YAW
    from mcl.diagnosis.model import fit_map_offsets

    idx = np.arange(noisy_ctx.obs.n_scans)
    me = fit_map_offsets(noisy_ctx, Model(), idx)  # taken up partly by the yaw
    base = replace(Model(), map_error=me, before_map=MOUNT_YAW)
    m = fit_geometric(noisy_ctx, base, ["mount_offset"], idx, held=MOUNT_YAW_ONLY)
    assert abs(m.geometric["mount_offset"]["yaw_rad"] - YAW) < 1e-3
    assert m.before_map == MOUNT_YAW and m.map_error is not me
    assert m.map_error["tau_m"] < me["tau_m"]


def band_room():
    """A 3 x 3 m room (5 cm cells): the left and lower walls one cell thick, the right and
    upper ones three cells deep (a map drawing its surfaces as bands)."""
    from mcl.maps import FREE, OCCUPIED, OccupancyMap

    data = np.full((64, 64), FREE, dtype=np.int8)
    data[:, 2] = data[2, :] = OCCUPIED
    data[:, 59:62] = data[59:62, :] = OCCUPIED
    return OccupancyMap(data, 0.05, origin=(0.0, 0.0, 0.0))


def test_band_depth_and_note():
    from mcl.diagnosis.map_error import band_depth, band_note

    caster = MapCaster(band_room())
    n = 10
    t = np.arange(n) * 0.1
    poses = np.column_stack([np.linspace(1.2, 1.8, n), np.linspace(1.3, 1.7, n), np.zeros(n)])
    bearings = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    blank = make_observations(t, np.zeros((n, 360)), bearings, (0.0, 0.0, 0.0), 0.05, 20.0, t,
                              poses, False, 0.0)
    sim = simulate(blank, caster, SimState())
    hit = np.isfinite(sim["z"]) & (sim["cell"] >= 0)
    depth = band_depth(caster, sim, hit)
    # beams straight right (bearing 0) meet the 3-cell wall, straight left the 1-cell one
    row = np.zeros_like(sim["z"], dtype=np.int64)
    row[hit] = depth
    assert (row[:, 180] == 3).all() and (row[:, 0] == 1).all()
    rng = np.random.default_rng(3)
    noise = rng.normal(0.0, 0.005, sim["z"].shape)
    # drawn walls: the real surface is the band's near face, no note
    ctx = Context(make_observations(t, sim["z"] + noise, bearings, (0.0, 0.0, 0.0), 0.05, 20.0,
                                    t, poses, False, 0.0), caster, skip_motion=True)
    assert band_note(ctx, Model(), np.arange(n)) is None
    # a map built from scans: the surface at the band's centre, one cell behind its near one
    behind = np.zeros_like(sim["z"])
    behind[hit] = (depth - 1) / 2 * 0.05 / np.cos(sim["incidence"][hit])
    ctx = Context(make_observations(t, sim["z"] + behind + noise, bearings, (0.0, 0.0, 0.0),
                                    0.05, 20.0, t, poses, False, 0.0), caster, skip_motion=True)
    note = band_note(ctx, Model(), np.arange(n))
    assert note is not None and "+0 mm at 1" in note and "+50 mm at 3" in note
