#!/usr/bin/env python
"""Soak benchmark (issue 11): many ``Localizer.update`` calls in one process; RSS and update
time per block of calls must stay flat (no leak, no slowdown: growing histories, caches,
fragmentation).

    python benchmarks/bench_soak.py [--calls 1000000] [--block 10000]
                                    [--out benchmarks/results/soak.md]

A tiny world keeps 10^6 calls within minutes: a 6 m x 6 m box room (0.05 m cells), a 60-beam
scan ray-cast in it analytically, 100 particles, every call a full filter update (the motion
gates are 0), the robot driving a circle with exact odometry. Reported per block: RSS at its
end, median and p99 update time; then the growth of RSS and the ratio of the last block's
median to the first's (after a warm-up block). Prints the CPU model.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from machine import cpu_model  # noqa: E402  (benchmarks/machine.py)

from mcl.config import Config  # noqa: E402
from mcl.localizer import Localizer  # noqa: E402
from mcl.maps import OccupancyMap  # noqa: E402
from mcl.types import Pose2D, Scan  # noqa: E402

SIZE_M, RES = 6.0, 0.05
N_BEAMS = 60


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def box_map() -> OccupancyMap:
    n = int(round(SIZE_M / RES))
    data = np.zeros((n, n), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[n // 3, n // 4:n // 2] = 100  # a wall stub, so the room is not symmetric
    return OccupancyMap(data, RES, (0.0, 0.0, 0.0), source="soak box")


def box_scan(pose: Pose2D, stamp: float, rng) -> Scan:
    """Ranges from pose to the room's inner walls (cells 1..n-2), with 1 cm noise."""
    lo, hi = RES, SIZE_M - RES
    ang = pose.yaw + np.linspace(-math.pi, math.pi, N_BEAMS, endpoint=False)
    c, s = np.cos(ang), np.sin(ang)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, (hi - pose.x) / c, (lo - pose.x) / c)
        ty = np.where(s > 0, (hi - pose.y) / s, (lo - pose.y) / s)
    r = np.minimum(np.where(np.isfinite(tx), tx, np.inf), np.where(np.isfinite(ty), ty, np.inf))
    r = (r + rng.normal(0.0, 0.01, N_BEAMS)).astype(np.float32)
    return Scan(stamp=stamp, ranges=r, angle_min=-math.pi,
                angle_increment=2 * math.pi / N_BEAMS, range_min=0.05, range_max=20.0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=1_000_000)
    ap.add_argument("--block", type=int, default=10_000)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "soak.md"))
    args = ap.parse_args()

    print(f"CPU: {cpu_model()} ({os.cpu_count()} cores), python {platform.python_version()}")
    cfg = Config().replace(
        particle_filter={"max_particles": 100, "min_particles": 100, "update_min_d": 0.0,
                         "update_min_a": 0.0, "update_min_scan_change": 0.0,
                         "recovery_candidates": 0, "global_candidates": 0,
                         "num_threads": 1, "random_seed": 1},
        laser={"max_beams": 30})
    loc = Localizer(box_map(), cfg)
    rng = np.random.default_rng(0)
    cx, cy, radius, w = 3.0, 3.5, 1.2, 0.5  # circle, rad/s
    dt = 0.05
    loc.set_pose(Pose2D(cx + radius, cy, math.pi / 2))
    rows = []
    times = np.empty(args.block)
    t_start = time.perf_counter()
    i = 0
    n_blocks = args.calls // args.block
    for _block in range(n_blocks):
        for k in range(args.block):
            t = i * dt
            a = w * t
            pose = Pose2D(cx + radius * math.cos(a), cy + radius * math.sin(a),
                          math.atan2(math.sin(a + math.pi / 2), math.cos(a + math.pi / 2)))
            scan = box_scan(pose, 1.0 + t, rng)
            t0 = time.perf_counter()
            est = loc.update(pose, scan)
            times[k] = time.perf_counter() - t0
            i += 1
        err = math.hypot(est.pose.x - pose.x, est.pose.y - pose.y)
        rows.append({"calls": i, "rss_mb": rss_mb(),
                     "update_ms_median": float(np.median(times)) * 1e3,
                     "update_ms_p99": float(np.percentile(times, 99)) * 1e3,
                     "pose_error_m": err, "wall_s": time.perf_counter() - t_start})
        r = rows[-1]
        print(f"{r['calls']:>9,d} calls  RSS {r['rss_mb']:7.1f} MB  update "
              f"{r['update_ms_median']:.3f} ms median {r['update_ms_p99']:.3f} ms p99  "
              f"error {err:.3f} m  ({r['wall_s']:.0f} s)", flush=True)

    ref = rows[1] if len(rows) > 2 else rows[0]  # block 0 is the warm-up (JIT, caches)
    last = rows[-1]
    summary = {
        "cpu": cpu_model(), "calls": i, "block": args.block,
        "rss_growth_mb": last["rss_mb"] - ref["rss_mb"],
        "rss_max_mb": max(r["rss_mb"] for r in rows[1:] or rows),
        "median_ratio_last_first": last["update_ms_median"] / ref["update_ms_median"],
        "update_ms_median_first": ref["update_ms_median"],
        "update_ms_median_last": last["update_ms_median"],
        "pose_error_max_m": max(r["pose_error_m"] for r in rows),
        "wall_s": last["wall_s"],
    }
    lines = [
        "# Soak: Localizer.update called in one process", "",
        f"Command: `python benchmarks/bench_soak.py --calls {args.calls} --block {args.block}`",
        f"CPU: {summary['cpu']}; {i:,} calls in {summary['wall_s']:.0f} s; a 6 m box room, "
        f"100 particles, 30 of 60 beams, every call a full update.", "",
        f"- RSS growth after the warm-up block: {summary['rss_growth_mb']:+.1f} MB "
        f"(max {summary['rss_max_mb']:.1f} MB)",
        f"- median update time, last block / first block after warm-up: "
        f"{summary['median_ratio_last_first']:.3f} ({summary['update_ms_median_first']:.3f} "
        f"-> {summary['update_ms_median_last']:.3f} ms)",
        f"- largest pose error at a block end: {summary['pose_error_max_m']:.3f} m", "",
        "| calls | RSS MB | update ms median | update ms p99 | pose error m |",
        "|---:|---:|---:|---:|---:|",
    ]
    lines += [f"| {r['calls']:,} | {r['rss_mb']:.1f} | {r['update_ms_median']:.3f} | "
              f"{r['update_ms_p99']:.3f} | {r['pose_error_m']:.3f} |" for r in rows]
    text = "\n".join(lines) + "\n"
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    out.with_suffix(".json").write_text(json.dumps({"summary": summary, "blocks": rows},
                                                   indent=1))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
