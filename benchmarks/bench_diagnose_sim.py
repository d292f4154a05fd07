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
and the wall time; checks each pair against the tolerances of the concealed-effect tests
(``CHECKS``: tests/diagnosis/test_diagnosis_recovery.py, test_diagnosis_against.py); writes
the JSON, a markdown table (same name, ``.md``) and copies each pair's sim_fit.png next to
it. Each distinct "your simulator" recording is diagnosed once and its fit reused by the
pairs that share it (``diagnose_sim(fits=...)``, as the tests do); ``wall_s`` of a pair is
the real recording's diagnosis plus the comparison, ``sim_wall_s`` that of its simulator's
(once per distinct simulator).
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

from conftest import (  # noqa: E402
    CONTROL_SCENE,
    GLASS,
    PROFILES,
    SHORT_ROUTE,
    SWEEP_TOL_S,
    specular_scene,
)

from benchmarks.machine import cpu_model  # noqa: E402
from mcl.jobs.diagnose import diagnose  # noqa: E402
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
    "motion_distortion": (PROFILES["motion_distortion"], {}, ()),
}


def _near(v, truth, tol) -> bool:
    return abs(float(v) - truth) < tol


def _check(name: str, doc: dict) -> list[str]:
    """What of the pair's result is outside the tolerances of the concealed-effect tests
    (empty: within them)."""
    f = {x["effect"]: x for x in doc["findings"]}
    p = {k: v["parameters"] for k, v in f.items()}
    rel = {k: v["relation"] for k, v in f.items()}
    bad = []

    def need(ok: bool, what: str) -> None:
        if not ok:
            bad.append(what)

    if name in ("identical", "both_latency"):
        need(not f, f"no finding expected, got {sorted(f)}")
        return bad
    if name == "sim_too_noisy":
        need(set(f) == {"noise"} and rel.get("noise") == "simulator_only",
             "noise (simulator_only) alone expected")
        return bad
    if name == "mirror_glass":
        need({"mirror", "glass"} <= set(f) and rel.get("glass") == "missing"
             and rel.get("mirror") == "missing", "mirror and glass missing expected")
        tr = (p.get("glass", {}).get("transmission") or [None])
        tr = tr[0] if isinstance(tr, list) else tr
        need(tr is not None and _near(tr, 0.6, 0.05 + 1e-9), f"transmission {tr} vs 0.6 +- 0.05")
        return bad
    eff = {"latency": "latency", "range_bias": "range_bias", "mount_offset": "mount_offset",
           "raydrop": "raydrop", "motion_distortion": "motion_distortion"}[name]
    need(rel.get(eff) == "missing", f"{eff} missing expected, got {rel}")
    q = p.get(eff, {})
    try:
        if name == "latency":
            need(_near(q["delay_s"], 0.03, 0.005), f"delay {q['delay_s']} vs 0.03 +- 0.005")
        elif name == "range_bias":
            need(_near(q["offset_m"], 0.03, 0.01), f"offset {q['offset_m']} vs 0.03 +- 0.01")
            need(_near(q["scale"], 1.008, 0.003), f"scale {q['scale']} vs 1.008 +- 0.003")
            need(_near(p.get("noise", {}).get("sigma_m", 0.0), 0.03, 0.005),
                 "noise sigma vs 0.03 +- 0.005")
        elif name == "mount_offset":
            need(_near(q["x_m"], 0.04, 0.02) and _near(q["y_m"], -0.03, 0.02),
                 f"mount x, y {q['x_m']}, {q['y_m']} vs 0.04, -0.03 +- 0.02")
            need(_near(q["yaw_rad"], 0.02, 0.3 * 3.141592653589793 / 180),
                 f"mount yaw {q['yaw_rad']} vs 0.02 +- 0.3 deg")
        elif name == "raydrop":
            need(_near(q["incidence_deg"], 60.0, 3.0), f"incidence {q['incidence_deg']} vs 60 +- 3")
        elif name == "motion_distortion":
            need(_near(q["scan_time_s"], 0.1, SWEEP_TOL_S) and q.get("stamp_beam") == "first",
                 f"sweep {q['scan_time_s']} ({q.get('stamp_beam')}) vs 0.1 +- {SWEEP_TOL_S} "
                 f"(first)")
    except KeyError as e:
        bad.append(f"no {e} in the finding")
    return bad


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v[:4]) + (", ..." if len(v) > 4 else "") + "]"
    return str(v)


