"""Session fixtures of the mirror-stage tests: simulated recordings of the shipped mirror
scenes with realistic range noise, localized once with and once without the stage.

* ``scene_runs(name, seed=None)``: (cached per session) the scene
  ``configs/scenes/NAME.yaml`` with the ``NOISE`` effects profile (2 cm Gaussian range
  noise, a typical scanner's spec) simulated in memory and replayed through
  ``mcl.localizer.Localizer`` from the true initial pose with the default config, with the
  mirror stage (recording every scan it saw) and without (``seed``: another seed than the
  scene's);
* ``corridor_bag``: the corridor_mirror scene simulated to disk with ``mcl.jobs.simulate.simulate``
  (the recording, truth.tum, truth.json), for the CLI / A/B / mapping tests;
* ``lab``: the real quickmcl lab bag and map from ../shared/data (skipped when absent).

Everything is seeded (the scenes' seeds, the default random_seed); nothing here asserts.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from ray_reference import ray_hit

REPO = Path(__file__).resolve().parents[2]
SCENES = REPO / "configs" / "scenes"
LAB_DIR = REPO.parent / "shared" / "data" / "quickmcl_lab"
NOISE = {"effects": {"noise": {"sigma_m": 0.02}}}


@dataclass
class LocRun:
    poses: np.ndarray  # (scans, 3) estimates
    ate_m: float
    ate_deg: float
    fail_share: float
    stage: object | None = None  # the MirrorStage (records per processed scan)
    rows: np.ndarray | None = None  # scan index of every processed scan
    folded: np.ndarray | None = None  # (processed scans, beams)
    update_ms: list = field(default_factory=list)


@dataclass
class SceneRun:
    name: str
    scene: object
    omap: object
    run: object  # mcl.sim.SimulatedRun
    truth_mirrors: list
    with_stage: LocRun
    without: LocRun


def simulate_scene(name: str, profile: dict | None = NOISE, seed: int | None = None):
    import dataclasses

    from mcl.sim import apply_effects, load_scene, scene_map, simulate

    scene = load_scene(SCENES / f"{name}.yaml")
    if seed is not None:  # another draw of the same scene (odometry, noise)
        scene = dataclasses.replace(scene, seed=seed)
    if profile:
        scene = apply_effects(scene, profile)
    omap = scene_map(scene)
    return scene, omap, simulate(scene, omap)


def localize_run(omap, run, mirror: bool, options: dict | None = None) -> LocRun:
    from mcl.config import Config
    from mcl.localizer import Localizer
    from mcl.types import Pose2D
    from mirror_pre import make_stage

    stage = make_stage(options or {}) if mirror else None
    if stage is not None:
        stage.record = True
    loc = Localizer(omap, Config(), run.mount, stage)
    loc.set_pose(Pose2D(*run.truth_poses[0]))
    ot = np.array([o.stamp for o in run.odom])
    poses, ms = [], []
    for scan in run.scans:
        i = int(np.argmin(np.abs(ot - scan.stamp)))
        est = loc.update(run.odom[i].pose, scan)
        poses.append(est.pose.as_array())
        if est.updated:
            ms.append(est.timing_ms.get("total", 0.0))
    poses = np.array(poses)
    err = np.hypot(*(poses[:, :2] - run.truth_poses[:, :2]).T)
    dyaw = (poses[:, 2] - run.truth_poses[:, 2] + math.pi) % (2 * math.pi) - math.pi
    out = LocRun(poses, float(np.sqrt(np.mean(err ** 2))),
                 float(np.degrees(np.sqrt(np.mean(dyaw ** 2)))),
                 float(np.mean((err > 0.5) | (np.abs(dyaw) > math.radians(10.0)))),
                 update_ms=ms)
    if stage is not None:
        stamps = np.array([s.stamp for s in run.scans])
        out.stage = stage
        out.rows = np.array([int(np.argmin(np.abs(stamps - r["stamp"])))
                             for r in stage.records], dtype=np.int64)
        out.folded = np.array([r["folded"] for r in stage.records]).reshape(
            len(stage.records), -1)
    return out


class _SceneCache:
    def __init__(self) -> None:
        self.cache: dict[str, SceneRun] = {}

    def __call__(self, name: str, seed: int | None = None) -> SceneRun:
        key = name if seed is None else f"{name}@{seed}"
        if key not in self.cache:
            scene, omap, run = simulate_scene(name, seed=seed)
            truth = [{"p1": list(s.p1), "p2": list(s.p2)} for s in scene.world.of("mirror")]
            self.cache[key] = SceneRun(name, scene, omap, run, truth,
                                       localize_run(omap, run, True),
                                       localize_run(omap, run, False))
        return self.cache[key]


@pytest.fixture(scope="session")
def scene_runs():
    return _SceneCache()


@dataclass
class Bag:
    dir: Path
    recording: Path
    truth_tum: Path
    truth_json: Path
    map_yaml: Path
    info: dict

    @property
    def initial_pose_arg(self) -> str:
        x, y, yaw = self.info["initial_pose"]
        return f"{x!r},{y!r},{yaw!r}"


@pytest.fixture(scope="session")
def corridor_bag(tmp_path_factory) -> Bag:
    from mcl.jobs.simulate import simulate as simulate_scene

    out = tmp_path_factory.mktemp("corridor_mirror")
    info = simulate_scene(SCENES / "corridor_mirror.yaml", out, effects=NOISE)
    return Bag(out, Path(info["recording"]), out / "truth.tum", out / "truth.json",
               REPO / "maps" / "corridor_mirror.yaml", info)


@pytest.fixture(scope="session")
def lab():
    bag, lab_map = LAB_DIR / "test_drive.bag", LAB_DIR / "lab.yaml"
    if not (bag.is_file() and lab_map.is_file()):
        pytest.skip(f"quickmcl lab data not found in {LAB_DIR}")
    return bag, lab_map


def mcl_command() -> list[str]:
    exe = shutil.which("mcl")
    return [exe] if exe else [sys.executable, "-m", "mcl.cli"]


def run_cli(args, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([*mcl_command(), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, check=False)


@pytest.fixture(scope="session")
def cli():
    return run_cli


@pytest.fixture(scope="session")
def read_json():
    return lambda p: json.loads(Path(p).read_text())


# ------------------------------------------------------------------- a synthetic room, numpy
class Room:
    """A 8 m x 6 m room (x -4..4, y -3..3) with a mirror in the upper wall (x -1..1, y = 3)
    and a box (x 1.5..2.5, y -1.5..-0.5), cast with plain numpy: one reflection at the
    mirror, then the walls. ``scan(pose)`` -> (ranges (n,), bearings (n,), mirror beam mask);
    ``score(points)`` -> exp(-d^2 / (2 * 0.2^2)) with d the distance to the nearest wall or
    mirror (the architect's map: the mirror is a wall)."""

    walls = np.array([[-4, -3, 4, -3], [4, -3, 4, 3], [4, 3, 1, 3], [-1, 3, -4, 3],
                      [-4, 3, -4, -3], [1.5, -1.5, 2.5, -1.5], [2.5, -1.5, 2.5, -0.5],
                      [2.5, -0.5, 1.5, -0.5], [1.5, -0.5, 1.5, -1.5]], dtype=float)
    mirror = np.array([-1.0, 3.0, 1.0, 3.0])

    def __init__(self, n: int = 360, fov: float = 2 * math.pi, noise: float = 0.0,
                 seed: int = 0, range_max: float = 12.0) -> None:
        self.n = n
        self.fov = fov
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.range_max = range_max
        full = abs(fov - 2 * math.pi) < 1e-9
        self.bearings = (np.linspace(-math.pi, math.pi, n, endpoint=False) if full
                         else np.linspace(-fov / 2, fov / 2, n))

    _hit = staticmethod(ray_hit)  # (tests/ray_reference.py)

    def scan(self, pose, laser_xy=(0.0, 0.0)):
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        o = np.array([x + c * laser_xy[0] - s * laser_xy[1], y + s * laser_xy[0] + c * laser_xy[1]])
        r = np.full(self.n, np.inf)
        mirror_beam = np.zeros(self.n, dtype=bool)
        segs_all = np.vstack([self.walls, self.mirror])
        for k, b in enumerate(self.bearings):
            d = np.array([math.cos(th + b), math.sin(th + b)])
            t, idx = self._hit(o, d, segs_all)
            total = t
            if idx == len(self.walls):  # the mirror: reflect once
                p = o + t * d
                d2 = np.array([d[0], -d[1]])
                t2, _ = self._hit(p + 1e-9 * d2, d2, self.walls)
                total = t + t2
                mirror_beam[k] = True
            if total < self.range_max:
                r[k] = total + (self.rng.normal(0.0, self.noise) if self.noise else 0.0)
        return r, self.bearings.copy(), mirror_beam

    def score(self, pts):
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        segs = np.vstack([self.walls, self.mirror])
        a, b = segs[:, :2], segs[:, 2:]
        ab = b - a
        t = np.clip(((pts[:, None, :] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
        q = a + t[..., None] * ab
        dist = np.sqrt(((pts[:, None, :] - q) ** 2).sum(-1)).min(axis=1)
        return np.exp(-np.minimum(dist, 2.0) ** 2 / (2 * 0.2 ** 2))


@pytest.fixture(scope="session")
def room():
    return Room()


@pytest.fixture(scope="session")
def corridor_localized(corridor_bag, tmp_path_factory):
    """``mcl.jobs.localize.localize`` of the corridor recording with the stage (its outputs,
    run.mcap included)."""
    from mcl.jobs.localize import localize as run_localize
    from mcl.types import Pose2D

    out = tmp_path_factory.mktemp("corridor_loc")
    res = run_localize(corridor_bag.recording, corridor_bag.map_yaml, out,
                        initial_pose=Pose2D(*corridor_bag.info["initial_pose"]),
                        gt=corridor_bag.truth_tum, mirror=True, mcap=True)
    return out, res


@pytest.fixture(scope="session")
def corridor_dirty_map(corridor_bag, tmp_path_factory):
    """A map built from the corridor recording along the true poses without knowing the
    mirror: it has the phantom corridor behind it."""
    from mcl.jobs.mapping import build_map

    out = tmp_path_factory.mktemp("dirty") / "dirty.yaml"
    build_map(corridor_bag.recording, corridor_bag.truth_tum, out)
    return out
