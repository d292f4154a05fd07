"""Mixed pixels and unmapped objects (mcl.diagnosis.clutter): the model matches the
simulator's physics, concealed effects are found with their parameters and improve the
held-out fit, controls yield no finding.

Tolerances. Beam width: the map's grid locates each depth edge only to about a cell
(5 cm, i.e. about one beam spacing at 3 m), and only the one or two beams next to an edge carry
the effect (about 2 % of the beams), so the width is identified to roughly 10 % (measured on
such recordings, rad: 0.005 -> 0.0054, 0.008 -> 0.0076, 0.012 -> 0.0115, under 2 cm noise
0.005 -> 0.0054 and 0.006 -> 0.0059; jackknife spread 0.0002-0.0006); the tests allow 25 %.
Objects: regions are boxes around the end points of the short returns (the visible side of an
object), padded by 0.1 m.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from mcl.config import Config
from mcl.diagnosis.clutter import mixed_pixels, select_clutter, unmapped
from mcl.diagnosis.model import Context, Model
from mcl.diagnosis.residuals import MapCaster, make_observations
from mcl.io.poses import read_poses
from mcl.jobs.diagnose import read_scans
from mcl.jobs.simulate import simulate as simulate_scene
from mcl.kernels.segments import cast_world_rays
from mcl.maps import load_map
from mcl.sim import apply_effects, load_scene

REPO = Path(__file__).resolve().parents[2]
CONTROL_MAP = REPO / "maps" / "control.yaml"


def short_scene(tmp: Path) -> Path:
    """The control corridor on the short route of this package's conftest (case fixture)."""
    doc = yaml.safe_load((REPO / "configs" / "scenes" / "control.yaml").read_text())
    doc["map"] = str(CONTROL_MAP)
    doc["route"]["waypoints"] = [[1.0, 1.2], [6.0, 1.2], [6.0, 0.7], [9.0, 0.7]]
    path = tmp / "scene.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def findings(doc: dict) -> dict:
    return {f["effect"]: f for f in doc["findings"]}


@pytest.fixture(scope="module")
def caster():
    return MapCaster(load_map(CONTROL_MAP))


def clutter_of(tmp, caster, effects: dict, seed=None):
    """select_clutter on a short control recording with ``effects``, poses from the truth
    (the mixed-pixel and unmapped-object fits alone, without the rest of the diagnosis)."""
    scene = short_scene(tmp)
    prof = tmp / "profile_in.yaml"
    prof.write_text(yaml.safe_dump({"effects": effects}))
    simulate_scene(scene, tmp / "sim", effects=prof, seed=seed)
    sc = read_scans(tmp / "sim" / "recording", Config())
    ref = read_poses(tmp / "sim" / "truth.tum", None)
    obs = make_observations(sc["stamps"], sc["ranges"], sc["bearings"], sc["mount"],
                            sc["range_min"], sc["range_max"], ref.stamps, ref.poses,
                            sc["has_odometry"], sc["time_increment"])
    ctx = Context(obs, caster)
    model = Model()
    acc, rej = select_clutter(ctx, model)
    return {c.name: c for c in acc}, {c.name: c for c in rej}, model


def test_mixed_fraction_is_the_simulators_footprint():
    """The simulator's kernel (9 sub-rays over +-w, mean range when the footprint holds an
    edge) returns z_own + q (z_other - z_own), q = mixed_fraction(distance to the edge, w)."""
    segs = np.array([[10.0, -100.0, 10.0, 0.0, 1, 0.0],  # near wall, its edge at angle 0
                     [20.0, -100.0, 20.0, 100.0, 1, 0.0]])  # far wall
    w = 0.01
    params = np.array([math.radians(2.0), 3, w, mixed_pixels.SUB_RAYS, 2.0])
    ang = np.linspace(-1.6 * w, 1.6 * w, 161) + 1e-3 * w  # no sub-ray exactly on the edge
    n = ang.size
    out_f, out_i = np.empty((n, 4)), np.empty((n, 4), np.int64)
    cast_world_rays(np.zeros((n, 2)), ang, 100.0, segs, np.zeros((0, 3)),
                    np.zeros((1, 1), np.uint8), np.full((1, 1), 1e6, np.float32), params,
                    np.zeros((n, 0)), out_f, out_i)
    z_own = np.where(ang < 0, 10.0, 20.0) / np.cos(ang)
    z_other = np.where(ang < 0, 20.0, 10.0)
    model = z_own + mixed_pixels.mixed_fraction(np.abs(ang), w) * (z_other - z_own)
    assert np.max(np.abs(out_f[:, 0] - model)) < 0.01  # cells, of a 10-cell jump
    assert np.all(mixed_pixels.mixed_fraction(np.array([1.01 * w, -1.01 * w]), w) == [0.0, 1.0])
    assert np.all(mixed_pixels.mixed_fraction(np.array([0.1, -0.1]), 0.0) == [0.0, 1.0])


