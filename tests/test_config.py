"""Tests of mcl.config: nav2_amcl defaults and names, validation, nav2 params files, dump/load."""

from __future__ import annotations

import math

import pytest
import yaml

from mcl.config import (
    Config,
    LaserConfig,
    MotionConfig,
    ParticleFilterConfig,
    dump_config,
    from_dict,
    load_config,
)
from mcl.errors import ConfigError

# nav2_amcl's documented defaults (docs.nav2.org, AMCL configuration guide)
NAV2_DEFAULTS = {
    "laser": {
        "laser_model_type": "likelihood_field", "z_hit": 0.5, "z_rand": 0.5, "z_short": 0.05,
        "z_max": 0.05, "lambda_short": 0.1, "laser_likelihood_max_dist": 2.0,
        "max_beams": 60, "laser_min_range": -1.0, "laser_max_range": 100.0,
        "do_beamskip": False, "beam_skip_distance": 0.5, "beam_skip_threshold": 0.3,
        "beam_skip_error_threshold": 0.9,
    },
    "particle_filter": {
        "min_particles": 500, "max_particles": 2000, "pf_err": 0.05, "pf_z": 0.99,
        "recovery_alpha_slow": 0.0, "recovery_alpha_fast": 0.0, "resample_interval": 1,
    },
    "motion": {"robot_model_type": "differential", "alpha1": 0.2, "alpha2": 0.2,
               "alpha3": 0.2, "alpha4": 0.2, "alpha5": 0.2},
}

NAV2_PARAMS = """
amcl:
  ros__parameters:
    use_sim_time: True
    alpha1: 0.21
    alpha2: 0.22
    alpha3: 0.23
    alpha4: 0.24
    alpha5: 0.25
    base_frame_id: "base_footprint"
    beam_skip_distance: 0.45
    beam_skip_error_threshold: 0.85
    beam_skip_threshold: 0.35
    do_beamskip: true
    global_frame_id: "map"
    lambda_short: 0.11
    laser_likelihood_max_dist: 2.5
    laser_max_range: 12
    laser_min_range: -1
    laser_model_type: "likelihood_field_prob"
    max_beams: 90
    max_particles: 3000
    min_particles: 400
    odom_frame_id: "odom_combined"
    pf_err: 0.04
    pf_z: 0.95
    recovery_alpha_fast: 0.1
    recovery_alpha_slow: 0.001
    resample_interval: 2
    robot_model_type: "nav2_amcl::DifferentialMotionModel"
    save_pose_rate: 0.5
    sigma_hit: 0.18
    tf_broadcast: true
    transform_tolerance: 1.0
    update_min_a: 0
    update_min_d: 0.2
    z_hit: 0.6
    z_max: 0.04
    z_rand: 0.4
    z_short: 0.06
    scan_topic: scan_front
    map_topic: map
    set_initial_pose: true
    always_reset_initial_pose: false
    first_map_only: false
    initial_pose:
      x: 1.0
      y: 2.0
      z: 0.0
      yaw: 0.5

amcl_map_client:
  ros__parameters:
    use_sim_time: True

map_server:
  ros__parameters:
    yaml_filename: "map.yaml"
"""


def test_defaults_equal_nav2s_documented_defaults():
    cfg = Config()
    for section, values in NAV2_DEFAULTS.items():
        sec = getattr(cfg, section)
        for key, value in values.items():
            got = getattr(sec, key)
            assert got == value and type(got) is type(value), (section, key, got)
    assert isinstance(cfg.particle_filter.random_seed, int)
    assert cfg.motion.kind == "differential" and cfg.motion.corrected
    # nav2's hard-coded KLD histogram bins
    assert cfg.particle_filter.kld_bin_xy == 0.5
    assert cfg.particle_filter.kld_bin_theta == pytest.approx(math.radians(10.0))
    assert load_config(None) == cfg == from_dict({})


def test_defaults_that_differ_from_nav2_by_design():
    """Measured in benchmarks/results/defaults.md (nav2: sigma_hit 0.2, update_min_d 0.25,
    update_min_a 0.2, no scan-change trigger, no slip term, uniform random particles)."""
    cfg = Config()
    assert cfg.laser.sigma_hit == 0.08
    pf = cfg.particle_filter
    assert (pf.update_min_d, pf.update_min_a, pf.update_min_scan_change) == (0.1, 0.05, 0.05)
    assert pf.recovery_candidates == 20_000
    assert (cfg.motion.slip_ratio, cfg.motion.slip_yaw, cfg.motion.slip_xy) == (0.05, 0.15, 0.05)


