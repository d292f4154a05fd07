"""Localization accuracy on real logs against their reference poses.

    python benchmarks/bench_real.py [--out benchmarks/results/real.json]

fr079 ships with the project (data/radish, maps/fr079.yaml); intel is used when ../shared/data
is present (maps/intel.yaml ships). Tracking starts from the first reference pose; global
localization from none. The references are GMapping estimates, not ground truth: the figures
say how far we are from GMapping, which itself slips in places (see the README).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mcl.io import open_recording  # noqa: E402
from mcl.io.poses import read_poses  # noqa: E402
from mcl.jobs.localize import localize as run_localize  # noqa: E402
from mcl.types import Pose2D  # noqa: E402

LOGS = {
    "fr079": (ROOT / "data/radish/fr079.clf.bz2", ROOT / "data/radish/fr079_reference_poses.txt",
              ROOT / "maps/fr079.yaml"),
    "intel": (ROOT.parent / "shared/data/radish/intel.clf.bz2",
              ROOT.parent / "shared/data/radish/intel_reference_poses.txt",
              ROOT / "maps/intel.yaml"),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/real.json"))
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="mcl_real_"))
    rows = []
    for name, (log, refs, omap) in LOGS.items():
        if not log.exists():
            continue
        with open_recording(log) as rec:
            ref = read_poses(refs, rec.laser_mount)
        for mode in ("tracking", "global"):
            out = tmp / f"{name}_{mode}"
            r = run_localize(log, omap, out, gt=refs, mirror=False,
                              initial_pose=Pose2D(*ref.poses[0]) if mode == "tracking" else None)
            a, t = r.summary["ate"], r.summary["timing"]
            rows.append({"log": name, "mode": mode, "ate_m": a["ate_m"], "ate_deg": a["ate_deg"],
                         "ate_median_m": a["ate_median_m"], "fail_share": a["fail_share"],
                         "time_to_converge_s": a["time_to_converge_s"], "matched": a["matched"],
                         "update_ms_median": t["update_ms_median"],
                         "scans_per_s": t["scans_per_s"]})
            shutil.copy(out / "trajectory.png",
                        Path(args.out).with_name(f"real_{name}_{mode}.png"))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=2))
    lines = ["| log | mode | ATE m | median m | ATE deg | fail share | converge s | scans/s |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        conv = r["time_to_converge_s"]
        lines.append(f"| {r['log']} | {r['mode']} | {r['ate_m']:.3f} | {r['ate_median_m']:.3f} "
                     f"| {r['ate_deg']:.2f} | {r['fail_share']:.3f} | "
                     f"{'-' if conv is None else f'{conv:.1f}'} | {r['scans_per_s']:.0f} |")
    text = "\n".join(lines)
    Path(args.out).with_suffix(".md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
