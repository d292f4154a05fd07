"""`mcl diagnose REAL --sim SIM`: pairs from our own simulator, what is found, how long it takes.

    python benchmarks/bench_diagnose_sim.py [--route short|full] [--cases latency,mirror,...]
        [--out benchmarks/results/diagnose_sim.json]

"Your simulator" is the control corridor's floor plan (mirror a plain wall, glass pane an
opaque wall, no people, the published mount, no sensor effects, nominal 1 cm noise) rendered
with seed 5; "the real world"
is the same scene and route (seed 11) with one concealed effect. Each pair is run through the
whole job (both recordings diagnosed against maps/control.yaml with their true poses, then
compared, then the held-out beam-by-beam comparison). Prints the CPU model, per pair the
findings (relation, parameters), the held-out RMSE and log-likelihood per beam before / after
and the wall time; writes the JSON and copies each pair's sim_fit.png next to it.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "diagnosis"))

from conftest import CONTROL_SCENE, GLASS, PROFILES, SHORT_ROUTE, specular_scene  # noqa: E402

from benchmarks.machine import cpu_model  # noqa: E402
from mcl.jobs.diagnose_sim import diagnose_sim  # noqa: E402
from mcl.jobs.simulate import simulate  # noqa: E402

MAP = ROOT / "maps" / "control.yaml"
CASES = {  # name: (effects of the real world, effects of your simulator, specular kinds)
    "identical": ({}, {}, ()),
    "latency": (PROFILES["latency"], {}, ()),
    "range_bias": (PROFILES["range_bias"], {}, ()),
    "mount_offset": (PROFILES["mount_offset"], {}, ()),
    "raydrop": (PROFILES["raydrop"], {}, ()),
    "mirror_glass": ({}, {}, ("mirror", "glass")),
    "sim_too_noisy": ({}, {"noise": {"sigma_m": 0.03}}, ()),
    "both_latency": (PROFILES["latency"], PROFILES["latency"], ()),
}


def scene_file(tmp: Path, route: str, kinds) -> Path:
    doc = yaml.safe_load(CONTROL_SCENE.read_text())
    doc["map"] = str(MAP)
    if route == "short":
        doc["route"]["waypoints"] = SHORT_ROUTE
    p = tmp / "scene.yaml"
    p.write_text(yaml.safe_dump(doc))
    if kinds:
        p = specular_scene(tmp, kinds)  # the short route
        if route == "full":
            d = yaml.safe_load(p.read_text())
            d["route"] = yaml.safe_load(CONTROL_SCENE.read_text())["route"]
            p.write_text(yaml.safe_dump(d))
    return p


def render(tmp: Path, route: str, effects: dict, seed: int, kinds=(),
           opaque_pane: bool = False) -> Path:
    tmp.mkdir(parents=True, exist_ok=True)
    prof = tmp / "effects.yaml"
    prof.write_text(yaml.safe_dump({"effects": effects}))
    scene = scene_file(tmp, route, kinds)
    if opaque_pane:  # the floor plan draws the pane as a wall
        doc = yaml.safe_load(scene.read_text())
        doc["world"]["walls"].append(list(GLASS))
        scene.write_text(yaml.safe_dump(doc))
    simulate(scene, tmp / "sim", effects=prof, seed=seed)
    return tmp / "sim"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--route", choices=("short", "full"), default="short")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/diagnose_sim.json"))
    a = ap.parse_args()
    print(f"CPU: {cpu_model()}")
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    results = {"cpu": cpu_model(), "route": a.route, "cases": {}}
    with tempfile.TemporaryDirectory() as td:
        td = Path(td)
        for name in a.cases.split(","):
            real_fx, sim_fx, kinds = CASES[name]
            real = render(td / name / "real", a.route, real_fx, 11, kinds)
            sim = render(td / name / "yours", a.route, sim_fx, 5,
                         opaque_pane="glass" in kinds)
            t0 = time.perf_counter()
            doc = diagnose_sim(real / "recording", MAP, td / name / "out", sim / "recording",
                               poses=real / "truth.tum", sim_poses=sim / "truth.tum")
            wall = time.perf_counter() - t0
            imp = doc["improvement"]
            fs = [{"effect": f["effect"], "relation": f["relation"],
                   "parameters": f["parameters"], "uncertainty": f["uncertainty"],
                   "explanation": f["explanation"]} for f in doc["findings"]]
            results["cases"][name] = {"findings": fs, "matched": [m["effect"] for m in
                                                                  doc["matched"]],
                                      "improvement": {k: imp[k] for k in (
                                          "before", "after", "gain_per_beam", "per_fold")},
                                      "scans": doc["scans"], "wall_s": wall}
            shutil.copy(td / name / "out" / "sim_fit.png",
                        out.parent / f"diagnose_sim_{name}.png")
            print(f"\n{name}: {doc['scans']} scans, {wall:.1f} s")
            for f in doc["findings"]:
                ps = {k: round(v, 5) for k, v in f["parameters"].items()
                      if isinstance(v, float)}
                print(f"  {f['effect']} ({f['relation']}): {ps}")
                print(f"    {f['explanation']}")
            if not doc["findings"]:
                print("  no finding")
            print(f"  matched: {[m['effect'] for m in doc['matched']]}")
            print(f"  held out per beam: RMSE {imp['before']['residual_rmse_m']:.4f} -> "
                  f"{imp['after']['residual_rmse_m']:.4f} m (all residuals "
                  f"{imp['before']['residual_rmse_all_m']:.4f} -> "
                  f"{imp['after']['residual_rmse_all_m']:.4f}), log-likelihood "
                  f"{imp['before']['loglik_per_beam']:.4f} -> "
                  f"{imp['after']['loglik_per_beam']:.4f} nats")
    out.write_text(json.dumps(results, indent=2, default=float))
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
