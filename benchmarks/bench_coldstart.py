#!/usr/bin/env python
"""First run on a fresh install: what numba compiles during one `localize` run, and how long.

    python benchmarks/bench_coldstart.py [--no-mirror] [--per-kernel] [--baseline TREE]
                                         [RECORDING MAP]

Runs ``mcl.jobs.localize.localize`` on the quickmcl lab bag (default) twice, each in a fresh
subprocess: first with NUMBA_CACHE_DIR pointing at an empty temp dir (cold: every kernel is
compiled), then with the same dir again (warm: loaded from the cache). In the cold run every
numba compilation is recorded through numba's event API (``numba:compile``): per top-level
function the CPU seconds of the compiling thread (CPU time, because on a shared machine wall
time mostly measures the scheduler) and the number of specialisations compiled, grouped by
package (mcl vs mirror_pre). Prints both runs' process CPU and wall seconds and the table.

``--per-kernel``: also every function compiled at any depth (numba compiles a kernel's callees
inside its compilation) with its exclusive CPU seconds (its own compilation, its callees'
taken out: its typing, lowering and the LLVM optimisation of the module its callees are
linked into) and how often it was compiled (more than once: several specialisations).

Every cold run also splits the compile CPU seconds by phase (numba's ``CPUCodeLibrary``
methods timed in the compiling thread): LLVM's function passes (run on each function as it is
added), LLVM's module passes (the -O3 pipeline over a library and everything linked into it),
machine-code generation (MCJIT), and the rest -- numba's own work in Python: bytecode analysis,
type inference, lowering to LLVM IR text and parsing it back.

``--baseline TREE``: the same cold and warm runs with ``PYTHONPATH=TREE`` (another checkout,
e.g. ``git archive s7base | tar -x -C /tmp/base``) in the same invocation, before this tree's,
each with its own empty cache; both are printed. ``--full-opt``: with ``MIRROR_PRE_FULL_OPT=1``
(mirror_pre.jit's compile hooks off: numba's own way of compiling the stage, for comparisons).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT.parent / "shared" / "data" / "quickmcl_lab"  # ../shared beside the checkout


def _timed(orig, key: str, phases: dict):
    def timed(self, *args):
        t = time.thread_time()
        try:
            return orig(self, *args)
        finally:
            phases[key] += time.thread_time() - t
    return timed


def worker(recording: str, map_path: str, mirror: bool) -> dict:
    t0 = time.perf_counter()
    from numba.core import event

    rec = []

    class Timer(event.Listener):
        def __init__(self):
            self.stack = []

        def on_start(self, ev):
            self.stack.append([ev.data.get("dispatcher"), time.thread_time(), 0.0])

        def on_end(self, ev):
            d, c, inner = self.stack.pop()
            cpu = time.thread_time() - c
            if self.stack:
                self.stack[-1][2] += cpu
            f = getattr(d, "py_func", None)
            rec.append({"fn": f"{getattr(f, '__module__', '?')}.{getattr(f, '__qualname__', d)}",
                        "cpu": cpu, "own": cpu - inner, "depth": len(self.stack)})

    event.register("numba:compile", Timer())
    phases = {"function passes": 0.0, "module passes": 0.0, "machine code": 0.0}
    from numba.core import codegen

    lib = codegen.CPUCodeLibrary
    for meth, key in (("_optimize_functions", "function passes"),
                      ("_optimize_final_module", "module passes"),
                      ("_finalize_final_module", "machine code")):
        setattr(lib, meth, _timed(getattr(lib, meth), key, phases))
    from mcl.jobs.localize import localize

    with tempfile.TemporaryDirectory() as out:
        localize(recording, map_path, out, mirror=mirror)
    per, own = {}, {}
    for r in rec:
        if r["depth"] == 0:
            e = per.setdefault(r["fn"], {"cpu_s": 0.0, "count": 0})
            e["cpu_s"] += r["cpu"]
            e["count"] += 1
        e = own.setdefault(r["fn"], {"own_s": 0.0, "count": 0})
        e["own_s"] += r["own"]
        e["count"] += 1
    total = sum(r["cpu"] for r in rec if r["depth"] == 0)
    phases["numba (typing, lowering, IR)"] = total - sum(phases.values())
    return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time(), "compiled": per,
            "exclusive": own, "phases": phases, "compile_s": total}


def report(label: str, tree: str, runs: dict, mirror: bool, per_kernel: bool) -> None:
    c, w = runs["cold"], runs["warm"]
    print(f"\n## {label} ({tree})\n\nmirror stage: {'on' if mirror else 'off'}; "
          f"cold: {c['cpu_s']:.1f} s CPU, {c['wall_s']:.1f} s wall; warm: {w['cpu_s']:.1f} s CPU, "
          f"{w['wall_s']:.1f} s wall; cold - warm: {c['cpu_s'] - w['cpu_s']:.1f} s CPU, "
          f"{c['wall_s'] - w['wall_s']:.1f} s wall\n")
    print("| compile phase | CPU s | share |\n|---|---|---|")
    tot = c["compile_s"] or 1.0
    for k, v in c["phases"].items():
        print(f"| {k} | {v:.1f} | {100 * v / tot:.0f} % |")
    print(f"| all (top-level compilations) | {c['compile_s']:.1f} | 100 % |\n")
    groups = {}
    for fn, e in c["compiled"].items():
        groups.setdefault(fn.split(".")[0], 0.0)
        groups[fn.split(".")[0]] += e["cpu_s"]
    print("| package | compile CPU s | share |\n|---|---|---|")
    tot = sum(groups.values()) or 1.0
    for g, v in sorted(groups.items(), key=lambda kv: -kv[1]):
        print(f"| {g} | {v:.1f} | {100 * v / tot:.0f} % |")
    print("\n| function | compile CPU s | specialisations |\n|---|---|---|")
    for fn, e in sorted(c["compiled"].items(), key=lambda kv: -kv[1]["cpu_s"]):
        print(f"| {fn} | {e['cpu_s']:.2f} | {e['count']} |")
    if per_kernel:
        ex = c["exclusive"]
        print(f"\n{len(ex)} functions compiled, {sum(e['count'] for e in ex.values())} "
              "compilations\n\n| function (any depth) | exclusive compile CPU s | compiled |"
              "\n|---|---|---|")
        for fn, e in sorted(ex.items(), key=lambda kv: -kv[1]["own_s"]):
            print(f"| {fn} | {e['own_s']:.2f} | {e['count']} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", nargs="?", default=str(LAB / "test_drive.bag"))
    ap.add_argument("map", nargs="?", default=str(LAB / "lab.yaml"))
    ap.add_argument("--no-mirror", action="store_true", help="without the mirror stage")
    ap.add_argument("--per-kernel", action="store_true",
                    help="also every function compiled, with its exclusive CPU seconds")
    ap.add_argument("--baseline", metavar="TREE",
                    help="also the runs of another checkout, in the same invocation")
    ap.add_argument("--full-opt", action="store_true",
                    help="MIRROR_PRE_FULL_OPT=1: the stage compiled the way numba does by itself")
    ap.add_argument("--_worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    mirror = not a.no_mirror
    if a._worker:
        print(json.dumps(worker(a.recording, a.map, mirror)))
        return 0
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_nav2 import cpu_info, cpu_line

    print(cpu_line(cpu_info()))
    print(f"load average at start: {os.getloadavg()}")
    trees = ([("baseline", a.baseline)] if a.baseline else []) + [("this tree", str(ROOT))]
    results = []
    for label, tree in trees:
        runs = {}
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=tree)
            if a.full_opt:
                env["MIRROR_PRE_FULL_OPT"] = "1"
            for name in ("cold", "warm"):
                cmd = [sys.executable, __file__, "--_worker", a.recording, a.map]
                p = subprocess.run(cmd + ([] if mirror else ["--no-mirror"]), env=env,
                                   capture_output=True, text=True)
                if p.returncode != 0:
                    print(f"{label}: {name} run failed:\n{p.stderr[-3000:]}")
                    return 1
                runs[name] = json.loads(p.stdout.strip().splitlines()[-1])
        results.append((label, tree, runs))
    print(f"load average at end: {os.getloadavg()}")
    for label, tree, runs in results:
        report(label, tree, runs, mirror, a.per_kernel)
    return 0


if __name__ == "__main__":
    sys.exit(main())
