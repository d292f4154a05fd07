"""`mcl diagnose` on the real logs with one injected effect, against the untouched logs.

    python benchmarks/bench_diagnosis_injected_bias.py [--bias-m 0.03] [--scans 800]
        [--logs fr079 intel] [--out benchmarks/results/diagnosis_injected_bias.json]

fr079 (ships) and intel (../shared) with their GMapping reference poses and the maps built
from them: each log as recorded (the control: real noise, people, clutter, the map's own
error) and with a range bias injected into every valid return (mcl.sim.inject
.inject_range_bias: z' = z + bias, everything else as recorded). A pass: the injected log's
first sensor/geometry finding is range_bias with its offset within TOL_M of the injected one
(and the injected minus the control's offset, if the control has one, as well), and the
control has no sensor/geometry finding. ``--scans``: the first N scans of each log (the
diagnosis fits on at most 300 scans anyway; fewer scans make it quicker).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.machine import cpu_model  # noqa: E402
from benchmarks.real_logs import REFERENCED_LOGS  # noqa: E402
from mcl.io import open_recording  # noqa: E402
from mcl.jobs.diagnose import diagnose  # noqa: E402
from mcl.sim.inject import InjectedRecording, inject_range_bias  # noqa: E402

LOGS = REFERENCED_LOGS
#: findings about the sensor or the geometry (not the map, not the world's clutter)
SENSOR_GEOMETRY = ("range_bias", "latency", "mount_offset", "motion_distortion", "noise",
                   "raydrop")
TOL_M = 0.01


def _params(p: dict) -> dict:
    """The scalar parameters and the offset interval of a finding's parameters."""
    return {k: v for k, v in p.items() if not isinstance(v, (list, dict))
            or k == "offset_interval_m"}


def _row(doc: dict, wall: float) -> dict:
    rb = next((r for r in doc["rejected"] if r["effect"] == "range_bias"), None)
    return {"wall_s": wall, "scans": doc["scans"],
            "findings": [{"effect": f["effect"], "parameters": _params(f["parameters"]),
                          "uncertainty": f["uncertainty"], "heldout_gain_per_beam":
                          f["heldout_gain_per_beam"]} for f in doc["findings"]],
            "rejected": {r["effect"]: r.get("reason", "") for r in doc["rejected"]},
            # a range bias taken back as the map's placement keeps its fit and interval
            "rejected_range_bias": _params(rb["parameters"]) if rb else None}


def _interval(res: dict) -> list | None:
    """The injected log's range offset interval (accepted or taken back)."""
    f = next((f for f in res["findings"] if f["effect"] == "range_bias"), None)
    p = f["parameters"] if f else res.get("rejected_range_bias") or {}
    return p.get("offset_interval_m")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--bias-m", type=float, default=0.03)
    ap.add_argument("--scans", type=int, default=800)
    ap.add_argument("--logs", nargs="+", default=list(LOGS))
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/diagnosis_injected_bias.json"))
    args = ap.parse_args()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="mcl_diag_inj_"))
    print(f"CPU: {cpu_model()}", flush=True)
    rows = {"cpu": cpu_model(), "bias_m": args.bias_m, "tolerance_m": TOL_M, "logs": {}}
    for name in args.logs:
        rec_path, omap, poses = LOGS[name]
        if not rec_path.exists():
            print(f"{name}: {rec_path} not found, skipped", flush=True)
            continue
        with open_recording(rec_path) as rec:
            frames = list(rec.frames())[: args.scans]
            control = InjectedRecording(frames, rec, f"first {len(frames)} scans")
        injected, truth = inject_range_bias(control, args.bias_m)
        res = {}
        for kind, r in (("control", control), ("injected", injected)):
            t0 = time.perf_counter()
            doc = diagnose(r, omap, tmp / name / kind, poses=poses)
            res[kind] = _row(doc, time.perf_counter() - t0)
            said = "; ".join(f"{f['effect']} " + json.dumps(
                {k: round(v, 4) for k, v in f["parameters"].items() if isinstance(v, float)})
                for f in res[kind]["findings"]) or "no finding"
            print(f"{name} {kind}: {said} ({res[kind]['wall_s']:.0f} s)", flush=True)
        sg = [f for f in res["injected"]["findings"] if f["effect"] in SENSOR_GEOMETRY]
        ctl_sg = [f for f in res["control"]["findings"] if f["effect"] in SENSOR_GEOMETRY]
        first = sg[0] if sg else None
        off = first["parameters"]["offset_m"] if first and first["effect"] == "range_bias" \
            else None
        res["pass"] = {
            "injected_first_is_range_bias": bool(first and first["effect"] == "range_bias"),
            "offset_error_m": None if off is None else off - args.bias_m,
            "offset_in_tolerance": off is not None and abs(off - args.bias_m) < TOL_M,
            "control_sensor_geometry_findings": [f["effect"] for f in ctl_sg]}
        iv = _interval(res["injected"])
        res["pass"]["injected_interval_m"] = iv
        res["pass"]["interval_covers_bias"] = bool(iv and iv[0] <= args.bias_m <= iv[1])
        res["truth"] = truth
        rows["logs"][name] = res
        print(f"{name}: {res['pass']}", flush=True)
    out.write_text(json.dumps(rows, indent=1, default=str))


if __name__ == "__main__":
    main()
