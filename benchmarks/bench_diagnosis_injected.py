"""`mcl diagnose` on real recordings with one injected effect, and on the untouched logs.

    python benchmarks/bench_diagnosis_injected.py [--logs fr079 intel] [--cases control yaw mirror]

fr079 (ships) and intel (../shared) with their GMapping reference poses (intel's are 3.4 s
apart: the scans between them get poses along the odometry, mcl.diagnosis.poses) and the
shipped maps. Cases (mcl.sim.inject, everything else as recorded):

- ``control``: the log as recorded (``linear``: the same with the poses between sparse
  references interpolated straight, as before mcl.diagnosis.poses);
- ``yaw``: the laser rotated by 0.02 rad against its declared mount (inject_yaw_offset);
  expected: a ``mount_offset`` finding with yaw 0.02 rad (within 0.003 of it, after the
  control's own yaw is taken off), the control without a yaw of that size;
- ``mirror``: a 3.5 m stretch of the mapped wall the log's beams return from most (RANSAC
  line through the real end points, the densest 3.5 m of it) made a mirror (inject_mirror,
  the beams re-ranged through the map); expected: a ``mirror`` finding with its endpoints
  within 0.1 m (the specular tests' tolerance), the control without one.

Writes benchmarks/results/diagnosis_injected.json and .md (findings, parameters, held-out
gains, the checks) and prints the CPU model.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.machine import cpu_model  # noqa: E402
from benchmarks.real_logs import REFERENCED_LOGS  # noqa: E402
from mcl.config import Config  # noqa: E402
from mcl.diagnosis.poses import scan_poses  # noqa: E402
from mcl.io import open_recording  # noqa: E402
from mcl.io.poses import read_poses  # noqa: E402
from mcl.jobs.diagnose import diagnose  # noqa: E402
from mcl.maps import load_map  # noqa: E402
from mcl.sim.inject import InjectedRecording, inject_mirror, inject_yaw_offset  # noqa: E402
from mcl.trajectory import Trajectory  # noqa: E402

LOGS = REFERENCED_LOGS
YAW = 0.02
MIRROR_M = 3.5
YAW_TOL = 0.003  # issue 15's mount tolerance (0.019 rad for 0.02 counted as found)
SEG_TOL = 0.1


def git_commit() -> str:
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                              capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def frame_poses(frames, rec, poses_path) -> Trajectory:
    """Base poses at every frame's scan stamp (the reference along the odometry)."""
    m = rec.laser_mount
    ref = read_poses(poses_path, m)
    st = np.array([f.scan.stamp for f in frames])
    od = np.array([(f.odom.x, f.odom.y, f.odom.yaw) if f.odom is not None else (np.nan,) * 3
                   for f in frames])
    keep = np.concatenate([[True], np.diff(st) > 0])
    t, p, _ = scan_poses(ref.stamps, ref.poses, st[keep], od[keep], "auto")
    return Trajectory(t, p)