def test_ray_box_against_marching():
    rng = np.random.default_rng(3)
    for _ in range(20):
        yaw = rng.uniform(-math.pi, math.pi)
        box = {"center": rng.uniform(-2, 2, 2), "u": np.array([math.cos(yaw), math.sin(yaw)]),
               "half": rng.uniform(0.1, 1.0, 2)}
        org = rng.uniform(-5, 5, (200, 2))
        a = rng.uniform(-math.pi, math.pi, 200)
        d = np.column_stack([np.cos(a), np.sin(a)])
        t0, t1 = unmapped.ray_box(org, d, box)
        ts = np.arange(0.0, 15.0, 0.002)
        pts = org[:, None, :] + ts[None, :, None] * d[:, None, :]
        v = np.array([-box["u"][1], box["u"][0]])
        p = pts - box["center"]
        ins = (np.abs(p @ box["u"]) < box["half"][0]) & (np.abs(p @ v) < box["half"][1])
        starts_in = ins[:, 0]
        hit = ins.any(1) & ~starts_in
        assert np.array_equal(np.isfinite(t0), hit)
        first = ts[np.argmax(ins, axis=1)]
        last = ts[ins.shape[1] - 1 - np.argmax(ins[:, ::-1], axis=1)]
        assert np.allclose(t0[hit], first[hit], atol=0.005)
        assert np.allclose(t1[hit], last[hit], atol=0.005)


def test_mixed_pixels_hidden_under_noise(tmp_path, caster):
    acc, rej, model = clutter_of(tmp_path, caster, {"mixed_pixels": {"beam_width_rad": 0.005},
                                                    "noise": {"sigma_m": 0.02}})
    assert "unmapped_objects" not in acc
    c = acc["mixed_pixels"]
    assert abs(c.params["beam_width_rad"] - 0.005) < 0.25 * 0.005
    assert c.gain_per_beam > 0.003 and all(g > 0 for g in c.gains)
    assert c.rmse_after < c.rmse_before
    assert model.clutter["mixed_pixels"]["beam_width_rad"] == c.params["beam_width_rad"]


@pytest.mark.parametrize("seed", [23, 31])
def test_controls_have_no_clutter(tmp_path, caster, seed):
    """The control corridor has depth edges (niches, a column, a door) and no effect."""
    acc, rej, model = clutter_of(tmp_path, caster, {}, seed=seed)
    assert acc == {}
    assert rej["mixed_pixels"].gain_per_beam < 0.003
    assert rej["unmapped_objects"].gain_per_beam < 0.003
    assert model.clutter == {}


def test_people_box_and_mixed_pixels_together(case):
    """The whole diagnosis: mixed pixels under 2 cm noise, a person walking back and forth
    at 0.8 m/s and a standing object (radius 0.3 m) the map lacks."""
    c = case("clutter")
    doc = c["doc"]
    f = findings(doc)
    assert "glass" not in f and "mirror" not in f  # the standing object is no pane
    mp = f["mixed_pixels"]
    assert abs(mp["parameters"]["beam_width_rad"] - 0.007) < 0.25 * 0.007
    assert mp["heldout_gain_per_beam"] > 0
    uo = f["unmapped_objects"]
    assert uo["heldout_gain_per_beam"] > 0
    assert uo["residual_rmse_after_m"] < uo["residual_rmse_before_m"]
    regs = uo["parameters"]["where"]
    standing = [r for r in regs if r["persistent"]]
    moving = [r for r in regs if not r["persistent"]]
    assert len(standing) == 1 and len(moving) == 1
    assert uo["parameters"]["persistent"] is False
    cx, cy, rad = standing[0]["circle"]
    assert math.hypot(cx - 8.0, cy - 1.8) < 0.1 and abs(rad - 0.3) < 0.1
    m = moving[0]
    u = np.array([math.cos(m["yaw_rad"]), math.sin(m["yaw_rad"])])
    v = np.array([-u[1], u[0]])
    for x in np.linspace(11.0, 14.0, 7):  # the walked path lies in the region
        p = np.array([x, 1.6]) - m["center_xy"]
        assert abs(p @ u) <= m["half_size_m"][0] + 0.1 and abs(p @ v) <= m["half_size_m"][1]
    assert abs(m["speed_m_s"] - 0.8) < 0.15
    # the profile replays: simulating the corridor with it comes closer to the recording
    out = c["out"]
    assert (out / "clutter.png").is_file()
    scene = apply_effects(load_scene(c["sim"].parent / "scene.yaml"), out / "profile.yaml")
    uop = scene.effects.unmapped_objects
    assert not uop.persistent and len(uop.people) == 2
    assert abs(scene.effects.mixed_pixels.beam_width_rad - 0.007) < 0.25 * 0.007
    real = read_scans(c["sim"] / "recording", Config())["ranges"]
    far = {}
    for name, eff in (("plain", None), ("profile", out / "profile.yaml")):
        simulate_scene(c["sim"].parent / "scene.yaml", out / f"replay_{name}", effects=eff)
        z = read_scans(out / f"replay_{name}" / "recording", Config())["ranges"]
        d = np.abs(np.where(np.isfinite(real), real, 0.0) - np.where(np.isfinite(z), z, 0.0))
        far[name] = float((d > 0.1).mean())
    assert far["profile"] < 0.6 * far["plain"]
