"""Session fixtures of the diagnosis tests: short recordings (about 25 s) of the control
corridor simulated the way ``mcl simulate SCENE --effects PROFILE --seed N`` does
(mcl.jobs.simulate.simulate), each with one effect concealed, diagnosed once with ``--poses
truth.tum`` (``case``) or by localizing the recording itself from the first true pose
(``localized_case``); ``specular_case``: the scene itself holds a mirror or a glass pane that
the map lacks."""

from __future__ import annotations

import fcntl
import os
import pickle
from pathlib import Path

import pytest
import yaml

from mcl.io.tum import read_tum
from mcl.jobs.diagnose import diagnose
from mcl.jobs.simulate import simulate as simulate_scene
from mcl.types import Pose2D

REPO = Path(__file__).resolve().parents[2]
CONTROL_SCENE = REPO / "configs" / "scenes" / "control.yaml"
CONTROL_MAP = REPO / "maps" / "control.yaml"
SHORT_ROUTE = [[1.0, 1.2], [6.0, 1.2], [6.0, 0.7], [9.0, 0.7]]
#: the motion-distortion cases: a shorter drive (9 s) whose 90 deg turn at 0.8 rad/s is a
#: fifth of it: a 100 ms sweep turns the scanner 80 mrad between its first and its last beam
#: there (16 cm at 2 m), and the 4.5 cm driven during a sweep shows on the corridor's end
#: wall behind the robot
TURN_ROUTE = [[1.0, 1.2], [3.0, 1.2], [3.0, 0.6]]

PROFILES = {
    "control": {},
    "latency": {"latency": {"delay_s": 0.03}},
    "latency25": {"latency": {"delay_s": 0.025}},
    "range_bias": {"range_bias": {"scale": 1.008, "offset_m": 0.03}, "noise": {"sigma_m": 0.03}},
    "mount_offset": {"mount_offset": {"x_m": 0.04, "y_m": -0.03, "yaw_rad": 0.02}},
    "raydrop": {"raydrop": {"incidence_deg": 60.0, "width_deg": 4.0}},
    # a 10 Hz scanner sweeping its 360 beams over the whole 100 ms period, stamped at the
    # first beam (what ROS drivers do); on TURN_ROUTE (ROUTES)
    "motion_distortion": {"motion_distortion": {"scan_time_s": 0.1, "stamp_beam": "first"}},
    "turn_control": {},
    # mixed pixels under 2 cm noise, masked by a person walking the corridor and a standing
    # object (a box the map lacks); tests/diagnosis/test_diagnosis_extra.py
    "clutter": {"mixed_pixels": {"beam_width_rad": 0.007}, "noise": {"sigma_m": 0.02},
                "unmapped_objects": {"persistent": False, "speed": 0.8, "people": [
                    {"path": [[11.0, 1.6], [14.0, 1.6]], "radius": 0.25},
                    {"position": [8.0, 1.8], "radius": 0.3}]}},
}


#: motion distortion's tolerance on the sweep time (s) of a 100 ms sweep. A sweep time off by
#: dT misplaces the mean beam in time by dT / 2 (5 ms: the latency tests' tolerance) and the
#: last beam by dT (8 mrad at the route's 0.8 rad/s turn: 1.6 cm at 2 m, under two sigma of
#: the 1 cm noise); the fit's jackknife spread on TURN_ROUTE is 0.1-0.3 ms
SWEEP_TOL_S = 0.01

#: the route of a profile's case where it is not SHORT_ROUTE
ROUTES = {"motion_distortion": TURN_ROUTE, "turn_control": TURN_ROUTE}


def short_scene(tmp: Path, route=None) -> Path:
    doc = yaml.safe_load(CONTROL_SCENE.read_text())
    doc["map"] = str(CONTROL_MAP)
    doc["route"]["waypoints"] = route or SHORT_ROUTE
    path = tmp / "scene.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


#: concealed surfaces the map (maps/control.yaml) lacks: a mirror replacing part of the upper
#: wall (its image is the lower wall with the column: no gap in the scan) and a glass pane
#: across the opening of the niche in the lower wall
MIRROR = [7.0, 2.4, 8.5, 2.4]
GLASS = [4.0, 0.0, 5.0, 0.0]
GLASS_TRANSMISSION = 0.6


