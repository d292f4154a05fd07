"""What `mcl diagnose` costs: CPU seconds per case, this tree against a baseline, same findings.

    python benchmarks/bench_diagnosis_cost.py --baseline DIR [--cases mount_offset range_bias
        latency fr079_yaw] [--reps 1] [--scans 300] [--out benchmarks/results/diagnosis_cost.md]

DIR is another checkout of the project (e.g. ``git worktree add /tmp/base s8base``); its
numba cache should be warm (run any diagnosis there once). Cases:

- ``mount_offset``, ``range_bias``, ``latency``, ``control``, ``specular``: the short control
  corridor recordings of tests/diagnosis/conftest.py (about 25 s, 360 beams) with that effect
  concealed (``specular``: a mirror and a glass pane the map lacks), simulated once (by this
  tree) and diagnosed with ``--poses truth.tum``;
- ``fr079_yaw``: the first ``--scans`` scans of the shipped fr079 log with the laser rotated
  by 0.02 rad (mcl.sim.inject, as benchmarks/bench_diagnosis_injected.py) against its
  GMapping reference poses and the shipped map.

Each case is diagnosed (mcl.jobs.diagnose.diagnose, the whole job: figures, report) in a
fresh Python process per tree, the baseline and this tree alternately, ``--reps`` times
each, with ``NUMBA_NUM_THREADS=--threads`` (default 1: the OpenMP threads of a parallel
cast spin between casts, and that CPU time grows with the machine's load); the figure is
the process CPU time (user + system, all threads) of the ``diagnose`` call, whose imports
are done before it starts (numba kernels loaded from the cache). Prints the CPU model,
per case the median CPU seconds of both and their ratio, and whether the findings agree:
the same effects in the same order, and the largest difference of any numeric value of the
diagnosis.json (findings, rejected, fit) relative to max(1, |value|).
Writes the markdown table to ``--out`` and the raw rows next to it (.json).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.machine import cpu_model  # noqa: E402

SIM_CASES = ("mount_offset", "range_bias", "latency", "control", "specular")
YAW = 0.02

#: run in a child process with PYTHONPATH set to the tree under test
CHILD = r"""
import json, sys, time
from pathlib import Path
import numpy as np
case, rec, mp, poses, out, scans = sys.argv[1:7]
from mcl.jobs.diagnose import diagnose
import mcl.diagnosis.selection, mcl.diagnosis.figures, matplotlib.pyplot  # noqa: E401
import scipy.optimize, scipy.stats  # noqa: E401
if case == "fr079_yaw":
    from mcl.config import Config
    from mcl.io import open_recording
    from mcl.sim.inject import InjectedRecording, inject_yaw_offset
    src = open_recording(Path(rec), Config().recording)
    with src:
        frames = list(src.frames())[:int(scans)]
    rec, _ = inject_yaw_offset(InjectedRecording(frames, src), 0.02)
else:
    rec = Path(rec)
from mcl.kernels.sensor import cast_rays  # loaded from the numba cache before the clock runs
from mcl.kernels.edt import distance_transform
distance_transform(np.zeros((4, 4), bool))
cast_rays(np.zeros((4, 4), np.uint8), np.ones((4, 4), np.float32), np.ones((1, 2)),
          np.zeros(1), 2.0)
t0, w0 = time.process_time(), time.perf_counter()
doc = diagnose(rec, mp, Path(out), poses=Path(poses))
cpu, wall = time.process_time() - t0, time.perf_counter() - w0
print("RESULT " + json.dumps({"cpu_s": cpu, "wall_s": wall, "doc": {
    k: doc[k] for k in ("findings", "rejected", "fit")}}, default=float))
