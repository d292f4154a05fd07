"""The seeded corpus of hostile files (tests/corpus/make_corpus.py, issue 11): every file is
read by its loader and gives the expected typed error (class and message) or loads."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from mcl import errors
from mcl.config import load_config
from mcl.maps import load_map
from mcl.sim import apply_effects, load_scene, scene_from_dict

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "corpus"))
from make_corpus import write_corpus  # noqa: E402


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return write_corpus(tmp_path_factory.mktemp("corpus"))


def _scene_with(profile):
    scene = scene_from_dict({"map": "x.yaml", "route": {"waypoints": [[0, 0], [1, 0]]}})
    return apply_effects(scene, profile)


LOADERS = {"map": load_map, "config": load_config, "scene": load_scene,
           "effects": _scene_with}


@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_corpus_files(corpus, kind):
    failures = []
    seen = 0
    for name, k, path, expected in corpus:
        if k != kind or name == "big_png.yaml":  # the 9000 x 9000 map: test_corpus_semantics
            continue
        seen += 1
        try:
            out = LOADERS[kind](path)
            got = "ok"
        except errors.MclError as e:
            out, got = None, f"{type(e).__name__}:{e}"
        except Exception as e:  # the defect this corpus exists for
            failures.append(f"{name}: untyped {type(e).__name__}: {e}")
            continue
        cls, _, frag = expected.partition(":")
        if expected == "ok":
            if got != "ok":
                failures.append(f"{name}: expected to load, got {got}")
            elif kind == "map":
                assert np.isin(out.data, [-1, 0, 100]).all() or out.data.dtype == np.int8
        elif not (got.startswith(cls + ":") and frag in got):
            failures.append(f"{name}: expected {expected}, got {got}")
        elif str(path) not in got and kind in ("map", "config") and "image" not in got \
                and "pixel" not in got and "PGM" not in got:
            # file-level errors name the file (image errors name the image)
            if path.name not in got:
                failures.append(f"{name}: the error does not name the file: {got}")
    assert seen > 0
    assert not failures, "\n".join(failures)


def test_corpus_semantics(corpus):
    """The lenient cases load with the right values, not just without an error."""
    by = {name: path for name, _k, path, _e in corpus}
    assert load_config(by["latin1_config.yaml"]).particle_filter.max_particles == 800
    assert load_config(by["latin1_nav2.yaml"]).particle_filter.max_particles == 900
    m = load_map(by["latin1_map.yaml"])
    assert m.data.shape == (3, 4) and (m.data[:, 2] == 100).all()
    s1 = load_config(by["seed_minus1.yaml"]).particle_filter.random_seed
    s2 = load_config(by["seed_minus1.yaml"]).particle_filter.random_seed
    assert s1 >= 0 and s2 >= 0 and s1 != s2  # drawn from entropy, recorded as a real seed
    big = load_map(by["big_png.yaml"])
    assert big.data.shape == (9000, 9000) and big.data.dtype == np.int8
    assert (big.data == 0).all()
    m16 = load_map(by["p5_16bit_ok.yaml"])
    assert m16.data.tolist() == [[100, 0]]
