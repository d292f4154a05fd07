"""The effects registry (mcl.diagnosis.effects): every effect's family explains it in a
sentence, and its profile section is one the simulator reads back (mcl simulate --effects)."""

from __future__ import annotations

import pytest

from mcl.diagnosis.effects import (
    FAMILIES,
    FAMILY_OF,
    MAP_FINDINGS,
    explanation,
    profile_section,
)
from mcl.diagnosis.model import EffectFamily
from mcl.sim import EFFECT_TYPES, parse_effects

#: fitted parameters and uncertainties as the families write them into findings
FOUND = {
    "range_bias": ({"scale": 1.008, "offset_m": 0.03}, {"scale": 1e-4, "offset_m": 1e-3}),
    "latency": ({"delay_s": 0.03}, {"delay_s": 1e-3}),
    "mount_offset": ({"x_m": 0.04, "y_m": -0.03, "yaw_rad": 0.02}, {}),
    "motion_distortion": ({"scan_time_s": 0.1, "stamp_beam": "last"}, {"scan_time_s": 0.01}),
    "noise": ({"sigma_m": 0.03, "nominal_sigma_m": 0.01}, {"sigma_m": 0.001}),
    "raydrop": ({"incidence_deg": 60.0, "width_deg": 4.0, "segments": []},
                {"incidence_deg": 0.5}),
    "mirror": ({"segments": [[7.0, 2.4, 8.5, 2.4]], "length_m": [1.5]},
               {"segments": [[0.01, 0.01, 0.01, 0.01]]}),
    "glass": ({"segments": [[4.0, 0.0, 5.0, 0.0]], "length_m": [1.0], "transmission": 0.6},
              {"transmission": 0.02}),
    "mixed_pixels": ({"beam_width_rad": 0.007, "sub_rays": 9, "edge_tol_m": 0.1,
                      "beam_spacing_rad": 0.0175}, {"beam_width_rad": 0.0005}),
    "unmapped_objects": ({"short_weight": 0.01, "short_rate": 0.4, "persistent": True,
                          "where": [{"circle": [8.0, 1.8, 0.3], "persistent": True,
                                     "center_xy": [8.0, 1.8], "block_probability": 0.9}]},
                         {"short_weight": 0.001}),
}


def test_every_family_is_an_effect_family_and_owns_its_effects():
    assert sorted(FOUND) == sorted(EFFECT_TYPES) == sorted(set(FAMILY_OF) - set(MAP_FINDINGS))
    for family in FAMILIES:
        assert isinstance(family, EffectFamily)
        assert all(FAMILY_OF[name] is family for name in family.effects)


@pytest.mark.parametrize("name", sorted(FOUND))
def test_each_effect_is_explained_and_its_profile_replays(name):
    params, unc = FOUND[name]
    text = explanation(name, params)
    assert isinstance(text, str) and len(text) > 40 and text.endswith(".")
    section = profile_section(name, params, unc)
    assert all(f"{k}_std" in section for k in unc if k in section)
    spec = getattr(parse_effects({name: section}), name)  # the simulator reads it
    assert spec is not None


def test_map_error_is_explained_and_not_replayed():
    """map_error is a finding about the map (mcl.diagnosis.map_error), not a simulator effect:
    explained, with no profile section."""
    p = {"rms_m": 0.027, "beam_rms_m": 0.027, "mean_m": 0.025, "sensor_sigma_m": 0.0205,
         "cells": 569, "share_off_1cm": 0.99, "resolution_m": 0.05}
    text = explanation("map_error", p)
    assert "27.0 mm RMS" in text and "20.5 mm" in text and text.endswith(".")
    assert profile_section("map_error", p, {"rms_m": 0.001}) is None