"""


def make_sim_case(tmp: Path, name: str) -> tuple[Path, Path, Path]:
    """(recording, map, poses) of a conftest case, simulated by this tree."""
    sys.path.insert(0, str(ROOT / "tests" / "diagnosis"))
    import yaml
    from conftest import CONTROL_MAP, PROFILES, ROUTES, short_scene, specular_scene

    from mcl.jobs.simulate import simulate

    d = tmp / name
    d.mkdir(parents=True, exist_ok=True)
    if name == "specular":
        simulate(specular_scene(d), d / "sim")
    else:
        prof = d / "profile_in.yaml"
        prof.write_text(yaml.safe_dump({"effects": PROFILES[name]}))
        simulate(short_scene(d, ROUTES.get(name)), d / "sim", effects=prof)
    return d / "sim" / "recording", CONTROL_MAP, d / "sim" / "truth.tum"


def run_child(tree: Path, case: str, inputs, out: Path, scans: int, threads: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_NUM_THREADS=str(threads))
    rec, mp, poses = inputs
    p = subprocess.run([sys.executable, "-c", CHILD, case, str(rec), str(mp), str(poses),
                        str(out), str(scans)], env=env, capture_output=True, text=True,
                       cwd=str(tree))
    line = next((x for x in p.stdout.splitlines() if x.startswith("RESULT ")), None)
    if p.returncode != 0 or line is None:
        raise RuntimeError(f"{case} in {tree} failed:\n{p.stderr[-3000:]}")
    return json.loads(line[7:])


def max_rel_diff(a, b, path: str = "") -> tuple[float, str]:
    """The largest |a - b| / max(1, |a|) over the numbers of two JSON trees (inf where their
    shapes or non-numeric values differ) and where it is."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return float("inf"), f"{path} keys"
        return max((max_rel_diff(a[k], b[k], f"{path}.{k}") for k in a), default=(0.0, path))
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return float("inf"), f"{path} length"
        return max((max_rel_diff(x, y, f"{path}[{i}]") for i, (x, y) in enumerate(zip(a, b))),
                   default=(0.0, path))
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, (int, float)):
        return (0.0, path) if a == b else (float("inf"), path)
    if not isinstance(b, (int, float)):
        return float("inf"), path
    if a == b:
        return 0.0, path
    return abs(a - b) / max(1.0, abs(a)), path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline", required=True, help="another checkout of the project")
    ap.add_argument("--cases", nargs="+", default=["mount_offset", "range_bias", "latency",
                                                   "fr079_yaw"])
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--scans", type=int, default=300, help="fr079_yaw: the first N scans")
    ap.add_argument("--threads", type=int, default=1,
                    help="NUMBA_NUM_THREADS of the children (1: no OpenMP threads spinning "
                         "between the parallel casts, whose CPU time would count)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/diagnosis_cost.md"))
    args = ap.parse_args()
    base = Path(args.baseline).resolve()
    label = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=base,
                           capture_output=True, text=True).stdout.strip() or str(base)
    here = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                          capture_output=True, text=True).stdout.strip()
    print(f"CPU: {cpu_model()}", flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="mcl_diag_cost_"))
    rows = []
    for case in args.cases:
        if case == "fr079_yaw":
            inputs = (ROOT / "data/radish/fr079.clf.bz2", ROOT / "maps/fr079.yaml",
                      ROOT / "data/radish/fr079_reference_poses.txt")
        elif case in SIM_CASES:
            inputs = make_sim_case(tmp, case)
        else:
            raise SystemExit(f"unknown case {case!r}")
        cpu = {"before": [], "after": []}
        docs = {}
        for k in range(args.reps):
            for who, tree in (("before", base), ("after", ROOT)):
                r = run_child(tree, case, inputs, tmp / f"{case}_{who}_{k}", args.scans,
                              args.threads)
                cpu[who].append(r["cpu_s"])
                docs[who] = r["doc"]
                print(f"{case} {who}: {r['cpu_s']:.1f} s CPU ({r['wall_s']:.1f} s wall)",
                      flush=True)
        order = [[f["effect"] for f in docs[w]["findings"]] for w in ("before", "after")]
        diff, where = max_rel_diff(docs["before"], docs["after"])
        row = {"case": case, "before_cpu_s": statistics.median(cpu["before"]),
               "after_cpu_s": statistics.median(cpu["after"]), "findings_before": order[0],
               "findings_after": order[1], "same_order": order[0] == order[1],
               "max_rel_diff": diff, "max_rel_diff_at": where,
               "all_cpu_s": cpu}
        row["speedup"] = row["before_cpu_s"] / max(row["after_cpu_s"], 1e-9)
        rows.append(row)
        print(f"{case}: {row['before_cpu_s']:.1f} -> {row['after_cpu_s']:.1f} s CPU "
              f"({row['speedup']:.2f}x), findings {order[1]} "
              f"{'same' if row['same_order'] else 'DIFFER from ' + str(order[0])}, "
              f"max relative difference {diff:.2e} ({where})", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(
        {"cpu": cpu_model(), "baseline": label, "tree": here, "reps": args.reps,
         "rows": rows}, indent=2, default=str))
    lines = [f"# `mcl diagnose` CPU cost, {label} (before) against {here} (after)", "",
             f"CPU: {cpu_model()}; `python benchmarks/bench_diagnosis_cost.py --baseline DIR "
             f"--reps {args.reps} --threads {args.threads}`; CPU s of the diagnose call "
             f"(process time, NUMBA_NUM_THREADS={args.threads}, numba cache warm), median "
             f"of {args.reps}, before and after alternately in one run on a shared machine.",
             "",
             "| case | before CPU s | after CPU s | speedup | findings (in order) | same | "
             "max rel. diff |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['before_cpu_s']:.1f} | {r['after_cpu_s']:.1f} | "
                     f"{r['speedup']:.2f}x | {', '.join(r['findings_after']) or '-'} | "
                     f"{'yes' if r['same_order'] else 'NO'} | {r['max_rel_diff']:.1e} |")
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
