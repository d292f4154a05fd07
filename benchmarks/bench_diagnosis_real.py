"""`mcl diagnose` on the real recordings: what it finds, how long it takes.

    python benchmarks/bench_diagnosis_real.py [--out benchmarks/results/diagnosis_real.json]

fr079 (ships) and intel (../shared) with their GMapping reference poses and the shipped maps;
the quickmcl lab bag (../shared) without poses (the diagnosis localizes it itself and iterates
with the fitted effects). Writes the JSON (findings with parameters, uncertainties, held-out
gains; rejected effects; fit before/after; wall time), a markdown summary (diagnosis_real.md)
and copies each run's mismatch map and residual image next to them.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.real_logs import REAL_LOGS  # noqa: E402
from mcl.jobs.diagnose import diagnose  # noqa: E402

RUNS = REAL_LOGS
FIGURES = ("mismatch_map.png", "residual_image.png")


def _short(v):
    if isinstance(v, float):
        return round(v, 5)
    if isinstance(v, dict):
        return {k: _short(x) for k, x in v.items() if k != "where"}
    if isinstance(v, list) and len(v) > 6:
        return f"[{len(v)} items]"
    return v


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/diagnosis_real.json"))
    args = ap.parse_args()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="mcl_diag_real_"))
    rows = {}
    for name, (rec, omap, poses) in RUNS.items():
        if not rec.exists():
            continue
        t0 = time.perf_counter()
        doc = diagnose(rec, omap, tmp / name, poses=poses)
        wall = time.perf_counter() - t0
        rows[name] = {
            "recording": rec.name, "poses": poses.name if poses else None, "wall_s": wall,
            "findings": [{k: _short(f[k]) for k in ("effect", "parameters", "uncertainty",
                                                     "heldout_gain_per_beam",
                                                     "residual_rmse_before_m",
                                                     "residual_rmse_after_m", "explanation")}
                         for f in doc["findings"]],
            "rejected": [{"effect": r["effect"], "reason": r.get("reason", "")}
                         for r in doc["rejected"]],
            "fit": {k: {kk: _short(vv) for kk, vv in doc["fit"][k].items() if kk != "effects"}
                    for k in ("before", "after")},
            "notes": doc.get("notes", []),
        }
        for fig in FIGURES:
            if (tmp / name / fig).exists():
                shutil.copy(tmp / name / fig, out.with_name(f"diagnosis_{name}_{fig}"))
        print(f"{name}: {', '.join(f['effect'] for f in doc['findings']) or 'no finding'} "
              f"({wall:.0f} s)", flush=True)
    out.write_text(json.dumps(rows, indent=1))
    lines = ["# `mcl diagnose` on the real recordings", ""]
    for name, r in rows.items():
        lines += [f"## {name} ({r['recording']}, poses: {r['poses'] or 'localized itself'}, "
                  f"{r['wall_s']:.0f} s)", "",
                  "| effect | parameters | held-out gain nats/beam | residual RMSE before -> "
                  "after m |", "|---|---|---|---|"]
        for f in r["findings"]:
            lines.append(f"| {f['effect']} | {json.dumps(f['parameters'])} | "
                         f"{f['heldout_gain_per_beam']:.4f} | {f['residual_rmse_before_m']:.4f}"
                         f" -> {f['residual_rmse_after_m']:.4f} |")
        lines += ["", "Rejected: " + ", ".join(x["effect"] for x in r["rejected"]), ""]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
