"""The map's error against the sensor's: `mcl diagnose` on floor-plan maps whose walls are not
where the scene's surfaces are.

    python benchmarks/bench_diagnosis_floor_plan.py [--cases off_centre control moved thick]
        [--out benchmarks/results/diagnosis_floor_plan.json]

The short control route (tests/diagnosis/conftest.py, seed 5), poses from the ground truth:

- ``off_centre``: the scene's walls moved by (13, 18) mm, the map rasterized from them at 5 cm
  (mcl.sim.rasterize_world: cell centres on multiples of 5 cm, so every wall is 13 - 37 mm off
  the surface of its first cell); 20 mm noise, range offset 30 mm;
- ``control``: the same with the nominal 10 mm noise and no bias (no sensor finding expected);
- ``moved``: the control map moved by (13, 18) mm under a recording of the control scene (20 mm
  noise, offset 30 mm);
- ``thick``: the control map with every wall one cell thicker on the free side (surfaces 5 cm
  behind the map's), same recording.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.machine import cpu_model  # noqa: E402
from mcl.jobs.diagnose import diagnose  # noqa: E402
from mcl.jobs.simulate import simulate  # noqa: E402
from mcl.maps import OccupancyMap, load_map, save_map  # noqa: E402

SCENE = ROOT / "configs/scenes/control.yaml"
MAP = ROOT / "maps/control.yaml"
ROUTE = [[1.0, 1.2], [6.0, 1.2], [6.0, 0.7], [9.0, 0.7]]
SHIFT = (0.013, 0.018)


def scene(tmp: Path, shift=(0.0, 0.0), own_map: bool = False) -> Path:
    doc = yaml.safe_load(SCENE.read_text())
    if own_map:  # no map file: the map is rasterized from the (moved) walls
        doc.pop("map")
    else:
        doc["map"] = str(MAP)
    w = doc["world"]
    w["walls"] = [[v + shift[i % 2] for i, v in enumerate(pl)] for pl in w["walls"]]
    w["boxes"] = [[v + shift[i % 2] for i, v in enumerate(b)] for b in w["boxes"]]
    doc["route"]["waypoints"] = [[x + shift[0], y + shift[1]] for x, y in ROUTE]
    p = tmp / "scene.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def recording(tmp: Path, noise: float, bias: float, shift=(0.0, 0.0), own_map=False) -> Path:
    eff = {"noise": {"sigma_m": noise}}
    if bias:
        eff["range_bias"] = {"scale": 1.0, "offset_m": bias}
    simulate(scene(tmp, shift, own_map), tmp / "sim", effects={"effects": eff}, seed=5,
             overwrite=True)
    return tmp / "sim"


def thick_map(path: Path) -> None:
    from scipy.ndimage import binary_dilation

    m = load_map(MAP)
    d = m.data.copy()
    occ = d == 100
    d[(binary_dilation(occ) & (d == 0)) | occ] = 100
    save_map(OccupancyMap(d, m.resolution, tuple(m.origin)), path)


def moved_map(path: Path) -> None:
    m = load_map(MAP)
    save_map(OccupancyMap(m.data.copy(), m.resolution, (m.origin[0] + SHIFT[0], m.origin[1]
                                                        + SHIFT[1], m.origin[2])), path)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", nargs="+", default=["off_centre", "control", "moved", "thick"])
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/diagnosis_floor_plan.json"))
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="mcl_floor_plan_"))
    print(f"CPU: {cpu_model()}", flush=True)
    rows = {"cpu": cpu_model()}
    shared = None
    for case in args.cases:
        d = tmp / case
        d.mkdir()
        if case in ("off_centre", "control"):
            truth = {"noise_m": 0.02 if case == "off_centre" else 0.01,
                     "offset_m": 0.03 if case == "off_centre" else 0.0}
            sim = recording(d, truth["noise_m"], truth["offset_m"], SHIFT, own_map=True)
            omap = sim / "map.yaml"
        else:
            truth = {"noise_m": 0.02, "offset_m": 0.03}
            if shared is None:
                (tmp / "shared").mkdir()
                shared = recording(tmp / "shared", 0.02, 0.03)
            sim = shared
            omap = d / "map.yaml"
            (thick_map if case == "thick" else moved_map)(omap)
        t0 = time.perf_counter()
        doc = diagnose(sim / "recording", omap, d / "diag", poses=sim / "truth.tum")
        wall = time.perf_counter() - t0
        found = {f["effect"]: {"parameters": {k: v for k, v in f["parameters"].items()
                                              if not isinstance(v, dict)},
                               "uncertainty": f["uncertainty"],
                               "heldout_gain_per_beam": f["heldout_gain_per_beam"]}
                 for f in doc["findings"]}
        rows[case] = {"truth": truth, "findings": found, "wall_s": wall}
        print(f"{case} ({wall:.0f} s): " + "; ".join(
            f"{k} " + json.dumps({q: round(v, 4) for q, v in f["parameters"].items()
                                  if isinstance(v, float)}) for k, f in found.items()), flush=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
