"""Mirror and glass the map lacks (mcl.diagnosis.specular): a concealed mirror and a glass pane
are found, their segments (and the pane's transmission) recovered, the held-out fit improves,
the profile replays in the simulator; controls yield no mirror or glass finding."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from mcl.config import Config
from mcl.diagnosis.model import Context, Model
from mcl.diagnosis.residuals import MapCaster, make_observations
from mcl.diagnosis.segments import SpecularCaster
from mcl.diagnosis.specular.segment_fit import kadane
from mcl.diagnosis.specular.select import select_specular
from mcl.errors import ConfigError
from mcl.io.tum import read_tum
from mcl.jobs.diagnose import read_scans
from mcl.jobs.simulate import simulate as simulate_scene
from mcl.maps import load_map
from mcl.sim import Segment, apply_effects, build_world, effective_world, load_scene, scene_map


def findings(doc: dict) -> dict:
    return {f["effect"]: f for f in doc["findings"]}


def endpoint_error(seg, truth) -> float:
    """Largest endpoint distance (m), the better of the two orderings."""
    a, b = np.reshape(seg, (2, 2)), np.reshape(truth, (2, 2))
    return float(min(np.hypot(*(a - b).T).max(), np.hypot(*(a[::-1] - b).T).max()))


def test_concealed_mirror_found(specular_case, scenes):
    c = specular_case
    beams = np.load(c["sim"] / "beams.npz")
    at_mirror = beams["first_material"] == 2
    # concealed: the beams meeting the mirror come back from the mirrored corridor (no gap;
    # 94 % return, the others are reflected along the corridor beyond range_max)
    assert at_mirror.sum() > 3000
    assert (beams["range_true"][at_mirror] < 12.0).mean() > 0.9
    f = findings(c["doc"])
    assert set(f) == {"mirror", "glass"}
    m = f["mirror"]
    (seg,) = m["parameters"]["segments"]
    assert endpoint_error(seg, scenes.mirror) < 0.1
    assert m["heldout_gain_per_beam"] > 0.1
    assert all(g > 0 for g in m["heldout_gain_per_fold"])
    assert m["residual_rmse_before_m"] > 1.0 and m["residual_rmse_after_m"] < 0.03
    assert len(m["uncertainty"]["segments"][0]) == 4
    assert "mirror" in m["explanation"]
    doc = c["doc"]
    assert doc["fit"]["after"]["loglik_per_beam"] > doc["fit"]["before"]["loglik_per_beam"]
    assert doc["fit"]["after"]["effects"]["mirror"]["segments"]
    assert "specular.png" in doc["figures"] and (c["out"] / "specular.png").is_file()


def test_concealed_glass_found(specular_case, scenes):
    g = findings(specular_case["doc"])["glass"]
    (seg,) = g["parameters"]["segments"]
    # the pane spans the niche's opening; the fit stops where the map's wall cells begin
    assert endpoint_error(seg, scenes.glass) < 0.1
    # transmission: about 2000 beams meet the pane (binomial spread ~0.011); the jackknife
    # spread of the fold fits measured 0.008 - 0.022 over 5 seeds
    assert abs(g["parameters"]["transmission"] - scenes.glass_transmission) <= 0.05
    assert 0 < g["uncertainty"]["transmission"] < 0.05
    assert g["heldout_gain_per_beam"] > 0.05
    assert all(v > 0 for v in g["heldout_gain_per_fold"])
    assert g["residual_rmse_after_m"] < 0.1 * g["residual_rmse_before_m"]
    assert "glass" in g["explanation"]


def test_profile_replays(specular_case, scenes, tmp_path):
    """Re-simulating the map's scene (no mirror, no pane) with the fitted profile reproduces
    the real recording. Same seed, so the range noise is the same: beams away from the pane
    match beam by beam; at the pane (random draws) the share of pane returns matches."""
    c = specular_case
    prof = yaml.safe_load((c["out"] / "profile.yaml").read_text())
    assert set(prof["effects"]) == {"mirror", "glass"}
    scene = scenes.short(tmp_path)
    simulate_scene(scene, tmp_path / "plain")
    simulate_scene(scene, tmp_path / "replay", effects=c["out"] / "profile.yaml")
    real, plain, replay = (read_scans(d / "recording", Config())["ranges"]
                           for d in (c["sim"], tmp_path / "plain", tmp_path / "replay"))
    b_real, b_rep = np.load(c["sim"] / "beams.npz"), np.load(tmp_path / "replay" / "beams.npz")
    pane = np.zeros(real.shape, bool)
    for b in (b_real, b_rep):
        pane |= (b["first_material"] == 3) | (b["final_material"] == 3)

    def rmse(z):
        both = np.isfinite(z) & np.isfinite(real) & ~pane
        return float(np.sqrt(np.mean((z[both] - real[both]) ** 2)))

    assert rmse(plain) > 0.5
    assert rmse(replay) < 0.1 * rmse(plain)

    def pane_share(b):
        at = b["first_material"] == 3
        return at.sum(), float((b["final_material"][at] == 3).mean())

    (n_real, s_real), (n_rep, s_rep) = pane_share(b_real), pane_share(b_rep)
    assert n_real > 1000 and n_rep > 0.8 * n_real
    assert abs(s_rep - s_real) < 0.05
    truth = json.loads((tmp_path / "replay" / "truth.json").read_text())
    assert len(truth["mirrors"]) == 1 and len(truth["glass"]) == 1


@pytest.mark.parametrize("seed", [7, 9, 13])
def test_controls_have_no_specular_candidate(scenes, tmp_path, seed):
    """Controls (no mirror, no glass, other seeds than the full control diagnoses): nothing
    is proposed, so nothing is found."""
    simulate_scene(scenes.short(tmp_path), tmp_path / "sim", seed=seed)
    sc = read_scans(tmp_path / "sim" / "recording", Config())
    ref = read_tum(tmp_path / "sim" / "truth.tum")
    obs = make_observations(sc["stamps"], sc["ranges"], sc["bearings"], sc["mount"],
                            sc["range_min"], sc["range_max"], ref.stamps, ref.poses)
    ctx = Context(obs, MapCaster(load_map(scenes.control_map)))
    model = Model()
    accepted, rejected = select_specular(ctx, model)
    assert accepted == [] and model.specular == []
    assert {c.name for c in rejected} == {"mirror", "glass"}
    assert all("no persistent cluster" in c.reason for c in rejected)


# -- building blocks -----------------------------------------------------------------------------
def test_kadane_matches_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = int(rng.integers(1, 40))
        s = rng.uniform(0, 5, n)
        d = rng.normal(-0.3, 1.0, n)
        best, lo, hi = kadane(s, d)
        o = np.argsort(s)
        brute = max([0.0] + [d[o][i:j].sum() for i in range(n) for j in range(i + 1, n + 1)])
        assert best == pytest.approx(brute, abs=1e-9)
        if best > 0:
            assert d[(s >= lo) & (s <= hi)].sum() == pytest.approx(best, abs=1e-9)


def test_caster_agrees_with_the_simulator(scenes, tmp_path):
    """The diagnosis's mirror / glass casts on the map grid match the simulator's casts in
    the scene (walls as segments) to about a cell: reflected, returned by the pane, passed."""
    scene = load_scene(scenes.specular(tmp_path))
    world = build_world(scene, scene_map(scene))
    rng = np.random.default_rng(0)
    n = 3000
    o = np.column_stack([rng.uniform(1.0, 9.0, n), rng.uniform(0.6, 1.6, n)])
    a = rng.uniform(-math.pi, math.pi, n)
    sc = SpecularCaster(MapCaster(load_map(scenes.control_map)))
    m, g = scenes.mirror, scenes.glass
    segs = [{"kind": "mirror", "p1": tuple(m[:2]), "p2": tuple(m[2:])},
            {"kind": "glass", "p1": tuple(g[:2]), "p2": tuple(g[2:]),
             "transmission": scenes.glass_transmission}]
    got = sc.cast(segs, o, a, 12.0)
    opaque = world.cast(o, a, 12.0)  # no draws: panes return
    passing = world.cast(o, a, 12.0, uniforms=np.zeros((n, 1)))  # every pane passes
    for code, idx in ((2, 0), (3, 1)):
        at = opaque["first_material"] == code
        assert at.sum() > 50
        assert np.array_equal(got["first"] == idx, at)
    at = got["first"] >= 0
    for z, ref in ((got["z_b"], opaque["range_m"]), (got["z_a"], passing["range_m"])):
        assert (np.isfinite(z[at]) == np.isfinite(ref[at])).mean() > 0.98  # inf: no return
        ok = np.isfinite(z[at]) & np.isfinite(ref[at])
        err = np.abs(z[at][ok] - ref[at][ok])
        assert np.median(err) < 0.01 and (err < 0.05).mean() > 0.95
    pane = at & (opaque["final_material"] == 3)
    assert np.allclose(got["p_a"][pane], scenes.glass_transmission)
    assert np.all(got["p_a"][at & ~pane] == 1.0)


def test_profile_segments_in_the_simulator(scenes, tmp_path):
    """``effects: mirror / glass`` add segments; parallel walls under them are cut."""
    scene = load_scene(scenes.short(tmp_path))
    mirror, glass = scenes.mirror, scenes.glass
    prof = {"effects": {"mirror": {"segments": [mirror], "segments_std": [[0.01] * 4]},
                        "glass": {"segments": [glass, [7.0, 1.0, 7.0, 1.5]],
                                  "transmission": [0.6, 0.3]}}}
    w = effective_world(apply_effects(scene, prof))
    mirrors, panes = w.of("mirror"), w.of("glass")
    assert [(*m.p1, *m.p2) for m in mirrors] == [tuple(mirror)]
    assert [g.transmission for g in panes] == [0.6, 0.3]
    walls = [s for s in w.segments if s.material == "wall"]
    # no wall left on the mirror's span of the upper wall; the rest of that wall is kept
    x0, x1 = sorted((mirror[0], mirror[2]))
    upper = [s for s in walls if s.p1[1] == s.p2[1] == 2.4 and max(s.p1[0], s.p2[0]) <= 10.0]
    assert not [s for s in upper if max(s.p1[0], s.p2[0]) > x0 + 1e-6
                and min(s.p1[0], s.p2[0]) < x1 - 1e-6]
    assert Segment((10.0, 2.4), (x1, 2.4)) in upper or Segment((x1, 2.4), (10.0, 2.4)) in upper
    assert any(np.allclose([*s.p1, *s.p2], [0.0, 2.4, x0, 2.4]) for s in upper)
    # the niche's side walls meet the pane at right angles: kept whole
    assert Segment((4.0, -0.8), (4.0, 0.0)) in walls
    with pytest.raises(ConfigError, match="transmission"):
        apply_effects(scene, {"glass": {"segments": [glass], "transmission": [0.5, 0.5]}})
    with pytest.raises(ConfigError, match="segments"):
        apply_effects(scene, {"mirror": {"segments": [[1.0, 2.0, 3.0]]}})
