"""Why the defaults differ from nav2_amcl's: the same recordings localized with nav2's update gate
and sigma_hit (and no slip term) and with mcl's defaults, side by side in one run.

    python benchmarks/bench_defaults.py [--seeds 2] [--out benchmarks/results/defaults.json]

Recordings: the simulated scenes (demo_office, mirror_room, glass_office, corridor_mirror; the
mirror stage off, so only the filter differs) and the real radish logs fr079 (ships) and intel
(from ../shared when present) against their reference poses. Tracking starts from the first
reference pose, global localization from none. Figures: ATE (m, deg; no alignment), ATE after
convergence, failure share (> 0.5 m or > 10 deg), time to converge, updates run. Writes the
JSON and a markdown table (defaults.md).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mcl.config import Config  # noqa: E402
from mcl.io import open_recording  # noqa: E402
from mcl.io.poses import read_poses  # noqa: E402
from mcl.jobs.localize import localize as run_localize  # noqa: E402
from mcl.jobs.simulate import simulate as simulate_scene  # noqa: E402
from mcl.types import Pose2D  # noqa: E402

VARIANTS = {
    "nav2 gate and sigma_hit": {
        "particle_filter": {"update_min_d": 0.25, "update_min_a": 0.2,
                            "update_min_scan_change": 0.0},
        "motion": {"slip_ratio": 0.0}, "laser": {"sigma_hit": 0.2}},
    "mcl defaults": {},
}
SCENES = ("demo_office", "mirror_room", "glass_office", "corridor_mirror")
SHARED = ROOT.parent / "shared" / "data" / "radish"
REAL = {
    "fr079": (ROOT / "data/radish/fr079.clf.bz2", ROOT / "data/radish/fr079_reference_poses.txt",
              ROOT / "maps/fr079.yaml"),
    "intel": (SHARED / "intel.clf.bz2", SHARED / "intel_reference_poses.txt",
              ROOT / "maps/intel.yaml"),
}


def cases(tmp: Path) -> list[tuple]:
    out = []
    for scene in SCENES:
        info = simulate_scene(ROOT / f"configs/scenes/{scene}.yaml", tmp / scene)
        out.append((scene, info["recording"], ROOT / f"maps/{scene}.yaml",
                    tmp / scene / "truth.tum", Pose2D(*info["initial_pose"])))
    for name, (log, refs, omap) in REAL.items():
        if not log.exists():
            continue
        with open_recording(log) as rec:
            ref = read_poses(refs, rec.laser_mount)
        out.append((name, log, omap, refs, Pose2D(*ref.poses[0])))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/defaults.json"))
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="mcl_defaults_"))
    rows = []
    for name, rec, omap, gt, x0 in cases(tmp):
        for mode in ("tracking", "global"):
            for variant, over in VARIANTS.items():
                for seed in range(args.seeds):
                    pf = {**over.get("particle_filter", {}), "random_seed": seed}
                    cfg = Config().replace(**{**over, "particle_filter": pf})
                    r = run_localize(rec, omap, tmp / f"{name}_{mode}_{seed}", config=cfg,
                                      gt=gt, mirror=False,
                                      initial_pose=x0 if mode == "tracking" else None)
                    a = r.summary["ate"]
                    rows.append({"data": name, "mode": mode, "variant": variant, "seed": seed,
                                 "ate_m": a["ate_m"], "ate_deg": a["ate_deg"],
                                 "ate_after_converge_m": a["ate_after_converge_m"],
                                 "fail_share": a["fail_share"],
                                 "time_to_converge_s": a["time_to_converge_s"],
                                 "updates": r.summary["counts"]["updates"]})
                    print(json.dumps(rows[-1]), flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    out.with_suffix(".md").write_text(markdown(rows, args.seeds))


def _med(vals):
    vals = [v for v in vals if v is not None]
    return statistics.median(vals) if vals else None


def _f(v, fmt):
    return "-" if v is None else format(v, fmt)


def markdown(rows: list[dict], seeds: int) -> str:
    lines = [
        "# nav2's gate and sigma_hit vs mcl's defaults",
        "",
        f"Medians over {seeds} seeds; mirror stage off. 'nav2 gate and sigma_hit': "
        "update_min_d 0.25, update_min_a 0.2, no scan-change trigger, no slip, sigma_hit 0.2. "
        "'mcl defaults': update_min_d 0.1, update_min_a 0.05, update_min_scan_change 0.05, "
        "slip_ratio 0.05, sigma_hit 0.08. ATE after convergence in brackets; converged = runs "
        "that converged.",
        "",
        "| data | mode | variant | ATE m | ATE deg | fail share | converge s (runs) | updates |",
        "|---|---|---|---|---|---|---|---|",
    ]
    keys = []
    for r in rows:
        k = (r["data"], r["mode"], r["variant"])
        if k not in keys:
            keys.append(k)
    for k in keys:
        g = [r for r in rows if (r["data"], r["mode"], r["variant"]) == k]
        conv = [r["time_to_converge_s"] for r in g if r["time_to_converge_s"] is not None]
        lines.append(
            f"| {k[0]} | {k[1]} | {k[2]} | {_f(_med([r['ate_m'] for r in g]), '.3f')} "
            f"({_f(_med([r['ate_after_converge_m'] for r in g]), '.3f')}) | "
            f"{_f(_med([r['ate_deg'] for r in g]), '.2f')} | "
            f"{_f(_med([r['fail_share'] for r in g]), '.3f')} | "
            f"{_f(_med(conv), '.1f')} ({len(conv)}/{len(g)}) | "
            f"{_f(_med([r['updates'] for r in g]), '.0f')} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
