"""Session fixtures of the diagnosis tests: short recordings (about 25 s) of the control
corridor simulated the way ``mcl simulate SCENE --effects PROFILE --seed N`` does
(mcl.runs.simulate), each with one effect concealed, diagnosed once with ``--poses
truth.tum`` (``case``) or by localizing the recording itself from the first true pose
(``localized_case``)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from mcl import runs
from mcl.diagnosis.job import diagnose
from mcl.io.tum import read_tum
from mcl.types import Pose2D

REPO = Path(__file__).resolve().parents[2]
CONTROL_SCENE = REPO / "configs" / "scenes" / "control.yaml"
CONTROL_MAP = REPO / "maps" / "control.yaml"
SHORT_ROUTE = [[1.0, 1.2], [6.0, 1.2], [6.0, 0.7], [9.0, 0.7]]

PROFILES = {
    "control": {},
    "latency": {"latency": {"delay_s": 0.03}},
    "latency25": {"latency": {"delay_s": 0.025}},
    "range_bias": {"range_bias": {"scale": 1.008, "offset_m": 0.03}, "noise": {"sigma_m": 0.03}},
    "mount_offset": {"mount_offset": {"x_m": 0.04, "y_m": -0.03, "yaw_rad": 0.02}},
    "raydrop": {"raydrop": {"incidence_deg": 60.0, "width_deg": 4.0}},
}


def short_scene(tmp: Path) -> Path:
    doc = yaml.safe_load(CONTROL_SCENE.read_text())
    doc["map"] = str(CONTROL_MAP)
    doc["route"]["waypoints"] = SHORT_ROUTE
    path = tmp / "scene.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def make_case(tmp: Path, name: str, seed: int | None = None, localized: bool = False) -> dict:
    scene = short_scene(tmp)
    prof = tmp / "profile_in.yaml"
    prof.write_text(yaml.safe_dump({"effects": PROFILES[name]}))
    sim = tmp / "sim"
    info = runs.simulate(scene, sim, effects=prof, seed=seed)
    if localized:
        first = read_tum(sim / "truth.tum").poses[0]
        doc = diagnose(sim / "recording", CONTROL_MAP, tmp / "diag",
                       initial_pose=Pose2D(*first))
    else:
        doc = diagnose(sim / "recording", CONTROL_MAP, tmp / "diag", poses=sim / "truth.tum")
    return {"sim": sim, "info": info, "doc": doc, "out": tmp / "diag"}


@pytest.fixture(scope="session")
def case(tmp_path_factory):
    cache: dict = {}

    def get(name: str, seed: int | None = None) -> dict:
        key = (name, seed)
        if key not in cache:
            cache[key] = make_case(tmp_path_factory.mktemp(f"dg_{name}_{seed}"), name, seed)
        return cache[key]

    return get


@pytest.fixture(scope="session")
def localized_case(tmp_path_factory):
    cache: dict = {}

    def get(name: str) -> dict:
        if name not in cache:
            cache[name] = make_case(tmp_path_factory.mktemp(f"dgl_{name}"), name,
                                    localized=True)
        return cache[name]

    return get
