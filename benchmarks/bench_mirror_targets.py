#!/usr/bin/env python
"""The mirror stage's targets on the shipped simulated scenes (the README's mirror table): per
scene, simulated in memory with 2 cm range noise and localized from the true initial pose with
and without the stage (default options; the same helpers as tests/mirror_pre), the mirror
estimates against the simulator's mirrors (mirror_pre.evaluation.mirror_errors), the beams
folded against the per-beam ground truth (beam_shares) and the translation error with and
without the stage; for some scenes also over further seeds.

    python benchmarks/bench_mirror_targets.py [--out benchmarks/results/mirror_targets.md]

Every run is deterministic (seeded): one run per scene and seed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "mirror_pre"))  # simulate_scene, localize_run

SCENES = ("mirror_room", "mirror_office", "corridor_mirror", "corridor_end_mirror",
          "hall_side_mirror", "corner_mirror", "glass_office", "glass_front", "glass_partitions",
          "control")
SEEDS = {"mirror_room": (1, 2, 3), "mirror_office": (7, 8, 9, 10),
         "corridor_end_mirror": (3, 4, 5, 6, 7, 8, 9, 10)}


def run(name: str, seed: int | None = None) -> dict:
    import conftest as C

    from mirror_pre.evaluation import beam_shares, mirror_errors

    scene, omap, sim = C.simulate_scene(name, seed=seed)
    w = C.localize_run(omap, sim, True)
    wo = C.localize_run(omap, sim, False)
    b = sim.beams
    sh = beam_shares(w.folded, b["bounces"][w.rows], b["first_material"][w.rows])
    truth = [{"p1": list(s.p1), "p2": list(s.p2)} for s in scene.world.of("mirror")]
    err = mirror_errors(w.stage.summary()["mirrors"], truth)
    return {"scene": name, "seed": scene.seed, "endpoint_rmse_m": err.get("endpoint_rmse_m"),
            "angle_rmse_deg": err.get("angle_rmse_deg"), "matched": err["matched"],
            "false": err["false"], "caught_share": sh["caught_share"],
            "wrong_share": sh["wrong_share"], "ate_with_m": w.ate_m, "ate_without_m": wo.ate_m,
            "ratio": w.ate_m / wo.ate_m, "fail_with": w.fail_share, "fail_without": wo.fail_share}


def _f(v, spec):
    return "" if v is None else format(v, spec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "mirror_targets.md"))
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows = [run(n) for n in SCENES]
    seeds = {n: [run(n, s) for s in ss] for n, ss in SEEDS.items()}
    lines = ["# Mirror stage targets on the shipped scenes", "",
             "`python benchmarks/bench_mirror_targets.py`: default options, 2 cm range noise, "
             "localized from the true initial pose; one deterministic run per scene and seed "
             f"({time.perf_counter() - t0:.0f} s).", "",
             "| scene (seed) | endpoint RMSE m | angle RMSE deg | mirrors matched / false | "
             "images caught | other beams folded | ATE with / without m | ratio | failures "
             "with / without |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} ({r['seed']}) | {_f(r['endpoint_rmse_m'], '.3f')} | "
                     f"{_f(r['angle_rmse_deg'], '.2f')} | {r['matched']} / {r['false']} | "
                     f"{_f(r['caught_share'], '.1%')} | {r['wrong_share']:.3%} | "
                     f"{r['ate_with_m']:.4f} / {r['ate_without_m']:.4f} | {r['ratio']:.2f} | "
                     f"{r['fail_with']:.1%} / {r['fail_without']:.1%} |")
    lines += ["", "Over further seeds (ratio = ATE with / without the stage):", ""]
    for n, rs in seeds.items():
        lines.append(f"- {n}: " + ", ".join(
            f"seed {r['seed']} {r['ratio']:.2f} (caught {_f(r['caught_share'], '.1%')}, "
            f"failures {r['fail_with']:.0%} / {r['fail_without']:.0%})" for r in rs))
    out = Path(args.out)
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps({"scenes": rows, "seeds": seeds}, indent=1))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
