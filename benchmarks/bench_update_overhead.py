#!/usr/bin/env python
"""The whole ``Localizer.update`` against the bare likelihood-field sum it contains.

    python benchmarks/bench_update_overhead.py [--scans 300] [--rounds 2] [--baseline REV]

Lab bag (60 valid beams per update), tracking from mcl's own pose at scan 300 (a first
global-localization run finds it), min = max = N particles (2k, 20k), an update forced on every
scan; after each update the bare kernel (``sum_field_at_endpoints`` or its serial twin, as the
model would pick) runs on the same particles and beams. The first 10 updates of a round are
dropped. Two settings per N:

* ``1 thread, CPU``: ``num_threads: 1``; CPU time of the calling thread (``time.thread_time``)
  per update and per bare call: the work, which other processes on a shared machine change
  little (they change the wall clock a lot);
* ``auto, wall``: the localizer's own thread policy (``num_threads: 0``), wall clock;
* the per-call overhead of ``log_likelihood`` with 8 particles (1 thread, wall clock).

Ratio: the median of the per-update ratios update / bare call (each pair measured back to back,
so a slow drift of the machine's load cancels: on a guest whose vCPUs share physical cores
and caches with other jobs even CPU time depends on what runs beside it), and the ratio of the
medians beside it; per-stage medians from ``Estimate.timing_ms`` (wall).

``--baseline REV``: the same measurement of git revision REV of this repository (extracted with
``git archive`` into ~/.cache/mcl/bench-trees/REV-SHA, its numba cache kept there), rounds of
the two trees alternating in fresh processes, so both see the same machine.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
SIZES = (2_000, 20_000)


def worker(scans: int) -> dict:
    """One round in this process (the mcl on sys.path): raw per-update samples."""
    import numba
    from bench_nav2 import LAB_DIR

    from mcl.beams import select_beams
    from mcl.config import Config, RecordingConfig
    from mcl.io import open_recording
    from mcl.kernels.sensor import sum_field_at_endpoints, sum_field_at_endpoints_serial
    from mcl.likelihood import TERM_LOG, LikelihoodField
    from mcl.localizer import Localizer
    from mcl.maps import load_map
    from mcl.sensor import SERIAL_WORK
    from mcl.types import Pose2D

    cfg = Config()
    omap = load_map(LAB_DIR / "lab.yaml")
    field = LikelihoodField(omap, cfg.laser)
    with open_recording(LAB_DIR / "test_drive.bag", RecordingConfig()) as rec:
        mount = rec.laser_mount
        frames = [f for f in rec.frames() if f.scan is not None]
    first = Localizer(omap, cfg.replace(particle_filter={"min_particles": 2000,
                                                         "max_particles": 5000}), mount,
                      field=field)
    first.start_global()
    for f in frames[:300]:
        est = first.update(f.odom, f.scan, force=True)
    start = Pose2D(est.pose.x, est.pose.y, est.pose.yaw)
    out = {}
    for n in SIZES:
        for mode, threads in (("1 thread, CPU", 1), ("auto, wall", 0)):
            c = cfg.replace(particle_filter={"min_particles": n, "max_particles": n,
                                             "num_threads": threads})
            loc = Localizer(omap, c, mount, field=field)
            loc.set_pose(start)
            clock = time.thread_time if threads == 1 else time.perf_counter
            upd, bare, stages = [], [], {}
            for i, f in enumerate(frames[300:300 + scans]):
                t = clock()
                est = loc.update(f.odom, f.scan, force=True)
                dt = clock() - t
                if i < 10 or not est.updated:
                    continue
                beams = select_beams(f.scan, f.scan.ranges.astype(np.float64), mount, c.laser,
                                     keep_no_return=False)
                padded, _ = field.padded(TERM_LOG, beams.range_max)
                p = loc.particles.poses
                res = np.empty(len(p))
                kern = (sum_field_at_endpoints_serial if len(p) * beams.size < SERIAL_WORK
                        or numba.get_num_threads() == 1 else sum_field_at_endpoints)
                ends = np.ascontiguousarray(beams.endpoints)
                t = clock()
                kern(p, ends, field.grid_frame, padded, res)
                bare.append(clock() - t)
                upd.append(dt)
                for k, v in est.timing_ms.items():
                    stages.setdefault(k, []).append(v)
            out[f"{n}|{mode}"] = {"update": upd, "bare": bare, "stages": stages,
                                  "threads": numba.get_num_threads()}
    # per-call overhead of the sensor model: 8 particles (the work itself is < 0.5 us)
    numba.set_num_threads(1)
    f = frames[400]
    beams = select_beams(f.scan, f.scan.ranges.astype(np.float64), mount, cfg.laser)
    p8 = np.ascontiguousarray(loc.particles.poses[:8])
    loc.sensor.log_likelihood(p8, beams)
    calls = []
    for _ in range(3000):
        t = time.perf_counter()
        loc.sensor.log_likelihood(p8, beams)
        calls.append(time.perf_counter() - t)
    out["overhead"] = {"beams": beams.size, "median_us": float(np.median(calls)) * 1e6,
                       "min_us": float(np.min(calls)) * 1e6}
    return out


def run_round(tree: Path, scans: int, cache: Path | None) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = str(cache)
    p = subprocess.run([sys.executable, __file__, "--_worker", "--scans", str(scans)],
                       env=env, capture_output=True, text=True, cwd=str(tree))
    if p.returncode != 0:
        raise SystemExit(f"worker for {tree} failed:\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def baseline_tree(rev: str) -> tuple[Path, str]:
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short=12", rev],
                         capture_output=True, text=True, check=True).stdout.strip()
    tree = Path.home() / ".cache" / "mcl" / "bench-trees" / f"{rev.replace('/', '_')}-{sha}"
    if not (tree / "mcl").is_dir():
        tree.mkdir(parents=True, exist_ok=True)
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", sha, "mcl"],
                              capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tree)], input=arch, check=True)
    return tree, sha


def table(name: str, rounds: list[dict]) -> tuple[list[str], dict]:
    lines = [f"\n{name}\n", "| N | setting | numba threads | update p50 | bare sum p50 | ratio "
             "(paired p50) | ratio of p50s | stage p50 (ms, wall) |",
             "|---|---|---|---|---|---|---|---|"]
    ratios = {}
    for key in rounds[0]:
        if key == "overhead":
            o = [r[key] for r in rounds]
            med = float(np.median([x["median_us"] for x in o]))
            lines.append(f"\nPer-call overhead of `log_likelihood` (8 particles x "
                         f"{o[0]['beams']} beams, 1 thread, wall): median {med:.1f} us, "
                         f"min {min(x['min_us'] for x in o):.1f} us (target <= 20 us)")
            continue
        n, mode = key.split("|")
        upd = np.concatenate([r[key]["update"] for r in rounds]) * 1e3
        bare = np.concatenate([r[key]["bare"] for r in rounds]) * 1e3
        st = {}
        for r in rounds:
            for k, v in r[key]["stages"].items():
                st.setdefault(k, []).extend(v)
        u, b = float(np.median(upd)), float(np.median(bare))
        paired = float(np.median(upd / bare))
        ratios[key] = paired
        sts = ", ".join(f"{k} {np.median(v):.3f}" for k, v in st.items() if k != "total")
        lines.append(f"| {int(n):,} | {mode} | {rounds[0][key]['threads']} | {u:.3f} ms | "
                     f"{b:.3f} ms | {paired:.2f}x | {u / b:.2f}x | {sts} |")
    return lines, ratios


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=2, help="rounds (fresh processes) per tree")
    ap.add_argument("--baseline", metavar="REV", help="also measure git revision REV")
    ap.add_argument("--_worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a._worker:
        print(json.dumps(worker(a.scans)))
        return 0
    from bench_nav2 import cpu_info, cpu_line

    print(cpu_line(cpu_info()))
    print(f"load average at start: {os.getloadavg()}")
    trees = [("this tree", ROOT, None)]
    if a.baseline:
        tree, sha = baseline_tree(a.baseline)
        trees.insert(0, (f"baseline {a.baseline} ({sha})", tree, tree / "numba-cache"))
    for _name, tree, cache in trees:  # compile outside the measured rounds
        run_round(tree, 12, cache)
    results = {name: [] for name, _, _ in trees}
    for _ in range(a.rounds):
        for name, tree, cache in trees:
            results[name].append(run_round(tree, a.scans, cache))
    ratios = {}
    for name, rounds in results.items():
        lines, ratios[name] = table(name, rounds)
        print("\n".join(lines))
    if a.baseline:
        (b, rb), (t, rt) = ratios.items()
        print("\n| N | setting | paired ratio, baseline | paired ratio, this tree |\n"
              "|---|---|---|---|")
        for key in rt:
            if key == "overhead":
                continue
            n, mode = key.split("|")
            print(f"| {int(n):,} | {mode} | {rb[key]:.2f}x | {rt[key]:.2f}x |")
    print(f"\nload average at end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
