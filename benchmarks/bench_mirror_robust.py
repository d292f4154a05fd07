"""Are the mirror stage's mirror / not-mirror decisions robust to the filter's random stream?
(issue 14 part 1.) The same recordings localized with several ``random_seed`` values (the
localizer config key: different particle trajectories, same accuracy), and per seed:

* no-mirror recordings - the real lab bag (whole, global start, as
  tests/mirror_pre/test_mirror_targets.py runs it), untouched slices of fr079 and intel (the
  slices of tests/mirror_pre/real_cases.py, from their reference pose), the glass scenes
  (glass mapped as walls) and the control scene: confirmed mirrors and folded beams
  (target 0 everywhere);
* the simulated mirror scenes: the targets of test_mirror_targets.py (matched / false
  mirrors, endpoint and angle RMSE, caught / wrong share, ATE with / without the stage);
* the real-log injected cases of real_cases.py (fast slices): matched / false mirrors,
  endpoint RMSE.

Writes a Markdown table (default benchmarks/results/mirror_robust.md) with the CPU model.

    python benchmarks/bench_mirror_robust.py --seeds 0 1 2 3 4 [--only lab glass_front ...]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "mirror_pre"), str(ROOT / "tests")]

from benchmarks.machine import cpu_model  # noqa: E402

GLASS = ("glass_front", "glass_partitions", "glass_office")
MIRRORS = ("corridor_mirror", "mirror_room", "hall_side_mirror", "corner_mirror",
           "mirror_office")
UNTOUCHED = {"fr079_corridor_slice": ("fr079", (100, 320)),
             "fr079_room_slice": ("fr079", (3150, 3520)),
             "intel_hall_slice": ("intel", (10140, 10330)),
             "intel_corridor_slice": ("intel", (780, 1040))}
INJECTED = ("fr079_room", "fr079_corridor", "intel_hall", "intel_corridor")


# the stage as on s7base (before issue 14's robustness work): no image-consistency test, a gap
# verified in a scan folds at once whatever its points as measured fit, so do the beams
# verified one by one beside an unconfirmed track
BEFORE = {"image_check": False, "fold_measured_max": 1.0, "fold_unconfirmed_growth": True}


@contextlib.contextmanager
def configured(seed: int, mirror: dict):
    """While inside, mcl.config.Config() gives random_seed = seed and mirror_pre.make_stage
    adds the ``mirror`` options (the test helpers build both so)."""
    import mcl.config as mc
    import mirror_pre

    orig, orig_stage = mc.Config, mirror_pre.make_stage

    def make(*a, **k):
        c = orig(*a, **k)
        return dataclasses.replace(c, particle_filter=dataclasses.replace(
            c.particle_filter, random_seed=seed))

    def make_stage(options=None):
        return orig_stage({**(options or {}), **mirror})

    mc.Config, mirror_pre.make_stage = make, make_stage
    try:
        yield
    finally:
        mc.Config, mirror_pre.make_stage = orig, orig_stage


def lab_row() -> dict:
    import conftest as C
    import test_mirror_targets as T

    runs = T._lab_runs(C.LAB_DIR / "test_drive.bag", C.LAB_DIR / "lab.yaml")
    (p1, fit1, stage), (p0, fit0, _) = runs[True], runs[False]
    s = stage.summary()
    d = np.hypot(*(p1[:, :2] - p0[:, :2]).T)
    return {"confirmed": s["n_confirmed"], "folded": int(s["mirror_beams"]),
            "beam_share": s["mirror_beam_share"], "median_d_m": float(np.median(d[200:])),
            "fit_ratio": fit1 / fit0, "contradicted": s.get("image_contradicted", 0)}


def scene_row(name: str, both: bool) -> dict:
    import conftest as C

    from mirror_pre.evaluation import beam_shares, mirror_errors

    scene, omap, run = C.simulate_scene(name)
    w = C.localize_run(omap, run, True)
    s = w.stage.summary()
    out = {"confirmed": s["n_confirmed"], "folded": int(w.folded.sum()), "ate_m": w.ate_m,
           "fail": w.fail_share, "contradicted": s.get("image_contradicted", 0)}
    truth = [{"p1": list(m.p1), "p2": list(m.p2)} for m in scene.world.of("mirror")]
    if truth:
        rep = mirror_errors(s["mirrors"], truth)
        b = run.beams
        sh = beam_shares(w.folded, b["bounces"][w.rows], b["first_material"][w.rows])
        out.update(matched=rep["matched"], false=rep["false"], missed=rep["missed"],
                   endpoint_rmse_m=rep["endpoint_rmse_m"], angle_deg=rep["angle_rmse_deg"],
                   caught=sh["caught_share"], wrong=sh["wrong_share"])
    if both:
        wo = C.localize_run(omap, run, False)
        out.update(ate_without_m=wo.ate_m, fail_without=wo.fail_share)
    return out


def untouched_row(log: str, scans: tuple) -> dict:
    import real_cases as R

    frames, mount, ref, omap, _ = R.load_log(log)
    w = R.localize_frames(frames[scans[0]:scans[1]], omap, mount, ref, True)
    s = w.stage.summary()
    return {"confirmed": s["n_confirmed"], "folded": int(w.folded.sum()),
            "ate_m": w.ate["ate_m"], "contradicted": s.get("image_contradicted", 0)}


def injected_row(name: str) -> dict:
    import real_cases as R

    case = R.make_case(name, R.CASES[name][3])
    w = R.localize_frames(case.frames, case.omap, case.mount, case.reference, True)
    s = w.stage.summary()
    x1, y1, x2, y2 = case.segment
    from mirror_pre.evaluation import mirror_errors

    err = mirror_errors(s["mirrors"], [{"p1": [x1, y1], "p2": [x2, y2]}])
    return {"matched": err["matched"], "false": err["false"],
            "endpoint_rmse_m": err["endpoint_rmse_m"], "angle_deg": err["angle_rmse_deg"],
            "confirmed": s["n_confirmed"]}


def fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.3f}"
    return str(v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--only", nargs="*", default=None, help="case names (default: all)")
    ap.add_argument("--append", action="store_true", help="add to --out, not overwrite")
    ap.add_argument("--before", action="store_true",
                    help="the stage as before issue 14's robustness work (%s)" % BEFORE)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/mirror_robust.md")
    args = ap.parse_args(argv)
    import real_cases as R

    jobs = [("lab", lab_row, ())]
    jobs += [(n, scene_row, (n, False)) for n in (*GLASS, "control")]
    jobs += [(n, scene_row, (n, True)) for n in MIRRORS]
    jobs += [(n, untouched_row, v) for n, v in UNTOUCHED.items() if R.available(
        {"fr079": "fr079_room", "intel": "intel_hall"}[v[0]])]
    jobs += [(n, injected_row, (n,)) for n in INJECTED if R.available(n)]
    if args.only:
        jobs = [j for j in jobs if j[0] in args.only]
    results: dict[str, dict[int, dict]] = {}
    t_all = time.perf_counter()
    for name, fn, fargs in jobs:
        for seed in args.seeds:
            t0 = time.perf_counter()
            with configured(seed, BEFORE if args.before else {}):
                row = fn(*fargs)
            row["s"] = time.perf_counter() - t0
            results.setdefault(name, {})[seed] = row
            print(name, seed, {k: fmt(v) for k, v in row.items()}, flush=True)
    tag = "before (--before: " + str(BEFORE) + ")" if args.before else "after (defaults)"
    lines = ["# Mirror stage robustness across random_seed (issue 14 part 1)", "",
             f"### {tag}", "",
             f"CPU: {cpu_model()}; seeds {args.seeds}; command: `python "
             f"benchmarks/bench_mirror_robust.py {' '.join(sys.argv[1:])}`; "
             f"total {time.perf_counter() - t_all:.0f} s", ""]
    for name, per in results.items():
        keys = [k for k in next(iter(per.values())) if k != "s"]
        lines += [f"#### {name} ({tag.split()[0]})", "", "| seed | " + " | ".join(keys) + " |",
                  "|" + "---|" * (len(keys) + 1)]
        for seed, row in per.items():
            lines.append(f"| {seed} | " + " | ".join(fmt(row.get(k)) for k in keys) + " |")
        lines.append("")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.append and args.out.exists():  # another run adds to the file
        lines = [args.out.read_text(), *lines[2:]]
    args.out.write_text("\n".join(lines) + "\n")
    print("wrote", args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
