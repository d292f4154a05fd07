"""The map's error told from the sensor's (mcl.diagnosis.map_error): on a map that draws the
walls off their true place, the persistent per-surface part of the residual is the
``map_error`` finding, the ``noise`` finding is the sensor's own sigma, and the range offset
is fitted on what a surface offset cannot explain, with an interval that covers the truth.

The floor-plan map: the control corridor's map moved by (13, 18) mm, so every wall the scans
see lies 13 or 18 mm (one side nearer, the other farther) off where the map draws it, in
every scan; the recordings are the session fixtures' (tests/diagnosis/conftest.py)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from mcl.diagnosis.model import project_cells
from mcl.jobs.diagnose import diagnose
from mcl.maps import OccupancyMap, load_map, save_map

SHIFT = (0.013, 0.018)
SENSOR_GEOMETRY = {"noise", "range_bias", "latency", "mount_offset", "motion_distortion",
                   "raydrop"}


@pytest.fixture(scope="module")
def floor_plan(tmp_path_factory, scenes):
    m = load_map(scenes.control_map)
    moved = OccupancyMap(m.data.copy(), m.resolution,
                         (m.origin[0] + SHIFT[0], m.origin[1] + SHIFT[1], m.origin[2]))
    path = tmp_path_factory.mktemp("floor_plan") / "moved.yaml"
    save_map(moved, path)
    return path


def diagnosed(c: dict, omap, out) -> dict:
    return diagnose(c["sim"] / "recording", omap, out, poses=c["sim"] / "truth.tum")


def test_map_error_told_from_sensor_noise_and_range_offset(case, floor_plan, tmp_path):
    """30 mm sensor noise and a range bias (1.008, 30 mm) against the moved map."""
    doc = diagnosed(case("range_bias"), floor_plan, tmp_path / "d")
    f = {x["effect"]: x for x in doc["findings"]}
    assert {"map_error", "noise", "range_bias"} <= set(f)
    me = f["map_error"]["parameters"]
    assert 0.012 < me["rms_m"] < 0.02, me  # the walls are 13 and 18 mm off
    assert f["map_error"]["where"]["places"]
    assert "mm RMS" in f["map_error"]["explanation"]
    assert abs(f["noise"]["parameters"]["sigma_m"] - 0.03) < 0.005  # the sensor's, not the map's
    rb = f["range_bias"]["parameters"]
    assert abs(rb["offset_m"] - 0.03) < 0.01 and abs(rb["scale"] - 1.008) < 0.003
    lo, hi = rb["offset_interval_m"]
    assert lo <= 0.03 <= hi
    prof = yaml.safe_load((tmp_path / "d" / "profile.yaml").read_text())
    assert "map_error" not in prof["effects"] and "range_bias" in prof["effects"]


def test_control_on_floor_plan_has_no_sensor_finding(case, floor_plan, tmp_path):
    """Nominal noise (10 mm), nothing concealed: the moved map gives a map error only."""
    doc = diagnosed(case("control"), floor_plan, tmp_path / "d")
    names = {x["effect"] for x in doc["findings"]}
    assert "map_error" in names and not names & SENSOR_GEOMETRY, names
    me = next(x for x in doc["findings"] if x["effect"] == "map_error")["parameters"]
    assert abs(me["sensor_sigma_m"] - 0.01) < 0.005


def test_project_cells_is_the_per_cell_least_squares_residual():
    """project_cells against a NumPy reference: per cell, the weighted ridge fit of g * d."""
    rng = np.random.default_rng(3)
    n, k, lam = 400, 17, 0.3
    cell = rng.integers(0, k, n)
    g = 1.0 / np.cos(rng.uniform(0.0, 1.2, n))
    w = (rng.random(n) > 0.1).astype(float)
    v = rng.normal(size=n)
    got = project_cells(v, cell, g, w, lam)
    ref = v.copy()
    for c in range(k):
        s = cell == c
        d = (w[s] * g[s] * v[s]).sum() / ((w[s] * g[s] ** 2).sum() + lam)
        ref[s] = v[s] - g[s] * d
    assert np.allclose(got, ref)
