#!/usr/bin/env python
"""What writing run.mcap costs a localize run: the same replay with and without it, side by side.

    python benchmarks/bench_runfile.py [--recording BAG --map YAML] [--repeats 3]
        [--out benchmarks/results/runfile.md]

Default: the quickmcl lab bag (../shared/data/quickmcl_lab, real, global localization), the
mirror stage on (its folded beams and tracks are written too), a fixed seed. Runs alternate
(with, without, with, ...) so a busy machine slows both alike; per variant the median over the
repeats of the replay loop's wall time (``summary.timing.replay_s``: reading, localizing and
recording every scan) and of the update time; for the runs with the file, the median time per
scan spent writing it (``summary.run_file.write_ms_median``) and the file's size.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
LAB = ROOT.parent / "shared" / "data" / "quickmcl_lab"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recording", default=str(LAB / "test_drive.bag"))
    ap.add_argument("--map", default=str(LAB / "lab.yaml"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-mirror", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "runfile.md"))
    a = ap.parse_args(argv)
    from machine import cpu_model

    from mcl.config import Config
    from mcl.jobs.localize import localize

    cfg = Config().replace(particle_filter={"random_seed": 7})
    rows: dict[bool, list[dict]] = {True: [], False: []}
    with tempfile.TemporaryDirectory() as tmp:
        # a first run compiles / loads the kernels (not counted)
        localize(a.recording, a.map, Path(tmp) / "warm", config=cfg, mirror=not a.no_mirror,
                 mcap=True)
        for r in range(a.repeats):
            for mcap in (True, False):
                out = Path(tmp) / f"run{r}_{int(mcap)}"
                s = localize(a.recording, a.map, out, config=cfg, mirror=not a.no_mirror,
                             mcap=mcap).summary
                rf = s.get("run_file") or {}
                rows[mcap].append({"replay_s": s["timing"]["replay_s"],
                                   "update_ms": s["timing"]["update_ms_median"],
                                   "frames": s["counts"]["frames"],
                                   "updates": s["counts"]["updates"],
                                   "write_ms": rf.get("write_ms_median"),
                                   "write_ms_p99": rf.get("write_ms_p99"),
                                   "write_s": rf.get("write_s_total"),
                                   "bytes": rf.get("bytes"), "error": rf.get("error")})
                print(f"repeat {r} mcap={mcap}: {rows[mcap][-1]}", flush=True)

    def med(mcap, k):
        return statistics.median(x[k] for x in rows[mcap])

    with_s, without_s = med(True, "replay_s"), med(False, "replay_s")
    frames = rows[True][0]["frames"]
    lines = [
        "# run.mcap: the cost of writing it",
        "",
        f"CPU: {cpu_model()}; recording {Path(a.recording).name} ({frames} scans, "
        f"{rows[True][0]['updates']} updates), mirror stage {'off' if a.no_mirror else 'on'},"
        f" {a.repeats} runs each, alternating; medians.",
        "",
        "| | replay loop s | update ms | writing run.mcap: s in all, ms / scan median (p99) "
        "| run.mcap |",
        "|---|---|---|---|---|",
        f"| with run.mcap | {with_s:.2f} | {med(True, 'update_ms'):.3f} | "
        f"{med(True, 'write_s'):.2f}, {med(True, 'write_ms'):.3f} "
        f"({med(True, 'write_ms_p99'):.2f}) | {med(True, 'bytes') / 1e6:.1f} MB |",
        f"| --no-mcap | {without_s:.2f} | {med(False, 'update_ms'):.3f} | - | - |",
        "",
        f"Slowdown of the replay loop, run against run: x{with_s / without_s:.3f} "
        f"({(with_s - without_s) / frames * 1e3:+.3f} ms per scan). Time spent in the run "
        f"file's writer, measured inside the runs: {med(True, 'write_s'):.2f} s = "
        f"{med(True, 'write_s') / without_s:.1%} of the loop without it.",
        "",
        "Command: `python benchmarks/bench_runfile.py" + (" --no-mirror" if a.no_mirror else "")
        + f" --repeats {a.repeats}`",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
