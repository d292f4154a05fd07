"""Glass the map draws as walls (mcl.diagnosis.specular, ``mapped`` panes): in the glass
office the floor plan (maps/glass_office.yaml) marks the glass fronts as walls; most beams
pass the panes and return from the rooms behind, longer than simulated. The diagnosis finds
the panes (segments within 0.1 m, transmission within 0.05), and the profile, replayed in the
map's scene (the glass drawn as walls), brings the simulation to the recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from mcl.config import Config
from mcl.jobs.diagnose import diagnose, read_scans
from mcl.jobs.simulate import simulate as simulate_scene

REPO = Path(__file__).resolve().parents[2]
SCENE = REPO / "configs" / "scenes" / "glass_office.yaml"
MAP = REPO / "maps" / "glass_office.yaml"
#: a short walk along the front of room A and past its door (8 s)
ROUTE = [[0.8, 3.8], [4.3, 3.8]]
#: per pane of the scene's world.glass (front A, the stub right of its door, the partition
#: between rooms A and B, room B's fronts)
TRANSMISSION = [0.8, 0.9, 0.6, 0.9, 0.7]
FRONT_A = [0.0, 5.0, 3.5, 5.0]


def scene_doc(glass_as_walls: bool) -> dict:
    doc = yaml.safe_load(SCENE.read_text())
    doc["map"] = str(MAP)
    doc["route"]["waypoints"] = ROUTE
    w = doc["world"]
    if glass_as_walls:  # the map's scene: the floor plan's walls where the glass is
        w["walls"] = list(w["walls"]) + [list(g) for g in w.pop("glass")]
    else:
        w["glass"] = [{"p1": g[:2], "p2": g[2:], "transmission": t}
                      for g, t in zip(w["glass"], TRANSMISSION)]
    return doc


def endpoint_error(seg, truth) -> float:
    a, b = np.reshape(seg, (2, 2)), np.reshape(truth, (2, 2))
    return float(min(np.hypot(*(a - b).T).max(), np.hypot(*(a[::-1] - b).T).max()))


@pytest.fixture(scope="module")
def office(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("dg_glass_mapped")
    (tmp / "scene.yaml").write_text(yaml.safe_dump(scene_doc(False)))
    simulate_scene(tmp / "scene.yaml", tmp / "sim")
    doc = diagnose(tmp / "sim" / "recording", MAP, tmp / "diag", poses=tmp / "sim" / "truth.tum")
    return {"tmp": tmp, "doc": doc}


def test_mapped_glass_found(office):
    f = {x["effect"]: x for x in office["doc"]["findings"]}
    assert "glass" in f and "mirror" not in f
    g = f["glass"]["parameters"]
    segs, ts = g["segments"], np.atleast_1d(g["transmission"])
    assert all(g["mapped"])
    err = [endpoint_error(s, FRONT_A) for s in segs]
    k = int(np.argmin(err))
    assert err[k] < 0.1
    assert abs(ts[k] - TRANSMISSION[0]) <= 0.05
    assert f["glass"]["heldout_gain_per_beam"] > 0.1
    assert all(v > 0 for v in f["glass"]["heldout_gain_per_fold"])
    assert "draws as walls" in f["glass"]["explanation"]


def test_mapped_glass_profile_replays(office, tmp_path):
    """The map's scene (glass drawn as walls) re-simulated with the profile: the glass
    segments go in and the walls under them are cut, so beams pass the panes at the fitted
    rate; the beam-by-beam mismatch to the recording falls."""
    tmp = office["tmp"]
    prof = yaml.safe_load((tmp / "diag" / "profile.yaml").read_text())
    assert "glass" in prof["effects"] and "mirror" not in prof["effects"]
    (tmp_path / "map_scene.yaml").write_text(yaml.safe_dump(scene_doc(True)))
    simulate_scene(tmp_path / "map_scene.yaml", tmp_path / "plain")
    simulate_scene(tmp_path / "map_scene.yaml", tmp_path / "replay",
                   effects=tmp / "diag" / "profile.yaml")
    real, plain, replay = (read_scans(d / "recording", Config())["ranges"]
                           for d in (tmp / "sim", tmp_path / "plain", tmp_path / "replay"))

    def off(z):  # share of beams more than 0.1 m off the recording
        both = np.isfinite(z) & np.isfinite(real)
        return float((np.abs(z[both] - real[both]) > 0.1).mean())

    b_real = np.load(tmp / "sim" / "beams.npz")
    b_rep = np.load(tmp_path / "replay" / "beams.npz")
    at_real = b_real["first_material"] == 3
    at_rep = b_rep["first_material"] == 3
    pass_real = float((b_real["final_material"][at_real] != 3).mean())
    pass_rep = float((b_rep["final_material"][at_rep] != 3).mean())
    assert off(plain) > 0.1
    assert off(replay) < 0.3 * off(plain)
    assert at_rep.sum() > 0.8 * at_real.sum()
    assert abs(pass_rep - pass_real) < 0.05
    # the same on the map's grid alone (no wall segments: the glass cells are carved under
    # the profile's panes, as for a real recording's map)
    grid = scene_doc(True)
    grid.pop("world")
    (tmp_path / "grid_scene.yaml").write_text(yaml.safe_dump(grid))
    simulate_scene(tmp_path / "grid_scene.yaml", tmp_path / "gplain")
    simulate_scene(tmp_path / "grid_scene.yaml", tmp_path / "greplay",
                   effects=tmp / "diag" / "profile.yaml")
    gplain, greplay = (read_scans(tmp_path / d / "recording", Config())["ranges"]
                       for d in ("gplain", "greplay"))
    assert off(greplay) < 0.3 * off(gplain)