def _effects(fx: dict, kinds=()) -> str:
    parts = []
    for k, p in fx.items():
        ps = ", ".join(f"{q} {_fmt(v)}" for q, v in p.items() if not isinstance(v, (dict, list)))
        parts.append(f"{k} ({ps})" if ps else k)
    parts += [f"{k} (concealed in the scene)" for k in kinds]
    return "; ".join(parts) or "none"


def markdown(results: dict) -> str:
    rows = ["# `mcl diagnose REAL --sim SIM`: pairs from our own simulator", "",
            f"CPU: {results['cpu']}; route: {results['route']}; command: "
            f"`python benchmarks/bench_diagnose_sim.py --route {results['route']}`", "",
            "| case | real world (truth) | your simulator | found (relation: parameters) | "
            "matched | held-out RMSE m before -> after | log-likelihood nats/beam before -> "
            "after | within tolerance | wall s (real + compare; simulator) |",
            "|---|---|---|---|---|---|---|---|---|"]
    for name, c in results["cases"].items():
        found = "; ".join(
            f"{f['effect']} ({f['relation']}: "
            + ", ".join(f"{k} {_fmt(v)}" for k, v in f["parameters"].items()
                        if isinstance(v, (int, float, str)) and not isinstance(v, bool)
                        and k not in ("beam_spacing_rad", "sub_rays", "edge_tol_m"))
            + ")" for f in c["findings"]) or "no finding"
        b, a = c["improvement"]["before"], c["improvement"]["after"]
        ok = "yes" if not c["outside_tolerance"] else "NO: " + "; ".join(c["outside_tolerance"])
        rows.append(f"| {name} | {c['truth']['real']} | {c['truth']['simulator']} | {found} | "
                    f"{', '.join(c['matched']) or '-'} | {b['residual_rmse_m']:.4f} -> "
                    f"{a['residual_rmse_m']:.4f} | {b['loglik_per_beam']:.4f} -> "
                    f"{a['loglik_per_beam']:.4f} | {ok} | {c['wall_s']:.0f}; "
                    f"{c['sim_wall_s']:.0f} |")
    return "\n".join(rows) + "\n"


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
        yours: dict = {}  # (simulator effects, opaque pane) -> (recording dir, its diagnosis)
        for name in a.cases.split(","):
            real_fx, sim_fx, kinds = CASES[name]
            real = render(td / name / "real", a.route, real_fx, 11, kinds)
            key = (json.dumps(sim_fx, sort_keys=True), "glass" in kinds)
            if key not in yours:
                sd = td / f"yours{len(yours)}"
                sim = render(sd, a.route, sim_fx, 5, opaque_pane="glass" in kinds)
                t0 = time.perf_counter()
                sdoc = diagnose(sim / "recording", MAP, sd / "diag", poses=sim / "truth.tum")
                yours[key] = (sim, sdoc, time.perf_counter() - t0)
            sim, sdoc, sim_wall = yours[key]
            t0 = time.perf_counter()
            rdoc = diagnose(real / "recording", MAP, td / name / "real_diag",
                            poses=real / "truth.tum")
            doc = diagnose_sim(real / "recording", MAP, td / name / "out", sim / "recording",
                               poses=real / "truth.tum", sim_poses=sim / "truth.tum",
                               fits=(rdoc, sdoc))
            wall = time.perf_counter() - t0
            imp = doc["improvement"]
            fs = [{"effect": f["effect"], "relation": f["relation"],
                   "parameters": f["parameters"], "uncertainty": f["uncertainty"],
                   "explanation": f["explanation"]} for f in doc["findings"]]
            bad = _check(name, doc)
            results["cases"][name] = {"truth": {"real": _effects(real_fx, kinds),
                                                "simulator": _effects(sim_fx)},
                                      "findings": fs, "matched": [m["effect"] for m in
                                                                  doc["matched"]],
                                      "improvement": {k: imp[k] for k in (
                                          "before", "after", "gain_per_beam", "per_fold")},
                                      "outside_tolerance": bad,
                                      "scans": doc["scans"], "wall_s": wall,
                                      "sim_wall_s": sim_wall}
            shutil.copy(td / name / "out" / "sim_fit.png",
                        out.parent / f"diagnose_sim_{name}.png")
            print(f"\n{name}: {doc['scans']} scans, {wall:.1f} s (simulator's fit "
                  f"{sim_wall:.1f} s)")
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
            print("  within tolerance" if not bad else f"  OUTSIDE TOLERANCE: {bad}")
            sys.stdout.flush()
    out.write_text(json.dumps(results, indent=2, default=float))
    out.with_suffix(".md").write_text(markdown(results))
    print(f"\nwrote {out} and {out.with_suffix('.md')}")


if __name__ == "__main__":
    main()