def test_unknown_keys_and_sections_list_the_valid_ones():
    with pytest.raises(ConfigError, match=r"unknown key\(s\) z_hits in section 'laser'") as e:
        from_dict({"laser": {"z_hits": 0.5}})
    assert "valid:" in str(e.value) and "z_hit" in str(e.value) and "sigma_hit" in str(e.value)
    with pytest.raises(ConfigError, match="alpha6") as e:
        from_dict({"motion": {"alpha6": 0.1}})
    assert "alpha5" in str(e.value) and "robot_model_type" in str(e.value)
    with pytest.raises(ConfigError, match="lasers") as e:
        from_dict({"lasers": {}})
    for name in ("particle_filter", "motion", "laser", "recording", "mirror"):
        assert name in str(e.value)
    with pytest.raises(ConfigError, match="mapping"):
        from_dict({"laser": [1, 2]})
    with pytest.raises(ConfigError):
        from_dict(["laser"])


@pytest.mark.parametrize("section, values, match", [
    ("laser", {"sigma_hit": 0.0}, "sigma_hit"),
    ("laser", {"sigma_hit": -0.1}, "sigma_hit"),
    ("laser", {"z_hit": -0.1}, "z_hit"),
    ("laser", {"z_rand": -0.5}, "z_rand"),
    ("laser", {"z_short": -0.01}, "z_short"),
    ("laser", {"z_max": -1}, "z_max"),
    ("laser", {"z_hit": 0.0, "z_rand": 0.0}, "z_hit \\+ z_rand"),
    ("laser", {"z_hit": math.nan}, "z_hit"),
    ("laser", {"lambda_short": 0.0}, "lambda_short"),
    ("laser", {"laser_likelihood_max_dist": 0}, "laser_likelihood_max_dist"),
    ("laser", {"max_beams": 0}, "max_beams"),
    ("laser", {"max_beams": 60.0}, "max_beams"),
    ("laser", {"max_beams": True}, "max_beams"),
    ("laser", {"beam_skip_threshold": 1.5}, "beam_skip_threshold"),
    ("laser", {"z_hit": "0.5"}, "z_hit"),
    ("laser", {"do_beamskip": 1}, "do_beamskip"),
    ("laser", {"laser_model_type": "string"}, "likelihood_field, likelihood_field_prob, beam"),
    ("laser", {"combination": "product"}, "tempered_log, nav2"),
    ("laser", {"unknown_space": "occupied"}, "free, penalized"),
    ("particle_filter", {"min_particles": 0}, "min_particles"),
    ("particle_filter", {"max_particles": 0}, "max_particles"),
    ("particle_filter", {"min_particles": 600, "max_particles": 500}, "max_particles"),
    ("particle_filter", {"min_particles": 500.0}, "min_particles"),
    ("particle_filter", {"pf_z": 1.0}, "pf_z"),
    ("particle_filter", {"pf_z": 1.5}, "pf_z"),
    ("particle_filter", {"pf_z": 0.0}, "pf_z"),
    ("particle_filter", {"pf_err": 0.0}, "pf_err"),
    ("particle_filter", {"resample_interval": 0}, "resample_interval"),
    ("particle_filter", {"recovery_alpha_slow": 0.1, "recovery_alpha_fast": 0.01},
     "recovery_alpha_slow"),
    ("particle_filter", {"update_min_d": -0.1}, "update_min_d"),
    ("particle_filter", {"resampler": "stratified"}, "systematic, multinomial"),
    ("motion", {"alpha3": -0.2}, "alpha3"),
    ("motion", {"robot_model_type": "ackermann"},
     "differential, nav2_amcl::DifferentialMotionModel"),
    ("recording", {"odom_source": "gps"}, "auto, tf, odometry"),
    ("recording", {"laser_pose": [0.1, 0.2]}, "laser_pose"),
])
def test_invalid_values_raise(section, values, match):
    with pytest.raises(ConfigError, match=match):
        from_dict({section: values})


def test_bad_model_types_list_all_choices():
    with pytest.raises(ConfigError) as e:
        MotionConfig(robot_model_type="diff_drive")
    for choice in ("differential", "omni", "nav2_amcl::OmniMotionModel", "diff-corrected"):
        assert choice in str(e.value)
    with pytest.raises(ConfigError) as e:
        LaserConfig(laser_model_type="likelihood")
    for choice in ("likelihood_field", "likelihood_field_prob", "beam"):
        assert choice in str(e.value)


def test_ints_for_float_fields_are_accepted():
    cfg = from_dict({"laser": {"z_hit": 1, "laser_max_range": 30, "sigma_hit": 1},
                     "particle_filter": {"update_min_a": 0, "pf_err": 1},
                     "motion": {"alpha1": 0}})
    assert cfg.laser.z_hit == 1.0 and type(cfg.laser.z_hit) is float
    assert type(cfg.laser.laser_max_range) is float
    assert type(cfg.particle_filter.update_min_a) is float
    assert type(cfg.motion.alpha1) is float


