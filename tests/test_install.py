"""Release hygiene: a non-editable ``pip install .`` into a fresh virtual environment works
from another folder (``mcl --help``, a short ``mcl localize`` of the shipped real log), and
the licence files agree with pyproject.

The venv sees the system's site-packages (numpy, numba, ... are not downloaded: the test runs
offline) but holds its own copy of ``mcl`` / ``mirror_pre``, built from a copy of this
checkout's files without build isolation (setuptools and wheel from the test extra); the
commands run from a temporary folder without PYTHONPATH, and the test
checks that the imported package is the installed copy, not the checkout. The localize runs
with ``NUMBA_DISABLE_JIT=1``: the installed copy's kernels would otherwise compile from
scratch (numba caches per source path; minutes on CI's two cores), and what this test checks
is the package, its entry point and its data, not numba.
"""

from __future__ import annotations

import bz2
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "data" / "radish" / "fr079.clf.bz2"
MAP = ROOT / "maps" / "fr079.yaml"
N_SCANS = 15


def _env(venv: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["VIRTUAL_ENV"] = str(venv)
    env["PIP_NO_INDEX"] = "1"  # offline: everything comes from the system site-packages
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    return env


def _run(args, cwd: Path, env: dict, timeout: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout, check=False)


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    d = tmp_path_factory.mktemp("install")
    venv = d / "venv"
    # without pip: the venv's own pip and setuptools would shadow the system's build tools;
    # ``venv/bin/python -m pip`` is the system's pip installing into the venv
    p = _run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", venv], d,
             dict(os.environ))
    assert p.returncode == 0, p.stderr
    env = _env(venv)
    # a copy of the tree without build outputs, so the build leaves the checkout untouched
    src = d / "src"
    p = _run(["git", "-C", ROOT, "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
             d, env)
    files = [f for f in p.stdout.split("\0") if f] if p.returncode == 0 else None
    if files is None:
        pytest.skip("not a git checkout: cannot tell the project's files")
    for f in files:
        s = ROOT / f
        if s.is_file() and not f.startswith(("data/", "notebooks/", "benchmarks/")):
            t = src / f
            t.parent.mkdir(parents=True, exist_ok=True)
            t.write_bytes(s.read_bytes())
    p = _run([venv / "bin" / "python", "-m", "pip", "install", "--no-deps",
              "--no-build-isolation", "--no-index", "-q", src], d, env)
    assert p.returncode == 0, p.stdout + p.stderr
    work = d / "elsewhere"
    work.mkdir()
    return {"venv": venv, "env": env, "cwd": work, "dir": d}


def test_installed_copy_is_imported_not_the_checkout(venv):
    py = venv["venv"] / "bin" / "python"
    p = _run([py, "-c", "import json, mcl, mirror_pre, mcl.reports; print(json.dumps("
                        "[mcl.__file__, mirror_pre.__file__, mcl.reports.__file__]))"],
             venv["cwd"], venv["env"])
    assert p.returncode == 0, p.stderr
    for f in json.loads(p.stdout):
        assert Path(f).resolve().is_relative_to(venv["venv"].resolve()), f
    # every module made it into the wheel (a subpackage missing from packages.find would
    # be absent here, and fail only when imported)
    for pkg, f in zip(("mcl", "mirror_pre"), json.loads(p.stdout)):
        inst = Path(f).parent
        mine = {q.relative_to(ROOT / pkg) for q in (ROOT / pkg).rglob("*.py")
                if "__pycache__" not in q.parts}
        theirs = {q.relative_to(inst) for q in inst.rglob("*.py")}
        assert mine <= theirs, sorted(map(str, mine - theirs))


def test_console_script_help(venv):
    exe = venv["venv"] / "bin" / "mcl"
    assert exe.is_file(), "the mcl console script is not in the venv"
    p = _run([exe, "--help"], venv["cwd"], venv["env"], timeout=120)
    assert p.returncode == 0, p.stderr
    for cmd in ("localize", "ab", "diagnose", "batch", "simulate"):
        assert cmd in p.stdout


def test_short_localize_on_the_shipped_log(venv):
    """The first scans of the shipped fr079 log through the installed ``mcl localize``."""
    d = venv["dir"]
    lines, n = [], 0
    with bz2.open(LOG, "rt") as fh:
        for line in fh:
            lines.append(line)
            n += line.startswith("FLASER")
            if n >= N_SCANS:
                break
    log = d / "fr079_short.clf"
    log.write_text("".join(lines))
    cfg = d / "small.yaml"
    cfg.write_text("particle_filter:\n  min_particles: 100\n  max_particles: 200\n"
                   "laser:\n  max_beams: 30\n")
    out = venv["cwd"] / "run"
    env = {**venv["env"], "NUMBA_DISABLE_JIT": "1"}
    p = _run([venv["venv"] / "bin" / "mcl", "localize", log, "--map", MAP, "--out", out,
              "--config", cfg, "--initial-pose", "0.0412,-0.0011,0.0", "--no-mirror",
              "--quiet"], venv["cwd"], env)
    assert p.returncode == 0, p.stderr
    rows = [ln.split() for ln in (out / "trajectory.tum").read_text().splitlines()
            if ln.strip()]
    assert len(rows) == N_SCANS and all(len(r) == 8 for r in rows)
    s = json.loads((out / "summary.json").read_text())
    assert s["counts"]["frames"] == N_SCANS and s["counts"]["laser_record"] == "FLASER"
    x, y = float(rows[-1][1]), float(rows[-1][2])
    assert abs(x) < 5 and abs(y) < 5  # near the start of the drive (fr079's first metres)
    for f in ("config.yaml", "trajectory.png", "health.csv"):
        assert (out / f).is_file(), f


def test_licence_and_changelog_match_pyproject():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    lic = meta["license"]["text"] if isinstance(meta["license"], dict) else meta["license"]
    text = (ROOT / "LICENSE").read_text()
    assert lic == "Apache-2.0" and "Apache License" in text and "Version 2.0" in text
    log = (ROOT / "CHANGELOG.md").read_text()
    assert log.startswith("# Changelog") and "\n## " in log
