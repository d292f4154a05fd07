"""The written diagnosis against a simulator recording: the sentence naming each finding in
the simulator's terms, report.md, profile.yaml (what to add to the simulator) and the figure
of the held-out beam-by-beam comparison (:mod:`.against` computes them)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .effects import profile_section
from .report import fmt_value, write_profile


def _seg(s) -> str:
    return f"({s[0]:.2f}, {s[1]:.2f})-({s[2]:.2f}, {s[3]:.2f})"


def sentence(f: dict) -> str:
    """What the simulator leaves out (or adds), in plain words."""
    n, rel, p = f["effect"], f["relation"], f["parameters"]
    pr, ps = f.get("real", {}), f.get("simulator", {})
    if n == "noise":
        a, b = 1000 * pr["sigma_m"], 1000 * ps["sigma_m"]
        if rel == "simulator_only":
            return (f"Your simulator adds more range noise than the real sensor shows: its "
                    f"ranges spread {b:.1f} mm around the map, the real ones {a:.1f} mm "
                    f"(the map's own error is in both); lower its noise by about "
                    f"{abs(1000 * p.get('sigma_change_quadrature_m', 0.0)) if p else 0.0:.1f}"
                    f" mm in quadrature.")
        return (f"The real ranges are noisier than your simulator's: {a:.1f} mm around the "
                f"map against {b:.1f} mm; add about "
                f"{abs(1000 * p['sigma_change_quadrature_m']):.1f} mm of noise in quadrature.")
    if rel == "simulator_only":
        what = {"latency": "a scan latency", "mount_offset": "a mount offset",
                "range_bias": "a range bias", "motion_distortion": "motion distortion",
                "raydrop": "ray drops at grazing incidence", "mixed_pixels": "mixed pixels",
                "unmapped_objects": "objects the map lacks", "mirror": "mirror surfaces",
                "glass": "glass panes"}.get(n, n)
        extra = ""
        if n in ("mirror", "glass") and ps.get("segments"):
            extra = " at " + ", ".join(_seg(s) for s in ps["segments"])
        return (f"Your simulator renders {what}{extra} that the real recording does not show "
                f"({_params(ps)}): the real sensor lacks it; take it out of the simulator.")
    if n == "glass":
        segs, tr = p["segments"], p["transmission"]
        parts = [f"{_seg(s)}" for s in segs]
        t = ", ".join(f"{100 * v:.0f} %" for v in tr)
        return (f"Your simulator renders the glass pane(s) at {', '.join(parts)} as opaque; "
                f"the real sensor sees through them {t} of the time.")
    if n == "mirror":
        parts = [f"{_seg(s)}" for s in p["segments"]]
        return (f"Your simulator renders the surface(s) at {', '.join(parts)} as matte walls; "
                f"in the real world they are mirrors: beams hitting them return from what "
                f"they reflect, farther than the wall.")
    if n == "latency":
        d = 1000 * p["delay_s"]
        more = "" if rel == "missing" else (f" (the real scans {1000 * pr['delay_s']:.1f} ms, "
                                             f"your simulator's {1000 * ps['delay_s']:.1f} ms)")
        return (f"Your simulator stamps its scans {abs(d):.1f} ms "
                f"{'earlier' if d > 0 else 'later'} than the real scanner does{more}: the "
                f"real scans are measured {d:.1f} ms before their stamps (a timestamp "
                f"latency; it shows in turns).")
    if n == "mount_offset":
        return (f"The real laser sits {100 * p['x_m']:+.1f} cm / {100 * p['y_m']:+.1f} cm and "
                f"{math.degrees(p['yaw_rad']):+.2f} deg off the mount your simulator uses: "
                f"move the simulated lidar by that (an extrinsic calibration your simulator "
                f"leaves out).")
    if n == "range_bias":
        return (f"The real ranges read {p['scale']:.4f} x the range "
                f"{1000 * p['offset_m']:+.1f} mm relative to your simulator's: a range "
                f"calibration error (zero point and scale) your simulator leaves out.")
    if n == "raydrop":
        return (f"Your simulator returns every beam it casts; the real sensor loses beams "
                f"beyond about {p['incidence_deg']:.0f} deg of incidence (width "
                f"{p['width_deg']:.1f} deg): too little light comes back at grazing "
                f"incidence.")
    if n == "motion_distortion":
        sb = p.get("stamp_beam", "first")
        return (f"Your simulator takes each scan at one instant; the real scanner sweeps over "
                f"{1000 * p['scan_time_s']:.0f} ms (stamped at its {sb} beam) while the robot "
                f"moves, so in turns and on walls across the motion its beams land where the "
                f"robot was during the sweep (motion distortion).")
    if n == "mixed_pixels":
        return (f"Your simulator casts each beam as a thin ray; the real beam is "
                f"{1000 * p['beam_width_rad']:.1f} mrad wide and mixes foreground and "
                f"background at depth edges (mixed pixels).")
    if n == "unmapped_objects":
        return ("The real run has objects or people your simulator's world lacks "
                "(see where and the figures): add them, or short returns at that rate.")
    return f"{n}: {_params(p)}"


def _params(p: dict) -> str:
    out = []
    for k, v in p.items():
        if isinstance(v, (list, tuple)) and v and all(isinstance(x, (int, float)) for x in v):
            out.append(f"{k} = [{', '.join(fmt_value(float(x)) for x in v)}]")
        elif (isinstance(v, (list, tuple)) and v and all(isinstance(x, (list, tuple))
                                                         and len(x) == 4 for x in v)):
            out.append(f"{k} = {', '.join(_seg(x) for x in v)}")
        elif not isinstance(v, (list, tuple, dict)):
            out.append(f"{k} = {fmt_value(v)}")
    return ", ".join(out)


def profile(findings: list, source: str, sim: str) -> dict:
    """profile.yaml: the effects to add to (or take out of) the simulator, as ``mcl simulate
    --effects`` reads them."""
    eff = {}
    for f in findings:
        n = f["effect"]
        if f["relation"] == "simulator_only" and n != "noise":
            eff[n] = {"enabled": False, "note": f"your simulator has it, the real sensor "
                                                f"does not: take it out ({sentence(f)})"}
            continue
        p = dict(f["parameters"])
        if n == "noise":
            sec = {"sigma_m": float(p["sigma_m"]),
                   "note": f"real spread {1000 * p['sigma_m']:.1f} mm around the map; "
                           f"change your simulator's noise by "
                           f"{1000 * p['sigma_change_quadrature_m']:+.1f} mm in quadrature"}
        else:
            sec = profile_section(n, p, {k: v for k, v in f.get("uncertainty", {}).items()
                                         if not isinstance(v, (list, dict))})
            if f["relation"] == "differs":
                sec["note"] = ("add this to what your simulator does already "
                               "(difference of the two fits)")
        eff[n] = sec
    return {"note": f"what your simulator ({sim}) leaves out relative to {source}, found by "
                    f"mcl diagnose --sim", "effects": eff}


def markdown(doc: dict, figs: list) -> str:
    imp = doc["improvement"]
    lines = ["# Sim-vs-real diagnosis against your simulator's recording", "",
             f"Real recording: `{doc['recording']}`  ",
             f"Simulator recording: `{doc['sim_recording']}`  ",
             f"Map: `{doc['map']}`  ", f"Poses: {doc['poses_source']}; simulator: "
             f"{doc['sim_poses_source']}  ",
             f"Pairs: {doc['pairing']['pairs']} by {doc['pairing']['mode']} "
             f"({doc['pairing']['dropped']} real scans dropped beyond "
             f"{doc['pairing']['tolerance_m']:.2f} m / "
             f"{math.degrees(doc['pairing']['tolerance_rad']):.0f} deg; median pose gap "
             f"{1000 * doc['pairing']['gap_m_median']:.1f} mm)", ""]
    lines += ["## What your simulator leaves out", ""]
    if not doc["findings"]:
        lines.append("Nothing: the two recordings show the same effects against the map "
                     "(within their uncertainties).")
    for f in doc["findings"]:
        ps = ", ".join(f"{k} = {fmt_value(v)}" + (f" ± {fmt_value(f['uncertainty'][k])}"
                                             if k in f.get("uncertainty", {}) and not
                                             isinstance(f["uncertainty"][k], (list, dict))
                                             else "")
                       for k, v in f["parameters"].items() if not isinstance(v, (list, dict)))
        lines += [f"### {f['effect']} ({f['relation'].replace('_', ' ')})", "",
                  f["explanation"], ""]
        if ps:
            lines.append(f"- to add: {ps}")
        lines += [f"- real fit: {_params(f.get('real', {})) or 'none'}; your simulator's: "
                  f"{_params(f.get('simulator', {})) or 'none'}",
                  f"- held-out gain in the {f['fitted_in']} recording's own diagnosis: "
                  f"{f['heldout_gain_per_beam']:.4f} nats/beam", ""]
    lines += ["## Present in both (no finding)", ""]
    if not doc["matched"]:
        lines.append("- none")
    for m in doc["matched"]:
        lines.append(f"- {m['effect']}: real {_brief(m['real'])}, simulator "
                     f"{_brief(m['simulator'])}")
    b, a = imp["before"], imp["after"]
    sp = imp["spread"]
    lines += ["", "## The fit improves (held out, beam by beam against the real scans)", "",
              "| | your simulator | with the findings applied |", "|---|---|---|",
              f"| RMSE per beam (m, residuals under 0.5 m) | {b['residual_rmse_m']:.4f} | "
              f"{a['residual_rmse_m']:.4f} |",
              f"| RMSE per beam (m, all) | {b['residual_rmse_all_m']:.4f} | "
              f"{a['residual_rmse_all_m']:.4f} |",
              f"| log-likelihood per beam (nats) | {b['loglik_per_beam']:.4f} | "
              f"{a['loglik_per_beam']:.4f} |", "",
              f"{imp['compared_beams']} beams compared over {imp['folds']} held-out blocks; "
              f"{imp['left_out_geometry']} left out where the two poses see different "
              f"geometry. Pair residual spread {1000 * sp['pair_residual_sigma_before_m']:.1f}"
              f" -> {1000 * sp['pair_residual_sigma_after_m']:.1f} mm (noise is a "
              f"spread, not a shift: it does not move this comparison).", ""]
    if "predicted_by_simulator_m" in sp:
        lines += [f"Noise: the pair residual spreads "
                  f"{1000 * sp['pair_residual_sigma_before_m']:.1f}"
                  f" mm; your simulator's own noise predicts "
                  f"{1000 * sp['predicted_by_simulator_m']:.1f} mm, with the finding "
                  f"{1000 * sp['predicted_with_finding_m']:.1f} mm.", ""]
    lines += ["## Each recording against the map", "",
              "| | real | your simulator |", "|---|---|---|",
              f"| residual RMSE after its fit (m) | "
              f"{doc['fit_real']['after']['residual_rmse_m']:.4f} | "
              f"{doc['sim_fit']['after']['residual_rmse_m']:.4f} |",
              f"| spread sigma (m) | {doc['fit_real']['after']['sigma_m']:.4f} | "
              f"{doc['sim_fit']['after']['sigma_m']:.4f} |",
              f"| findings | {', '.join(f['effect'] for f in doc['real_findings']) or 'none'}"
              f" | {', '.join(f['effect'] for f in doc['sim_fit']['findings']) or 'none'} |",
              ""]
    lines += ["## Notes", ""] + [f"- {n}" for n in doc["notes"]] + [""]
    lines += ["## Figures", ""] + [f"![{n}]({n})" for n in figs] + [""]
    lines += [f"Add to your simulator: `{doc['profile']}` (replay in our simulator with "
              f"`mcl simulate SCENE --effects {doc['profile']}`)", ""]
    return "\n".join(lines)


def _brief(p) -> str:
    if isinstance(p, dict):
        return _params(p) or "(segments)" if p else "-"
    return str(p)


def improvement_figure(out: Path, plot: dict) -> list:
    """sim_fit.png: held-out per-beam residuals real - simulator before / after, and the
    per-scan RMSE along the run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rb, ra = plot["r_before"], plot["r_after"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    lim = 0.3
    bins = np.linspace(-lim, lim, 121)
    for r, lab in ((rb, "your simulator"), (ra, "with the findings")):
        v = r[np.isfinite(r)]
        ax[0].hist(np.clip(v, -lim, lim), bins=bins, histtype="step", lw=1.5,
                   label=f"{lab} (RMSE {np.sqrt(np.mean(v[np.abs(v) < 0.5] ** 2)):.3f} m)")
    ax[0].set_yscale("log")
    ax[0].set_xlabel("real - simulated range (m), held out, clipped at +-0.3 m")
    ax[0].set_ylabel("beams")
    ax[0].legend()
    sr = plot["scan_rmse"]
    if sr.size:
        t = plot["stamps"][sr[:, 0].astype(int)]
        t = t - t[0] if t.size else t
        ax[1].plot(t, sr[:, 1], ".", ms=3, label="your simulator")
        ax[1].plot(t, sr[:, 2], ".", ms=3, label="with the findings")
    ax[1].set_xlabel("time (s)")
    ax[1].set_ylabel("RMSE per scan (m)")
    ax[1].legend()
    fig.suptitle("Real scans against your simulator's, held out")
    fig.tight_layout()
    fig.savefig(out / "sim_fit.png", dpi=110)
    plt.close(fig)
    return ["sim_fit.png"]


__all__ = ["sentence", "profile", "markdown", "improvement_figure", "write_profile"]
