"""The live commands: ``mcl node`` (a ROS 2 amcl peer) and ``mcl play`` (publish a
recording), with the signal handling that lets them stop cleanly."""

from __future__ import annotations

import os
import sys

from .common import CliError, Progress, pose_triple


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
    from ..config import load_config
    from ..ros2.node import NodeOptions, load_saved_pose
    from ..types import Pose2D

    if args.params and args.config:
        raise CliError("give either --params (a nav2 amcl params file) or --config, not both")
    if args.initial_pose is not None and args.global_localization:
        raise CliError("give either --initial-pose or --global, not both")
    if getattr(args, "viz", None) and not args.record:
        raise CliError("--viz writes DIR/run.rrd: give --record DIR as well")
    report: dict = {}
    opts: dict = {}
    if args.params:
        from ..nav2_params import load_nav2_params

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
        opts["initial_pose"] = Pose2D(*pose_triple(args.initial_pose, "--initial-pose"))
    if args.global_localization:
        opts.pop("initial_pose", None)
        opts["global_localization"] = True
    return config, NodeOptions(**opts), report


def cmd_node(args) -> int:
    from ..jobs.node import run_node
    from ..ros2.transport import domain_id_from_env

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
                           on_ready=ready, params_report=report,
                           mcap=not getattr(args, "no_mcap", False),
                           viz=getattr(args, "viz", None))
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
    from ..config import load_config
    from ..jobs.play import play
    from ..ros2.transport import domain_id_from_env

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
