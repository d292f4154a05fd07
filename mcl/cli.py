"""Command line: ``mcl localize | simulate``. Thin: parse, build the config, call one job in
mcl.jobs, report. Heavy imports happen inside the commands so ``--help`` is instant. Library
errors become one line on stderr and exit code 2 (set MCL_DEBUG=1 for a traceback)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

EXIT_BAD_INPUT = 2


class CliError(Exception):
    """A usage problem found by the CLI itself (exit code 2)."""


def _triple(text: str, what: str) -> tuple[float, float, float]:
    import math

    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise CliError(f"{what} must be X,Y,YAW (metres, metres, radians), got '{text}'")
    return vals


class Progress:
    """A progress bar on stderr: redrawn in place on a terminal, a line per 10% otherwise."""

    def __init__(self, label: str, enabled: bool = True, eta: bool = False) -> None:
        self.label = label
        self.enabled = enabled
        self.eta = eta  # append the time left (from the rate so far)
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self.last_draw = 0.0
        self.last_decile = -1

    def __call__(self, done: int, total: int | None) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.eta and done == 0:  # the work starts now (after e.g. a cluster start)
            self.t0 = now
        rate = done / max(now - self.t0, 1e-9)
        if total:
            frac = min(done / total, 1.0)
            left = ""
            if self.eta and 0 < done < total:
                s = (total - done) / max(rate, 1e-9)
                left = f" ETA {int(s // 3600)}:{int(s % 3600 // 60):02d}:{int(s % 60):02d}"
            if self.tty:
                if now - self.last_draw < 0.1 and done < total:
                    return
                bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
                sys.stderr.write(f"\r{self.label} [{bar}] {100 * frac:5.1f}% {done}/{total} "
                                 f"{rate:7.{2 if self.eta else 0}f}/s{left}")
            else:
                decile = int(10 * frac)
                if decile == self.last_decile:
                    return
                self.last_decile = decile
                sys.stderr.write(f"{self.label}: {100 * frac:3.0f}% ({done}/{total}, "
                                 f"{rate:.{2 if self.eta else 0}f}/s{left})\n")
        elif self.tty and now - self.last_draw >= 0.1:
            sys.stderr.write(f"\r{self.label}: {done} ({rate:.0f}/s)")
        self.last_draw = now
        sys.stderr.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _load_config(args):
    from .config import load_config

    overrides: dict[str, dict] = {}
    if getattr(args, "seed", None) is not None:
        overrides.setdefault("particle_filter", {})["random_seed"] = args.seed
    if getattr(args, "threads", None) is not None:
        overrides.setdefault("particle_filter", {})["num_threads"] = args.threads
    if getattr(args, "laser_pose", None):
        overrides.setdefault("recording", {})["laser_pose"] = list(
            _triple(args.laser_pose, "--laser-pose"))
    if getattr(args, "scan_topic", None):
        overrides.setdefault("recording", {})["scan_topic"] = args.scan_topic
    return load_config(args.config, overrides or None)


def cmd_localize(args) -> int:
    from .jobs.localize import localize
    from .types import Pose2D

    config = _load_config(args)
    pose = (Pose2D(*_triple(args.initial_pose, "--initial-pose"))
            if args.initial_pose is not None else None)
    if pose is not None and args.global_localization:
        raise CliError("give either --initial-pose or --global, not both")
    with Progress("localize", not args.quiet) as bar:
        result = localize(args.recording, args.map, args.out, config=config,
                               initial_pose=pose, global_localization=args.global_localization,
                               gt=args.gt, mirror=not args.no_mirror, config_path=args.config,
                               progress=bar)
    s = result.summary
    t = s["timing"]
    line = (f"{s['counts']['frames']} scans, {s['counts']['updates']} updates, "
            f"update {t['update_ms_median'] or 0:.2f} ms median / {t['update_ms_p99'] or 0:.2f}"
            f" ms p99, {t['scans_per_s'] or 0:.0f} scans/s")
    if "ate_m" in s:
        line += f"; ATE {s['ate_m']:.3f} m, {s['ate_deg']:.2f} deg, fail {s['fail_share']:.1%}"
    if "final" in s:
        f = s["final"]["pose"]
        line += (f"; final pose ({f['x']:.3f}, {f['y']:.3f}, {f['yaw']:.3f})"
                 f"{' converged' if s['final']['converged'] else ' NOT converged'}")
    print(line)
    if "ate_error" in s:
        print(f"mcl localize: warning: no ATE: {s['ate_error']}", file=sys.stderr)
    if "health" in s:
        h = s["health"]
        print(f"health: lost {h['lost_share']:.1%} ({len(h['lost_episodes'])} episodes), "
              f"uncertain {h['uncertain_share']:.1%}")
    print(f"results in {args.out}/ (trajectory.tum, health.csv, summary.json, config.yaml, "
          f"trajectory.png)")
    if result.error is not None:
        raise result.error
    return 0


def cmd_simulate(args) -> int:
    from .jobs.simulate import simulate

    with Progress("simulate", not args.quiet) as bar:
        info = simulate(args.scene, args.out, fmt=args.format, progress=bar,
                             overwrite=args.overwrite, seed=args.seed, effects=args.effects)
    x, y, yaw = info["initial_pose"]
    print(f"{info['scans']} scans over {info['duration_s']:.1f} s -> {info['recording']}; "
          f"ground truth {args.out}/truth.tum")
    if info.get("effects"):
        print(f"effects: {', '.join(info['effects'])} (parameters in {args.out}/truth.json)")
    print(f"initial pose: --initial-pose {x:.3f},{y:.3f},{yaw:.4f}  map: {info['map']}")
    return 0


def cmd_map_build(args) -> int:
    from .jobs.mapping import build_map

    config = _load_config(args)
    with Progress("map build", not args.quiet) as bar:
        info = build_map(args.recording, args.poses, args.out, config=config,
                              resolution=args.resolution, max_dt=args.max_dt, progress=bar,
                              max_range=args.max_range, free_cutoff=args.free_cutoff,
                              hit_margin=args.hit_margin, mirrors=args.mirrors)
    print(f"{info['width']} x {info['height']} cells at {info['resolution']} m from "
          f"{info['scans_used']} of {info['scans']} scans -> {info['map']}")
    return 0


def cmd_evaluate(args) -> int:
    from .evaluation import evaluate, pose_errors
    from .io.poses import read_poses
    from .io.tum import read_tum
    from .jsonutil import jsonable

    est = read_tum(args.estimate)
    ref = read_poses(args.reference)
    report = evaluate(est, ref, max_dt=args.max_dt)
    from pathlib import Path as _Path

    health_csv = args.health or _Path(args.estimate).with_name("health.csv")
    if args.health or _Path(health_csv).is_file():  # mcl localize writes it beside the TUM
        from .recorder import health_summary, read_health_csv

        report["health"] = health_summary(*read_health_csv(health_csv))
        report["lost_share"] = report["health"]["lost_share"]
    text = json.dumps(jsonable(report), indent=2, allow_nan=False)
    if args.out:
        from pathlib import Path

        Path(args.out).write_text(text + "\n")
    if args.plot:
        import numpy as np

        from .plotting import plot_errors

        st, te, ye = pose_errors(est, ref, max_dt=args.max_dt)
        plot_errors(st, te, np.degrees(ye), args.plot)
    print(text)
    return 0


def cmd_diagnose(args) -> int:
    from .jobs.diagnose import diagnose
    from .types import Pose2D

    config = _load_config(args)
    pose = (Pose2D(*_triple(args.initial_pose, "--initial-pose"))
            if args.initial_pose is not None else None)
    with Progress("diagnose", not args.quiet) as bar:
        doc = diagnose(args.recording, args.map, args.out, poses=args.poses, initial_pose=pose,
                       config=config, progress=bar,
                       pose_interpolation=args.pose_interpolation)
    found = ", ".join(f["effect"] for f in doc["findings"]) or "nothing significant missing"
    print(f"{doc['scans']} scans in {doc['wall_s']:.1f} s: {found}; results in {args.out}/ "
          f"(diagnosis.json, report.md, profile.yaml)")
    return 0


def cmd_ab(args) -> int:
    from .jobs import ab as ab_job

    config = _load_config(args)
    pose = _triple(args.initial_pose, "--initial-pose") if args.initial_pose is not None \
        else None
    doc = ab_job.run_ab(args.recording, args.map, args.out, gt=args.gt, initial_pose=pose,
                        config_path=args.config, config=config,
                        global_localization=pose is None, workers=args.workers)
    for name in ("with_mirror", "without_mirror"):
        m = doc[name]
        line = f"{name.replace('_', ' '):15s}"
        if m.get("ate_m") is not None:
            line += (f" ATE {m['ate_m']:.3f} m {m['ate_deg']:.2f} deg, fail "
                     f"{m['fail_share']:.1%},")
        line += (f" update {m['update_ms_median'] or 0:.2f} ms median, mirror beams "
                 f"{m['mirror_beam_share']:.1%}")
        if m.get("lost_share") is not None:
            line += f", lost {m['lost_share']:.1%}"
        print(line)
    d = doc["difference"]
    if "trajectory_distance_mean_m" in d:
        print(f"trajectories {d['trajectory_distance_mean_m']:.3f} m apart on average "
              f"(max {d['trajectory_distance_max_m']:.3f} m)")
    print(f"results in {args.out}/ (ab.json, report.md, with_mirror/, without_mirror/)")
    return 0


def cmd_batch(args) -> int:
    from .jobs.batch import batch

    if args.retries < 0:
        raise CliError(f"--retries must be >= 0, got {args.retries}")
    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers must be >= 1, got {args.workers}")
    with Progress("batch", not args.quiet, eta=True) as bar:
        res = batch(args.manifest, args.out, scheduler=args.scheduler, workers=args.workers,
                    retries=args.retries, progress=bar)
    line = f"{res.n_cells} cells: {res.n_ok} ok, {res.n_failed} failed"
    if res.n_skipped:
        line += f" ({res.n_skipped} complete from an earlier run)"
    if res.workers:
        line += f"; {res.workers} worker(s) on {res.hosts} host(s)"
    print(f"{line}; {res.wall_s:.1f} s")
    for note in res.notes:
        print(f"mcl batch: note: {note}", file=sys.stderr)
    for r in res.rows:
        if r.get("status") != "ok":
            print(f"mcl batch: failed: {r['name']}/{r['config']}/seed{r['seed']}/{r['job']}: "
                  f"{r.get('error')}", file=sys.stderr)
    print(f"results in {args.out}/ (results.csv, report.md, <name>/<config>/seed<seed>/<job>/)")
    return 0 if res.n_failed == 0 else 1


def cmd_map_clean(args) -> int:
    from .mirror_maps import clean_map_file

    info = clean_map_file(args.map, args.mirrors, args.out, max_range=args.max_range,
                          clear_free=not args.keep_free, all_tracks=args.all_tracks)
    print(f"{info['n_mirrors']} mirrors: {info['phantom_occupied']} phantom occupied and "
          f"{info['phantom_free']} phantom free cells made unknown, {info['mirror_cells']} "
          f"mirror cells marked occupied -> {info['map']}")
    return 0


class _Stopper:
    """SIGINT / SIGTERM: set a flag the node's loop checks every 50 ms; before the loop runs
    (loading, warming up) exit at once. Either way the command returns 0."""

    def __init__(self) -> None:
        import signal

        self.stopped = False
        self.looping = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum, frame) -> None:
        self.stopped = True
        if not self.looping:
            raise _Stopped()

    def __call__(self) -> bool:
        self.looping = True
        return self.stopped


class _Stopped(Exception):
    pass


def _node_log(level: str, text: str) -> None:
    print(f"[mcl node] {level}: {text}", file=sys.stderr, flush=True)


def _node_setup(args):
    """(config, NodeOptions, params report) from --params / --config and the options."""
    from .config import load_config
    from .ros2.node import NodeOptions, load_saved_pose
    from .types import Pose2D

    if args.params and args.config:
        raise CliError("give either --params (a nav2 amcl params file) or --config, not both")
    if args.initial_pose is not None and args.global_localization:
        raise CliError("give either --initial-pose or --global, not both")
    report: dict = {}
    opts: dict = {}
    if args.params:
        from .nav2_params import load_nav2_params

        nav = load_nav2_params(args.params)
        config = nav.config
        n = nav.node
        opts = {k: n[k] for k in ("global_frame_id", "odom_frame_id", "base_frame_id",
                                  "scan_topic", "map_topic", "transform_tolerance",
                                  "tf_broadcast", "first_map_only", "save_pose_rate")}
        if n["initialize_at_saved_pose"] or n["save_pose_rate"] > 0:
            opts["saved_pose_filepath"] = n["saved_pose_filepath"]
        if nav.initial_pose is not None:
            x, y, yaw = nav.initial_pose
            opts["initial_pose"] = Pose2D(x, y, yaw)
        elif n["initialize_at_saved_pose"]:
            saved = load_saved_pose(n["saved_pose_filepath"])
            if saved is None:
                _node_log("warn", f"initialize_at_saved_pose is true but there is no saved "
                          f"pose in {n['saved_pose_filepath']}")
            else:
                opts["initial_pose"] = saved[0]
        report = {"file": args.params, "honoured": nav.honoured, "ignored": nav.ignored,
                  "unknown": nav.unknown,
                  "random_seed": config.particle_filter.random_seed,
                  "seed_from_entropy": nav.seed_from_entropy}
        for key, why in nav.ignored.items():
            _node_log("info", f"nav2 parameter {key} {why}")
        if nav.unknown:
            _node_log("warn", f"unknown nav2 amcl parameter(s) ignored: "
                      f"{', '.join(nav.unknown)}")
        if nav.seed_from_entropy:
            _node_log("info", f"random_seed -1: seeded from entropy with "
                      f"{config.particle_filter.random_seed}")
    else:
        config = load_config(args.config)
        rc = config.recording
        opts = {"odom_frame_id": rc.odom_frame_id, "base_frame_id": rc.base_frame_id}
        if rc.scan_topic:
            opts["scan_topic"] = rc.scan_topic
    if args.seed is not None:
        config = config.replace(particle_filter={"random_seed": args.seed})
    if args.initial_pose is not None:
        opts["initial_pose"] = Pose2D(*_triple(args.initial_pose, "--initial-pose"))
    if args.global_localization:
        opts.pop("initial_pose", None)
        opts["global_localization"] = True
    return config, NodeOptions(**opts), report


def cmd_node(args) -> int:
    from .jobs.node import run_node
    from .ros2.transport import domain_id_from_env

    stopper = _Stopper()
    try:
        domain = domain_id_from_env(args.domain_id)
        config, options, report = _node_setup(args)

        def ready(info: dict) -> None:
            print(f"ready: map {info['map']}, domain {info['domain_id']}, "
                  f"{info['ready_s']:.1f} s to ready (kernels warmed in "
                  f"{info['warm_up_s']:.1f} s)", flush=True)

        summary = run_node(config, options, map_path=args.map, mirror=not args.no_mirror,
                           domain_id=domain, record=args.record, stop=stopper, log=_node_log,
                           on_ready=ready, params_report=report)
    except _Stopped:
        print("mcl node: stopped before ready", file=sys.stderr)
        return 0
    c = summary["counts"]
    print(f"mcl node: stopped; {c['scans_processed']} scans processed, {c['scans_dropped']} "
          f"dropped" + (f"; results in {args.record}/" if args.record else ""), flush=True)
    # Everything is written and closed. The interpreter's own teardown (numba's thread pool,
    # the DDS participant) takes 1.5-2 s on a loaded 2-core machine: skip it, so SIGINT /
    # SIGTERM end the process within the 2 s a launch system allows.
    sys.stderr.flush()
    os._exit(0)


def cmd_play(args) -> int:
    from .config import load_config
    from .jobs.play import play
    from .ros2.transport import domain_id_from_env

    stopper = _Stopper()
    if args.rate < 0:
        raise CliError(f"--rate must be >= 0 (0: as fast as possible), got {args.rate}")
    try:
        domain = domain_id_from_env(args.domain_id)
        config = load_config(args.config)
        with Progress("play", not args.quiet) as bar:
            st = play(args.recording, domain, config, rate=args.rate, loop=args.loop,
                      sync=args.sync, wait_subscriber=args.wait, laser_frame=args.laser_frame,
                      stop=stopper, progress=bar,
                      log=lambda level, text: print(f"mcl play: {level}: {text}",
                                                    file=sys.stderr))
    except _Stopped:
        return 0
    line = (f"{st['published']} scans published in {st['wall_s']:.1f} s "
            f"({st['duration_s']:.1f} s of recording)")
    if st["latency_ms_p50"] is not None:
        line += (f"; {st['poses_seen']} poses back, scan -> /amcl_pose latency "
                 f"{st['latency_ms_p50']:.1f} ms p50 / {st['latency_ms_p99']:.1f} ms p99")
    print(line, flush=True)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="mcl", description="Monte Carlo localization for 2D lidars (numba), with mirror "
        "preprocessing. Units: metres, radians; frames per REP 103/105.")
    p.add_argument("--version", action="version", version="mcl 0.1.0")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    lo = sub.add_parser(
        "localize", help="replay a recording against a map",
        description="Replay a recording (ROS 1 .bag, ROS 2 bag folder (sqlite3/mcap), CARMEN "
        "log) against a map_server map and write DIR/trajectory.tum, summary.json, "
        "config.yaml and trajectory.png. Without --initial-pose the robot is localized "
        "globally.")
    lo.add_argument("recording", help="the recording: .bag, ROS 2 bag folder, .clf[.bz2|.gz]")
    lo.add_argument("--map", required=True, help="map_server YAML (image + resolution + origin)")
    lo.add_argument("--out", required=True, metavar="DIR", help="output directory")
    lo.add_argument("--config", help="YAML config: our sections or a nav2 amcl params file")
    lo.add_argument("--initial-pose", metavar="X,Y,YAW",
                    help="initial base pose in the map frame (m, m, rad)")
    lo.add_argument("--global", dest="global_localization", action="store_true",
                    help="global localization from uniform free space (default when no "
                    "--initial-pose is given)")
    lo.add_argument("--no-mirror", action="store_true",
                    help="run without the mirror preprocessing stage")
    lo.add_argument("--gt", metavar="FILE.tum",
                    help="reference trajectory: report ATE (no alignment) in summary.json")
    lo.add_argument("--laser-pose", metavar="X,Y,YAW",
                    help="laser pose in the base frame, overriding the recording's /tf_static")
    lo.add_argument("--scan-topic", help="LaserScan topic (default: the only one)")
    lo.add_argument("--seed", type=int, help="random seed (particle_filter.random_seed)")
    lo.add_argument("--threads", type=int, help="numba threads (default: all cores)")
    lo.add_argument("--quiet", action="store_true", help="no progress bar")
    lo.set_defaults(func=cmd_localize)

    si = sub.add_parser(
        "simulate", help="simulate a scene into a recording with ground truth",
        description="Turn a scene (map or wall/mirror/glass segments + route + sensor + "
        "odometry noise + sensor effects, see configs/scenes/ and mcl/sim/) into a "
        "ROS bag with /scan, /odom, /tf, /tf_static, plus DIR/truth.tum and DIR/truth.json "
        "(the world and the effects with their parameters).")
    si.add_argument("scene", help="scene YAML")
    si.add_argument("--out", required=True, metavar="DIR", help="output directory")
    si.add_argument("--format", choices=("mcap", "sqlite3", "ros1"), default="mcap",
                    help="bag format (default: ROS 2 mcap)")
    si.add_argument("--overwrite", action="store_true",
                    help="replace a recording already in DIR")
    si.add_argument("--seed", type=int, help="random seed (overrides the scene's)")
    si.add_argument("--effects", metavar="PROFILE.yaml",
                    help="effects profile laid over the scene's effects (a YAML file with an "
                    "'effects:' section, e.g. written by the sim-vs-real diagnosis)")
    si.add_argument("--quiet", action="store_true", help="no progress bar")
    si.set_defaults(func=cmd_simulate)

    ev = sub.add_parser(
        "evaluate", help="trajectory errors against a reference",
        description="ATE (translation m, heading deg, no alignment), RPE per metre, failure "
        "share (> 0.5 m or > 10 deg), time to converge, of a TUM trajectory against a "
        "reference (TUM of the base, or a radish reference-pose file of the laser, taken as "
        "the base: give a TUM for a mounted laser). Poses are paired by nearest stamp.")
    ev.add_argument("estimate", help="TUM trajectory (e.g. DIR/trajectory.tum)")
    ev.add_argument("--ref", dest="reference", required=True, help="reference poses")
    ev.add_argument("--max-dt", type=float, default=0.02,
                    help="stamp tolerance when pairing poses (s, 0.02)")
    ev.add_argument("--out", help="write the report as JSON here")
    ev.add_argument("--plot", metavar="PNG", help="plot errors over time")
    ev.add_argument("--health", metavar="CSV",
                    help="health.csv of the run, for the lost share (default: health.csv "
                    "beside the estimate, when there is one)")
    ev.set_defaults(func=cmd_evaluate)

    mp = sub.add_parser("map", help="build maps from recordings",
                        description="Occupancy maps in the map_server format.")
    msub = mp.add_subparsers(dest="map_command", metavar="MAP_COMMAND")
    mb = msub.add_parser(
        "build", help="log-odds occupancy map along known poses",
        description="Build a map_server map (YAML + PGM) from a recording and known poses "
        "(a TUM trajectory of the base, or a radish *_reference_poses.txt of the laser): "
        "free space is ray-cast to each return, returns are occupied, no-return beams clear "
        "free space up to --free-cutoff.")
    mb.add_argument("recording", help="the recording (bag, bag folder, CARMEN log)")
    mb.add_argument("--poses", required=True, help="TUM file or radish reference-pose file")
    mb.add_argument("--out", required=True, metavar="MAP.yaml", help="map YAML to write")
    mb.add_argument("--resolution", type=float, default=0.05, help="cell size in m (0.05)")
    mb.add_argument("--max-range", type=float, default=30.0,
                    help="returns beyond this count as no return (m, 30)")
    mb.add_argument("--free-cutoff", type=float, default=8.0,
                    help="no-return beams clear free space up to this range (m, 8)")
    mb.add_argument("--hit-margin", type=float, default=0.2,
                    help="a return's beam clears no cell within this distance before it (m, "
                    "0.2): the longer readings of a noisy wall do not erase its near side, "
                    "which would move the mapped wall away from the sensor")
    mb.add_argument("--max-dt", type=float, default=None,
                    help="pose/scan stamp tolerance in s (TUM 0.005, radish exact)")
    mb.add_argument("--mirrors", metavar="mirrors.json",
                    help="tracked mirrors (mcl localize writes them): beams through a mirror "
                    "end at its surface, so the phantom room behind it is not mapped")
    mb.add_argument("--config", help="config YAML (its recording section is used)")
    mb.add_argument("--laser-pose", metavar="X,Y,YAW", help="laser pose in the base frame")
    mb.add_argument("--quiet", action="store_true", help="no progress bar")
    mb.set_defaults(func=cmd_map_build)
    mc = msub.add_parser(
        "clean", help="remove the phantom structure behind mirrors from a map",
        description="Clean an existing map with tracked mirrors (DIR/mirrors.json of mcl "
        "localize, confirmed ones): occupied and free cells behind a mirror, in view through "
        "it and mirror images of the structure in front, become unknown; the mirror surface "
        "becomes occupied. Writes map_server YAML + PGM.")
    mc.add_argument("map", metavar="MAP.yaml", help="the map to clean")
    mc.add_argument("--mirrors", required=True, metavar="mirrors.json",
                    help="tracked mirrors (mcl localize) or any {p1, p2} list")
    mc.add_argument("--out", required=True, metavar="CLEAN.yaml", help="map YAML to write")
    mc.add_argument("--max-range", type=float, default=12.0,
                    help="how far behind a mirror to look (m, 12)")
    mc.add_argument("--keep-free", action="store_true",
                    help="leave phantom free space as it is (only occupied cells go)")
    mc.add_argument("--all-tracks", action="store_true",
                    help="use unconfirmed mirrors too")
    mc.set_defaults(func=cmd_map_clean)
    mp.set_defaults(func=lambda a: (mp.print_help(), EXIT_BAD_INPUT)[1])

    dg = sub.add_parser(
        "diagnose", help="find what the simulation leaves out of a real recording",
        description="Simulate every scan of a recording in the map at its pose, locate where "
        "real and simulated scans disagree, fit candidate sensor effects (held-out block "
        "cross-validation) and write DIR/diagnosis.json, report.md, figures and profile.yaml "
        "(replay with mcl simulate --effects).")
    dg.add_argument("recording", help="the recording (bag, bag folder, CARMEN log)")
    dg.add_argument("--map", required=True, help="map_server YAML")
    dg.add_argument("--out", required=True, metavar="DIR", help="output directory")
    dg.add_argument("--poses", metavar="FILE.tum",
                    help="reference poses of the base (default: localize the recording)")
    dg.add_argument("--initial-pose", metavar="X,Y,YAW",
                    help="initial pose when localizing (default: global)")
    dg.add_argument("--pose-interpolation", choices=("auto", "odometry", "linear"),
                    default="auto", help="poses of the scans between sparse --poses: along "
                    "the odometry, meeting every reference pose (auto: when the poses are "
                    "sparser than the scans) or straight")
    dg.add_argument("--config", help="YAML config (recording and localizer sections)")
    dg.add_argument("--quiet", action="store_true", help="no progress bar")
    dg.set_defaults(func=cmd_diagnose)
    abp = sub.add_parser(
        "ab", help="localize with and without the mirror stage, side by side",
        description="Run the same recording twice, with and without the mirror preprocessing "
        "stage (same config and seed), in parallel processes; write DIR/with_mirror/ and "
        "DIR/without_mirror/ (each what mcl localize writes), DIR/ab.json (ATE, failure "
        "share, update time, mirror-beam share per run) and DIR/report.md with the figures.")
    abp.add_argument("recording", help="the recording (bag, bag folder, CARMEN log)")
    abp.add_argument("--map", required=True, help="map_server YAML")
    abp.add_argument("--out", required=True, metavar="DIR", help="output directory")
    abp.add_argument("--gt", metavar="FILE.tum", help="reference trajectory (ATE, failures)")
    abp.add_argument("--initial-pose", metavar="X,Y,YAW",
                     help="initial base pose in the map frame (default: global localization)")
    abp.add_argument("--config", help="YAML config (the mirror: section configures the stage)")
    abp.add_argument("--seed", type=int, help="random seed (particle_filter.random_seed)")
    abp.add_argument("--workers", type=int, default=2,
                     help="processes (2: both runs at once; 1: one after the other)")
    abp.set_defaults(func=cmd_ab)
    ba = sub.add_parser(
        "batch", help="recordings x configs x seeds x jobs on Dask, one table at the end",
        description="Run every cell of a manifest (runs: recordings with map, optional gt and "
        "initial_pose; configs; seeds; jobs: localize, ab, diagnose) on Dask distributed: an "
        "embedded LocalCluster, or an existing scheduler. Each cell writes what the single "
        "command writes into DIR/<name>/<config>/seed<seed>/<job>/; DIR/results.csv has one "
        "row per cell, DIR/report.md the figures. A rerun skips complete cells. Exit 0: all "
        "ok, 1: some cells failed, 2: usage error.")
    ba.add_argument("manifest", metavar="MANIFEST.yaml", help="the batch manifest")
    ba.add_argument("--out", required=True, metavar="DIR", help="output directory")
    ba.add_argument("--scheduler", metavar="ADDRESS",
                    help="an existing Dask scheduler (tcp://HOST:PORT or a scheduler JSON "
                    "file); default: a LocalCluster on this machine")
    ba.add_argument("--workers", type=int, metavar="N",
                    help="worker processes of the LocalCluster (default: the CPU count); with "
                    "--scheduler: wait for N workers before starting")
    ba.add_argument("--retries", type=int, default=2, metavar="K",
                    help="re-runs of a cell whose worker died or raised (default 2)")
    ba.add_argument("--quiet", action="store_true", help="no progress bar")
    ba.set_defaults(func=cmd_batch)

    nd = sub.add_parser(
        "node", help="run as a ROS 2 node over DDS (a drop-in for nav2_amcl)",
        description="A ROS 2 participant (Cyclone DDS, no ROS installation): subscribes "
        "/scan, /tf, /tf_static, /initialpose (and /map without --map), publishes "
        "/amcl_pose, /particle_cloud, /tf map->odom, /amcl/health and /diagnostics, serves "
        "nav2's reinitialize_global_localization, request_nomotion_update and "
        "set_initial_pose. Prints a 'ready' line once it accepts scans. Reads ROS_DOMAIN_ID "
        "and CYCLONEDDS_URI. SIGINT/SIGTERM: exit 0.")
    nd.add_argument("--map", help="map_server YAML (default: the map topic, transient local)")
    nd.add_argument("--params", metavar="NAV2_PARAMS.yaml",
                    help="nav2 amcl params file as it is (nav2 defaults for missing keys)")
    nd.add_argument("--config", help="YAML config (our sections)")
    nd.add_argument("--initial-pose", metavar="X,Y,YAW",
                    help="initial base pose in the map frame (m, m, rad)")
    nd.add_argument("--global", dest="global_localization", action="store_true",
                    help="start with global localization (default: wait for an initial pose, "
                    "as nav2_amcl)")
    nd.add_argument("--domain-id", type=int, help="DDS domain (default: ROS_DOMAIN_ID or 0)")
    nd.add_argument("--no-mirror", action="store_true",
                    help="run without the mirror preprocessing stage")
    nd.add_argument("--record", metavar="DIR",
                    help="write trajectory.tum, health.csv, summary.json, mirrors.json here")
    nd.add_argument("--seed", type=int, help="random seed (particle_filter.random_seed)")
    nd.set_defaults(func=cmd_node)

    pl = sub.add_parser(
        "play", help="publish a recording over DDS, like ros2 bag play",
        description="Publish a recording's /scan, /tf (odom -> base at each scan), /tf_static "
        "(base -> laser) and /odom on a DDS domain in time order. Waits for a /scan "
        "subscriber first (--wait). With --sync each scan waits for its /amcl_pose.")
    pl.add_argument("recording", help="the recording (bag, bag folder, CARMEN log)")
    pl.add_argument("--rate", type=float, default=1.0,
                    help="playback rate (1: real time, 0: as fast as possible)")
    pl.add_argument("--loop", action="store_true", help="start over at the end")
    pl.add_argument("--domain-id", type=int, help="DDS domain (default: ROS_DOMAIN_ID or 0)")
    pl.add_argument("--sync", action="store_true",
                    help="lock step: after each scan wait (<= 2 s) for its /amcl_pose")
    pl.add_argument("--wait", type=float, default=10.0,
                    help="seconds to wait for a /scan subscriber before playing (10)")
    pl.add_argument("--laser-frame", default="laser", help="frame_id of the scans (laser)")
    pl.add_argument("--config", help="YAML config (its recording section is used)")
    pl.add_argument("--quiet", action="store_true", help="no progress bar")
    pl.set_defaults(func=cmd_play)
    return p


POSE_OPTIONS = ("--initial-pose", "--laser-pose")

# Paths each command reads and writes, by argparse dest: checked before the command runs, so
# a bad path is one line naming it (exit 2), not a failure minutes into a run.
# kinds: "in" an input file; "out_dir" an output folder; "out_file" an output file.
PATH_ARGS: dict[str, dict[str, tuple[str, str]]] = {
    "localize": {"map": ("in", "--map"), "config": ("in", "--config"), "gt": ("in", "--gt"),
                 "out": ("out_dir", "--out")},
    "simulate": {"scene": ("in", "scene"), "effects": ("in", "--effects"),
                 "out": ("out_dir", "--out")},
    "evaluate": {"estimate": ("in", "estimate"), "reference": ("in", "--ref"),
                 "out": ("out_file", "--out"), "plot": ("out_file", "--plot")},
    "map build": {"poses": ("in", "--poses"), "mirrors": ("in", "--mirrors"),
                  "config": ("in", "--config"), "out": ("out_file", "--out")},
    "map clean": {"map": ("in", "MAP.yaml"), "mirrors": ("in", "--mirrors"),
                  "out": ("out_file", "--out")},
    "diagnose": {"map": ("in", "--map"), "poses": ("in", "--poses"),
                 "config": ("in", "--config"), "out": ("out_dir", "--out")},
    "ab": {"map": ("in", "--map"), "gt": ("in", "--gt"), "config": ("in", "--config"),
           "out": ("out_dir", "--out")},
}


def _existing_ancestor(path):
    p = path
    while not os.path.lexists(p):
        parent = p.parent
        if parent == p:
            break
        p = parent
    return p


def _check_input(path, opt: str) -> None:
    from pathlib import Path

    p = Path(path)
    if not p.exists():
        raise CliError(f"{opt} {p} does not exist")
    if p.is_dir():
        raise CliError(f"{opt} {p} is a directory, not a file")
    if not p.is_file():
        raise CliError(f"{opt} {p} is not a regular file")
    if not os.access(p, os.R_OK):
        raise CliError(f"{opt} {p} is not readable (permission denied)")


def _make_dir(p, opt: str, shown) -> None:
    """Create folder ``p`` (and its parents) or raise CliError naming ``opt shown`` and why."""
    where = f"{opt} {shown}"
    if os.path.lexists(p) and not p.is_dir():
        raise CliError(f"{where}: {p} exists and is not a directory")
    anc = _existing_ancestor(p)
    if anc != p and not anc.is_dir():
        raise CliError(f"{where}: cannot create a directory under {anc}, which is a file")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CliError(f"{where}: cannot create the directory {p} ({e.strerror or e})") \
            from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise CliError(f"{where}: the directory {p} is not writable (permission denied)")


def _check_output_dir(path, opt: str) -> None:
    from pathlib import Path

    p = Path(path)
    if os.path.lexists(p) and not p.is_dir():
        kind = "a file" if p.is_file() else "not a directory"
        raise CliError(f"{opt} {p} is {kind}; give a directory for the results")
    _make_dir(p, opt, p)


def _check_output_file(path, opt: str) -> None:
    from pathlib import Path

    p = Path(path)
    if p.is_dir():
        raise CliError(f"{opt} {p} is a directory; give a file name")
    if os.path.lexists(p) and not p.is_file():
        raise CliError(f"{opt} {p} exists and is not a regular file")
    parent = p.parent if str(p.parent) else Path(".")
    _make_dir(parent, opt, p)
    if os.path.exists(p) and not os.access(p, os.W_OK):
        raise CliError(f"{opt} {p} is not writable (permission denied)")


def check_paths(args) -> None:
    """Check the paths of a parsed command line (PATH_ARGS) before the command runs."""
    name = args.command + (f" {args.map_command}" if getattr(args, "map_command", None)
                           else "")
    checks = {"in": _check_input, "out_dir": _check_output_dir,
              "out_file": _check_output_file}
    spec = PATH_ARGS.get(name, {})
    # inputs first: a bad input must not leave a new empty output folder behind
    for kind_first in (True, False):
        for dest, (kind, opt) in spec.items():
            value = getattr(args, dest, None)
            if value is None or (kind == "in") != kind_first:
                continue
            checks[kind](value, opt)


def _resolve_seed_arg(args) -> None:
    """``--seed``: negative means "draw one" (nav2's random_seed -1); resolved here so the
    seed used is the one recorded."""
    if getattr(args, "seed", None) is not None and args.command == "simulate":
        from .config import seed_value

        args.seed = seed_value(args.seed, "--seed")


def _os_error_line(e: OSError) -> str:
    where = f" {e.filename}" if getattr(e, "filename", None) else ""
    return f"cannot access{where}: {e.strerror or e}"


def _join_negative_values(argv: list[str]) -> list[str]:
    """argparse takes "-1.0,2,0" for an option: glue such values to their option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in POSE_OPTIONS and i + 1 < len(argv) and argv[i + 1][:1] == "-" and \
                argv[i + 1][1:2].replace(".", "").isdigit():
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text or type(e).__name__


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(_join_negative_values(argv))
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_BAD_INPUT
    from .errors import MclError

    try:
        check_paths(args)
        _resolve_seed_arg(args)
        return int(args.func(args) or 0)
    except (MclError, CliError) as e:
        if os.environ.get("MCL_DEBUG"):
            raise
        print(f"mcl {args.command}: error: {_one_line(e)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError:
        if os.environ.get("MCL_DEBUG"):
            raise
        print(f"mcl {args.command}: error: out of memory (fewer particles or candidates, a "
              f"smaller map?)", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (UnicodeDecodeError, RecursionError) as e:  # an input file (e.g. mirrors.json)
        if os.environ.get("MCL_DEBUG"):
            raise
        why = ("an input file is not UTF-8 text" if isinstance(e, UnicodeDecodeError)
               else "an input file is nested too deeply to read")
        print(f"mcl {args.command}: error: {why} ({_one_line(e)})", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as e:
        # SIGINT, or SIGTERM/SIGHUP turned into RunInterrupted by a job (results written)
        signum = getattr(e, "signum", 2)
        print(f"mcl {args.command}: interrupted", file=sys.stderr)
        return 128 + signum
    except BrokenPipeError:
        # stdout closed by the reader (``mcl ... | head``): the results are written already;
        # point stdout at devnull so the interpreter's final flush does not fail again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as e:  # a file the user named, a full disk, a permission, mid-run
        if os.environ.get("MCL_DEBUG"):
            raise
        print(f"mcl {args.command}: error: {_os_error_line(e)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as e:  # a bug: still one line, the traceback on request
        if os.environ.get("MCL_DEBUG"):
            raise
        print(f"mcl {args.command}: internal error: {type(e).__name__}: {e} "
              f"(set MCL_DEBUG=1 for a traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
