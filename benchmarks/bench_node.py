#!/usr/bin/env python
"""``mcl node`` latency over DDS: scan publication -> /amcl_pose arrival, p50 / p99, at 2000
particles (min = max, so KLD sampling does not shrink the set) with the mirror stage, on the
shipped recordings; time to ``ready`` cold (empty numba cache) and warm.

    python benchmarks/bench_node.py [--seconds 60] [--no-cold] [--out benchmarks/results/node.md]

The node runs as its own process (the CLI, ``mcl node``); the player runs in this process
(mcl.ros2.player.Player, the code of ``mcl play``) and times each scan from just before its
publication to the arrival of the /amcl_pose with that scan's stamp, on loopback
(CYCLONEDDS_URI restricted to ``lo``), an isolated domain id. Per recording:

- real time (rate 1) for ``--seconds`` of the recording;
- lock step (``mcl play --sync``): the throughput bound, scans per second;
- rates 2, 4, 8, ... x real time, each for ``--seconds`` of recording or 20 s of wall time:
  the fastest rate it keeps up with (every scan's pose comes back, none dropped, and the
  median latency stays below the scan interval at that rate).

Both processes share the machine (2 cores here) with whatever else runs: the load average is
recorded with every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from machine import cpu_model  # noqa: E402  (benchmarks/machine.py)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DEMO_SCENE = ROOT / "configs" / "scenes" / "demo_office.yaml"
LAB_DIR = ROOT / ".." / "shared" / "data" / "quickmcl_lab"
LOOPBACK = ("<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\"/>"
            "</Interfaces><AllowMulticast>true</AllowMulticast></General></Domain></CycloneDDS>")
TARGET_P50, TARGET_P99 = 10.0, 50.0
SETTLE_S = 15.0  # seconds of recording excluded from the "settled" latencies


def load() -> float:
    return os.getloadavg()[0]


def mcl_cmd() -> list[str]:
    return [sys.executable, "-m", "mcl.cli"]


class Node:
    def __init__(self, args: list[str], log: Path, env: dict | None = None) -> None:
        self.log = log
        self.t0 = time.perf_counter()
        self.out = open(log.with_suffix(".out"), "w")
        self.err = open(log.with_suffix(".err"), "w")
        self.p = subprocess.Popen([*mcl_cmd(), "node", *map(str, args)], stdout=self.out,
                                  stderr=self.err, env={**os.environ, **(env or {})},
                                  start_new_session=True)

    def wait_ready(self, timeout: float) -> float:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if "ready" in self.log.with_suffix(".out").read_text():
                return time.perf_counter() - self.t0
            if self.p.poll() is not None:
                raise RuntimeError(f"node exited: {self.log.with_suffix('.err').read_text()}")
            time.sleep(0.05)
        raise RuntimeError("node not ready in time")

    def stop(self) -> float:
        t0 = time.perf_counter()
        self.p.send_signal(signal.SIGINT)
        try:
            self.p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(self.p.pid, signal.SIGKILL)
            self.p.wait()
        self.out.close()
        self.err.close()
        return time.perf_counter() - t0


def play(domain: int, recording: Path, rate: float, seconds: float, sync: bool = False,
         wall_limit: float = 20.0) -> dict:
    from mcl.ros2.player import Player

    pl = Player(domain, laser_frame="laser")
    try:
        if not pl.wait_for_subscriber(20.0, lambda: False):
            raise RuntimeError("node's /scan reader not matched")
        t0 = time.perf_counter()
        first: list[float] = []

        def stop() -> bool:
            if time.perf_counter() - t0 > wall_limit:
                return True
            return False

        st = pl.play(recording, rate=rate, sync=sync, stop=lambda: stop() or (
            pl.stats.published > 0 and seconds > 0 and rate > 0 and not sync and
            time.perf_counter() - t0 > seconds / rate + 0.5), sync_timeout=2.0)
        del first
        d = st.to_dict()
        lat = np.asarray(st.latencies_ms)
        d["latency_ms_first"] = float(lat[0]) if lat.size else None
        d["latency_ms_p50_after_first"] = float(np.percentile(lat[1:], 50)) if lat.size > 1 \
            else None
        d["latency_ms_p99_after_first"] = float(np.percentile(lat[1:], 99)) if lat.size > 1 \
            else None
        d["latency_ms_max"] = float(lat.max()) if lat.size else None
        # after the first SETTLE_S of the recording (global localization converging)
        ts = np.asarray(st.latency_stamps)
        late = lat[ts - ts.min() >= SETTLE_S] if lat.size else lat
        d["latency_ms_p50_settled"] = float(np.percentile(late, 50)) if late.size else None
        d["latency_ms_p99_settled"] = float(np.percentile(late, 99)) if late.size else None
        d["rate"] = rate
        d["sync"] = sync
        d["load"] = load()
        return d
    finally:
        pl.close()


def bench_recording(name: str, recording: Path, map_path: Path, init: list[str],
                    scan_hz: float, tmp: Path, args, domain: int) -> dict:
    cfg = tmp / "node2k.yaml"
    cfg.write_text("particle_filter: {min_particles: 2000, max_particles: 2000}\n")
    node = Node(["--map", map_path, "--config", cfg, "--domain-id", domain, *init],
                tmp / f"node_{domain}")
    res: dict = {"name": name, "recording": str(recording), "scan_hz": scan_hz}
    try:
        res["ready_s"] = node.wait_ready(600)
        print(f"  {name}: ready in {res['ready_s']:.1f} s", flush=True)
        rt = play(domain, recording, 1.0, args.seconds, wall_limit=args.seconds + 5)
        res["realtime"] = rt
        print(f"  real time: {rt['published']} scans, {rt['poses_seen']} poses, p50 "
              f"{rt['latency_ms_p50']:.2f} ms, p99 {rt['latency_ms_p99']:.2f} ms (first "
              f"{rt['latency_ms_first']:.1f} ms), load {rt['load']:.2f}", flush=True)
        sy = play(domain, recording, 0.0, 0.0, sync=True, wall_limit=15.0)
        sy["scans_per_s"] = sy["published"] / sy["wall_s"] if sy["wall_s"] else None
        res["lockstep"] = sy
        print(f"  lock step: {sy['scans_per_s']:.0f} scans/s = "
              f"{sy['scans_per_s'] / scan_hz:.1f} x real time", flush=True)
        res["rates"] = []
        best = None
        bound = sy["scans_per_s"] / scan_hz
        rate = 2.0
        while rate <= bound * 1.5 and rate <= 256:
            r = play(domain, recording, rate, args.seconds, wall_limit=20.0)
            interval_ms = 1e3 / (scan_hz * rate)
            r["keeps_up"] = bool(r["poses_seen"] >= r["published"] - 1 and r["latency_ms_p50"]
                                 is not None and r["latency_ms_p50"] < interval_ms)
            res["rates"].append(r)
            print(f"  rate {rate:g}: {r['published']} scans, {r['poses_seen']} poses, p50 "
                  f"{r['latency_ms_p50'] or float('nan'):.2f} ms, p99 "
                  f"{r['latency_ms_p99'] or float('nan'):.2f} ms, keeps up {r['keeps_up']}",
                  flush=True)
            if not r["keeps_up"]:
                break
            best = r
            rate *= 2.0
        res["fastest"] = best
    finally:
        res["stop_s"] = node.stop()
        res["node_stderr_tail"] = (tmp / f"node_{domain}.err").read_text()[-1500:]
    return res


def ready_cold_warm(map_path: Path, tmp: Path, domain: int) -> dict:
    cache = tmp / "numba_cache"
    cache.mkdir(exist_ok=True)
    env = {"NUMBA_CACHE_DIR": str(cache)}
    out = {}
    for kind in ("cold", "warm"):
        n = Node(["--map", map_path, "--initial-pose", "2,9.5,0", "--domain-id", domain],
                 tmp / f"ready_{kind}", env)
        try:
            out[f"{kind}_s"] = n.wait_ready(1200)
        finally:
            out[f"{kind}_stop_s"] = n.stop()
        out[f"{kind}_load"] = load()
        print(f"  time to ready, {kind} numba cache: {out[f'{kind}_s']:.1f} s", flush=True)
    return out


def filter_only(recording: Path, map_path: Path, seconds: float, mirror: bool) -> dict:
    """The same 2000-particle filter without DDS: Localizer.update on the recording's first
    ``seconds``, globally initialised (what the node's latency is made of)."""
    from mcl.config import Config
    from mcl.io import open_recording
    from mcl.jobs.localize import make_stage
    from mcl.localizer import Localizer
    from mcl.maps import load_map

    cfg = Config().replace(particle_filter={"min_particles": 2000, "max_particles": 2000})
    rows = []
    with open_recording(recording) as rec:
        loc = Localizer(load_map(map_path), cfg, rec.laser_mount, make_stage(cfg, mirror))
        loc.start_global()
        t0 = None
        for f in rec.frames():
            t0 = f.scan.stamp if t0 is None else t0
            if f.scan.stamp - t0 > seconds:
                break
            w = time.perf_counter()
            est = loc.update(f.odom, f.scan)
            rows.append((f.scan.stamp - t0, (time.perf_counter() - w) * 1e3,
                         dict(est.timing_ms)))
    ms = np.array([r[1] for r in rows])
    slow = sorted(rows, key=lambda r: -r[1])[:5]
    return {"mirror": mirror, "scans": len(rows), "p50_ms": float(np.percentile(ms, 50)),
            "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max()),
            "slowest": [{"t_s": round(t, 2), "ms": round(w, 1),
                         "stages": {k: round(v, 1) for k, v in tm.items() if v >= 5.0}}
                        for t, w, tm in slow], "load": load()}


def filter_report(runs: list[dict], seconds: float) -> str:
    lines = ["# The filter alone (no DDS): what the node's latency is made of", "",
             f"CPU: {cpu_model()} ({os.cpu_count()} cores); "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. Command: `python "
             f"benchmarks/bench_node.py --only filter --seconds {seconds:g}`.", "",
             f"lab test_drive.bag, first {seconds:g} s, global localization, 2000 particles, "
             "`Localizer.update` wall time per scan (gated scans included).", "",
             "| mirror stage | scans | p50 ms | p99 ms | max ms | slowest steps (t s: ms, "
             "stages >= 5 ms) | load |", "|---|---|---|---|---|---|---|"]
    for r in runs:
        def stages(st: dict) -> str:
            return ", ".join(f"{k} {v}" for k, v in st.items() if k != "total")

        slow = "; ".join(f"{s['t_s']}: {s['ms']} ({stages(s['stages'])})" for s in r["slowest"])
        lines.append(f"| {'on' if r['mirror'] else 'off'} | {r['scans']} | {r['p50_ms']:.2f} | "
                     f"{r['p99_ms']:.2f} | {r['max_ms']:.1f} | {slow} | {r['load']:.2f} |")
    return "\n".join(lines) + "\n"


def report(doc: dict) -> str:
    lines = ["# `mcl node` latency: scan publication -> /amcl_pose arrival", "",
             f"CPU: {doc['cpu']} ({doc['cores']} cores), python {doc['python']}; "
             f"{doc['date']}. Command: `python benchmarks/bench_node.py "
             f"--seconds {doc['seconds']:g}`.", "",
             "Node (`mcl node`, own process) and player (mcl.ros2.player, this process) on one "
             "machine, loopback DDS (Cyclone, isolated domain). 2000 particles (min = max), "
             "mirror stage on, default config otherwise. The machine is shared with other "
             "work (load average per row).", "",
             "| recording | mode | scans | poses back | p50 ms | p99 ms | first ms | "
             f"p50 / p99 ms after {SETTLE_S:g} s | load |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in doc["runs"]:
        rows = [("real time", r.get("realtime"))]
        if r.get("fastest"):
            rows.append((f"fastest kept up: {r['fastest']['rate']:g} x real time",
                         r["fastest"]))
        for rr in r.get("rates", []):
            if rr is not r.get("fastest"):
                rows.append((f"{rr['rate']:g} x{' (falls behind)' if not rr['keeps_up'] else ''}",
                             rr))
        if r.get("lockstep"):
            rows.append((f"lock step (--sync): {r['lockstep']['scans_per_s']:.0f} scans/s",
                         r["lockstep"]))
        for mode, d in rows:
            if not d:
                continue
            lines.append(f"| {r['name']} | {mode} | {d['published']} | {d['poses_seen']} | "
                         f"{_f(d['latency_ms_p50'])} | {_f(d['latency_ms_p99'])} | "
                         f"{_f(d['latency_ms_first'])} | {_f(d['latency_ms_p50_settled'])} / "
                         f"{_f(d['latency_ms_p99_settled'])} | {d['load']:.2f} |")
    lines += ["", f"Targets: p50 <= {TARGET_P50:g} ms, p99 <= {TARGET_P99:g} ms."]
    for r in doc["runs"]:
        rt = r.get("realtime") or {}
        if rt.get("latency_ms_p50") is not None:
            ok = rt["latency_ms_p50"] <= TARGET_P50 and rt["latency_ms_p99"] <= TARGET_P99
            ok2 = (rt["latency_ms_p50_settled"] or 1e9) <= TARGET_P50 and \
                (rt["latency_ms_p99_settled"] or 1e9) <= TARGET_P99
            lines.append(f"- {r['name']}, real time: p50 {rt['latency_ms_p50']:.2f} ms, p99 "
                         f"{rt['latency_ms_p99']:.2f} ms: {'met' if ok else 'NOT met'}; after "
                         f"{SETTLE_S:g} s: p50 {_f(rt['latency_ms_p50_settled'])}, p99 "
                         f"{_f(rt['latency_ms_p99_settled'])} ms: {'met' if ok2 else 'NOT met'}; "
                         f"node ready {r['ready_s']:.1f} s after start, stopped "
                         f"{r['stop_s']:.2f} s after SIGINT.")
    rc = doc.get("ready")
    if not rc:
        f = ROOT / "benchmarks" / "results" / "node_ready.json"
        if f.is_file():
            rc = json.loads(f.read_text())
            lines += ["", f"(time to ready from node_ready.json, measured {rc['date']})"]
    if rc:
        lines += ["", f"Time to `ready` (process start -> the line, demo office map): "
                  f"{rc['cold_s']:.1f} s with an empty numba cache (NUMBA_CACHE_DIR), "
                  f"{rc['warm_s']:.1f} s with the cache (load {rc['cold_load']:.2f} / "
                  f"{rc['warm_load']:.2f})."]
    return "\n".join(lines) + "\n"


def _f(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0,
                    help="seconds of recording per real-time / rate run (60)")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-cache ready time")
    ap.add_argument("--only", choices=("demo", "lab", "none", "filter"),
                    help="one recording only (none: only the time to ready; filter: the lab's "
                    "filter without DDS, mirror stage on and off -> results/node_filter.md)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "node.md"))
    args = ap.parse_args()
    os.environ["CYCLONEDDS_URI"] = LOOPBACK
    if args.only == "filter":
        lab_bag, lab_map = LAB_DIR / "test_drive.bag", LAB_DIR / "lab.yaml"
        runs = [filter_only(lab_bag, lab_map, args.seconds, m) for m in (True, False)]
        text = filter_report(runs, args.seconds)
        out = Path(args.out).parent / "node_filter.md"
        out.write_text(text)
        out.with_suffix(".json").write_text(json.dumps(runs, indent=2))
        print(text)
        return 0
    os.environ.setdefault("PYTHONPATH", str(ROOT))
    print(f"CPU: {cpu_model()} ({os.cpu_count()} cores), load {load():.2f}", flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="bench_node_"))
    out_dir = Path(args.out).parent
    out_dir.mkdir(parents=True, exist_ok=True)
    domain = 150 + os.getpid() % 50
    doc = {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
           "seconds": args.seconds, "runs": []}
    try:
        from mcl.jobs.simulate import simulate

        if args.only in (None, "demo"):
            info = simulate(DEMO_SCENE, tmp / "demo")
            x, y, yaw = info["initial_pose"]
            print("demo office (simulated, 10 Hz, 360 beams):", flush=True)
            doc["runs"].append(bench_recording(
                "demo office (simulated)", Path(info["recording"]),
                ROOT / "maps" / "demo_office.yaml", ["--initial-pose", f"{x},{y},{yaw}"],
                10.0, tmp, args, domain))
        lab_bag, lab_map = LAB_DIR / "test_drive.bag", LAB_DIR / "lab.yaml"
        if args.only in (None, "lab") and lab_bag.exists():
            print("lab test_drive.bag (real, 7 Hz, 720 beams, global localization):",
                  flush=True)
            doc["runs"].append(bench_recording(
                "lab test_drive.bag (real)", lab_bag, lab_map, ["--global"], 1666 / 238.0,
                tmp, args, domain + 1))
        if not args.no_cold:
            doc["ready"] = ready_cold_warm(ROOT / "maps" / "demo_office.yaml", tmp, domain + 2)
            (out_dir / "node_ready.json").write_text(json.dumps(
                {**doc["ready"], "cpu": doc["cpu"], "date": doc["date"],
                 "command": "python benchmarks/bench_node.py"}, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    text = report(doc)
    out.write_text(text)
    out.with_suffix(".json").write_text(json.dumps(doc, indent=2))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
