"""Options of the mirror stage: the paper's defaults, unknown keys and bad values."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import mirror_pre
from mirror_pre import MirrorConfigError, MirrorOptions, MirrorStage, make_stage


def test_defaults_are_the_papers():
    o = MirrorOptions()
    assert o.gap_distance == 1.5
    assert o.tau == 0.5
    assert o.sigma_alpha_deg == 3.0
    assert o.sigma_rho == 0.2
    assert o.fold == "surface"
    assert o.known_mirrors is None


def test_make_stage_builds_the_stage():
    st = make_stage({})
    assert isinstance(st, MirrorStage) and st.name == "mirror"
    assert make_stage(None).opts == MirrorOptions()
    st = make_stage({"fold": "drop", "tau": 0.6, "gap_distance": 1})
    assert st.opts.fold == "drop" and st.opts.tau == 0.6
    assert isinstance(st.opts.gap_distance, float)


def test_unknown_key_lists_the_valid_ones():
    with pytest.raises(MirrorConfigError) as e:
        make_stage({"tua": 0.5, "fold": "surface"})
    msg = str(e.value)
    assert "tua" in msg and "valid:" in msg and "gap_distance" in msg and "tau" in msg
    assert isinstance(e.value, ValueError)


@pytest.mark.parametrize("key,value", [
    ("fold", "mirror"), ("tau", 1.5), ("tau", -0.1), ("gap_distance", 0.0),
    ("sigma_rho", float("nan")), ("min_points", 2.5), ("min_points", 0),
    ("refine_line", "yes"), ("known_mirrors", 3), ("max_incidence_deg", 95.0),
    ("endpoint_mode", "longest"), ("sigma_alpha_deg", True), ("surface_from", "map"),
])
def test_bad_values_are_refused(key, value):
    with pytest.raises(MirrorConfigError, match=key):
        make_stage({key: value})


def test_options_must_be_a_mapping():
    with pytest.raises(MirrorConfigError, match="mapping"):
        MirrorOptions.from_dict([("tau", 0.5)])


def test_config_mirror_section_reaches_the_stage(tmp_path):
    from mcl.config import load_config
    from mcl.jobs.localize import make_stage as runs_make_stage

    p = tmp_path / "c.yaml"
    p.write_text("mirror:\n  fold: reflect\n  tau: 0.55\n")
    cfg = load_config(p)
    st = runs_make_stage(cfg, True)
    assert st.name == "mirror" and st.opts.fold == "reflect" and st.opts.tau == 0.55
    assert runs_make_stage(cfg, False).name == "none"


def test_mirror_pre_does_not_import_mcl():
    """The package stands on its own: no module of it imports the localizer."""
    root = Path(mirror_pre.__file__).parent
    for f in root.glob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""] if node.level == 0 else []
            else:
                continue
            assert not any(n == "mcl" or n.startswith("mcl.") for n in names), f.name


def test_every_option_belongs_to_one_step():
    from dataclasses import fields

    from mirror_pre.options import STEPS

    keys = [k for step in STEPS.values() for k in step]
    assert sorted(keys) == sorted(f.name for f in fields(MirrorOptions))
    assert len(keys) == len(set(keys))


def test_options_nested_per_step_are_the_flat_ones():
    flat = MirrorOptions.from_dict({"tau": 0.6, "fold": "drop", "grow_m": 0.5})
    nested = MirrorOptions.from_dict({"verification": {"tau": 0.6}, "folding": {"fold": "drop"},
                                      "growth": {"grow_m": 0.5}})
    mixed = MirrorOptions.from_dict({"tau": 0.6, "folding": {"fold": "drop"}, "grow_m": 0.5})
    assert flat == nested == mixed
    assert nested.verification.tau == 0.6 and nested.folding.fold == "drop"
    assert nested.to_nested_dict()["growth"]["grow_m"] == 0.5
    assert MirrorOptions.from_dict(nested.to_nested_dict()) == nested
    with pytest.raises(MirrorConfigError, match="tua.*section verification"):
        MirrorOptions.from_dict({"verification": {"tua": 0.5}})
    with pytest.raises(MirrorConfigError, match="fold"):  # an option of another step
        MirrorOptions.from_dict({"verification": {"fold": "drop"}})
    with pytest.raises(MirrorConfigError, match="tau given both"):
        MirrorOptions.from_dict({"tau": 0.5, "verification": {"tau": 0.6}})
    with pytest.raises(MirrorConfigError, match="section gaps must be a mapping"):
        MirrorOptions.from_dict({"gaps": 1.5})


def test_nested_config_section_reaches_the_stage(tmp_path):
    from mcl.config import load_config
    from mcl.jobs.localize import make_stage as runs_make_stage

    p = tmp_path / "c.yaml"
    p.write_text("mirror:\n  folding:\n    fold: reflect\n  verification:\n    tau: 0.55\n")
    st = runs_make_stage(load_config(p), True)
    assert st.opts.fold == "reflect" and st.opts.tau == 0.55
