"""The written diagnosis: diagnosis.json entries of findings and rejected candidates,
report.md and the replayable profile.yaml (figures: :mod:`.figures`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .effects import explanation, profile_section
from .locate import where_for


def finding_dict(c, loc: dict) -> dict:
    params = {k: v for k, v in c.params.items() if k not in ("eps", "nominal_sigma_m")}
    return {"effect": c.name, "parameters": params, "uncertainty": c.uncertainty,
            "where": getattr(c, "where", None) or where_for(c.name, loc),
            "heldout_gain_per_beam": c.gain_per_beam,
            "heldout_gain_per_fold": list(c.gains),
            "residual_rmse_before_m": c.rmse_before, "residual_rmse_after_m": c.rmse_after,
            "explained_share": c.explained_share,
            "explanation": explanation(c.name, c.params)}


def rejected_dict(c) -> dict:
    params = {k: v for k, v in c.params.items() if k != "eps"}
    return {"effect": c.name, "parameters": params, "heldout_gain_per_beam": c.gain_per_beam,
            "heldout_gain_per_fold": list(c.gains), "reason": c.reason}


def profile(findings: list, source: str) -> dict:
    eff = {}
    for f in findings:
        p = dict(f["parameters"])
        sec = profile_section(f["effect"], p, f["uncertainty"])
        if sec is not None:  # map findings (map_error) are not replayed
            eff[f["effect"]] = sec
    return {"note": f"effects found by mcl diagnose in {source}", "effects": eff}


def write_profile(doc: dict, path: Path) -> None:
    import yaml

    def plain(v):
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, (np.floating, float)):
            return float(v)
        if isinstance(v, np.integer):
            return int(v)
        return v

    path.write_text(yaml.safe_dump(plain(doc), sort_keys=False))


def markdown(doc: dict, figs: list[str]) -> str:
    lines = ["# Sim-vs-real diagnosis", "", f"Recording: `{doc['recording']}`  ",
             f"Map: `{doc['map']}`  ", f"Poses: {doc['poses_source']}  ",
             f"Scans: {doc['scans']}, beams per scan: {doc['beams_per_scan']}", ""]
    fb, fa = doc["fit"]["before"], doc["fit"]["after"]
    lines += ["## Fit", "", "| | before | after |", "|---|---|---|",
              f"| residual RMSE (m) | {fb['residual_rmse_m']:.4f} | {fa['residual_rmse_m']:.4f} |",
              f"| log-likelihood per beam | {fb['loglik_per_beam']:.4f} | "
              f"{fa['loglik_per_beam']:.4f} |", ""]
    lines += ["## Findings", ""]
    if not doc["findings"]:
        lines.append("Nothing significant is missing from the simulation.")
    for f in doc["findings"]:
        ps = ", ".join(f"{k} = {fmt_value(v)} ± {fmt_value(f['uncertainty'].get(k, float('nan')))}"
                       if k in f["uncertainty"] else f"{k} = {fmt_value(v)}"
                       for k, v in f["parameters"].items()
                       if k != "where")  # unmapped-object regions: see where / the figures
        lines += [f"### {f['effect']}", "", f["explanation"], "", f"- parameters: {ps}",
                  f"- held-out gain: {f['heldout_gain_per_beam']:.4f} nats/beam",
                  f"- residual RMSE {f['residual_rmse_before_m']:.4f} -> "
                  f"{f['residual_rmse_after_m']:.4f} m, explained share "
                  f"{f['explained_share']:.0%}", f"- where: {f['where'].get('look_at', '')}", ""]
    lines += ["## Rejected candidates", ""]
    for r in doc["rejected"]:
        lines.append(f"- {r['effect']}: {r['reason']}")
    lines += ["", "## Notes", ""] + [f"- {n}" for n in doc["notes"]] + [""]
    lines += ["## Figures", ""] + [f"![{n}]({n})" for n in figs] + [""]
    lines += [f"Replay: `mcl simulate SCENE --effects {doc['profile']}`", ""]
    return "\n".join(lines)


def fmt_value(v) -> str:
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.5g}"
    return str(v)
