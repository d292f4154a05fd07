"""mcl batch on Dask: 2 workers against 1 on the same manifest, side by side in one run, and
the overhead per cell (scheduling + result collection).

    python benchmarks/bench_batch.py [--repeats 1] [--seeds 4] [--out benchmarks/results/batch.json]

Manifest: 2 simulated recordings (two routes through the demo office, ~30 s each) x 2 configs
(the defaults and configs/nav2_amcl_params.yaml) x ``--seeds`` seeds x localize = 16 cells by
default. Each repeat runs the batch with ``--workers 1`` and ``--workers 2`` (fresh output
folders, alternating; each starts its own LocalCluster, whose worker processes load the numba
kernels from the cache). Figures:

* wall: the whole ``batch()`` call (cluster start, hashing, cells, report);
* run: first submit to last result; speed-up = run(1 worker) / run(2 workers) (and of wall);
* overhead per cell = (workers x run - sum of the cells' own wall time) / cells: scheduling,
  result collection and idle workers (the tail of the last cells), from the driver's view;
* Dask's own per-task cost: 2000 no-op tasks through the same kind of cluster (tasks/s), the
  figure that bounds how far the scheduler scales.

Prints the CPU model and the load average; writes the JSON and batch.md beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import yaml  # noqa: E402
from machine import cpu_model  # noqa: E402  (benchmarks/machine.py)

from mcl.jobs.batch import batch  # noqa: E402
from mcl.jobs.simulate import simulate  # noqa: E402

ROUTES = {
    "corridor": [[2.0, 9.5], [9.0, 9.5], [10.5, 10.2], [10.5, 13.5], [14.2, 13.5]],
    "east": [[10.5, 9.5], [21.5, 9.5], [21.5, 7.0], [25.0, 5.0]],
}


def loadavg() -> list[float]:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return []


def make_data(tmp: Path, seeds: int) -> Path:
    runs = []
    for name, route in ROUTES.items():
        scene = {"map": str(ROOT / "maps/demo_office.yaml"), "seed": 11,
                 "route": {"waypoints": route, "speed": 0.5, "turn_rate": 0.8},
                 "sensor": {"n_beams": 360, "range_max": 12.0, "noise_sigma": 0.01,
                            "rate_hz": 10.0, "mount": [0.15, 0.0, 0.0]}}
        (tmp / f"{name}.yaml").write_text(yaml.safe_dump(scene))
        info = simulate(tmp / f"{name}.yaml", tmp / name, fmt="ros1")
        runs.append({"name": name, "recording": info["recording"], "map": info["map"],
                     "gt": str(tmp / name / "truth.tum"),
                     "initial_pose": info["initial_pose"]})
    man = {"runs": runs, "configs": {"default": {},
                                     "nav2": str(ROOT / "configs/nav2_amcl_params.yaml")},
           "seeds": list(range(seeds)), "jobs": ["localize"]}
    path = tmp / "manifest.yaml"
    path.write_text(yaml.safe_dump(man, sort_keys=False))
    return path


def one(manifest: Path, out: Path, workers: int) -> dict:
    t0 = time.perf_counter()
    res = batch(manifest, out, workers=workers, retries=2)
    wall = time.perf_counter() - t0
    cells = [float(r["wall_s"]) for r in res.rows]
    cpu = [float(r["cpu_s"]) for r in res.rows]
    n = len(cells)
    # the gap between one cell's end and the next one's start on the same worker: the
    # scheduling and result handling between cells, as the worker saw it
    gaps = []
    by_worker: dict[str, list] = {}
    for r in res.rows:
        by_worker.setdefault(r["worker"], []).append((r["started"], r["finished"]))
    for spans in by_worker.values():
        spans.sort()
        gaps += [b[0] - a[1] for a, b in zip(spans, spans[1:])]
    return {"workers": workers, "cells": n, "ok": res.n_ok, "wall_s": wall,
            "gap_median_s": statistics.median(gaps) if gaps else None,
            "gap_max_s": max(gaps) if gaps else None,
            "startup_s": res.startup_s, "run_s": res.run_s, "cell_sum_s": sum(cells),
            "cell_median_s": statistics.median(cells),
            "cell_median_later_s": statistics.median(sorted(cells)[:max(1, n - workers)]),
            "cell_max_s": max(cells), "cell_cpu_median_s": statistics.median(cpu),
            "cpu_share": sum(cpu) / (workers * res.run_s),
            "overhead_per_cell_s": (workers * res.run_s - sum(cells)) / n,
            "loadavg": loadavg()}


def _burn(n: int) -> float:
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i * i
    return time.perf_counter() - t0


def ceiling_probe(n: int = 25_000_000) -> dict:
    """What this machine gives two processes against one right now: a fixed CPU-bound loop
    (no memory traffic, no I/O) run alone, then twice at once in two processes. Its speed-up
    is the most any 2-worker run can reach at that moment (on a VM, other guests' load and
    the host's clock policy show up here, not in the batch runner)."""
    import multiprocessing as mp

    one = _burn(n)
    with mp.get_context("spawn").Pool(2) as pool:
        pool.map(_burn, [1000, 1000])  # start both processes before timing
        t0 = time.perf_counter()
        pool.map(_burn, [n, n], chunksize=1)
        two = time.perf_counter() - t0
    return {"one_s": one, "two_s": two, "speedup": 2 * one / two}


def dask_task_rate(n: int = 2000) -> dict:
    """No-op tasks through a 2-worker LocalCluster: Dask's own cost per task."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=50) as cluster, \
            Client(cluster, set_as_default=False) as client:
        client.wait_for_workers(2, timeout=120)
        client.gather(client.map(int, range(50), pure=False))  # warm the connections
        t0 = time.perf_counter()
        futs = client.map(int, range(n), pure=False)
        client.gather(futs)
        dt = time.perf_counter() - t0
    return {"tasks": n, "seconds": dt, "tasks_per_s": n / dt, "ms_per_task": 1000 * dt / n}


def report(res: dict) -> str:
    m = res["meta"]
    lines = ["# mcl batch: 2 workers vs 1 (Dask LocalCluster)", "",
             f"CPU: {m['cpu']}, {m['cores']} cores; load average at start {m['loadavg_start']}"
             f", at end {m['loadavg_end']} (the benchmark's own processes included). Other "
             "jobs on the same cores show in the machine ceiling below (a fixed CPU-bound loop "
             "in two processes against one, after each repeat): the batch cannot beat it.", "",
             f"Manifest: {res['manifest']['cells']} localize cells (2 simulated recordings of "
             f"{res['manifest']['scans']} scans x 2 configs x {res['manifest']['seeds']} seeds)."
             f" Command: `{m['command']}`.", "",
             "| repeat | workers | wall s | startup s | run s | cell median s | cell CPU median s"
             " | cell sum s | overhead / cell s | gap between cells median / max s | CPU share |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, rep in enumerate(res["repeats"]):
        for r in rep:
            lines.append(f"| {k} | {r['workers']} | {r['wall_s']:.1f} | {r['startup_s']:.1f} | "
                         f"{r['run_s']:.1f} | {r['cell_median_s']:.2f} | "
                         f"{r['cell_cpu_median_s']:.2f} | {r['cell_sum_s']:.1f} | "
                         f"{r['overhead_per_cell_s']:.3f} | {r['gap_median_s']:.3f} / "
                         f"{r['gap_max_s']:.3f} | {r['cpu_share']:.0%} |")
    s = res["summary"]
    lines += ["", f"Speed-up 2 workers / 1 (median over repeats): run **{s['speedup_run']:.2f}x**"
              f", whole call {s['speedup_wall']:.2f}x (target >= 1.7x). Overhead per cell: "
              f"{s['overhead_1_s']:.3f} s with 1 worker, {s['overhead_2_s']:.3f} s with 2 "
              f"(target < 0.5 s; with 2 workers it includes the idle tail). Between two cells a"
              f" worker waits {s['gap_median_s']:.3f} s (median). Per-cell time: median "
              f"{s['cell_median_s']:.2f} s.", "",
              "Machine ceiling: after each repeat the same 2 cores ran a fixed CPU-bound loop "
              "(pure Python, no memory traffic) in one process, then in two at once: "
              + ", ".join(f"{p['speedup']:.2f}x" for p in res["ceiling"])
              + f" (median {s['ceiling']:.2f}x). That is the most any 2-process run could "
              f"reach at that moment; the batch reached {s['efficiency']:.0%} of it (median of"
              " the per-repeat ratios).", "",
              f"Dask itself: {res['dask']['tasks']} no-op tasks in {res['dask']['seconds']:.2f}"
              f" s = {res['dask']['tasks_per_s']:.0f} tasks/s "
              f"({res['dask']['ms_per_task']:.2f} ms per task) through a 2-worker LocalCluster "
              f"on this machine.", "",
              "CPU share = the cells' CPU time / (workers x run time): how much of a core each "
              "worker got. Below 100 % the other jobs on the machine took the rest; the "
              "speed-up then measures the share of the machine two processes get against one,"
              " not the batch runner. The overhead per cell (driver's view) does not depend on "
              "that.", ""]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/batch.json"))
    args = ap.parse_args()
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores, load {loadavg()}", flush=True)
    res: dict = {"meta": {"cpu": cpu_model(), "cores": os.cpu_count(),
                          "python": platform.python_version(),
                          "date": time.strftime("%Y-%m-%d %H:%M:%S"),
                          "loadavg_start": loadavg(),
                          "command": "python benchmarks/bench_batch.py " + " ".join(
                              sys.argv[1:])}, "repeats": []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        manifest = make_data(tmp, args.seeds)
        from mcl.io import open_recording

        doc = yaml.safe_load(manifest.read_text())
        with open_recording(doc["runs"][0]["recording"]) as rec:
            scans = sum(1 for _ in rec.frames())
        res["manifest"] = {"cells": 4 * args.seeds, "seeds": args.seeds, "scans": scans}
        for k in range(args.repeats):
            rep = []
            for w in (1, 2) if k % 2 == 0 else (2, 1):
                r = one(manifest, tmp / f"out_{k}_{w}", w)
                print(f"repeat {k}, {w} worker(s): wall {r['wall_s']:.1f} s, run "
                      f"{r['run_s']:.1f} s, cell median {r['cell_median_s']:.2f} s (CPU "
                      f"{r['cell_cpu_median_s']:.2f} s), overhead "
                      f"{r['overhead_per_cell_s']:.3f} s/cell (gap {r['gap_median_s']:.3f} s), "
                      f"CPU share {r['cpu_share']:.0%}, "
                      f"load {r['loadavg']}", flush=True)
                rep.append(r)
            rep.sort(key=lambda r: r["workers"])
            res["repeats"].append(rep)
            probe = ceiling_probe()
            res.setdefault("ceiling", []).append(probe)
            print(f"repeat {k}, machine ceiling (2 CPU-bound processes vs 1): "
                  f"{probe['speedup']:.2f}x", flush=True)
        res["dask"] = dask_task_rate()
        print(f"dask: {res['dask']['tasks_per_s']:.0f} no-op tasks/s", flush=True)
    one_w = [rep[0] for rep in res["repeats"]]
    two_w = [rep[1] for rep in res["repeats"]]
    res["summary"] = {
        "speedup_run": statistics.median(a["run_s"] / b["run_s"] for a, b in zip(one_w, two_w)),
        "speedup_wall": statistics.median(a["wall_s"] / b["wall_s"]
                                          for a, b in zip(one_w, two_w)),
        "overhead_1_s": statistics.median(a["overhead_per_cell_s"] for a in one_w),
        "overhead_2_s": statistics.median(b["overhead_per_cell_s"] for b in two_w),
        "gap_median_s": statistics.median(r["gap_median_s"] for r in one_w + two_w),
        "cell_median_s": statistics.median(a["cell_median_s"] for a in one_w + two_w),
        "ceiling": statistics.median(p["speedup"] for p in res["ceiling"]),
        "efficiency": statistics.median(a["run_s"] / b["run_s"] / p["speedup"]
                                        for a, b, p in zip(one_w, two_w, res["ceiling"]))}
    res["meta"]["loadavg_end"] = loadavg()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    out.with_suffix(".md").write_text(report(res))
    s = res["summary"]
    print(f"speed-up 2/1 workers: run {s['speedup_run']:.2f}x, wall {s['speedup_wall']:.2f}x; "
          f"overhead/cell {s['overhead_1_s']:.3f} s (1 worker), {s['overhead_2_s']:.3f} s "
          f"(2); machine ceiling {s['ceiling']:.2f}x, batch at {s['efficiency']:.0%} of it; "
          f"results in {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
