"""The CLI over the bad-input classes of issue 11: every command with every kind of bad path
(--out a file, under a file, /dev/null, not creatable; an input that is a directory or
missing) and the hostile files of the corpus gives exit 2 and one line on stderr naming the
problem: never a traceback, never "internal error" (kept for bugs)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from mcl.cli import main
from mcl.errors import MclError

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "corpus"))
from make_corpus import write_corpus  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
MAP = REPO / "maps" / "demo_office.yaml"
SCENE = REPO / "configs" / "scenes" / "demo_office.yaml"


def run(capsys, args) -> tuple[int, str]:
    code = main([str(a) for a in args])
    cap = capsys.readouterr()
    return code, cap.err


def assert_bad_input(code: int, err: str, *needles) -> None:
    assert code == 2, (code, err)
    assert "Traceback" not in err and "internal error" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert ": error: " in lines[0], err
    for n in needles:
        assert str(n) in lines[0], (n, lines[0])


@pytest.fixture(scope="module")
def paths(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli_fuzz")
    a_file = d / "a_file.txt"
    a_file.write_text("x\n")
    a_dir = d / "a_dir"
    a_dir.mkdir()
    rec = d / "rec.bag"
    rec.write_bytes(b"")
    tum = d / "est.tum"
    tum.write_text("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n")
    corpus = {name: p for name, _k, p, _e in write_corpus(d / "corpus")}
    return {"file": a_file, "dir": a_dir, "rec": rec, "tum": tum, "corpus": corpus, "tmp": d}


def bad_outputs(p) -> list[tuple[str, Path | str]]:
    return [("a file", p["file"]), ("under a file", p["file"] / "sub"),
            ("/dev/null", "/dev/null"), ("not creatable", "/proc/mcl_no/such")]


def commands(p, out) -> dict[str, list]:
    """Each command with --out set to ``out`` (the rest valid or at least existing)."""
    return {
        "localize": ["localize", p["rec"], "--map", MAP, "--out", out, "--quiet"],
        "diagnose": ["diagnose", p["rec"], "--map", MAP, "--out", out, "--quiet"],
        "ab": ["ab", p["rec"], "--map", MAP, "--out", out],
        "simulate": ["simulate", SCENE, "--out", out, "--quiet"],
    }


@pytest.mark.parametrize("case", range(4))
def test_bad_output_dirs(capsys, paths, case):
    what, out = bad_outputs(paths)[case]
    for _name, args in commands(paths, out).items():
        code, err = run(capsys, args)
        assert_bad_input(code, err, out)


def test_bad_output_files(capsys, paths):
    p = paths
    for _what, out in [("a dir", p["dir"]), ("under a file", p["file"] / "x.json"),
                       ("/dev/null", "/dev/null"), ("not creatable", "/proc/mcl_no/x.json")]:
        for args in (["evaluate", p["tum"], "--ref", p["tum"], "--out", out],
                     ["evaluate", p["tum"], "--ref", p["tum"], "--plot", out],
                     ["map", "build", p["rec"], "--poses", p["tum"], "--out", out, "--quiet"],
                     ["map", "clean", MAP, "--mirrors", p["file"], "--out", out]):
            code, err = run(capsys, args)
            assert_bad_input(code, err, out)


def test_bad_inputs(capsys, paths):
    p = paths
    out = p["tmp"] / "never"
    for bad in (p["dir"], p["tmp"] / "missing.tum"):
        for args in (["localize", p["rec"], "--map", MAP, "--out", out, "--gt", bad],
                     ["localize", p["rec"], "--map", bad, "--out", out],
                     ["localize", p["rec"], "--map", MAP, "--out", out, "--config", bad],
                     ["ab", p["rec"], "--map", MAP, "--out", out, "--gt", bad],
                     ["evaluate", bad, "--ref", p["tum"]],
                     ["evaluate", p["tum"], "--ref", bad],
                     ["simulate", bad, "--out", out],
                     ["simulate", SCENE, "--out", out, "--effects", bad],
                     ["map", "build", p["rec"], "--poses", bad, "--out", out / "m.yaml"],
                     ["map", "clean", bad, "--mirrors", p["file"], "--out", out / "m.yaml"]):
            code, err = run(capsys, args)
            assert_bad_input(code, err, bad)
    assert not out.exists()  # inputs are checked before any output folder is made


def test_hostile_files_through_the_cli(capsys, paths):
    """Every hostile map and config of the corpus, given to mcl localize."""
    p = paths
    out = p["tmp"] / "out_hostile"
    n = 0
    for name, path in sorted(p["corpus"].items()):
        if name.endswith(".yaml") and not name.startswith(("latin1", "seed", "nav2_seed",
                                                             "ok", "big", "p5_16bit_ok",
                                                             "yaml12")):
            if "scene" in name or "effects" in name:
                args = ["simulate", path, "--out", out / name, "--quiet"]
            elif _is_map(path):
                args = ["localize", p["rec"], "--map", path, "--out", out / name, "--quiet"]
            else:
                args = ["localize", p["rec"], "--map", MAP, "--config", path, "--out",
                        out / name, "--quiet"]
            code, err = run(capsys, args)
            assert_bad_input(code, err)
            n += 1
    assert n > 40


def _is_map(path: Path) -> bool:
    head = path.read_bytes()[:200]
    return head.startswith(b"image:") or b"\nimage:" in head


def test_negative_seed_is_recorded(capsys, paths, small_bag, tmp_path):
    """--seed -5 (and nav2's random_seed -1): seeded from entropy; summary.json says which
    seed was used and config.yaml holds it, so the run can be repeated exactly."""
    out = tmp_path / "run"
    code, err = run(capsys, ["localize", small_bag.bag, "--map", MAP, "--out", out, "--quiet",
                             "--initial-pose", small_bag.initial_pose_arg, "--seed", "-5"])
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    seed = summary["seed_used"]
    assert isinstance(seed, int) and seed >= 0
    assert f"random_seed: {seed}" in (out / "config.yaml").read_text()
    again = tmp_path / "again"
    code, err = run(capsys, ["localize", small_bag.bag, "--map", MAP, "--out", again,
                             "--quiet", "--initial-pose", small_bag.initial_pose_arg,
                             "--seed", str(seed)])
    assert code == 0, err
    assert (again / "trajectory.tum").read_text() == (out / "trajectory.tum").read_text()
    from mcl.config import seed_value
    from mcl.sim import scene_from_dict

    # mcl simulate --seed -3 and a scene's seed: -1 resolve the same way (truth.json records
    # scene.seed); a seed that is not an integer is a ConfigError
    doc = {"map": str(MAP), "seed": -1, "route": {"waypoints": [[2.0, 9.5], [4.0, 9.5]]}}
    assert scene_from_dict(doc).seed >= 0
    assert seed_value(-3) >= 0 and seed_value(7) == 7
    with pytest.raises(MclError, match="seed"):
        scene_from_dict({**doc, "seed": "abc"})
