"""The diagnosis finds a concealed effect, recovers its parameters and improves the held-out
fit; controls yield no finding. (Without --poses: test_diagnosis_recovery_localized.py.)"""

from __future__ import annotations

import json
import math

import pytest

from mcl.sim import apply_effects, load_scene


def findings(doc: dict) -> dict:
    return {f["effect"]: f for f in doc["findings"]}


@pytest.mark.parametrize("seed", [None, 5])
def test_control_has_no_finding(case, seed):
    doc = case("control", seed)["doc"]
    assert doc["findings"] == []
    assert {r["effect"] for r in doc["rejected"]} >= {"range_bias", "latency", "mount_offset",
                                                      "motion_distortion"}


def test_latency_only_visible_in_turns(case):
    f = findings(case("latency")["doc"])
    assert "latency" in f
    assert abs(f["latency"]["parameters"]["delay_s"] - 0.03) < 0.005
    assert f["latency"]["heldout_gain_per_beam"] > 0
    assert f["latency"]["residual_rmse_after_m"] < f["latency"]["residual_rmse_before_m"]
    assert "mount_offset" not in f and "range_bias" not in f


def test_range_offset_under_noise(case):
    f = findings(case("range_bias")["doc"])
    p = f["range_bias"]["parameters"]
    assert abs(p["offset_m"] - 0.03) < 0.01
    assert abs(p["scale"] - 1.008) < 0.003
    assert f["range_bias"]["heldout_gain_per_beam"] > 0
    assert abs(f["noise"]["parameters"]["sigma_m"] - 0.03) < 0.005
    assert "latency" not in f


def test_mount_offset(case):
    f = findings(case("mount_offset")["doc"])
    p = f["mount_offset"]["parameters"]
    assert abs(p["x_m"] - 0.04) < 0.02 and abs(p["y_m"] + 0.03) < 0.02
    assert abs(math.degrees(p["yaw_rad"] - 0.02)) < 0.3
    assert f["mount_offset"]["explained_share"] > 0.5


def test_motion_distortion_in_turns(case, scenes):
    """A 100 ms sweep stamped at the first beam, on a short route with a 90 deg turn: the
    sweep and its stamp beam are found (not a latency: the beams drift apart over the scan,
    the whole scan does not shift), it improves every held-out fold; the control on the same
    route has no such finding (tolerance: tests/diagnosis/conftest.py SWEEP_TOL_S)."""
    tol = scenes.sweep_tol_s
    f = findings(case("motion_distortion")["doc"])
    assert set(f) == {"motion_distortion"}, list(f)
    md = f["motion_distortion"]
    assert abs(md["parameters"]["scan_time_s"] - 0.1) < tol
    assert md["parameters"]["stamp_beam"] == "first"
    assert md["uncertainty"]["scan_time_s"] < 0.25 * tol
    assert all(g > 0 for g in md["heldout_gain_per_fold"])
    assert md["residual_rmse_after_m"] < 0.5 * md["residual_rmse_before_m"]
    assert "sweep" in md["explanation"] and "100 ms" in md["explanation"]
    control = case("turn_control", 5)["doc"]
    assert control["findings"] == []
    rej = {r["effect"]: r for r in control["rejected"]}
    assert rej["motion_distortion"]["parameters"]["scan_time_s"] < tol


def test_raydrop_incidence(case):
    f = findings(case("raydrop")["doc"])
    assert abs(f["raydrop"]["parameters"]["incidence_deg"] - 60.0) < 3.0
    assert f["raydrop"]["heldout_gain_per_beam"] > 0


def test_outputs_and_profile_replays(case):
    c = case("latency")
    out = c["out"]
    for name in ("diagnosis.json", "report.md", "profile.yaml", "residual_image.png",
                 "residual_hist.png", "mismatch_map.png"):
        assert (out / name).is_file(), name
    doc = json.loads((out / "diagnosis.json").read_text())
    assert set(doc) >= {"findings", "rejected", "fit"}
    assert set(doc["fit"]) == {"before", "after"}
    for f in doc["findings"]:
        assert set(f) >= {"effect", "parameters", "uncertainty", "where",
                          "heldout_gain_per_beam", "residual_rmse_before_m",
                          "residual_rmse_after_m", "explained_share", "explanation"}
    scene = apply_effects(load_scene(c["sim"].parent / "scene.yaml"), out / "profile.yaml")
    assert abs(scene.effects.latency.delay_s - 0.03) < 0.005
