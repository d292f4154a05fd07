#!/usr/bin/env python
"""The mirror stage on real logs with an injected mirror (issue 14, part 2): per case of
tests/mirror_pre/real_cases.py a straight mapped wall segment of fr079 / intel is made a
mirror (mcl.sim.inject.inject_mirror: every beam that returned from it re-ranged as a mirror
would, cast on through the map built from the log, at the GMapping reference poses carried
along the odometry; noise, people and odometry as recorded), and the whole log is tracked from
its first reference pose with and without the stage (default config). Figures: the confirmed
mirror against the injected one (endpoint RMSE, angle), false mirrors, re-ranged beams folded
(caught) and other beams folded, ATE against the reference poses with / without the stage.

    python benchmarks/bench_mirror_real.py [--cases fr079_room,intel_hall] [--slice]
        [--seeds 1,2] [--out benchmarks/results/mirror_real.md]

``--slice``: only the short slice of each case the fast test uses; ``--seeds``: the
particle filter's random_seed values to run (default: the config's). Deterministic (seeded).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "mirror_pre"))  # real_cases

from machine import cpu_model  # noqa: E402  (benchmarks/machine.py)


def _f(v, spec):
    return "-" if v is None else format(v, spec)


def main() -> int:
    import real_cases as R

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default=",".join(R.CASES))
    ap.add_argument("--slice", action="store_true", help="the fast test's slices only")
    ap.add_argument("--seeds", default="", help="random_seed values, comma-separated")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "mirror_real.md"))
    args = ap.parse_args()
    names = [n for n in args.cases.split(",") if n]
    try:
        seeds = [int(v) for v in args.seeds.split(",") if v.strip()] or [None]
    except ValueError:
        print(f"--seeds must be integers, got {args.seeds!r}", file=sys.stderr)
        return 2
    bad = [n for n in names if n not in R.CASES]
    if bad:
        print(f"unknown case(s) {', '.join(bad)} (choices: {', '.join(R.CASES)})",
              file=sys.stderr)
        return 2
    print(f"CPU: {cpu_model()}", flush=True)
    rows = []
    t0 = time.perf_counter()
    for n in names:
        if not R.available(n):
            print(f"{n}: log not found, skipped", flush=True)
            continue
        for seed in seeds:
            t1 = time.perf_counter()
            r = R.run_case(n, R.CASES[n][3] if args.slice else None, seed=seed)
            r["wall_s"] = time.perf_counter() - t1
            rows.append(r)
            print(json.dumps({k: v for k, v in r.items() if k != "false_estimates"}),
                  flush=True)
    lines = ["# Mirror stage on real logs with an injected mirror", "",
             f"`python benchmarks/bench_mirror_real.py{' --slice' if args.slice else ''}"
             f"{' --seeds ' + args.seeds if args.seeds else ''}` "
             f"({time.perf_counter() - t0:.0f} s, CPU: {cpu_model()}): default options, "
             "tracked from the first reference pose; ATE against the GMapping reference poses.",
             "",
             "| case | seed | scans (with the mirror) | mirror m | endpoint RMSE m | "
             "end errors m | angle deg | "
             "confirmed matched / false | re-ranged beams folded | other beams folded | "
             "ATE with / without m | failures with / without |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ends = r.get("endpoint_errors_m") or []
        lines.append(f"| {r['case']} | {'default' if r['seed'] is None else r['seed']} | "
                     f"{r['scans']} ({r['scans_with_mirror']}) | "
                     f"{r['length_m']:.2f} | {_f(r['endpoint_rmse_m'], '.3f')} | "
                     f"{' / '.join(format(v, '.3f') for v in ends) or '-'} | "
                     f"{_f(r['angle_deg'], '.2f')} | {r['matched']} / {r['false']} | "
                     f"{r['caught_share']:.1%} | {r['wrong_share']:.3%} | "
                     f"{r['ate_with_m']:.4f} / {r['ate_without_m']:.4f} | "
                     f"{r['fail_with']:.1%} / {r['fail_without']:.1%} |")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(rows, indent=1, default=str))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