def test_robot_model_types():
    for name, kind, corrected in [
        ("differential", "differential", True),
        ("nav2_amcl::DifferentialMotionModel", "differential", True),
        ("diff-corrected", "differential", True),
        ("diff", "differential", False),
        ("omni", "omni", True),
        ("nav2_amcl::OmniMotionModel", "omni", True),
        ("omni-corrected", "omni", True),
        ("omni-legacy", "omni", False),
    ]:
        m = MotionConfig(robot_model_type=name)
        assert (m.kind, m.corrected) == (kind, corrected), name


def test_nav2_params_file_loads_and_maps_names(tmp_path):
    path = tmp_path / "nav2_params.yaml"
    path.write_text(NAV2_PARAMS)
    cfg = load_config(path)
    params = yaml.safe_load(NAV2_PARAMS)["amcl"]["ros__parameters"]
    owner = {"laser": cfg.laser, "particle_filter": cfg.particle_filter, "motion": cfg.motion}
    mapped = set()
    for key, value in params.items():
        for sec in owner.values():
            if hasattr(sec, key):
                got = getattr(sec, key)
                assert got == value, key
                if isinstance(value, int) and isinstance(got, float):
                    assert type(got) is float
                mapped.add(key)
    assert len(mapped) == 30
    # the rest is renamed into the recording section or has no meaning offline
    assert set(params) - mapped == {
        "base_frame_id", "odom_frame_id", "scan_topic",
        "use_sim_time", "global_frame_id", "save_pose_rate", "tf_broadcast",
        "transform_tolerance", "map_topic", "set_initial_pose", "always_reset_initial_pose",
        "first_map_only", "initial_pose"}
    assert cfg.recording.base_frame_id == "base_footprint"
    assert cfg.recording.odom_frame_id == "odom_combined"
    assert cfg.recording.scan_topic == "scan_front"
    assert cfg.motion.kind == "differential" and cfg.motion.corrected
    assert cfg.laser.combination == "nav2"
    assert cfg.laser.laser_max_range == 12.0 and type(cfg.laser.laser_max_range) is float
    assert cfg.particle_filter.update_min_a == 0.0
    # anything nav2 does not set keeps our defaults
    assert cfg.laser.laser_tempering == LaserConfig().laser_tempering
    assert cfg.particle_filter.kld_bin_xy == ParticleFilterConfig().kld_bin_xy


def test_nav2_params_variants():
    doc = yaml.safe_load(NAV2_PARAMS)
    doc["amcl"]["ros__parameters"]["robot_model_type"] = "nav2_amcl::OmniMotionModel"
    cfg = from_dict(doc)
    assert cfg.motion.kind == "omni" and cfg.motion.alpha5 == 0.25
    # a bare ros__parameters mapping works too
    cfg = from_dict({"ros__parameters": {"z_hit": 0.7, "max_beams": 30}})
    assert cfg.laser.z_hit == 0.7 and cfg.laser.max_beams == 30
    assert cfg.laser.combination == "nav2"
    # an explicit combination wins
    cfg = from_dict({"amcl": {"ros__parameters": {"combination": "tempered_log"}}})
    assert cfg.laser.combination == "tempered_log"
    with pytest.raises(ConfigError, match="laser_beams"):
        from_dict({"amcl": {"ros__parameters": {"laser_beams": 30}}})
    with pytest.raises(ConfigError, match="pf_z"):
        from_dict({"amcl": {"ros__parameters": {"pf_z": 1.0}}})
    with pytest.raises(ConfigError, match="mapping"):
        from_dict({"amcl": {"ros__parameters": [1, 2]}})


def test_dump_load_roundtrip(tmp_path):
    nav2_path = tmp_path / "nav2.yaml"
    nav2_path.write_text(NAV2_PARAMS)
    configs = [
        Config(),
        Config().replace(laser={"max_beams": 30, "unknown_space": "penalized"},
                         particle_filter={"kld_bin_theta": 0.123456789012345},
                         recording={"laser_pose": [0.1, -0.2, 3.0], "odom_source": "tf"},
                         mirror={"enabled": True, "min_run": 5}),
        load_config(nav2_path),
    ]
    for i, cfg in enumerate(configs):
        out = tmp_path / f"effective_{i}.yaml"
        dump_config(cfg, out)
        doc = yaml.safe_load(out.read_text())
        assert set(doc) == {"particle_filter", "motion", "laser", "recording", "health",
                            "mirror"}
        back = load_config(out)
        assert back == cfg
        assert back.to_dict() == cfg.to_dict()
    assert configs[1].recording.laser_pose == (0.1, -0.2, 3.0)
    assert configs[2].laser.combination == "nav2"


def test_load_config_errors_and_overrides(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("laser: {z_hit: [0.5\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_config(empty) == Config()
    cfg = load_config(empty, overrides={"laser": {"max_beams": 12}})
    assert cfg.laser.max_beams == 12 and cfg.laser.z_hit == 0.5
    with pytest.raises(ConfigError, match="valid"):
        Config().replace(laser={"beams": 3})
    # frozen: no mutation after validation
    with pytest.raises(AttributeError):
        cfg.laser.max_beams = 3
