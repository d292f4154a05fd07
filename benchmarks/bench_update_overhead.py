#!/usr/bin/env python
"""The whole ``Localizer.update`` against the bare likelihood-field sum it contains.

    python benchmarks/bench_update_overhead.py [--scans 400]

Lab bag (60 valid beams per update), tracking from mcl's own pose at scan 300 (a first
global-localization run finds it), min = max = N particles (2k, 20k), an update forced on every
scan; after each update the bare kernel (``sum_field_at_endpoints`` or its serial twin, as the
model would pick) runs on the same particles and beams. Wall clock medians, the first 10 updates
dropped, and the per-stage medians from ``Estimate.timing_ms``. Threads as the localizer's
auto policy picks them (``num_threads: 0``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", type=int, default=400)
    a = ap.parse_args(argv)
    import numba
    from bench_nav2 import LAB_DIR, cpu_info, cpu_line

    from mcl.beams import select_beams
    from mcl.config import Config, RecordingConfig
    from mcl.io import open_recording
    from mcl.kernels.sensor import sum_field_at_endpoints, sum_field_at_endpoints_serial
    from mcl.likelihood import TERM_LOG, LikelihoodField
    from mcl.localizer import Localizer
    from mcl.maps import load_map
    from mcl.sensor import SERIAL_WORK
    from mcl.types import Pose2D

    print(cpu_line(cpu_info()))
    print(f"load average at start: {os.getloadavg()}")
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
    print("\n| N | numba threads | update p50 | bare sum p50 | ratio | stage p50 (ms) |\n"
          "|---|---|---|---|---|---|")
    for n in (2_000, 20_000):
        c = cfg.replace(particle_filter={"min_particles": n, "max_particles": n})
        loc = Localizer(omap, c, mount, field=field)
        loc.set_pose(start)
        upd, bare, stages = [], [], {}
        for i, f in enumerate(frames[300:300 + a.scans]):
            t = time.perf_counter()
            est = loc.update(f.odom, f.scan, force=True)
            dt = time.perf_counter() - t
            if i < 10 or not est.updated:
                continue
            upd.append(dt)
            for k, v in est.timing_ms.items():
                stages.setdefault(k, []).append(v)
            beams = select_beams(f.scan, f.scan.ranges.astype(np.float64), mount, c.laser,
                                 keep_no_return=False)
            padded, _ = field.padded(TERM_LOG, beams.range_max)
            p = loc.particles.poses
            out = np.empty(len(p))
            kern = (sum_field_at_endpoints_serial if len(p) * beams.size < SERIAL_WORK
                    or numba.get_num_threads() == 1 else sum_field_at_endpoints)
            ends = np.ascontiguousarray(beams.endpoints)
            t = time.perf_counter()
            kern(p, ends, field.grid_frame, padded, out)
            bare.append(time.perf_counter() - t)
        u, b = float(np.median(upd)) * 1e3, float(np.median(bare)) * 1e3
        st = ", ".join(f"{k} {np.median(v):.3f}" for k, v in stages.items() if k != "total")
        print(f"| {n:,} | {numba.get_num_threads()} | {u:.3f} ms | {b:.3f} ms | {u / b:.2f}x | "
              f"{st} |")
    print(f"\nload average at end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
