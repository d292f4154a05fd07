"""Is it lost? Kidnap and false-alarm benchmark of the health assessment, with DEFAULT options.

    python benchmarks/bench_health.py [--out benchmarks/results/health.md] [--quick]
        [--seed 20261219] [--holdout-seed 7] [--fresh-seed 424242] [--only SOURCE,...]

Recordings: every simulated scene in configs/scenes (rendered with mcl.jobs.simulate and read
back through the readers), demo_office with people walking about (an effects profile laid over
the scene: a crowd along the corridor plus short readings), and the real logs fr079
(data/radish, GMapping reference poses), intel (../shared/data/radish, sparse reference
poses) and the quickmcl lab bag (../shared/data/quickmcl_lab; no ground truth: our own
converged run of the unspliced bag stands in for it, said so in the table).

Normal runs: each whole recording, tracked from its first true pose (lab: global), default
options: lost share, the longest ``lost`` stretch while the true error is under 0.5 m (false
lost), the update time with and without the health assessment's own share.

Kidnaps (mcl.kidnap.splice): at t_k the recording switches to the scans and motion of another
part of the route (3-20 m from where the robot is; stamps shifted, odometry continuous, ground
truth following the body); per source some random jumps and one to a look-alike place (the
frame whose scan is most like the scan before the kidnap, at least 3 m away). Each trial tracks
from the true pose 10 s before t_k to 25 s after. Scores: time to ``lost``, time until the
error is under 0.3 m and stays there 3 s. Two sets of trials: those drawn with ``--seed``
(the ones the health assessment was studied on) and a hold-out set drawn with
``--holdout-seed`` (other kidnap frames and places, never looked at while developing the
first design; its misses were studied in the next session) and a fresh hold-out set drawn
with ``--fresh-seed`` (never run before the final measurement of that session), reported
apart and together, with a per-trial table. Detected: ``lost`` within 2 s of the kidnap.
A trial where the filter was back under 0.3 m (held 3 s) from a moment within 2 s of the
kidnap, before any ``lost`` (it found the true pose by itself: flagging lost then would be
wrong), is counted apart as *recovered by itself*, never as detected.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from machine import cpu_model  # noqa: E402  (benchmarks/machine.py)

from mcl.config import Config  # noqa: E402
from mcl.io import open_recording  # noqa: E402
from mcl.io.poses import read_poses  # noqa: E402
from mcl.io.tum import read_tum  # noqa: E402
from mcl.jobs.localize import make_stage  # noqa: E402
from mcl.jobs.simulate import simulate  # noqa: E402
from mcl.kidnap import kidnap_metrics, splice  # noqa: E402
from mcl.localizer import Localizer  # noqa: E402
from mcl.maps import load_map  # noqa: E402
from mcl.types import Pose2D  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
SCENES = sorted((ROOT / "configs" / "scenes").glob("*.yaml"))
# A crowd in the demo office's corridor (not in the map) and 5 % short readings.
PEOPLE = {"unmapped_objects": {
    "short_weight": 0.05, "short_rate": 0.5, "persistent": False,
    "people": [{"path": [[3.0, 9.0], [27.0, 9.0]], "radius": 0.25, "speed": 0.9},
               {"path": [[26.0, 10.0], [4.0, 10.0]], "radius": 0.25, "speed": 1.1},
               {"path": [[8.0, 9.6], [20.0, 9.6]], "radius": 0.3, "speed": 0.6},
               {"path": [[12.0, 8.8], [12.0, 10.4]], "radius": 0.25, "speed": 0.5},
               {"path": [[15.0, 10.3], [25.0, 8.9]], "radius": 0.25, "speed": 0.8},
               {"position": [6.0, 10.2], "radius": 0.3},
               {"position": [18.5, 8.7], "radius": 0.3}],
    "where": [[11.0, 13.0, 0.4], [22.5, 5.5, 0.4], [4.0, 3.0, 0.5]], "wander_m": 1.0,
    "speed": 0.6}}


class Source:
    """One recording in memory: frames, the true base pose per frame (NaN where unknown),
    the map, the mount."""

    def __init__(self, name, rec_path, map_path, truth, kind, init="pose", truth_note=""):
        self.name, self.kind, self.init, self.truth_note = name, kind, init, truth_note
        with open_recording(rec_path) as rec:
            self.frames = list(rec.frames())
            self.mount = rec.laser_mount
        self.stamps = np.array([f.scan.stamp for f in self.frames])
        self.omap = load_map(map_path)
        self.truth = truth(self) if callable(truth) else truth


def _match(stamps: np.ndarray, ref, max_dt: float = 0.02) -> np.ndarray:
    out = np.full((len(stamps), 3), np.nan)
    i = np.clip(np.searchsorted(ref.stamps, stamps), 1, len(ref.stamps) - 1)
    for cand in (i - 1, i):
        ok = np.abs(ref.stamps[cand] - stamps) <= max_dt
        out[ok] = ref.poses[cand[ok]]
    return out


def run_track(src: Source, frames, truth, a: int, b: int, cfg: Config, init="pose"):
    """Localize frames[a:b] (from the true pose at a, or global); per frame the stamp,
    status, fit, translation error and timings."""
    loc = Localizer(src.omap, cfg, src.mount, make_stage(cfg, True))
    if init == "pose":
        loc.set_pose(Pose2D(*truth[a]))
    else:
        loc.start_global()
    rows = []
    for i in range(a, b):
        f = frames[i]
        est = loc.update(f.odom, f.scan)
        h = est.health
        t = truth[i]
        err = (math.hypot(est.pose.x - t[0], est.pose.y - t[1]) if np.isfinite(t[:2]).all()
               else math.nan)
        rows.append((f.scan.stamp, h.status, h.fit, err, est.updated,
                     est.timing_ms.get("health", 0.0), est.timing_ms.get("total", 0.0),
                     (est.pose.x, est.pose.y, est.pose.yaw)))
    return rows, loc


def false_lost(rows, bound=0.5) -> tuple[float, float]:
    """(longest lost stretch (s) while the error is under bound, lost share)."""
    longest, start = 0.0, None
    for t, s, _, e, *_ in rows:
        if s == "lost" and (not math.isfinite(e) or e < bound):
            start = t if start is None else start
            longest = max(longest, t - start)
        else:
            start = None
    return longest, sum(r[1] == "lost" for r in rows) / max(len(rows), 1)


def normal_run(src: Source, cfg: Config) -> dict:
    t0 = time.perf_counter()
    a = 0
    if src.init == "pose":
        a = int(np.flatnonzero(np.isfinite(src.truth[:, 0]))[0])
    rows, loc = run_track(src, src.frames, src.truth, a, len(src.frames), cfg, src.init)
    wall = time.perf_counter() - t0
    fl, share = false_lost(rows)
    upd = [r for r in rows if r[4]]
    tot = np.array([r[6] for r in upd])
    hel = np.array([r[5] for r in upd])
    err = np.array([r[3] for r in rows])
    probe_ms = [r[5] for r in upd if r[5] > 1.0]
    return {"source": src.name, "kind": src.kind, "frames": len(rows), "lost_share": share,
            "uncertain_share": sum(r[1] == "uncertain" for r in rows) / len(rows),
            "false_lost_s": fl, "probes": loc.health.n_probes,
            "ate_m": float(np.sqrt(np.nanmean(err ** 2))) if np.isfinite(err).any() else None,
            "err_max_m": float(np.nanmax(err)) if np.isfinite(err).any() else None,
            "update_ms_median": float(np.median(tot)),
            "health_ms_median": float(np.median(hel)),
            "update_without_health_ms_median": float(np.median(tot - hel)),
            "probe_ms_median": float(np.median(probe_ms)) if probe_ms else None,
            "wall_s": wall, "truth_note": src.truth_note,
            "_rows": rows}


def lookalike(src: Source, k: int, min_d: float = 3.0, margin_s: float = 25.0) -> int | None:
    """The frame (at least min_d m from the pose before k, margin_s before the end) whose scan
    is most like the scan at k - 1 (median |range difference| over beams valid in both)."""
    r0 = src.frames[k - 1].scan.ranges
    p0 = src.truth[k - 1]
    best, best_j = math.inf, None
    t_end = src.stamps[-1] - margin_s
    for j in range(1, len(src.frames)):
        if src.stamps[j] > t_end or not np.isfinite(src.truth[j, 0]):
            continue
        if math.hypot(*(src.truth[j, :2] - p0[:2])) < min_d:
            continue
        r = src.frames[j].scan.ranges
        if r.shape != r0.shape:
            continue
        ok = np.isfinite(r) & np.isfinite(r0) & (r > 0.05) & (r0 > 0.05)
        if ok.sum() < 20:
            continue
        d = float(np.median(np.abs(r[ok] - r0[ok])))
        if d < best:
            best, best_j = d, j
    return best_j


def pick_trials(src: Source, n: int, rng, pre_s=10.0, post_s=25.0) -> list[tuple[int, int, str]]:
    st, T = src.stamps, src.truth
    ok_k = np.flatnonzero((st >= st[0] + pre_s + 2.0) & (st <= st[-1] - post_s)
                          & np.isfinite(T[:, 0]))
    ok_j = np.flatnonzero((st <= st[-1] - post_s) & (st >= st[0] + 1.0) & np.isfinite(T[:, 0]))
    out = []
    tries = 0
    while len(out) < n and tries < 5000 and len(ok_k) and len(ok_j):
        tries += 1
        k = int(rng.choice(ok_k))
        j = int(rng.choice(ok_j))
        if not np.isfinite(T[k - 1, 0]):
            continue
        d = math.hypot(*(T[j, :2] - T[k - 1, :2]))
        if 3.0 <= d <= 20.0 and abs(st[j] - st[k]) > 5.0:
            out.append((k, j, "random"))
    if len(ok_k):
        k = int(ok_k[len(ok_k) // 2])
        if np.isfinite(T[k - 1, 0]):
            j = lookalike(src, k)
            if j is not None:
                out.append((k, j, "look-alike"))
    return out


def kidnap_trial(src: Source, k: int, j: int, cfg: Config, pre_s=10.0, post_s=25.0) -> dict:
    frames, truth, tk = splice(src.frames, src.truth, k, j)
    st = np.array([f.scan.stamp for f in frames])
    a = int(np.searchsorted(st, tk - pre_s))
    while a < k and not np.isfinite(truth[a, 0]):
        a += 1
    b = int(min(len(frames), np.searchsorted(st, tk + post_s)))
    rows, _ = run_track(src, frames, truth, a, b, cfg, "pose")
    m = kidnap_metrics([r[0] for r in rows], [r[1] for r in rows], [r[3] for r in rows], tk)
    m.update(jump_m=float(math.hypot(*(src.truth[j, :2] - src.truth[k - 1, :2]))),
             source=src.name, kind=src.kind, k=k, j=j, t_kidnap=tk, _rows=rows)
    return m


def self_recovered(t: dict) -> bool:
    """The filter was back (error < 0.3 m held 3 s) from within 2 s of the kidnap, before any
    lost: nothing to detect."""
    tl, tr = t["time_to_lost_s"], t["time_to_recover_s"]
    return tr is not None and tr <= 2.0 and (tl is None or tl > tr)


def _med(v):
    v = [x for x in v if x is not None]
    return float(np.median(v)) if v else None


def _max(v):
    v = [x for x in v if x is not None]
    return max(v) if v else None


def _fmt(v, spec=".2f", none="-"):
    return none if v is None else format(v, spec)


def figure(trial: dict, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = trial["_rows"]
    t0 = rows[0][0]
    t = np.array([r[0] for r in rows]) - t0
    err = np.array([r[3] for r in rows])
    fit = np.array([r[2] for r in rows])
    status = [r[1] for r in rows]
    fig = Figure(figsize=(8.0, 4.6), dpi=150, layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1.3])
    ax.plot(t, np.maximum(err, 3e-3), color="tab:blue", lw=1.2,
            label="error vs ground truth [m]")
    ax.axhline(0.3, color="0.4", ls="--", lw=0.8, label="0.3 m")
    tk = trial["t_kidnap"] - t0
    for a in (ax, ax2):
        a.axvline(tk, color="k", lw=1.0, ls=":")
    ax.set_yscale("log")
    ax.set_ylim(3e-3, 60.0)
    ax.text(tk, 25.0, " kidnap", fontsize="small", va="top")
    ax.set_ylabel("translation error [m]")
    ax.legend(loc="center right", fontsize="small")
    colours = {"ok": "tab:green", "uncertain": "tab:orange", "lost": "tab:red"}
    level = {"ok": 2, "uncertain": 1, "lost": 0}
    for name, c in colours.items():
        sel = np.array([s == name for s in status])
        ax2.scatter(t[sel], np.full(sel.sum(), level[name]), s=6, color=c, label=name)
    ax2.plot(t, fit * 2.0, color="0.3", lw=0.8, label="fit (x2)")
    ax2.set_yticks([0, 1, 2], ["lost", "uncertain", "ok"])
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="lower right", fontsize="x-small", ncols=4)
    fig.suptitle(f"{trial['source']}: kidnapped {trial['jump_m']:.1f} m, default options "
                 f"(lost after {_fmt(trial['time_to_lost_s'], '.1f')} s, error < 0.3 m held "
                 f"3 s from {_fmt(trial['time_to_recover_s'], '.1f')} s)", fontsize="medium")
    fig.savefig(path, dpi=150, format="png")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/health.md"))
    ap.add_argument("--quick", action="store_true", help="fewer sources and trials")
    ap.add_argument("--trials", type=int, default=3, help="random kidnaps per source")
    ap.add_argument("--seed", type=int, default=20261219,
                    help="seed of the development trials")
    ap.add_argument("--holdout-seed", type=int, default=7,
                    help="seed of the hold-out trials (negative: none)")
    ap.add_argument("--fresh-seed", type=int, default=424242,
                    help="seed of the fresh hold-out trials (negative: none)")
    ap.add_argument("--only", default="", help="comma-separated sources (development aid)")
    args = ap.parse_args()
    t_all = time.perf_counter()
    cfg = Config()
    only = {x for x in args.only.split(",") if x}
    tmp = Path(tempfile.mkdtemp(prefix="mcl_health_"))
    print(f"CPU: {cpu_model()} ({platform.python_version()})", flush=True)

    sources: list[Source] = []

    def sim(name, scene, effects=None):
        out = tmp / name
        info = simulate(scene, out, effects=effects)
        tr = read_tum(out / "truth.tum")
        return Source(name, info["recording"], info["map"],
                      lambda s: _match(s.stamps, tr), "sim")

    scenes = SCENES if not args.quick else [p for p in SCENES if p.stem == "demo_office"]
    if only:
        scenes = [p for p in scenes if p.stem in only or p.stem == "demo_office"
                  and "demo_office+people" in only]
    for p in scenes:
        sources.append(sim(p.stem, p))
        print(f"simulated {p.stem}", flush=True)
    if not only or "demo_office+people" in only:
        sources.append(sim("demo_office+people", ROOT / "configs/scenes/demo_office.yaml",
                           {"effects": PEOPLE}))
    fr = ROOT / "data/radish"
    ref079 = fr / "fr079_reference_poses.txt"
    if not only or "fr079" in only:
        sources.append(Source("fr079", fr / "fr079.clf.bz2", ROOT / "maps/fr079.yaml",
                              lambda s: _match(s.stamps, read_poses(ref079, s.mount)), "real"))
    intel = SHARED / "radish/intel.clf.bz2"
    if intel.exists() and not args.quick and (not only or "intel" in only):
        refi = SHARED / "radish/intel_reference_poses.txt"
        sources.append(Source("intel", intel, ROOT / "maps/intel.yaml",
                              lambda s: _match(s.stamps, read_poses(refi, s.mount)), "real",
                              truth_note="reference every ~3 s"))
    lab = SHARED / "quickmcl_lab/test_drive.bag"
    lab_src = None
    if lab.exists() and (not only or "lab" in only):
        lab_src = Source("lab", lab, SHARED / "quickmcl_lab/lab.yaml",
                         np.full((0, 3), np.nan), "real", init="global",
                         truth_note="no ground truth: our converged run stands in")
        lab_src.truth = np.full((len(lab_src.frames), 3), np.nan)
        sources.append(lab_src)

    normals = []
    for src in sources:
        r = normal_run(src, cfg)
        if src is lab_src:  # pseudo ground truth: our own run where it said ok
            rows = r["_rows"]
            first_ok = next((i for i, x in enumerate(rows) if x[1] == "ok"), None)
            if first_ok is not None:
                for i in range(first_ok, len(rows)):
                    if rows[i][1] == "ok":
                        src.truth[i] = rows[i][7]
            src.init = "pose"
        normals.append(r)
        print(f"normal {src.name}: lost {r['lost_share']:.2%}, false lost {r['false_lost_s']:.1f}"
              f" s, update {r['update_ms_median']:.3f} ms (health {r['health_ms_median']:.3f})",
              flush=True)

    trials = []
    kidnap_sources = [s for s in sources if s.name in (
        "demo_office", "demo_office+people", "glass_office", "mirror_office", "control",
        "corridor_mirror", "hall_side_mirror", "corner_mirror", "fr079", "intel", "lab")]
    sets = [("development", args.seed)]
    if args.holdout_seed >= 0:
        sets.append(("hold-out", args.holdout_seed))
    if args.fresh_seed >= 0:
        sets.append(("fresh hold-out", args.fresh_seed))
    for set_name, seed in sets:
        rng = np.random.default_rng(seed)
        for src in kidnap_sources:
            n = args.trials if not args.quick else 2
            if src.name in ("demo_office", "fr079"):
                n += 2
            for k, j, how in pick_trials(src, n, rng):
                if set_name != "development" and how == "look-alike":
                    continue  # the same frame pair as in the development set
                m = kidnap_trial(src, k, j, cfg)
                m["how"], m["set"] = how, set_name
                trials.append(m)
                print(f"kidnap [{set_name}] {src.name} {how} {m['jump_m']:.1f} m: lost after "
                      f"{_fmt(m['time_to_lost_s'], '.1f')} s, recovered after "
                      f"{_fmt(m['time_to_recover_s'], '.1f')} s", flush=True)

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig_trial = next((t for t in trials if t["source"] == "fr079" and t["how"] == "random"
                      and t["time_to_recover_s"] is not None), None) or (
        trials[0] if trials else None)
    if fig_trial is not None:
        figure(fig_trial, out.with_name("health_kidnap.png"))
    wall = time.perf_counter() - t_all
    lines = ["# Is it lost? Kidnap and false-alarm benchmark (default options)", "",
             f"`python benchmarks/bench_health.py` on {cpu_model()}, {wall / 60:.1f} min; "
             f"{len(trials)} kidnap trials.", "",
             "## Kidnaps", "",
             "| source | kind | jump | trials | lost <= 2 s | time to lost (median, max) | "
             "recovered <= 10 s | time to recover (median, max) | false lost before |",
             "|---|---|---|---|---|---|---|---|---|"]
    groups: dict = {}
    for t in trials:  # both sets together here; apart below
        groups.setdefault((t["source"], t["how"]), []).append(t)
    for (name, how), ts in groups.items():
        tl = [t["time_to_lost_s"] for t in ts]
        tr = [t["time_to_recover_s"] for t in ts]
        jumps = [t["jump_m"] for t in ts]
        lines.append(
            f"| {name} | {how} | {min(jumps):.1f}-{max(jumps):.1f} m | {len(ts)} | "
            f"{sum(x is not None and x <= 2.0 for x in tl)}/{len(ts)} | "
            f"{_fmt(_med(tl), '.1f')}, {_fmt(_max(tl), '.1f')} s | "
            f"{sum(x is not None and x <= 10.0 for x in tr)}/{len(ts)} | "
            f"{_fmt(_med(tr), '.1f')}, {_fmt(_max(tr), '.1f')} s | "
            f"{max(t['false_lost_s'] for t in ts):.1f} s |")
    lines.append("")
    for label, ts in [(f"{name} set ({sum(t['set'] == name for t in trials)} trials)",
                       [t for t in trials if t["set"] == name]) for name, _ in sets] + [
            (f"All {len(trials)} trials", trials)]:
        tl = [t["time_to_lost_s"] for t in ts]
        tr = [t["time_to_recover_s"] for t in ts]
        lines += [f"{label}: lost within 2 s in "
                  f"{sum(x is not None and x <= 2.0 for x in tl)}, recovered by itself "
                  f"before any lost in {sum(self_recovered(t) for t in ts)}, never lost in "
                  f"{sum(x is None for x in tl)}; time to lost median "
                  f"{_fmt(_med(tl), '.1f')} s, max {_fmt(_max(tl), '.1f')} s; "
                  f"recovered (< 0.3 m held 3 s) within 10 s in "
                  f"{sum(x is not None and x <= 10.0 for x in tr)}, never in "
                  f"{sum(x is None for x in tr)}; time to recover median "
                  f"{_fmt(_med(tr), '.1f')} s, quartiles "
                  f"{_fmt(_q(tr, 25), '.1f')} / {_fmt(_q(tr, 75), '.1f')} s.", ""]
    lines += ["Seeds: development " + str(args.seed) + (
        f", hold-out {args.holdout_seed}" if args.holdout_seed >= 0 else "") + (
        f", fresh hold-out {args.fresh_seed}" if args.fresh_seed >= 0 else "") + ".", "",
              "### Per trial", "",
              "| set | source | kind | k | j | jump [m] | time to lost [s] | "
              "time to recover [s] | false lost before [s] |",
              "|---|---|---|---|---|---|---|---|---|"]
    for t in trials:
        late = t["time_to_lost_s"] is None or t["time_to_lost_s"] > 2.0
        slow = t["time_to_recover_s"] is None or t["time_to_recover_s"] > 10.0
        lines.append(f"| {t['set']} | {t['source']} | {t['how']} | {t['k']} | {t['j']} | "
                     f"{t['jump_m']:.1f} | {_fmt(t['time_to_lost_s'], '.2f')}"
                     f"{' **late**' if late else ''} | {_fmt(t['time_to_recover_s'], '.2f')}"
                     f"{' **slow**' if slow else ''} | {t['false_lost_s']:.1f} |")
    lines += ["", "## Normal runs (no kidnap)", "",
              "| source | kind | frames | lost share | uncertain share | longest false lost | "
              "probes | error RMS / max [m] | update median [ms] | of which health [ms] | "
              "health share |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in normals:
        share = r["health_ms_median"] / r["update_ms_median"] if r["update_ms_median"] else 0
        lines.append(
            f"| {r['source']} | {r['kind']} | {r['frames']} | {r['lost_share']:.2%} | "
            f"{r['uncertain_share']:.1%} | {r['false_lost_s']:.1f} s | {r['probes']} | "
            f"{_fmt(r['ate_m'], '.3f')} / {_fmt(r['err_max_m'], '.2f')}"
            f"{' (' + r['truth_note'] + ')' if r['truth_note'] else ''} | "
            f"{r['update_ms_median']:.3f} | {r['health_ms_median']:.3f} | {share:.1%} |")
    hs = [r["health_ms_median"] / r["update_ms_median"] for r in normals]
    pm = [r["probe_ms_median"] for r in normals + [] if r["probe_ms_median"]]
    pm += [x[5] for t in trials for x in t["_rows"] if x[5] > 1.0]
    lines += ["", f"Health share of the median update: median {np.median(hs):.1%}, max "
              f"{max(hs):.1%} over the {len(normals)} normal runs (the fit, the place check and "
              f"the state machine, measured inside the same updates: `timing_ms['health']`). "
              f"A whole-map probe (only while suspect or lost) takes "
              f"{_fmt(_med(pm), '.1f')} ms median.", ""]
    fr = next((r for r in normals if r["source"] == "fr079"), None)
    if fr is not None and fr["ate_m"] is not None:
        lines += [f"fr079 tracking ATE (RMS translation error against the reference, whole "
                  f"log, default options): {fr['ate_m']:.3f} m, max {fr['err_max_m']:.2f} m. "
                  f"False alarms: longest `lost` while the error is under 0.5 m "
                  f"{max(r['false_lost_s'] for r in normals):.1f} s, largest lost share "
                  f"{max(r['lost_share'] for r in normals):.2%} over the normal runs.", ""]
    if fig_trial is not None:
        lines += [f"Figure: `health_kidnap.png` ({fig_trial['source']}, "
                  f"{fig_trial['jump_m']:.1f} m).", ""]
    text = "\n".join(lines)
    out.write_text(text + "\n")
    dump = {"cpu": cpu_model(), "wall_s": wall,
            "normal": [{k: v for k, v in r.items() if k != "_rows"} for r in normals],
            "kidnaps": [{k: v for k, v in t.items() if k != "_rows"} for t in trials]}
    out.with_suffix(".json").write_text(json.dumps(dump, indent=1))
    print(text)
    return 0


def _q(v, q):
    v = [x for x in v if x is not None]
    return float(np.percentile(v, q)) if v else None


if __name__ == "__main__":
    sys.exit(main())
