"""How dense must the reference poses be? `mcl diagnose` of one simulated recording with the
poses thinned.

    python benchmarks/bench_diagnosis_pose_density.py [--spacings 0 0.5 1 2 4]

The control corridor's short route (25 s, 10 Hz scans, odometry with the scene's drift) with a
mirror replacing part of the upper wall (the map lacks it) and, concealed together, a 30 ms
latency, the laser yawed 0.02 rad, a range offset of 30 mm and 2 cm range noise. Its true
poses (one per scan) are thinned to one every ``spacing`` s (0: all) and the scans between
them get poses along the odometry (``--pose-interpolation odometry``, the default for sparse
poses) or straight (``linear``). Each effect's fit counts as found when its value is within
tolerance: latency 5 ms, mount yaw 2 mrad, range offset 10 mm, noise sigma 5 mm, mirror
endpoints 0.1 m. Writes benchmarks/results/diagnosis_pose_density.{json,md}; prints the CPU.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.machine import cpu_model  # noqa: E402
from mcl.io.tum import read_tum, write_tum  # noqa: E402
from mcl.jobs.diagnose import diagnose  # noqa: E402
from mcl.jobs.simulate import simulate  # noqa: E402

SCENE = ROOT / "configs/scenes/control.yaml"
MAP = ROOT / "maps/control.yaml"
ROUTE = [[1.0, 1.2], [6.0, 1.2], [6.0, 0.7], [9.0, 0.7]]
MIRROR = [7.0, 2.4, 8.5, 2.4]
EFFECTS = {"latency": {"delay_s": 0.03}, "mount_offset": {"yaw_rad": 0.02},
           "range_bias": {"offset_m": 0.03}, "noise": {"sigma_m": 0.02}}
TOL = {"latency": 0.005, "mount_yaw": 0.002, "range_offset": 0.01, "noise": 0.005,
       "mirror": 0.1}


def scene(tmp: Path) -> Path:
    doc = yaml.safe_load(SCENE.read_text())
    doc["map"] = str(MAP)
    doc["route"]["waypoints"] = ROUTE
    w = doc["world"]
    first = w["walls"][0]
    w["walls"][0] = first[:-2] + MIRROR[:2]
    w["walls"].append(MIRROR[2:] + first[-2:])
    w["mirrors"] = [MIRROR]
    (tmp / "scene.yaml").write_text(yaml.safe_dump(doc))
    (tmp / "effects.yaml").write_text(yaml.safe_dump({"effects": EFFECTS}))
    return tmp / "scene.yaml"


def endpoint_error(seg, truth) -> float:
    a, b = np.reshape(seg, (2, 2)), np.reshape(truth, (2, 2))
    return float(min(np.hypot(*(a - b).T).max(), np.hypot(*(a[::-1] - b).T).max()))


def fitted(doc: dict) -> dict:
    f = {x["effect"]: x["parameters"] for x in doc["findings"]}
    mirror = f.get("mirror", {}).get("segments", [])
    return {"latency": f.get("latency", {}).get("delay_s"),
            "mount_yaw": f.get("mount_offset", {}).get("yaw_rad"),
            "range_offset": f.get("range_bias", {}).get("offset_m"),
            "noise": f.get("noise", {}).get("sigma_m"),
            "mirror": min((endpoint_error(s, MIRROR) for s in mirror), default=None)}


def found(v: dict) -> dict:
    truth = {"latency": 0.03, "mount_yaw": 0.02, "range_offset": 0.03, "noise": 0.02,
             "mirror": 0.0}
    return {k: (v[k] is not None and abs(v[k] - truth[k]) <= TOL[k]) for k in truth}


def write_markdown(rows: dict, out: Path) -> None:
    """The table of ``rows`` (JSON rows of this benchmark) next to ``out`` (.md)."""
    keys = ("latency", "mount_yaw", "range_offset", "noise", "mirror")
    lines = ["# Reference-pose density and the diagnosis (control corridor, 25 s, concealed: "
             "latency 30 ms, yaw 0.02 rad, range offset 30 mm, noise 20 mm, a 1.5 m mirror)",
             "", f"CPU: {cpu_model()}", "",
             "| pose spacing | interpolation | latency ms | mount yaw mrad | range offset mm | "
             "noise mm | mirror endpoint error m |", "|---|---|---|---|---|---|---|"]
    scale = {"latency": 1e3, "mount_yaw": 1e3, "range_offset": 1e3, "noise": 1e3, "mirror": 1}
    for r in sorted(rows.values(), key=lambda r: (r["spacing_s"] > 0, r["mode"] != "odometry",
                                                r["spacing_s"])):
        cells = []
        for k in keys:
            x = r["fitted"][k]
            cells.append("not found" if x is None else
                         f"{x * scale[k]:.{3 if k == 'mirror' else 1}f}"
                         + ("" if r["found"][k] else " (off)"))
        sp = f"{r['spacing_s']:g} s" if r["spacing_s"] else "every scan (0.1 s)"
        lines.append(f"| {sp} | {r['mode'] if r['spacing_s'] else '-'} | "
                     + " | ".join(cells) + " |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spacings", nargs="*", type=float, default=[0, 0.5, 1, 2, 4])
    ap.add_argument("--linear", nargs="*", type=float, default=[0.5, 1, 2],
                    help="spacings also run with straight interpolation")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/diagnosis_pose_density.json"))
    args = ap.parse_args()
    print(f"CPU: {cpu_model()}", flush=True)
    out = Path(args.out)
    tmp = Path(tempfile.mkdtemp(prefix="mcl_diag_density_"))
    simulate(scene(tmp), tmp / "sim", effects=tmp / "effects.yaml")
    truth = read_tum(tmp / "sim" / "truth.tum")
    rows = json.loads(out.read_text()) if out.exists() else {}
    runs = [(s, "odometry") for s in args.spacings] + [(s, "linear") for s in args.linear]
    for spacing, mode in runs:
        if spacing > 0:
            keep = [0]
            for k in range(1, truth.stamps.size):
                if truth.stamps[k] - truth.stamps[keep[-1]] >= spacing - 1e-6:
                    keep.append(k)
            if keep[-1] != truth.stamps.size - 1:
                keep.append(truth.stamps.size - 1)
        else:
            keep = list(range(truth.stamps.size))
        pf = tmp / f"poses_{spacing}.tum"
        write_tum(pf, truth.stamps[keep], truth.poses[keep])
        t0 = time.perf_counter()
        doc = diagnose(tmp / "sim" / "recording", MAP, tmp / f"diag_{spacing}_{mode}",
                       poses=pf, pose_interpolation=mode if spacing > 0 else "linear")
        v = fitted(doc)
        rows[f"{spacing}_{mode}"] = {"spacing_s": spacing, "mode": mode, "poses": len(keep),
                                     "scans": doc["scans"], "fitted": v, "found": found(v),
                                     "findings": [x["effect"] for x in doc["findings"]],
                                     "wall_s": time.perf_counter() - t0}
        print(f"{spacing} s {mode}: {json.dumps(v)} {found(v)}", flush=True)
        out.write_text(json.dumps(rows, indent=1))
    write_markdown(rows, out)

if __name__ == "__main__":
    main()