def mirror_segment(frames, traj: Trajectory, rec, length: float = MIRROR_M) -> tuple:
    """The densest ``length`` m of the straight wall most real end points lie on."""
    from mcl.diagnosis.specular.propose import ransac

    m = rec.laser_mount
    idx = np.arange(0, len(frames), max(1, len(frames) // 600))
    pts, scans = [], []
    for k in idx:
        f = frames[k]
        p = traj.interpolate(np.array([f.scan.stamp])).reshape(3)
        if not np.isfinite(p).all():
            continue
        z = np.asarray(f.scan.ranges, float)
        ok = np.isfinite(z) & (z > f.scan.range_min) & (z < min(f.scan.range_max, 8.0))
        c, s = math.cos(p[2]), math.sin(p[2])
        ox, oy = p[0] + c * m.x - s * m.y, p[1] + s * m.x + c * m.y
        a = p[2] + m.yaw + f.scan.bearings()[ok]
        pts.append(np.column_stack([ox + z[ok] * np.cos(a), oy + z[ok] * np.sin(a)]))
        scans.append(np.full(ok.sum(), k))
    pts, scans = np.vstack(pts), np.concatenate(scans)
    runs = ransac(pts, scans, 0.04, np.random.default_rng(0), max_segments=3)
    runs = [r for r in runs if math.dist(r["p1"], r["p2"]) >= length]
    if not runs:
        raise SystemExit("no straight wall of the mirror's length")
    r = max(runs, key=lambda r: r["n_beams"])
    a, b = np.asarray(r["p1"]), np.asarray(r["p2"])
    u = (b - a) / np.linalg.norm(b - a)
    s = np.sort((pts[r["members"]] - a) @ u)
    # the window of the mirror's length holding the most end points
    hi = np.searchsorted(s, s + length)
    j = int(np.argmax(hi - np.arange(s.size)))
    lo_s = min(s[j], float(np.linalg.norm(b - a)) - length)
    p1, p2 = a + lo_s * u, a + (lo_s + length) * u
    return (float(p1[0]), float(p1[1]), float(p2[0]), float(p2[1]))


def endpoint_error(seg, truth) -> float:
    a, b = np.reshape(seg, (2, 2)), np.reshape(truth, (2, 2))
    return float(min(np.hypot(*(a - b).T).max(), np.hypot(*(a[::-1] - b).T).max()))


def summary(doc: dict) -> list:
    out = []
    for f in doc["findings"]:
        p = {k: v for k, v in f["parameters"].items() if k != "where"}
        out.append({"effect": f["effect"], "parameters": p, "uncertainty": {
            k: v for k, v in f.get("uncertainty", {}).items() if k != "where"},
            "heldout_gain_per_beam": f["heldout_gain_per_beam"]})
    return out


def write_markdown(rows: dict, out: Path) -> None:
    """The table of ``rows`` (JSON rows of this benchmark) next to ``out`` (.md)."""
    lines = ["# `mcl diagnose` on real logs with one injected effect", "",
             f"CPU: {cpu_model()}", "",
             "| log / case | findings (held-out gain nats/beam) | check | pass |",
             "|---|---|---|---|"]
    for key, r in rows.items():
        fl = "; ".join(f"{f['effect']} {json.dumps(f['parameters'], default=float)[:160]} "
                       f"({f['heldout_gain_per_beam']:.3f})" for f in r["findings"])
        chk = {k: v for k, v in r.items() if k.endswith(("_m", "_rad"))}
        lines.append(f"| {key} | {fl or 'none'} | {json.dumps(chk, default=float)} | "
                     f"{r['pass']} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")



def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--logs", nargs="+", default=list(LOGS))
    ap.add_argument("--cases", nargs="+", default=["control", "yaw", "mirror"])
    ap.add_argument("--scans", type=int, default=1500,
                    help="the first N scans of each log (0: all)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/diagnosis_injected.json"))
    args = ap.parse_args()
    print(f"CPU: {cpu_model()}", flush=True)
    out = Path(args.out)
    rows = json.loads(out.read_text()) if out.exists() else {}
    tmp = Path(tempfile.mkdtemp(prefix="mcl_diag_inj_"))
    for name in args.logs:
        rec_path, map_path, poses_path = LOGS[name]
        if not rec_path.exists():
            print(f"{name}: {rec_path} missing, skipped")
            continue
        src = open_recording(rec_path, Config().recording)
        with src:
            frames = list(src.frames())
        if args.scans:
            frames = frames[:args.scans]
        like = InjectedRecording(frames, src)
        traj = frame_poses(frames, src, poses_path)
        omap = load_map(map_path)
        for case in args.cases:
            truth: dict = {}
            if case in ("control", "linear"):
                rec = like
            elif case == "yaw":
                rec, _ = inject_yaw_offset(like, YAW)
                truth = {"yaw_rad": YAW}
            else:
                seg = mirror_segment(frames, traj, src)
                rec, mt = inject_mirror(like, omap, traj, seg)
                truth = {"segment": list(seg), **{k: v for k, v in mt.as_dict().items()
                                                   if k != "mirrors"}}
            t0 = time.perf_counter()
            doc = diagnose(rec, map_path, tmp / f"{name}_{case}", poses=poses_path,
                           pose_interpolation="linear" if case == "linear" else "auto")
            wall = time.perf_counter() - t0
            fs = {f["effect"]: f for f in doc["findings"]}
            mo = fs.get("mount_offset", {}).get("parameters", {})
            row = {"wall_s": wall, "scans": doc["scans"], "truth": truth, "findings": summary(doc),
                   "rejected": {r["effect"]: r.get("reason", "") for r in doc["rejected"]},
                   "rejected_mount_offset": next(
                       ({k: v for k, v in r["parameters"].items() if k != "where"}
                        for r in doc["rejected"] if r["effect"] == "mount_offset"), None),
                   "code": git_commit(),
                   "notes": [n for n in doc["notes"] if "reference poses" in n]}
            if case == "mirror":
                segs = fs.get("mirror", {}).get("parameters", {}).get("segments", [])
                errs = [endpoint_error(s, truth["segment"]) for s in segs]
                row["mirror_endpoint_error_m"] = min(errs) if errs else None
                row["pass"] = bool(errs and min(errs) <= SEG_TOL)
            elif case == "yaw":
                ctl = rows.get(f"{name}_control", {})
                base = next((f["parameters"].get("yaw_rad", 0.0) for f in ctl.get(
                    "findings", []) if f["effect"] == "mount_offset"), 0.0)
                got = mo.get("yaw_rad")
                row["yaw_found_rad"] = got
                row["yaw_less_control_rad"] = None if got is None else got - base
                row["pass"] = bool(got is not None and abs(got - base - YAW) <= YAW_TOL)
            else:
                row["pass"] = ("mirror" not in fs and abs(mo.get("yaw_rad", 0.0)) < YAW / 2)
            rows[f"{name}_{case}"] = row
            print(f"{name} {case}: {', '.join(f['effect'] for f in doc['findings'])} "
                  f"({wall:.0f} s) pass={row['pass']} "
                  f"{json.dumps({k: v for k, v in row.items() if k.endswith(('_m', '_rad'))})}",
                  flush=True)
            out.write_text(json.dumps(rows, indent=1, default=float))
    write_markdown(rows, out)

if __name__ == "__main__":
    main()
