"""Localization accuracy on the shipped demo recording (and the real lab bag when ../shared is
present), ours vs nav2's beam combination, side by side in one run.

    python benchmarks/bench_accuracy.py [--seeds 3] [--out benchmarks/results/accuracy.json]

Tracking starts from the true initial pose; global localization from none. Figures: ATE
(translation RMSE m, heading RMSE deg, no alignment), failure share (> 0.5 m or > 10 deg), time
to converge (error < 0.25 m / 0.25 rad held 1 s), per-update median ms. Writes the JSON, a
markdown table (accuracy.md) and a plot of the demo run (accuracy_demo.png).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mcl.config import Config  # noqa: E402
from mcl.jobs.localize import localize as run_localize  # noqa: E402
from mcl.jobs.simulate import simulate as simulate_scene  # noqa: E402
from mcl.types import Pose2D  # noqa: E402

VARIANTS = {
    "mcl (tempered log)": {},
    # nav2's beam combination; global localization still seeded from the first scan

    "nav2 combination": {"laser": {"combination": "nav2"}},
    "mcl beam model": {"laser": {"laser_model_type": "beam"}},
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/accuracy.json"))
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="mcl_acc_"))
    info = simulate_scene(ROOT / "configs/scenes/demo_office.yaml", tmp / "demo")
    rec, gt = info["recording"], str(tmp / "demo" / "truth.tum")
    x0 = Pose2D(*info["initial_pose"])
    rows = []
    for name, over in VARIANTS.items():
        for seed in range(args.seeds):
            cfg = Config().replace(**over, particle_filter={"random_seed": seed})
            for mode in ("tracking", "global"):
                out = tmp / f"{name}_{seed}_{mode}".replace(" ", "_")
                r = run_localize(rec, ROOT / "maps/demo_office.yaml", out, config=cfg,
                                  initial_pose=x0 if mode == "tracking" else None, gt=gt,
                                  mirror=False)
                a = r.summary["ate"]
                rows.append({"data": "demo_office (sim)", "variant": name, "seed": seed,
                             "mode": mode, "ate_m": a["ate_m"], "ate_deg": a["ate_deg"],
                             "ate_after_converge_m": a.get("ate_after_converge_m"),
                             "fail_share": a["fail_share"],
                             "time_to_converge_s": a["time_to_converge_s"],
                             "update_ms_median": r.summary["timing"]["update_ms_median"]})
                if name == "mcl (tempered log)" and seed == 0 and mode == "tracking":
                    import shutil

                    shutil.copy(out / "trajectory.png",
                                Path(args.out).with_name("accuracy_demo.png"))
    lab = ROOT.parent / "shared/data/quickmcl_lab"
    if lab.exists():
        for name, over in VARIANTS.items():
            cfg = Config().replace(**over)
            r = run_localize(lab / "test_drive.bag", lab / "lab.yaml", tmp / f"lab_{name}",
                              config=cfg, mirror=False)
            f = r.summary["final"]
            rows.append({"data": "quickmcl lab (real, global)", "variant": name, "seed": 0,
                         "mode": "global", "final_converged": f["converged"],
                         "final_pose": f["pose"],
                         "update_ms_median": r.summary["timing"]["update_ms_median"],
                         "scans_per_s": r.summary["timing"]["scans_per_s"]})
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=2))
    md = ["| data | variant | mode | ATE m (median over seeds) | ATE deg | fail share | "
          "converge s | update ms |", "|---|---|---|---|---|---|---|---|"]
    keys = sorted({(r["data"], r["variant"], r["mode"]) for r in rows},
                  key=lambda k: (k[0], k[2], list(VARIANTS).index(k[1])))
    for d, v, m in keys:
        sel = [r for r in rows if (r["data"], r["variant"], r["mode"]) == (d, v, m)]

        def med(k, sel=sel):
            vals = [r[k] for r in sel if r.get(k) is not None]
            return f"{np.median(vals):.3f}" if vals else "-"

        conv = [r["time_to_converge_s"] for r in sel if "time_to_converge_s" in r]
        conv_s = (f"{np.median([c for c in conv if c is not None]):.1f} "
                  f"({sum(c is not None for c in conv)}/{len(conv)})") if conv else (
            "converged" if sel[0].get("final_converged") else "not converged")
        md.append(f"| {d} | {v} | {m} | {med('ate_m')} | {med('ate_deg')} | "
                  f"{med('fail_share')} | {conv_s} | {med('update_ms_median')} |")
    text = "\n".join(md)
    Path(args.out).with_suffix(".md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
