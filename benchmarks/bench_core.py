#!/usr/bin/env python
"""Core performance benchmark of mcl: sensor update, full update latency, resampling, startup,
replay speed and JIT cold/warm start, on the shipped data.

    python benchmarks/bench_core.py [--quick] [--out benchmarks/results/core.json]

Prints a markdown report, writes it next to the JSON (same name, .md) and the JSON itself.
See benchmarks/README.md for what every figure means.

Measuring on a shared, noisy 2-core machine: every figure is the median of repeated samples;
comparisons (1 vs 2 threads, ours vs nav2's resampler) are measured interleaved in the same run,
and speed-ups are medians of the per-sample ratios. The load average is recorded per section.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEMO_MAP = ROOT / "maps" / "demo_office.yaml"
DEMO_SCENE = ROOT / "configs" / "scenes" / "demo_office.yaml"
LAB_DIR = ROOT / ".." / "shared" / "data" / "quickmcl_lab"
LAB_BAG = LAB_DIR / "test_drive.bag"
LAB_MAP = LAB_DIR / "lab.yaml"

# Targets the report checks (see the brief / benchmarks/README.md).
TARGET_NS_PER_PB_1T = 2.0  # ns per particle-beam, one thread
TARGET_SPEEDUP_2T = 1.7  # at >= 10k particles
TARGET_STARTUP_S = {"4000x4000": 2.0, "12000x4000": 6.0}


# ----------------------------------------------------------------------------- helpers
def med(xs) -> float:
    return float(np.median(np.asarray(xs, dtype=np.float64)))


def pct(xs, q) -> float:
    return float(np.percentile(np.asarray(xs, dtype=np.float64), q))


def loadavg() -> list[float]:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return []


def rss_now_mb() -> float:
    try:
        with open("/proc/self/statm") as fh:
            pages = int(fh.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError):
        return float("nan")


def maxrss_mb() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 1024.0 if sys.platform != "darwin" else r / 2**20


class CpuProbe:
    """CPU time used by *other* processes, from /proc/stat (all CPUs, busy jiffies) minus this
    process's own (and its waited-for children's) jiffies. foreign(a, b) is the mean number of
    cores other processes kept busy between two snapshots; 10 ms tick resolution, so use
    windows of >= 0.1 s."""

    def __init__(self) -> None:
        try:
            self.clk = os.sysconf("SC_CLK_TCK")
            self.snap()
            self.ok = True
        except (OSError, ValueError, IndexError):
            self.ok = False

    def snap(self):
        t = time.perf_counter()
        with open("/proc/stat") as fh:
            vals = [int(v) for v in fh.readline().split()[1:9]]
        busy = sum(vals) - vals[3] - vals[4]  # minus idle and iowait
        with open("/proc/self/stat") as fh:
            st = fh.read()
        f = st[st.rindex(")") + 2:].split()
        own = int(f[11]) + int(f[12]) + int(f[13]) + int(f[14])  # utime stime cutime cstime
        return (t, busy, own)

    def foreign(self, a, b) -> float:
        if not self.ok or b[0] <= a[0]:
            return float("nan")
        return max(0.0, ((b[1] - a[1]) - (b[2] - a[2])) / self.clk / (b[0] - a[0]))


PROBE = CpuProbe()
QUIET = 0.25  # a sample is "quiet" when other processes used < 0.25 core on average


def snap():
    return PROBE.snap() if PROBE.ok else (time.perf_counter(), 0, 0)


def section_env(env0) -> dict:
    """Machine load over a section: load average at start and end, and the mean number of
    cores other processes used meanwhile."""
    la0, s0 = env0
    return {"loadavg_start": la0, "loadavg_end": loadavg(),
            "foreign_cores_mean": PROBE.foreign(s0, snap())}


def env_start():
    return (loadavg(), snap())


def env_line(env: dict) -> str:
    return (f"Machine during this section: other processes used "
            f"{env['foreign_cores_mean']:.2f} cores on average (of {os.cpu_count()}); load "
            f"average {env['loadavg_start'][:1]} -> {env['loadavg_end'][:1]}.")


def calibrate(fn, min_time: float) -> int:
    """How many calls of fn make one sample of at least min_time seconds."""
    fn()
    t = time.perf_counter()
    fn()
    dt = time.perf_counter() - t
    return max(1, int(math.ceil(min_time / max(dt, 1e-7))))


def wait_quiet(max_wait: float, window: float = 0.15) -> float:
    """Sleep in windows of ``window`` s until other processes used < QUIET cores during one,
    or ``max_wait`` s have passed. Returns the time waited."""
    t0 = time.perf_counter()
    if not PROBE.ok:
        return 0.0
    while time.perf_counter() - t0 < max_wait:
        a = snap()
        time.sleep(window)
        if PROBE.foreign(a, snap()) < QUIET:
            break
    return time.perf_counter() - t0


def time_interleaved(variants: dict, samples: int, min_time: float, budget_s: float = 5.0,
                     max_wait_s: float = 0.0) -> dict:
    """variants: name -> (prepare, fn). Each round runs every variant once, in turn, so slow
    drifts of the machine's load hit all variants alike. Rounds continue until ``samples``
    quiet rounds (other processes < QUIET cores during every sample of the round) were taken,
    or, after at least ``samples`` rounds, until ``budget_s`` seconds are spent. Before a
    round it waits (sleeping, up to ``max_wait_s`` in all) for the machine to be quiet. Returns
    {"all": {name: [s/call]},
    "quiet": {name: [s/call]}, "rounds": n, "quiet_rounds": n, "foreign": [per round max]}."""
    inner = {}
    for name, (prep, fn) in variants.items():
        prep()
        inner[name] = calibrate(fn, min_time)
    allv: dict = {name: [] for name in variants}
    quiet: dict = {name: [] for name in variants}
    foreign = []
    rounds = 0
    waited = 0.0
    t_start = time.perf_counter()
    while len(quiet[next(iter(variants))]) < samples and (
            rounds < samples or time.perf_counter() - t_start - waited < budget_s):
        if waited < max_wait_s:
            waited += wait_quiet(max_wait_s - waited)
        rounds += 1
        row, worst = {}, 0.0
        for name, (prep, fn) in variants.items():
            prep()
            k = inner[name]
            a = snap()
            t = time.perf_counter()
            for _ in range(k):
                fn()
            row[name] = (time.perf_counter() - t) / k
            fo = PROBE.foreign(a, snap())
            worst = max(worst, fo) if math.isfinite(fo) else worst
        foreign.append(worst)
        for name, v in row.items():
            allv[name].append(v)
            if worst < QUIET:
                quiet[name].append(v)
        if rounds >= samples and not PROBE.ok:
            break
    return {"all": allv, "quiet": quiet, "rounds": rounds, "waited_s": waited,
            "quiet_rounds": len(quiet[next(iter(variants))]), "foreign": foreign}


def pick(res: dict, name) -> tuple[list[float], bool]:
    """The quiet samples of a variant when there are >= 3 quiet rounds, else all samples."""
    if res["quiet_rounds"] >= 3:
        return res["quiet"][name], True
    return res["all"][name], False


def paired_ratio(a: list[float], b: list[float]) -> float:
    return med(np.asarray(a) / np.asarray(b))


def fmt_t(s: float) -> str:
    if s is None or not math.isfinite(s):
        return "-"
    if s >= 1.0:
        return f"{s:.2f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.2f} ms"
    return f"{s * 1e6:.1f} us"


def md_table(headers: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(str(c) for c in r) + " |")
    return "\n".join(lines)


class Report:
    def __init__(self) -> None:
        self.parts: list[str] = []

    def add(self, text: str = "") -> None:
        self.parts.append(text)
        print(text, flush=True)

    def text(self) -> str:
        return "\n".join(self.parts) + "\n"


class BlasThreads:
    """Set numpy's OpenBLAS thread count at run time (ctypes; best effort: ``ok`` False when
    the library or its symbol is not found). numpy has no API for it and threadpoolctl is
    not a dependency."""

    def __init__(self) -> None:
        import ctypes
        import glob

        self.ok = False
        self.default = None
        libdir = Path(np.__file__).resolve().parent.parent / "numpy.libs"
        for path in sorted(glob.glob(str(libdir / "*openblas*"))):
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for prefix in ("scipy_openblas", "openblas"):
                for suffix in ("64_", "_64_", ""):
                    set_fn = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                    get_fn = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                    if set_fn is not None and get_fn is not None:
                        set_fn.argtypes = [ctypes.c_int]
                        self._set, self._get = set_fn, get_fn
                        self.default = int(get_fn())
                        self.ok = True
                        self.lib = Path(path).name
                        return

    def set(self, n: int | None) -> None:
        if self.ok:
            self._set(int(self.default if n is None else n))

    def get(self) -> int | None:
        return int(self._get()) if self.ok else None


def git_state() -> dict:
    """Commit of the working tree and the files under mcl/ that differ from it (the numbers
    belong to that code)."""
    def git(*a):
        p = subprocess.run(["git", *a], capture_output=True, text=True, cwd=ROOT)
        return p.stdout.strip() if p.returncode == 0 else ""

    head = git("rev-parse", "--short", "HEAD")
    dirty = [ln[3:] for ln in git("status", "--porcelain", "--", "mcl").splitlines()]
    return {"commit": head or None, "mcl_modified": dirty}


def set_threads(n: int) -> None:
    import numba

    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))


# ----------------------------------------------------------------------------- data
class DemoData:
    """The demo recording simulated into a temp dir, its map, field, frames and truth."""

    def __init__(self, tmp: Path) -> None:
        from mcl.config import Config, RecordingConfig
        from mcl.io import open_recording
        from mcl.io.tum import read_tum
        from mcl.jobs.simulate import simulate as simulate_scene
        from mcl.likelihood import LikelihoodField
        from mcl.maps import load_map

        t = time.perf_counter()
        self.dir = tmp / "demo"
        self.info = simulate_scene(DEMO_SCENE, self.dir, overwrite=True)
        self.sim_s = time.perf_counter() - t
        self.recording = Path(self.info["recording"])
        self.truth_path = self.dir / "truth.tum"
        truth = read_tum(self.truth_path)
        self.truth_stamps = np.asarray(truth.stamps)
        self.truth_poses = np.asarray(truth.poses)
        self.map = load_map(DEMO_MAP)
        self.config = Config()
        self.field = LikelihoodField(self.map, self.config.laser)
        with open_recording(self.recording, RecordingConfig()) as rec:
            self.mount = rec.laser_mount
            self.frames = list(rec.frames())
        self.initial_pose = tuple(self.info["initial_pose"])

    def truth_at(self, stamp: float) -> np.ndarray:
        k = int(np.argmin(np.abs(self.truth_stamps - stamp)))
        return self.truth_poses[k]


# ----------------------------------------------------------------------------- 1. sensor
def filter_snapshots(d: DemoData, n_base: int, targets: list[int]) -> list[dict]:
    """Run the Localizer (n_base particles, default gating) over the demo recording and keep,
    for update numbers in ``targets``, its posterior particle set and the odometry pose, plus
    the frame of the *next* sensor update (whose odometry increment and scan the next update
    uses)."""
    from mcl.localizer import Localizer
    from mcl.types import Pose2D

    cfg = d.config.replace(particle_filter={"min_particles": n_base, "max_particles": n_base})
    loc = Localizer(d.map, cfg, d.mount, field=d.field)
    loc.set_pose(Pose2D(*d.initial_pose))
    pending = None
    snaps = []
    want = set(targets)
    for f in d.frames:
        est = loc.update(f.odom, f.scan)
        if not est.updated:
            continue
        if pending is not None:
            pending.update(frame=f, old_odom=pending["odom"], new_odom=f.odom)
            snaps.append(pending)
            pending = None
        if loc.n_updates in want:
            pending = {"update": loc.n_updates, "posterior": loc.particles.poses.copy(),
                       "odom": f.odom}
    return snaps


def make_inputs(d: DemoData, snaps: list[dict], n: int, kind: str, seed: int) -> list[dict]:
    """Per snapshot: map-frame particles (n, 3) as the filter has them at the sensor update,
    their grid-frame version, and 60 beams of the scan (likelihood-field and beam-model sets).

    kind "filter": n particles drawn (with replacement) from the filter's posterior, then moved
    by the motion model with the real odometry increment (exactly the filter's predict step).
    kind "gaussian": N(truth, diag(0.2 m, 0.2 m, 0.1 rad)^2) around the true pose."""
    from mcl.beams import select_beams
    from mcl.motion import MotionModel
    from mcl.sensor import particles_to_grid

    rng = np.random.default_rng(seed)
    motion = MotionModel(d.config.motion)
    laser = d.config.laser
    out = []
    for s in snaps:
        f = s["frame"]
        if kind == "filter":
            post = s["posterior"]
            p = post[rng.integers(0, len(post), size=n)].copy()
            motion.apply(p, s["old_odom"], s["new_odom"], rng)
        else:
            t = d.truth_at(f.scan.stamp)
            p = t + rng.normal(0.0, 1.0, size=(n, 3)) * np.array([0.2, 0.2, 0.1])
            p[:, 2] = (p[:, 2] + math.pi) % (2 * math.pi) - math.pi
        p = np.ascontiguousarray(p)
        ranges = f.scan.ranges.astype(np.float64)
        beams = select_beams(f.scan, ranges, d.mount, laser, keep_no_return=False)
        beams_b = select_beams(f.scan, ranges, d.mount, laser, keep_no_return=True)
        pg = particles_to_grid(p, d.field)
        ends = np.ascontiguousarray(beams.endpoints / d.map.resolution)
        out.append({"p": p, "pg": pg, "beams": beams, "beams_b": beams_b, "ends": ends,
                    "truth": d.truth_at(f.scan.stamp)})
    return out


def describe_inputs(d: DemoData, inputs: list[dict]) -> dict:
    """Spread of the clouds and share of end points off the map / on the capped field."""
    stds, errs, off, capped = [], [], [], []
    dist = d.field.dist_m
    h, w = dist.shape
    for x in inputs:
        p, t = x["p"], x["truth"]
        yaw_mean = np.angle(np.exp(1j * p[:, 2]).mean())
        stds.append([p[:, 0].std(), p[:, 1].std(),
                     np.angle(np.exp(1j * (p[:, 2] - yaw_mean))).std()])
        errs.append(math.hypot(p[:, 0].mean() - t[0], p[:, 1].mean() - t[1]))
        pg, e = x["pg"][:2000], x["ends"]
        c, s = np.cos(pg[:, 2:3]), np.sin(pg[:, 2:3])
        gx = pg[:, 0:1] + c * e[:, 0] - s * e[:, 1]
        gy = pg[:, 1:2] + s * e[:, 0] + c * e[:, 1]
        ok = (gx >= 0) & (gy >= 0) & (gx < w) & (gy < h)
        off.append(1.0 - ok.mean())
        dd = dist[np.clip(gy.astype(np.int64), 0, h - 1), np.clip(gx.astype(np.int64), 0, w - 1)]
        capped.append(float(((dd >= d.field.max_dist - 1e-6) | ~ok).mean()))
    st = np.median(np.array(stds), axis=0)
    return {"std_x_m": float(st[0]), "std_y_m": float(st[1]), "std_yaw_rad": float(st[2]),
            "mean_err_m": med(errs), "endpoints_off_map": med(off),
            "endpoints_at_cap": med(capped),
            "beams": int(inputs[0]["beams"].size),
            "beams_valid_in_scan": int(inputs[0]["beams"].n_valid)}


def bench_sensor(d: DemoData, quick: bool, rep: Report) -> dict:
    from mcl.config import LaserConfig
    from mcl.kernels.sensor import sum_field_at_endpoints
    from mcl.likelihood import TERM_LOG
    from mcl.sensor import BeamModel, LikelihoodFieldModel

    env0 = env_start()
    samples = 5 if quick else 15
    min_time = 0.02 if quick else 0.05
    budget = 2.0 if quick else 15.0
    max_wait = 1.0 if quick else 8.0
    t = time.perf_counter()
    targets = [30, 75, 120, 165, 210, 255] if not quick else [40, 120, 200]
    snaps = filter_snapshots(d, 10_000, targets)
    snap_s = time.perf_counter() - t
    model = LikelihoodFieldModel(d.field, d.config.laser)
    table, off = d.field.padded(TERM_LOG, snaps[0]["frame"].scan.range_max)
    frame = d.field.grid_frame
    ns = [1_000, 10_000, 100_000]
    results = {"snapshots": len(snaps), "snapshot_updates": [s["update"] for s in snaps],
               "snapshot_run_s": snap_s, "rows": [], "inputs": {}}
    for kind in ("filter", "gaussian"):
        for n in ns:
            inputs = make_inputs(d, snaps, n, kind, seed=n)
            m = inputs[0]["beams"].size
            assert all(x["beams"].size == m for x in inputs)
            if n == 10_000:
                results["inputs"][kind] = describe_inputs(d, inputs)
            outs = [np.empty(n) for _ in inputs]

            def kernel_all(inputs=inputs, outs=outs):
                for x, o in zip(inputs, outs):
                    sum_field_at_endpoints(x["p"], x["beams"].endpoints, frame, table, o)

            def model_all(inputs=inputs):
                for x in inputs:
                    model.log_likelihood(x["p"], x["beams"])

            variants = {}
            for path, fn in (("kernel", kernel_all), ("model", model_all)):
                for th in (1, 2):
                    variants[(path, th)] = (lambda th=th: set_threads(th), fn)
            res = time_interleaved(variants, samples, min_time, budget, max_wait)
            k = len(inputs)
            for path in ("kernel", "model"):
                s1, q1 = pick(res, (path, 1))
                s2, _ = pick(res, (path, 2))
                t1 = [v / k for v in s1]
                t2 = [v / k for v in s2]
                a1 = [v / k for v in res["all"][(path, 1)]]
                a2 = [v / k for v in res["all"][(path, 2)]]
                row = {"input": kind, "n": n, "beams": m, "path": path,
                       "quiet": q1, "rounds": res["rounds"], "quiet_rounds": res["quiet_rounds"],
                       "foreign_cores_median": med(res["foreign"]),
                       "waited_s": res["waited_s"],
                       "t1_s": med(t1), "t2_s": med(t2),
                       "ns_pb_1t": med(t1) / (n * m) * 1e9, "ns_pb_2t": med(t2) / (n * m) * 1e9,
                       "pb_per_s_1t": n * m / med(t1), "pb_per_s_2t": n * m / med(t2),
                       "speedup_2t": paired_ratio(t1, t2),
                       "all_ns_pb_1t": med(a1) / (n * m) * 1e9,
                       "all_speedup_2t": paired_ratio(a1, a2),
                       "t1_samples": a1, "t2_samples": a2, "foreign": res["foreign"]}
                results["rows"].append(row)
    set_threads(2)

    # Beam model (ray casting), 1k particles, for reference.
    beam_cfg = LaserConfig(laser_model_type="beam")
    bm = BeamModel(d.field, beam_cfg)
    inputs = make_inputs(d, snaps, 1_000, "filter", seed=1)
    mb = inputs[0]["beams_b"].size

    def beam_all():
        for x in inputs:
            bm.log_likelihood(x["p"], x["beams_b"])

    variants = {th: (lambda th=th: set_threads(th), beam_all) for th in (1, 2)}
    res = time_interleaved(variants, samples, min_time, budget, max_wait)
    k = len(inputs)
    t1 = [v / k for v in pick(res, 1)[0]]
    t2 = [v / k for v in pick(res, 2)[0]]
    results["beam_model"] = {
        "n": 1000, "beams": mb, "t1_s": med(t1), "t2_s": med(t2),
        "ns_ray_1t": med(t1) / (1000 * mb) * 1e9, "ns_ray_2t": med(t2) / (1000 * mb) * 1e9,
        "rays_per_s_1t": 1000 * mb / med(t1), "rays_per_s_2t": 1000 * mb / med(t2),
        "speedup_2t": paired_ratio(t1, t2), "quiet_rounds": res["quiet_rounds"],
        "rounds": res["rounds"]}
    set_threads(2)
    results["ceiling"] = two_thread_ceiling(snaps, d, table, quick)
    results["contention"] = contention_test(d, snaps, table, off)
    results["env"] = section_env(env0)

    # ---- report
    rep.add("## 1. Sensor update throughput (likelihood field)\n")
    fi = results["inputs"]["filter"]
    gi = results["inputs"]["gaussian"]
    rep.add(f"Inputs: {len(snaps)} snapshots of the demo recording (filter updates "
            f"{results['snapshot_updates']}), {fi['beams']} valid beams each (of "
            f"{fi['beams_valid_in_scan']} valid in the scan). *filter*: the Localizer's "
            f"posterior (10k run) resampled to N and moved by the motion model with the real "
            f"odometry increment (std {fi['std_x_m']:.2f} / {fi['std_y_m']:.2f} m, "
            f"{fi['std_yaw_rad']:.3f} rad; {100 * fi['endpoints_off_map']:.1f}% of end points "
            f"off the map). *gaussian*: N(truth, 0.2 m / 0.1 rad) (std {gi['std_x_m']:.2f} m, "
            f"{gi['std_yaw_rad']:.3f} rad). Map {d.map.width}x{d.map.height} cells. "
            f"Each round times all four variants (kernel / model x 1 / 2 threads) back to "
            f"back; rounds go on until {samples} *quiet* rounds (other processes < {QUIET} "
            f"core during every sample) were taken or {budget:g} s are spent; before each round "
            f"it sleeps until the machine is quiet (up to {max_wait:g} s per row). Figures: "
            f"medians over the "
            f"quiet rounds (over all rounds, marked *, when fewer than 3 were quiet); "
            f"speed-up = median of per-round ratios t(1 thread) / t(2 threads). The last "
            f"two columns use all rounds, contended ones included.\n")
    rows = []
    for r in results["rows"]:
        ok1 = "ok" if r["ns_pb_1t"] <= TARGET_NS_PER_PB_1T else "MISS"
        ok2 = ("-" if r["n"] < 10_000 else
               ("ok" if r["speedup_2t"] >= TARGET_SPEEDUP_2T else "MISS"))
        star = "" if r["quiet"] else "*"
        rows.append([r["input"], f"{r['n']:,}", r["path"], f"{r['quiet_rounds']}/{r['rounds']}",
                     fmt_t(r["t1_s"]) + star, fmt_t(r["t2_s"]) + star,
                     f"{r['ns_pb_1t']:.2f} ({ok1})", f"{r['ns_pb_2t']:.2f}",
                     f"{r['pb_per_s_1t'] / 1e6:.0f} M", f"{r['pb_per_s_2t'] / 1e6:.0f} M",
                     f"{r['speedup_2t']:.2f}x ({ok2})", f"{r['all_ns_pb_1t']:.2f}",
                     f"{r['all_speedup_2t']:.2f}x"])
    rep.add(md_table(["cloud", "N", "path", "quiet rounds", "t 1T", "t 2T", "ns/pb 1T (<= 2)",
                      "ns/pb 2T", "pb/s 1T", "pb/s 2T", "2T speed-up (>= 1.7 at >= 10k)",
                      "all rounds: ns/pb 1T", "all rounds: speed-up"], rows))
    b = results["beam_model"]
    rep.add(f"\nBeam model (ray casting, `BeamModel.log_likelihood`), 1,000 particles x {mb} "
            f"beams: {fmt_t(b['t1_s'])} on 1 thread = {b['ns_ray_1t']:.0f} ns/ray = "
            f"{b['rays_per_s_1t'] / 1e6:.2f} M rays/s; 2 threads {fmt_t(b['t2_s'])} = "
            f"{b['rays_per_s_2t'] / 1e6:.2f} M rays/s ({b['speedup_2t']:.2f}x; "
            f"{b['quiet_rounds']}/{b['rounds']} rounds quiet). "
            f"(MIT range_libc CDDT: ~6.1 M rays/s on one thread.)")
    cl = results["ceiling"]
    kern2 = {r["n"]: r for r in results["rows"] if r["input"] == "filter" and r["path"] == "kernel"}
    rep.add(f"\n**Machine ceiling for 2 threads.** Two independent single-thread copies of the "
            f"kernel (the serial likelihood-field sum, compiled nogil) on their own particle "
            f"sets in two Python threads, against one copy alone, interleaved over "
            f"{cl['rounds']} rounds: what 2 threads can give on this machine as it is now "
            f"(shared cores, other jobs), with no thread pool, no work split and no shared "
            f"output. Throughput ratio = 2 t(one) / t(two at once), median of the per-round "
            f"ratios.\n")
    rep.add(md_table(["N", "ceiling: 2 copies vs 1", "kernel 2T speed-up (above, all rounds)",
                      "kernel / ceiling"],
                     [[f"{r['n']:,}", f"{r['ratio']:.2f}x",
                       (f"{kern2[r['n']]['all_speedup_2t']:.2f}x" if r["n"] in kern2 else "-"),
                       (f"{kern2[r['n']]['all_speedup_2t'] / r['ratio']:.2f}"
                        if r["n"] in kern2 else "-")] for r in cl["rows"]]))
    c = results["contention"]
    rep.add("\n**Contended core.** The same calls, 200 in a row each, first on the machine as "
            "it is, then with this benchmark's own spinning child process (`while True: "
            "pass`) taking one core, as another ROS node would on a robot: the likelihood-field "
            f"kernel at {c['kernel_n']:,} particles x {c['beams']} beams on 1 / 2 numba threads "
            "(back to back, and with 2 ms of serial Python work before each call, as in a "
            "replay where bag decoding separates the kernels), and "
            f"`mcl.estimate.weighted_stats` ({c['ws_n']:,} particles) with numpy's OpenBLAS "
            f"at its default ({c['blas_default']} threads) and at 1 thread (it mattered while "
            "weighted_stats used numpy dot products, which OpenBLAS threads).\n")
    rows = []
    for r in c["rows"]:
        rows.append([r["what"], r["setting"], f"{r['as_is_p50_ms']:.3f} / {r['as_is_p99_ms']:.2f}",
                     f"{r['spin_p50_ms']:.3f} / {r['spin_p99_ms']:.2f}"])
    rep.add(md_table(["call", "threads", "as is: p50 / p99 ms", "one core busy: p50 / p99 ms"],
                     rows))
    rep.add("\n" + env_line(results["env"]) + "\n")
    return results


def two_thread_ceiling(snaps: list[dict], d: DemoData, table, quick: bool) -> dict:
    """The most 2 threads can give here: two independent nogil single-thread copies of the
    serial likelihood-field kernel, each on its own particle set and output, run at once in
    two Python threads, against one copy alone; rounds interleaved. Ratio per round:
    2 t(one) / t(two at once)."""
    import threading

    from numba import njit

    from mcl.kernels.sensor import sum_field_at_endpoints_serial

    kern = njit(nogil=True)(sum_field_at_endpoints_serial.py_func)
    frame = d.field.grid_frame
    rounds = 5 if quick else 15
    out = {"rounds": rounds, "rows": []}
    for n in (10_000, 100_000):
        inputs = make_inputs(d, snaps, n, "filter", seed=7 + n)[:2]
        jobs = [(np.ascontiguousarray(x["p"]), np.ascontiguousarray(x["beams"].endpoints),
                 np.empty(n)) for x in inputs]
        reps = max(1, int(2_000_000 // (n * jobs[0][1].shape[0]) + 1))

        def run(job, reps=reps):
            for _ in range(reps):
                kern(job[0], job[1], frame, table, job[2])

        run(jobs[0])
        ratios, t_one, t_two = [], [], []
        for _ in range(rounds):
            t = time.perf_counter()
            run(jobs[0])
            one = time.perf_counter() - t
            ths = [threading.Thread(target=run, args=(j,)) for j in jobs]
            t = time.perf_counter()
            for th in ths:
                th.start()
            for th in ths:
                th.join()
            two = time.perf_counter() - t
            ratios.append(2.0 * one / two)
            t_one.append(one / reps)
            t_two.append(two / reps)
        out["rows"].append({"n": n, "beams": int(jobs[0][1].shape[0]), "ratio": med(ratios),
                            "t_one_s": med(t_one), "t_two_s": med(t_two), "ratios": ratios})
    return out


def contention_test(d: DemoData, snaps: list[dict], table, off) -> dict:
    """p50/p99 of the sensor kernel (1 vs 2 numba threads) and of weighted_stats (OpenBLAS
    default vs 1 thread), without and with a spinning child process on one core."""
    from mcl.estimate import weighted_stats
    from mcl.kernels.sensor import sum_field_at_endpoints

    blas = BlasThreads()
    x = make_inputs(d, snaps[:1], 10_000, "filter", seed=7)[0]
    y = make_inputs(d, snaps[:1], 20_000, "filter", seed=8)[0]
    wy = np.random.default_rng(0).random(len(y["p"]))
    out = np.empty(len(x["p"]))

    def kern():
        sum_field_at_endpoints(x["p"], x["beams"].endpoints, d.field.grid_frame, table, out)

    def prep_threads(n):
        return lambda: (set_threads(n), blas.set(None))

    # (call, setting, prepare, fn, serial work before each call in s)
    calls = [("sum_field_at_endpoints", "numba 1T, back to back", prep_threads(1), kern, 0.0),
             ("sum_field_at_endpoints", "numba 2T, back to back", prep_threads(2), kern, 0.0),
             ("sum_field_at_endpoints", "numba 1T, 2 ms serial work between calls",
              prep_threads(1), kern, 0.002),
             ("sum_field_at_endpoints", "numba 2T, 2 ms serial work between calls",
              prep_threads(2), kern, 0.002)]
    if blas.ok:
        calls += [("weighted_stats", f"OpenBLAS default ({blas.default}T)",
                   lambda: blas.set(None), lambda: weighted_stats(y["p"], wy), 0.0),
                  ("weighted_stats", "OpenBLAS 1T",
                   lambda: blas.set(1), lambda: weighted_stats(y["p"], wy), 0.0)]

    def measure():
        res = []
        for _, _, prep, fn, gap in calls:
            prep()
            fn()
            ts = []
            for _ in range(200):
                t = time.perf_counter()
                while time.perf_counter() - t < gap:  # serial Python work (bag decoding...)
                    pass
                t = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t)
            res.append((med(ts) * 1e3, pct(ts, 99) * 1e3))
        set_threads(2)
        blas.set(None)
        return res

    as_is = measure()
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)
        spin = measure()
    finally:
        spinner.kill()
        spinner.wait()
    rows = [{"what": w, "setting": st, "as_is_p50_ms": a[0], "as_is_p99_ms": a[1],
             "spin_p50_ms": b[0], "spin_p99_ms": b[1]}
            for (w, st, _, _, _), a, b in zip(calls, as_is, spin)]
    return {"kernel_n": len(x["p"]), "beams": int(x["beams"].size), "ws_n": len(y["p"]),
            "blas_default": blas.default, "rows": rows}


# ----------------------------------------------------------------------------- 2. latency
LATENCY_VARIANTS = {
    # name: (particle_filter.num_threads, OpenBLAS threads or None for its default)
    "shipped: num_threads 0 (auto)": (0, None),
    "num_threads 1": (1, None),
    "num_threads 2": (2, None),
    "num_threads 2, OpenBLAS 1T": (2, 1),
}


def auto_threads(work: int) -> int | None:
    """What the Localizer's auto thread policy picks for ``work`` particle-beams (None when
    this version of mcl has no such policy)."""
    try:
        from mcl.threads import threads_for
    except ImportError:
        return None
    return int(threads_for(work, 0))


def window_foreign(snaps: list, min_window: float = 0.1) -> list[float]:
    """Foreign CPU (cores) of the window of >= min_window seconds each snapshot falls in."""
    out = [float("nan")] * (len(snaps) - 1)
    i = 0
    while i < len(snaps) - 1:
        j = i + 1
        while j < len(snaps) - 1 and snaps[j][0] - snaps[i][0] < min_window:
            j += 1
        fo = PROBE.foreign(snaps[i], snaps[j])
        for k in range(i, j):
            out[k] = fo
        i = j
    return out


def bench_latency(d: DemoData, quick: bool, rep: Report) -> dict:
    from mcl.localizer import Localizer
    from mcl.types import Pose2D

    env0 = env_start()
    blas = BlasThreads()
    n_updates = 80 if quick else 400
    skip = 10
    frames = d.frames[: n_updates + skip]
    variants = {k: v for k, v in LATENCY_VARIANTS.items() if blas.ok or v[1] is None}
    results = {"n_updates": len(frames) - skip, "skipped_first": skip, "rows": [],
               "blas": {"lib": getattr(blas, "lib", None), "default_threads": blas.default}}
    for n in (2_000, 20_000):
        base = {"min_particles": n, "max_particles": n}
        # warm-up: dispatch and cache loading of every kernel on this size and thread count
        for nt in sorted({v[0] for v in variants.values()}):
            cfg = d.config.replace(particle_filter={**base, "num_threads": nt})
            w = Localizer(d.map, cfg, d.mount, field=d.field)
            w.set_pose(Pose2D(*d.initial_pose))
            for f in d.frames[:5]:
                w.update(f.odom, f.scan, force=True)
        locs = {}
        for name, (nt, _) in variants.items():
            cfg = d.config.replace(particle_filter={**base, "num_threads": nt})
            loc = Localizer(d.map, cfg, d.mount, field=d.field)
            loc.set_pose(Pose2D(*d.initial_pose))
            locs[name] = loc
        lat = {k: [] for k in variants}
        stages = {k: {} for k in variants}
        sizes = {k: [] for k in variants}
        snaps = []
        for k, f in enumerate(frames):
            if k >= skip:
                snaps.append(snap())
            for name, loc in locs.items():  # same frame for every variant, back to back
                blas.set(variants[name][1])  # the Localizer sets numba's thread count itself
                t = time.perf_counter()
                est = loc.update(f.odom, f.scan, force=True)
                dt = time.perf_counter() - t
                if k >= skip:
                    lat[name].append(dt * 1e3)
                    sizes[name].append(est.n_particles)
                    for s_, v in est.timing_ms.items():
                        stages[name].setdefault(s_, []).append(v)
        snaps.append(snap())
        blas.set(None)
        fo = np.array(window_foreign(snaps))
        quiet = fo < QUIET
        for name in variants:
            x = np.array(lat[name])
            q = x[quiet] if quiet.sum() >= 20 else None
            nt = variants[name][0]
            results["rows"].append({
                "n": n, "variant": name, "num_threads": nt,
                "numba_threads": auto_threads(n * d.config.laser.max_beams) if nt == 0 else nt,
                "blas_threads": variants[name][1] or blas.default,
                "p50_ms": med(x), "p99_ms": pct(x, 99), "max_ms": float(np.max(x)),
                "mean_ms": float(np.mean(x)),
                "quiet_updates": int(quiet.sum()),
                "quiet_p50_ms": med(q) if q is not None else None,
                "quiet_p99_ms": pct(q, 99) if q is not None else None,
                "n_particles_median": med(sizes[name]),
                "stages_p50_ms": {s_: med(v) for s_, v in stages[name].items()},
                "stages_p99_ms": {s_: pct(v, 99) for s_, v in stages[name].items()},
                "latency_ms": lat[name], "foreign_cores": fo.tolist()})
    set_threads(2)
    results["env"] = section_env(env0)

    rep.add("## 2. Full update latency (Localizer.update, forced every scan)\n")
    rep.add(f"Demo recording, first {len(frames)} scans, update forced on each (motion + beam "
            f"selection + sensor + estimate + resample), min_particles = max_particles = N; "
            f"first {skip} updates dropped, {len(frames) - skip} measured. Latency = wall time "
            f"around `Localizer.update`. One localizer per variant, all fed the same frame "
            f"back to back (same seed, same work), differing only in "
            f"`particle_filter.num_threads` (0 = the shipped auto policy; 'numba threads' is "
            f"what it runs with) and, in the last row, numpy's OpenBLAS "
            f"({results['blas']['lib']}) limited to one thread. *quiet*: updates in 0.1 s "
            f"windows where other processes used < {QUIET} core.\n")
    rows = []
    for r in results["rows"]:
        st = r["stages_p50_ms"]
        qp = (f"{r['quiet_p50_ms']:.2f} / {r['quiet_p99_ms']:.2f} ({r['quiet_updates']})"
              if r["quiet_p50_ms"] is not None else f"- ({r['quiet_updates']})")
        rows.append([f"{r['n']:,}", r["variant"], r["numba_threads"],
                     f"{r['p50_ms']:.2f}", f"{r['p99_ms']:.2f}",
                     f"{r['max_ms']:.1f}", qp,
                     " / ".join(f"{st.get(s_, 0):.2f}" for s_ in
                                ("predict", "preprocess", "weigh", "estimate", "resample")),
                     f"{r['stages_p99_ms'].get('estimate', 0):.2f}"])
    rep.add(md_table(["N", "variant", "numba threads", "p50 ms", "p99 ms", "max ms",
                      "quiet p50 / p99 (updates)",
                      "stage p50 ms: predict / preprocess / weigh / estimate / resample",
                      "estimate p99 ms"], rows))
    rep.add("\n" + env_line(results["env"]) + "\n")
    return results


# ----------------------------------------------------------------------------- 3. resample
def _nav2_kernel():
    from numba import njit

    @njit(cache=False)
    def nav2_resample(poses, weights, max_samples, w_diff, seed):
        """nav2_amcl pf.c pf_update_resample's draw loop, faithfully: the cumulative table
        c[0..n], then per new sample drand48() < w_diff (random pose; never with recovery off),
        else r = drand48() and a linear search from the start for c[i] <= r < c[i+1].
        The kd-tree histogram insert and the KLD limit check are left out (so this is a lower
        bound of nav2's time; with min = max particles the loop runs max_samples draws)."""
        np.random.seed(seed)
        n = weights.shape[0]
        c = np.empty(n + 1)
        c[0] = 0.0
        for i in range(n):
            c[i + 1] = c[i] + weights[i]
        out = np.empty((max_samples, 3))
        count = 0
        while count < max_samples:
            if np.random.random() < w_diff:
                out[count, 0] = 0.0
                out[count, 1] = 0.0
                out[count, 2] = 0.0
            else:
                r = np.random.random()
                i = 0
                while i < n:
                    if c[i] <= r and r < c[i + 1]:
                        break
                    i += 1
                if i >= n:  # rounding: c[n] < r (nav2 would assert)
                    i = n - 1
                out[count, 0] = poses[i, 0]
                out[count, 1] = poses[i, 1]
                out[count, 2] = poses[i, 2]
            count += 1
        return out

    return nav2_resample


def resample_inputs(d: DemoData, snaps_frame, n: int, seed: int):
    """A Gaussian cloud of n particles around the true pose, weighted by the likelihood field
    of a real scan (normalised): the weights a resampler sees in a running filter."""
    from mcl.beams import select_beams
    from mcl.sensor import LikelihoodFieldModel

    rng = np.random.default_rng(seed)
    t = d.truth_at(snaps_frame.scan.stamp)
    p = t + rng.normal(0.0, 1.0, size=(n, 3)) * np.array([0.2, 0.2, 0.1])
    p[:, 2] = (p[:, 2] + math.pi) % (2 * math.pi) - math.pi
    p = np.ascontiguousarray(p)
    beams = select_beams(snaps_frame.scan, snaps_frame.scan.ranges.astype(np.float64), d.mount,
                         d.config.laser)
    ll = LikelihoodFieldModel(d.field, d.config.laser).log_likelihood(p, beams)
    w = np.exp(ll - ll.max())
    return p, w / w.sum()


def bench_resample(d: DemoData, quick: bool, rep: Report) -> dict:
    from mcl.config import ParticleFilterConfig
    from mcl.filter import ParticleSet
    from mcl.kernels.resample import systematic_indices

    env0 = env_start()
    frame = d.frames[600]
    ours_ns = [10_000, 100_000] + ([] if quick else [1_000_000])
    reps = {10_000: 9, 100_000: 7, 1_000_000: 5} if not quick else {10_000: 5, 100_000: 3}

    def no_random(k):
        raise AssertionError("recovery is off: no random particles expected")

    results = {"ours": [], "nav2": []}
    for n in ours_ns:
        p, w = resample_inputs(d, frame, n, seed=n)
        ess = 1.0 / float(np.sum(w * w))
        sets = {
            "fixed": ParticleSet(ParticleFilterConfig(min_particles=n, max_particles=n),
                                 np.random.default_rng(1)),
            "kld": ParticleSet(ParticleFilterConfig(min_particles=500, max_particles=n),
                               np.random.default_rng(1)),
        }
        times = {"fixed": [], "kld": [], "systematic": []}
        n_out = {}
        rng = np.random.default_rng(3)
        for ps in sets.values():  # warm-up
            ps.reset(p)
            ps.weights = w.copy()
            ps.resample(no_random)
        systematic_indices(w, n, 0.5)
        for _ in range(reps[n]):
            for name, ps in sets.items():
                ps.reset(p)
                ps.weights = w.copy()
                gc.collect()
                t = time.perf_counter()
                ps.resample(no_random)
                times[name].append(time.perf_counter() - t)
                n_out[name] = len(ps)
            u0 = float(rng.random())
            t = time.perf_counter()
            systematic_indices(w, n, u0)
            times["systematic"].append(time.perf_counter() - t)
        results["ours"].append({
            "n": n, "ess": ess, "n_out_fixed": n_out["fixed"], "n_out_kld": n_out["kld"],
            "fixed_s": med(times["fixed"]), "kld_s": med(times["kld"]),
            "systematic_s": med(times["systematic"]),
            "fixed_ns_per_particle": med(times["fixed"]) / n * 1e9,
            "systematic_ns_per_particle": med(times["systematic"]) / n * 1e9,
            "samples": times})

    nav2 = _nav2_kernel()
    # compile + sanity check: the draws follow the weights
    p, w = resample_inputs(d, frame, 1_000, seed=1)
    draws = nav2(p, w, 20_000, 0.0, 0)
    mean_w = w @ p[:, 0]
    assert abs(draws[:, 0].mean() - mean_w) < 0.02, (draws[:, 0].mean(), mean_w)
    nav2_ns = [1_000, 10_000, 30_000]
    nav2_reps = {1_000: 15, 10_000: 7, 30_000: 3} if not quick else {1_000: 7, 10_000: 3,
                                                                      30_000: 1}
    for n in nav2_ns:
        p, w = resample_inputs(d, frame, n, seed=n)
        ts, ts_ours = [], []
        for k in range(nav2_reps[n]):
            t = time.perf_counter()
            nav2(p, w, n, 0.0, k)
            ts.append(time.perf_counter() - t)
            t = time.perf_counter()
            systematic_indices(w, n, 0.5)
            ts_ours.append(time.perf_counter() - t)
        results["nav2"].append({"n": n, "s": med(ts), "measured": True, "samples": ts,
                                "ours_systematic_s": med(ts_ours),
                                "ratio_vs_systematic": med(ts) / med(ts_ours)})
    # quadratic fit t = a N^2 + b N over the measured points
    nn = np.array([r["n"] for r in results["nav2"]], dtype=np.float64)
    tt = np.array([r["s"] for r in results["nav2"]])
    coef, *_ = np.linalg.lstsq(np.column_stack([nn * nn, nn]), tt, rcond=None)
    a, b = (float(c) for c in coef)
    slope = float(np.polyfit(np.log(nn[1:]), np.log(tt[1:]), 1)[0])
    pred_100k = a * 1e10 + b * 1e5
    budget = 3.0 if quick else 30.0
    results["nav2_fit"] = {"a_s_per_n2": a, "b_s_per_n": b, "loglog_slope_10k_30k": slope,
                           "predicted_100k_s": pred_100k}
    if pred_100k < budget:
        p, w = resample_inputs(d, frame, 100_000, seed=100_000)
        t = time.perf_counter()
        nav2(p, w, 100_000, 0.0, 0)
        t_nav = time.perf_counter() - t
        t = time.perf_counter()
        systematic_indices(w, 100_000, 0.5)
        t_o = time.perf_counter() - t
        results["nav2"].append({"n": 100_000, "s": t_nav, "measured": True, "samples": [t_nav],
                                "ours_systematic_s": t_o, "ratio_vs_systematic": t_nav / t_o,
                                "predicted_s": pred_100k})
    else:
        results["nav2"].append({"n": 100_000, "s": pred_100k, "measured": False,
                                "extrapolated": "quadratic fit of the measured points"})
    results["env"] = section_env(env0)

    rep.add("## 3. Resampling time vs N\n")
    rep.add("Weights: a Gaussian cloud (0.2 m, 0.1 rad) around the true pose weighted by the "
            "likelihood field of a real scan. *ParticleSet.resample (fixed N)*: systematic "
            "draw + shuffle + KLD walk over all N (min = max = N, the worst case). *KLD stops "
            "early*: min_particles 500, max N: the KLD walk stops once the bound for the "
            "occupied bins is met (set shrinks to 'N out'). *systematic_indices*: the raw "
            "kernel.\n")
    rows = []
    for r in results["ours"]:
        rows.append([f"{r['n']:,}", f"{r['ess']:.0f}", fmt_t(r["fixed_s"]),
                     f"{r['fixed_ns_per_particle']:.1f}", fmt_t(r["kld_s"]),
                     f"{r['n_out_kld']:,}", fmt_t(r["systematic_s"]),
                     f"{r['systematic_ns_per_particle']:.2f}"])
    rep.add(md_table(["N", "ESS", "resample (fixed N)", "ns/particle", "resample (KLD stops "
                      "early)", "N out", "systematic_indices", "ns/particle"], rows))
    o = results["ours"]
    if len(o) >= 2:
        rep.add(f"\nGrowth of ParticleSet.resample from {o[0]['n']:,} to {o[-1]['n']:,}: "
                f"x{o[-1]['fixed_s'] / o[0]['fixed_s']:.0f} for x{o[-1]['n'] // o[0]['n']} "
                f"particles (systematic_indices: "
                f"x{o[-1]['systematic_s'] / o[0]['systematic_s']:.0f}).")
    rep.add("\nnav2_amcl's draw loop (pf.c pf_update_resample: per sample, drand48() and a "
            "linear search of the cumulative weights from the start), re-implemented in numba "
            "without the kd-tree insert (a lower bound of nav2's cost), next to our "
            "systematic_indices on the same weights:\n")
    rows = []
    for r in results["nav2"]:
        label = "measured" if r["measured"] else "**extrapolated** (quadratic fit)"
        ours = fmt_t(r.get("ours_systematic_s")) if "ours_systematic_s" in r else "-"
        ratio = f"{r['ratio_vs_systematic']:,.0f}x" if "ratio_vs_systematic" in r else "-"
        rows.append([f"{r['n']:,}", fmt_t(r["s"]), label,
                     f"{r['s'] / r['n'] * 1e9:,.0f}", ours, ratio])
    rep.add(md_table(["N", "nav2 draw loop", "", "ns/particle", "ours (systematic_indices)",
                      "nav2 / ours"], rows))
    f = results["nav2_fit"]
    rep.add(f"\nFit t = a N^2 + b N: a = {f['a_s_per_n2'] * 1e9:.3f} ns per N^2; log-log slope "
            f"10k->30k = {f['loglog_slope_10k_30k']:.2f} (2 = quadratic); predicted 100k: "
            f"{fmt_t(f['predicted_100k_s'])}.")
    rep.add("\n" + env_line(results["env"]) + "\n")
    return results


# ----------------------------------------------------------------------------- 4. startup
def synthetic_map(h: int, w: int, seed: int = 0):
    """A campus-like occupancy grid: buildings of rooms (2-cell walls, doors) on a grid of
    blocks, corridors between them, unmapped blocks and yards (unknown), unknown patches
    inside rooms, and random clutter (furniture, racks, mapping speckle) in free space."""
    from mcl.maps import OccupancyMap

    rng = np.random.default_rng(seed)
    data = np.full((h, w), -1, dtype=np.int8)
    blk = 320  # 16 m blocks at 5 cm
    for by in range(0, h - 40, blk):
        for bx in range(0, w - 40, blk):
            if rng.random() < 0.25:
                continue  # unmapped block
            m = int(rng.integers(10, 40))
            y0, x0 = by + m, bx + m
            y1, x1 = min(by + blk - m // 2, h - 2), min(bx + blk - m // 2, w - 2)
            if y1 - y0 < 60 or x1 - x0 < 60:
                continue
            data[y0:y1, x0:x1] = 100
            data[y0 + 2:y1 - 2, x0 + 2:x1 - 2] = 0
            # partition walls with doors
            for _ in range(int(rng.integers(1, 4))):
                x = int(rng.integers(x0 + 30, x1 - 30))
                data[y0:y1, x:x + 2] = 100
                for _ in range(2):
                    dy = int(rng.integers(y0 + 5, y1 - 25))
                    data[dy:dy + 18, x:x + 2] = 0
            for _ in range(int(rng.integers(1, 3))):
                y = int(rng.integers(y0 + 30, y1 - 30))
                data[y:y + 2, x0:x1] = 100
                for _ in range(2):
                    dx = int(rng.integers(x0 + 5, x1 - 25))
                    data[y:y + 2, dx:dx + 18] = 0
            # outer doors
            dy = int(rng.integers(y0 + 10, y1 - 30))
            data[dy:dy + 20, x0:x0 + 2] = 0
            dx = int(rng.integers(x0 + 10, x1 - 30))
            data[y0:y0 + 2, dx:dx + 20] = 0
            # unseen patches (behind furniture, closed rooms)
            for _ in range(int(rng.integers(0, 3))):
                uy = int(rng.integers(y0 + 3, y1 - 40))
                ux = int(rng.integers(x0 + 3, x1 - 40))
                data[uy:uy + int(rng.integers(10, 40)), ux:ux + int(rng.integers(10, 40))] = -1
    # corridors along the block boundaries (free, lined with walls)
    for y in range(blk - 20, h - 20, 2 * blk):
        data[y - 1:y + 19, :] = np.where(data[y - 1:y + 19, :] == 0, 0, 100)
        data[y + 1:y + 17, 2:w - 2] = 0
    # clutter in free space: 1-cell speckle, 3x3 and 6x6 objects
    free = np.flatnonzero(data.ravel() == 0)
    for size, share in ((1, 0.002), (3, 0.0004), (6, 0.00005)):
        k = int(free.size * share)
        cy, cx = np.divmod(rng.choice(free, size=k), w)
        for dy in range(size):
            for dx in range(size):
                yy = np.minimum(cy + dy, h - 1)
                xx = np.minimum(cx + dx, w - 1)
                data[yy, xx] = 100
    return OccupancyMap(data, 0.05, (0.0, 0.0, 0.0))


def startup_worker(yaml_path: str) -> dict:
    """Runs in a fresh process: load + likelihood field + table, timed as a user's startup
    (first time in the process), then the steps one by one (breakdown), then the whole again
    (a repeat in a warm process). Peak RSS of the first pass."""
    from mcl.config import Config
    from mcl.kernels.edt import distance_transform
    from mcl.likelihood import TERM_LOG, LikelihoodField
    from mcl.localizer import Localizer
    from mcl.maps import OccupancyMap, _read_pgm, grid_from_image, load_map, read_map_meta

    try:
        from mcl.kernels.edt import capped_distance_index
    except ImportError:
        capped_distance_index = None
    cfg = Config()
    # warm-up on a tiny map: loads the numba cache of the EDT and yaml, so neither is timed
    tiny = np.zeros((64, 64), dtype=np.int8)
    tiny[10, :] = 100
    f0 = LikelihoodField(OccupancyMap(tiny, 0.05), cfg.laser)
    f0.table(TERM_LOG, 30.0)
    meta = read_map_meta(yaml_path)
    image = Path(yaml_path).parent / meta.image
    del f0
    gc.collect()
    out = {"rss_base_mb": rss_now_mb(), "maxrss_base_mb": maxrss_mb()}

    def whole():
        t0 = time.perf_counter()
        omap = load_map(yaml_path)
        t1 = time.perf_counter()
        field = LikelihoodField(omap, cfg.laser)
        t2 = time.perf_counter()
        field.table(TERM_LOG, 30.0)
        t3 = time.perf_counter()
        return omap, field, {"load_s": t1 - t0, "field_s": t2 - t1, "table_s": t3 - t2,
                             "total_s": t3 - t0}

    omap, field, out["fresh"] = whole()
    out["maxrss_after_mb"] = maxrss_mb()
    out["rss_retained_mb"] = rss_now_mb()
    # what the map and the field hold now (lazily built arrays are not forced)
    arrays = {"map.data": omap.data.nbytes}
    for k, v in vars(field).items():
        if isinstance(v, np.ndarray):
            arrays[f"field.{k} {v.dtype}"] = v.nbytes
        elif k == "_tables":
            arrays["field tables"] = sum(t[0].nbytes for t in v.values())
    out["arrays_mb"] = {k: v / 2**20 for k, v in arrays.items() if v >= 2**20}
    out["shape"] = list(omap.data.shape)
    out["unknown_share"] = float((omap.data < 0).mean())
    out["occupied_share"] = float((omap.data == 100).mean())
    t = time.perf_counter()
    loc = Localizer(omap, cfg, field=field)
    out["localizer_init_s"] = time.perf_counter() - t
    fi = getattr(loc, "_free_index", None)
    out["free_index_mb"] = fi.nbytes / 2**20 if isinstance(fi, np.ndarray) else 0.0
    del loc
    # breakdown (warm process): the steps of load_map and the EDT on their own
    br = {}
    t = time.perf_counter()
    grey = _read_pgm(image)
    br["pgm_read_s"] = time.perf_counter() - t
    t = time.perf_counter()
    grid_from_image(grey, meta, None)
    br["threshold_s"] = time.perf_counter() - t
    del grey
    occ = omap.occupied
    t = time.perf_counter()
    if capped_distance_index is not None:  # what LikelihoodField uses where it exists
        capped_distance_index(occ, cfg.laser.laser_likelihood_max_dist / omap.resolution)
    else:
        distance_transform(occ)
    br["edt_s"] = time.perf_counter() - t
    del omap, field, occ
    gc.collect()
    omap, field, out["warm"] = whole()
    out["warm"].update(br)
    return out


STARTUP_ENVS = {"default": {}, "NUMPY_MADVISE_HUGEPAGE=0": {"NUMPY_MADVISE_HUGEPAGE": "0"}}


def bench_startup(tmp: Path, quick: bool, rep: Report) -> dict:
    from mcl.maps import save_map

    env0 = env_start()
    sizes = [(4000, 4000)] + ([] if quick else [(4000, 12000)])  # (h, w)
    n_proc = {4000: 1 if quick else 3, 12000: 2}
    results = {"maps": []}
    for h, w in sizes:
        name = f"{w}x{h}"
        t = time.perf_counter()
        omap = synthetic_map(h, w, seed=w)
        path = save_map(omap, tmp / f"synthetic_{name}.yaml")
        gen_s = time.perf_counter() - t
        del omap
        gc.collect()
        runs_ = {k: [] for k in STARTUP_ENVS}
        for _ in range(n_proc[w]):
            for key, extra in STARTUP_ENVS.items():  # alternate the variants
                cmd = [sys.executable, str(Path(__file__).resolve()), "--_startup-worker",
                       str(path)]
                p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT,
                                   env={**os.environ, **extra})
                if p.returncode != 0:
                    raise RuntimeError(f"startup worker failed:\n{p.stderr}")
                runs_[key].append(json.loads(p.stdout.strip().splitlines()[-1]))
        d0 = runs_["default"]
        res = {k: v for k, v in d0[0].items() if k not in ("fresh", "warm")}
        res.update(
            name=name, generate_s=gen_s, processes=n_proc[w],
            pgm_mb=(tmp / f"synthetic_{name}.pgm").stat().st_size / 2**20,
            target_s=TARGET_STARTUP_S.get(name),
            fresh={k: med([r["fresh"][k] for r in d0]) for k in d0[0]["fresh"]},
            warm={k: med([r["warm"][k] for r in d0]) for k in d0[0]["warm"]},
            peak_rss_delta_mb=med([r["maxrss_after_mb"] - r["maxrss_base_mb"] for r in d0]),
            variants={k: {"fresh_total_s": med([r["fresh"]["total_s"] for r in v]),
                          "fresh": [r["fresh"] for r in v], "warm": [r["warm"] for r in v],
                          "peak_rss_delta_mb": med([r["maxrss_after_mb"] - r["maxrss_base_mb"]
                                                    for r in v])}
                      for k, v in runs_.items()})
        results["maps"].append(res)
        (tmp / f"synthetic_{name}.pgm").unlink()
    results["env"] = section_env(env0)

    rep.add("## 4. Startup: map load + likelihood field\n")
    rep.add("Synthetic campus maps (0.05 m cells: buildings of rooms, corridors, unmapped "
            "blocks, clutter) written as PGM + YAML. Each run is a fresh process that first "
            "warms up on a tiny map (numba cache and yaml loaded, not timed), then times "
            "`load_map` + `LikelihoodField(...)` + `.table('log', 30.0)` once (*fresh*: what a "
            "user's startup pays, the target figure), then the steps one by one (breakdown), "
            "then the whole again (*warm*: same process, memory already obtained from the OS). "
            "Medians over the processes; the *NUMPY_MADVISE_HUGEPAGE=0* runs alternate with "
            "the default ones. Peak RSS = ru_maxrss after the fresh pass minus before it.\n")
    rows = []
    for m in results["maps"]:
        f, w_ = m["fresh"], m["warm"]
        tgt = m["target_s"]
        ok = "ok" if tgt and f["total_s"] < tgt else "MISS"
        nh = m["variants"].get("NUMPY_MADVISE_HUGEPAGE=0", {}).get("fresh_total_s")
        rows.append([m["name"], m["processes"],
                     f"{100 * m['unknown_share']:.0f}% / {100 * m['occupied_share']:.1f}%",
                     f"**{f['total_s']:.2f} s** (< {tgt:g} s: {ok})",
                     f"{f['load_s']:.2f} / {f['field_s']:.2f} / {f['table_s']:.2f}",
                     f"{nh:.2f} s" if nh is not None else "-",
                     f"{w_['total_s']:.2f} s",
                     f"{w_['load_s']:.2f} / {w_['field_s']:.2f} / {w_['table_s']:.2f}",
                     f"{w_['pgm_read_s']:.2f} / {w_['threshold_s']:.2f}",
                     f"{w_['edt_s']:.2f} / {max(w_['field_s'] - w_['edt_s'], 0.0):.2f}",
                     f"{m['peak_rss_delta_mb']:.0f} MB", f"{sum(m['arrays_mb'].values()):.0f} MB",
                     f"{m['localizer_init_s']:.2f} s (+{m['free_index_mb']:.0f} MB)"])
    rep.add(md_table(["map (cells)", "processes", "unknown / occupied", "fresh total",
                      "fresh: load / field / table s", "fresh, no THP madvise", "warm total",
                      "warm: load / field / table s", "warm load: PGM read / threshold s",
                      "warm field: EDT (own call) / rest s", "peak RSS", "kept arrays",
                      "+ Localizer()"], rows))
    rep.add("\n" + env_line(results["env"]) + "\n")
    return results


# ----------------------------------------------------------------------------- 5. replay
def bench_replay(d: DemoData, tmp: Path, quick: bool, rep: Report) -> dict:
    from mcl.config import Config
    from mcl.jobs.localize import localize as run_localize
    from mcl.types import Pose2D

    env0 = env_start()
    reps = 1 if quick else 3
    jobs = [("demo (simulated, mcap)", d.recording, DEMO_MAP,
             {"initial_pose": Pose2D(*d.initial_pose), "gt": d.truth_path})]
    if LAB_BAG.exists() and LAB_MAP.exists():
        jobs.append(("lab test_drive.bag (real, ROS 1)", LAB_BAG, LAB_MAP,
                     {"global_localization": True}))
    # name: (particle_filter.num_threads, mirror stage on)
    variants = {"default (num_threads 0 = auto)": (0, True), "num_threads 1": (1, True),
                "num_threads 2": (2, True), "default, no mirror stage": (0, False)}
    results = {"runs": []}
    for name, rec, mp, kw in jobs:
        summaries = {k: [] for k in variants}
        for nt, mirror in set(variants.values()):  # warm-up (first calls, stage kernels)
            run_localize(rec, mp, tmp / "replay_warmup", mirror=mirror,
                          config=Config().replace(particle_filter={"num_threads": nt}), **kw)
        for k in range(reps):
            for j, (tname, (nt, mirror)) in enumerate(variants.items()):  # alternate variants
                set_threads(2)
                cfg = Config().replace(particle_filter={"num_threads": nt})
                r = run_localize(rec, mp, tmp / f"replay_{len(results['runs'])}_{j}_{k}",
                                  config=cfg, mirror=mirror, **kw)
                summaries[tname].append(r.summary)
        set_threads(2)
        for tname, ss in summaries.items():
            tm = [s_["timing"] for s_ in ss]
            results["runs"].append({
                "name": name, "variant": tname, "frames": ss[0]["counts"]["frames"],
                "preprocessing": ss[0].get("preprocessing"),
                "updates": ss[0]["counts"]["updates"], "duration_s": ss[0].get("duration_s"),
                "scans_per_s": med([t["scans_per_s"] for t in tm]),
                "realtime_factor": med([s_["realtime_factor"] for s_ in ss]),
                "replay_s": med([t["replay_s"] for t in tm]),
                "startup_s": med([t["startup_s"] for t in tm]),
                "update_p50_ms": med([t["update_ms_median"] for t in tm]),
                "update_p99_ms": med([t["update_ms_p99"] for t in tm]),
                "init": ss[0]["init"], "converged": ss[-1].get("final", {}).get("converged"),
                "ate_m": ss[-1].get("ate_m"),
                "samples": [{k: t[k] for k in ("scans_per_s", "replay_s", "update_ms_median",
                                                "update_ms_p99")} for t in tm]})
    results["env"] = section_env(env0)

    rep.add("## 5. Replay speed (`mcl.jobs.localize.localize`)\n")
    pf = Config().particle_filter
    rep.add(f"Default config ({pf.min_particles}..{pf.max_particles} particles, update gate "
            f"{pf.update_min_d} m / {pf.update_min_a} rad / scan change "
            f"{pf.update_min_scan_change} m), median of "
            f"{reps} run(s) per row; the variants (thread count, mirror stage on/off as "
            f"`--no-mirror`) alternate, after one untimed warm-up run of each. scans/s = "
            f"scans / replay loop time (reading + decoding the bag + localizing, from "
            f"summary['timing']); x real time = recording duration / replay loop time.\n")
    rows = []
    for r in results["runs"]:
        extra = f"ATE {r['ate_m']:.3f} m" if r["ate_m"] is not None else (
            f"converged: {r['converged']}")
        rows.append([r["name"], r["variant"], r["preprocessing"], r["init"], r["frames"],
                     r["updates"],
                     f"{r['duration_s']:.0f} s", f"**{r['scans_per_s']:,.0f}**",
                     f"**{r['realtime_factor']:,.0f}x**", f"{r['update_p50_ms']:.2f} / "
                     f"{r['update_p99_ms']:.2f}", f"{r['startup_s']:.2f} s", extra])
    rep.add(md_table(["recording", "variant", "stage", "init", "scans", "updates", "duration",
                      "scans/s",
                      "x real time", "update p50 / p99 ms", "startup", "result"], rows))
    rep.add("\n" + env_line(results["env"]) + "\n")
    return results


# ----------------------------------------------------------------------------- 6. cold/warm
def bench_coldwarm(d: DemoData, tmp: Path, quick: bool, rep: Report) -> dict:
    env0 = env_start()
    exe = shutil.which("mcl")
    base = [exe] if exe else [sys.executable, "-m", "mcl.cli"]
    x, y, yaw = d.initial_pose
    n_cold = 1 if quick else 2
    n_warm = 1 if quick else 3
    shown = ["mcl"] if exe else ["python", "-m", "mcl.cli"]  # no machine path in the report
    results = {"command": " ".join(shown + ["localize", "<demo recording>", "--map",
                                           "maps/demo_office.yaml", "--out", "<dir>",
                                           "--initial-pose", f"{x},{y},{yaw}", "--quiet"]),
               "cold": [], "warm": [], "warm_1t": []}

    def run(cache: Path, out: Path, extra: list | None = None) -> dict:
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
        cmd = base + ["localize", str(d.recording), "--map", str(DEMO_MAP), "--out", str(out),
                      "--initial-pose", f"{x},{y},{yaw}", "--quiet"] + (extra or [])
        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
        wall = time.perf_counter() - t
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        if p.returncode != 0:
            raise RuntimeError(f"mcl localize failed ({p.returncode}):\n{p.stderr}")
        s = json.loads((out / "summary.json").read_text())["timing"]
        return {"wall_s": wall, "cpu_s": (ru1.ru_utime - ru0.ru_utime)
                + (ru1.ru_stime - ru0.ru_stime), "startup_s": s["startup_s"],
                "replay_s": s["replay_s"], "cache_files": sum(1 for _ in cache.rglob("*.nbi"))}

    for k in range(n_cold):
        cache = tmp / f"numba_cache_{k}"
        if cache.exists():
            shutil.rmtree(cache)
        cache.mkdir()
        results["cold"].append(run(cache, tmp / f"cw_cold_{k}"))
        if k == 0:
            for j in range(n_warm):  # alternate default and --threads 1
                results["warm"].append(run(cache, tmp / f"cw_warm_{j}"))
                results["warm_1t"].append(run(cache, tmp / f"cw_warm1_{j}", ["--threads", "1"]))
    for key in ("cold", "warm", "warm_1t"):
        results[f"{key}_median"] = {f: med([r[f] for r in results[key]])
                                    for f in ("wall_s", "cpu_s", "startup_s", "replay_s")}
    results["env"] = section_env(env0)

    rep.add("## 6. Cold vs warm start (`mcl localize` subprocess)\n")
    rep.add(f"`{results['command']}`. Cold: empty NUMBA_CACHE_DIR (every kernel is JIT "
            f"compiled), {n_cold} run(s), each with a fresh dir; warm: the same cache dir "
            f"again, {n_warm} run(s), alternating with the same command plus `--threads 1` "
            f"(*warm, 1 thread*). wall = whole process (interpreter start, imports, "
            f"compile or cache load, replay, plot); startup / replay from summary.json "
            f"(compilation happens at first call, so it lands in both).\n")
    rows = []
    for key in ("cold", "warm", "warm_1t"):
        m = results[f"{key}_median"]
        rows.append([key.replace("_1t", ", 1 thread"), len(results[key]),
                     f"{m['wall_s']:.2f} s", f"{m['cpu_s']:.2f} s",
                     f"{m['startup_s']:.2f} s", f"{m['replay_s']:.2f} s"])
    rep.add(md_table(["start", "runs", "wall", "CPU (user+sys)", "startup_s", "replay_s"],
                     rows))
    c, w = results["cold_median"]["wall_s"], results["warm_median"]["wall_s"]
    rep.add(f"\nCold start costs {c - w:.1f} s more than a warm one ({c / w:.1f}x); "
            f"{results['cold'][0]['cache_files']} cache index files written.")
    rep.add("\n" + env_line(results["env"]) + "\n")
    return results


# ----------------------------------------------------------------------------- targets
def target_summary(res: dict, rep: Report) -> list[dict]:
    out = []
    s = res.get("sensor")
    if s:
        for r in s["rows"]:
            if r["path"] != "kernel" or r["input"] != "filter":
                continue
            q = (f" ({r['quiet_rounds']}/{r['rounds']} quiet rounds)" if r["quiet"] else
                 f" (contended: {r['quiet_rounds']}/{r['rounds']} quiet rounds)")
            out.append({"what": f"likelihood field kernel, 1 thread, {r['n']:,} x {r['beams']}",
                        "target": f"<= {TARGET_NS_PER_PB_1T} ns/pb",
                        "value": f"{r['ns_pb_1t']:.2f} ns/pb" + q,
                        "ok": r["ns_pb_1t"] <= TARGET_NS_PER_PB_1T})
            if r["n"] >= 10_000:
                out.append({"what": f"likelihood field kernel, 2 threads, {r['n']:,}",
                            "target": f">= {TARGET_SPEEDUP_2T}x",
                            "value": f"{r['speedup_2t']:.2f}x" + q,
                            "ok": r["speedup_2t"] >= TARGET_SPEEDUP_2T})
    st = res.get("startup")
    if st:
        for m in st["maps"]:
            if m["target_s"]:
                out.append({"what": f"startup {m['name']} (load + field + table, fresh "
                                    f"process)",
                            "target": f"< {m['target_s']:g} s",
                            "value": f"{m['fresh']['total_s']:.2f} s",
                            "ok": m["fresh"]["total_s"] < m["target_s"]})
    rep.add("## Targets\n")
    rep.add(md_table(["what", "target", "measured", ""],
                     [[t["what"], t["target"], t["value"], "ok" if t["ok"] else "**MISS**"]
                      for t in out]))
    rep.add("")
    return out


# ----------------------------------------------------------------------------- main
SECTIONS = ("sensor", "latency", "resample", "startup", "replay", "coldwarm")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="fewer repetitions; skips the 12000x4000 map and the 1M resample")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "core.json"),
                    help="JSON results (the markdown report goes next to it as .md)")
    ap.add_argument("--only", default=",".join(SECTIONS),
                    help=f"comma-separated subset of {','.join(SECTIONS)}")
    ap.add_argument("--_startup-worker", dest="startup_worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.startup_worker:
        print(json.dumps(startup_worker(args.startup_worker)))
        return 0
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    bad = set(only) - set(SECTIONS)
    if bad:
        ap.error(f"unknown section(s) {', '.join(sorted(bad))}")

    import numba

    t_all = time.perf_counter()
    rep = Report()
    res: dict = {}
    with tempfile.TemporaryDirectory(prefix="mcl_bench_") as td:
        tmp = Path(td)
        d = DemoData(tmp)
        set_threads(2)
        # touch every kernel once so dispatch / cache loading is not timed anywhere
        from mcl.localizer import Localizer
        from mcl.types import Pose2D

        w = Localizer(d.map, d.config, d.mount, field=d.field)
        w.set_pose(Pose2D(*d.initial_pose))
        for f in d.frames[:5]:
            w.update(f.odom, f.scan, force=True)
        try:
            layer = numba.threading_layer()
        except ValueError:
            layer = "unknown"
        cpu = platform.processor() or ""
        try:
            for line in Path("/proc/cpuinfo").read_text().splitlines():
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
        except OSError:
            pass
        res["meta"] = {
            "quick": args.quick, "date": time.strftime("%Y-%m-%d %H:%M:%S"),
            "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "threading_layer": layer,
            "numba_num_threads": numba.config.NUMBA_NUM_THREADS, "cpu": cpu,
            "cores": os.cpu_count(), "loadavg_start": loadavg(),
            "demo": {"scans": len(d.frames), "duration_s": d.info["duration_s"],
                     "simulate_s": d.sim_s, "map_cells": [d.map.width, d.map.height]},
            "lab_bag": str(LAB_BAG) if LAB_BAG.exists() else None,
            "git": git_state(),
        }
        rep.add(f"# mcl core benchmark{' (quick)' if args.quick else ''}\n")
        rep.add(f"{res['meta']['date']}; {cpu}, {os.cpu_count()} cores; Python "
                f"{res['meta']['python']}, numpy {np.__version__}, numba {numba.__version__} "
                f"(threading layer {layer}); load average at start {loadavg()}. Demo "
                f"recording: {len(d.frames)} scans over {d.info['duration_s']:.0f} s "
                f"(simulated in {d.sim_s:.1f} s). ns/pb = nanoseconds per particle-beam; "
                f"1T / 2T = 1 / 2 numba threads. Code: commit {res['meta']['git']['commit']}"
                + (f", modified under mcl/: {', '.join(res['meta']['git']['mcl_modified'])}"
                   if res["meta"]["git"]["mcl_modified"] else ", mcl/ unmodified") + ".\n")
        if "sensor" in only:
            res["sensor"] = bench_sensor(d, args.quick, rep)
        if "latency" in only:
            res["latency"] = bench_latency(d, args.quick, rep)
        if "resample" in only:
            res["resample"] = bench_resample(d, args.quick, rep)
        if "startup" in only:
            res["startup"] = bench_startup(tmp, args.quick, rep)
        if "replay" in only:
            res["replay"] = bench_replay(d, tmp, args.quick, rep)
        if "coldwarm" in only:
            res["coldwarm"] = bench_coldwarm(d, tmp, args.quick, rep)
        res["targets"] = target_summary(res, rep)
    res["meta"]["total_s"] = time.perf_counter() - t_all
    res["meta"]["loadavg_end"] = loadavg()
    rep.add(f"Benchmark wall time: {res['meta']['total_s']:.0f} s; load average at end "
            f"{loadavg()}.")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1, default=float))
    out.with_suffix(".md").write_text(rep.text())
    print(f"\nwrote {out} and {out.with_suffix('.md')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
