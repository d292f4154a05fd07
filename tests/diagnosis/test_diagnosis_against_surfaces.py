"""``mcl diagnose REAL --sim SIM`` (as test_diagnosis_against.py, split from it so that the
two run side by side, ``--dist loadfile``): the real world's mirror and glass pane, clutter,
and a simulator noisier than the real sensor."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from test_diagnosis_against import MAP, against, by_effect  # the shared helpers


@pytest.fixture(scope="module")
def yours(case):
    return case("control", 5)


@pytest.fixture(scope="module")
def noisy_sim(case, tmp_path_factory, scenes):
    """Your simulator with 3 cm range noise (the real sensor has the nominal 1 cm), the pair
    diagnosed end to end through the CLI (both recordings diagnosed)."""
    from mcl.jobs.simulate import simulate

    short_scene = scenes.short  # (not "from conftest import": another conftest may be it)
    tmp = tmp_path_factory.mktemp("dga_noisy")
    prof = tmp / "p.yaml"
    prof.write_text(yaml.safe_dump({"effects": {"noise": {"sigma_m": 0.03}}}))
    simulate(short_scene(tmp), tmp / "sim", effects=prof, seed=5)
    real = case("control")["sim"]
    p = subprocess.run([sys.executable, "-m", "mcl.cli", "diagnose", str(real / "recording"),
                        "--map", str(MAP), "--poses", str(real / "truth.tum"),
                        "--sim", str(tmp / "sim" / "recording"),
                        "--sim-poses", str(tmp / "sim" / "truth.tum"), "--out",
                        str(tmp / "out"), "--quiet"], capture_output=True, text=True)
    return {"sim": tmp / "sim", "out": tmp / "out", "cli": p}


@pytest.fixture(scope="module")
def floor_plan(tmp_path_factory, scenes):
    """Your simulator on the floor plan with the glass pane drawn as a wall (opaque; the
    mirror is a wall in the control scene already), nominal noise, seed 5."""
    from mcl.jobs.diagnose import diagnose
    from mcl.jobs.simulate import simulate

    tmp = tmp_path_factory.mktemp("dga_floor")
    scene = scenes.short(tmp)
    doc = yaml.safe_load(scene.read_text())
    doc["world"]["walls"].append(list(scenes.glass))
    scene.write_text(yaml.safe_dump(doc))
    simulate(scene, tmp / "sim", seed=5)
    d = diagnose(tmp / "sim" / "recording", MAP, tmp / "diag", poses=tmp / "sim" / "truth.tum")
    return {"sim": tmp / "sim", "doc": d}


def test_clutter_missing_from_simulator(case, yours, tmp_path):
    """The real world has mixed pixels (beam width 7 mrad) under 2 cm noise, a person walking
    and a standing object the map lacks; your simulator has none of them and 1 cm noise."""
    doc = against(case("clutter"), yours, tmp_path)
    f = by_effect(doc)
    assert {"mixed_pixels", "unmapped_objects", "noise"} <= set(f), doc["findings"]
    assert all(f[k]["relation"] == "missing" for k in ("mixed_pixels", "unmapped_objects"))
    assert abs(f["mixed_pixels"]["parameters"]["beam_width_rad"] - 0.007) < 0.25 * 0.007
    assert "mirror" not in f and "glass" not in f
    prof = yaml.safe_load((tmp_path / "profile.yaml").read_text())
    assert {"mixed_pixels", "unmapped_objects"} <= set(prof["effects"])


def test_mirror_and_glass_missing(specular_case, floor_plan, tmp_path, scenes):
    """The real world has a mirror and a pane (transmission 0.6) where your simulator's
    floor plan has walls; its own fit sees the opaque pane as an object the map lacks, which
    is read as the pane rendered opaque, not as an object it adds."""
    doc = against(specular_case, floor_plan, tmp_path)
    f = by_effect(doc)
    assert set(f) == {"mirror", "glass"}, doc["findings"]
    assert f["mirror"]["relation"] == "missing" and f["glass"]["relation"] == "missing"
    seg = np.asarray(f["mirror"]["parameters"]["segments"][0])
    m = np.asarray(scenes.mirror)
    err = min(np.abs(seg - m).max(), np.abs(seg - np.r_[m[2:], m[:2]]).max())
    assert err < 0.1
    assert abs(f["glass"]["parameters"]["transmission"][0] - scenes.glass_transmission) <= 0.05
    assert "opaque" in f["glass"]["explanation"] and "60 %" in f["glass"]["explanation"]
    assert "mirror" in f["mirror"]["explanation"]
    imp = doc["improvement"]
    assert imp["after"]["loglik_per_beam"] > imp["before"]["loglik_per_beam"] + 0.05
    assert imp["after"]["residual_rmse_all_m"] < 0.5 * imp["before"]["residual_rmse_all_m"]


def test_simulator_noisier_than_real(noisy_sim):
    p = noisy_sim["cli"]
    assert p.returncode == 0, p.stderr
    assert "noise (simulator only)" in p.stdout
    out = noisy_sim["out"]
    doc = json.loads((out / "diagnosis.json").read_text())
    f = by_effect(doc)
    assert set(f) == {"noise"}
    assert f["noise"]["relation"] == "simulator_only"
    assert abs(f["noise"]["simulator"]["sigma_m"] - 0.03) < 0.005
    assert f["noise"]["real"]["sigma_m"] < 0.015
    assert "more range noise" in f["noise"]["explanation"]
    assert doc["against"] == "recording" and doc["sim_fit"]["findings"][0]["effect"] == "noise"
    prof = yaml.safe_load((out / "profile.yaml").read_text())
    assert prof["effects"]["noise"]["sigma_m"] < 0.015
    report = (out / "report.md").read_text()
    assert "more range noise" in report and "sim_fit.png" in report
    for name in ("sim_fit.png", "real/diagnosis.json", "sim/diagnosis.json"):
        assert (out / name).is_file(), name