def specular_scene(tmp: Path, kinds=("mirror", "glass")) -> Path:
    """The short control scene with the MIRROR and / or the GLASS pane."""
    path = short_scene(tmp)
    doc = yaml.safe_load(path.read_text())
    w = doc["world"]
    if "mirror" in kinds:
        first = w["walls"][0]
        assert first[-4:] == [0.0, 2.4, 10.0, 2.4]  # ... the upper wall
        w["walls"][0] = first[:-2] + MIRROR[:2]
        w["walls"].append(MIRROR[2:] + first[-2:])
        w["mirrors"] = [MIRROR]
    if "glass" in kinds:
        w["glass"] = [{"p1": GLASS[:2], "p2": GLASS[2:], "transmission": GLASS_TRANSMISSION}]
    path.write_text(yaml.safe_dump(doc))
    return path


def make_case(tmp: Path, name: str, seed: int | None = None, localized: bool = False) -> dict:
    scene = short_scene(tmp, ROUTES.get(name))
    prof = tmp / "profile_in.yaml"
    prof.write_text(yaml.safe_dump({"effects": PROFILES[name]}))
    sim = tmp / "sim"
    info = simulate_scene(scene, sim, effects=prof, seed=seed)
    if localized:
        first = read_tum(sim / "truth.tum").poses[0]
        doc = diagnose(sim / "recording", CONTROL_MAP, tmp / "diag",
                       initial_pose=Pose2D(*first))
    else:
        doc = diagnose(sim / "recording", CONTROL_MAP, tmp / "diag", poses=sim / "truth.tum")
    return {"sim": sim, "info": info, "doc": doc, "out": tmp / "diag"}


def shared(tmp_path_factory, key: str, build):
    """``build(folder)`` made once per test run, however many xdist workers ask (the suite
    runs ``-n auto --dist loadfile``: a session fixture is per worker, and the files that
    need the same case run in different ones): the first to ask builds it in a folder of
    the run's base directory under an exclusive lock, the others wait for it (the build's
    own time, bounded) and load its pickled result."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):  # the workers' base folders share this one
        base = base.parent
    root = base / "dg_shared"
    root.mkdir(exist_ok=True)
    done = root / f"{key}.pkl"
    with open(root / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if done.exists():
                return pickle.loads(done.read_bytes())
            folder = root / key
            folder.mkdir(exist_ok=True)
            result = build(folder)
            tmp = done.with_suffix(".tmp")
            tmp.write_bytes(pickle.dumps(result))
            tmp.replace(done)
            return result
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


@pytest.fixture(scope="session")
def case(tmp_path_factory):
    cache: dict = {}

    def get(name: str, seed: int | None = None) -> dict:
        key = (name, seed)
        if key not in cache:
            cache[key] = shared(tmp_path_factory, f"dg_{name}_{seed}",
                                lambda d: make_case(d, name, seed))
        return cache[key]

    return get


@pytest.fixture(scope="session")
def localized_case(tmp_path_factory):
    cache: dict = {}

    def get(name: str) -> dict:
        if name not in cache:
            cache[name] = shared(tmp_path_factory, f"dgl_{name}",
                                 lambda d: make_case(d, name, localized=True))
        return cache[name]

    return get


def _specular(tmp: Path) -> dict:
    scene = specular_scene(tmp)
    sim = tmp / "sim"
    info = simulate_scene(scene, sim)
    doc = diagnose(sim / "recording", CONTROL_MAP, tmp / "diag", poses=sim / "truth.tum")
    return {"sim": sim, "info": info, "doc": doc, "out": tmp / "diag", "scene": scene}


@pytest.fixture(scope="session")
def specular_case(tmp_path_factory):
    """A recording of specular_scene (mirror and glass) diagnosed with --poses truth.tum."""
    return shared(tmp_path_factory, "dg_specular", _specular)


@pytest.fixture(scope="session")
def scenes():
    """The scene builders and the concealed surfaces, for tests that simulate their own."""
    from types import SimpleNamespace

    return SimpleNamespace(short=short_scene, specular=specular_scene, control_map=CONTROL_MAP,
                           mirror=MIRROR, glass=GLASS, glass_transmission=GLASS_TRANSMISSION,
                           sweep_tol_s=SWEEP_TOL_S)
