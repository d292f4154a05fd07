"""The argument parser: one subcommand per job, its options and help."""

from __future__ import annotations

import argparse

from .commands import (
    cmd_ab,
    cmd_batch,
    cmd_diagnose,
    cmd_evaluate,
    cmd_localize,
    cmd_map_build,
    cmd_map_clean,
    cmd_simulate,
)
from .common import EXIT_BAD_INPUT
from .live import cmd_node, cmd_play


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
    lo.add_argument("--no-mcap", action="store_true",
                    help="do not write DIR/run.mcap (the run for Foxglove / RViz / evo)")
    lo.add_argument("--viz", choices=["rerun"],
                    help="also log the run to DIR/run.rrd for the rerun viewer (needs the "
                    "rerun-sdk package: the 'rerun' extra)")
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
    # against the user's own simulator (mcl.jobs.diagnose_sim)
    dg.add_argument("--sim", metavar="SIM_RECORDING",
                    help="diagnose against your simulator's recording of the same run instead "
                    "of our simulation of the map: what your simulator leaves out")
    dg.add_argument("--sim-poses", metavar="FILE.tum",
                    help="with --sim: the poses your simulator rendered its recording at")
    dg.add_argument("--pair", choices=("stamp", "pose"),
                    help="with --sim: pair scans by stamp (default when the stamps overlap) "
                    "or by nearest pose")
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
    abp.add_argument("--no-mcap", action="store_true",
                     help="do not write run.mcap in with_mirror/ and without_mirror/")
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
                    help="write trajectory.tum, health.csv, summary.json, mirrors.json, "
                    "run.mcap here")
    nd.add_argument("--no-mcap", action="store_true",
                    help="with --record: do not write run.mcap")
    nd.add_argument("--viz", choices=["rerun"],
                    help="with --record: also log the run to DIR/run.rrd for the rerun viewer "
                    "(needs the rerun-sdk package: the 'rerun' extra)")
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
