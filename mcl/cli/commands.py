"""The file commands (localize, simulate, map build / clean, evaluate, diagnose, ab, batch):
each builds its inputs from the options, calls one job in mcl.jobs and prints a summary."""

from __future__ import annotations

import json
import sys

from .common import CliError, Progress, config_from_args, pose_triple


def cmd_localize(args) -> int:
    from ..jobs.localize import localize
    from ..types import Pose2D

    config = config_from_args(args)
    pose = (Pose2D(*pose_triple(args.initial_pose, "--initial-pose"))
            if args.initial_pose is not None else None)
    if pose is not None and args.global_localization:
        raise CliError("give either --initial-pose or --global, not both")
    with Progress("localize", not args.quiet) as bar:
        result = localize(args.recording, args.map, args.out, config=config,
                               initial_pose=pose, global_localization=args.global_localization,
                               gt=args.gt, mirror=not args.no_mirror, config_path=args.config,
                               progress=bar, mcap=not args.no_mcap, viz=args.viz)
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
    for key, name in (("run_file", "run.mcap"), ("rerun_file", "run.rrd")):
        if (s.get(key) or {}).get("error"):
            print(f"mcl localize: warning: {name} incomplete: {s[key]['error']}",
                  file=sys.stderr)
    print(f"results in {args.out}/ (trajectory.tum, health.csv, summary.json, config.yaml, "
          f"trajectory.png{', run.mcap' if 'run_file' in s else ''}"
          f"{', run.rrd' if 'rerun_file' in s else ''})")
    if result.error is not None:
        raise result.error
    return 0


def cmd_simulate(args) -> int:
    from ..jobs.simulate import simulate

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
    from ..jobs.mapping import build_map

    config = config_from_args(args)
    with Progress("map build", not args.quiet) as bar:
        info = build_map(args.recording, args.poses, args.out, config=config,
                              resolution=args.resolution, max_dt=args.max_dt, progress=bar,
                              max_range=args.max_range, free_cutoff=args.free_cutoff,
                              hit_margin=args.hit_margin, mirrors=args.mirrors)
    print(f"{info['width']} x {info['height']} cells at {info['resolution']} m from "
          f"{info['scans_used']} of {info['scans']} scans -> {info['map']}")
    return 0


def cmd_evaluate(args) -> int:
    from ..evaluation import evaluate, pose_errors
    from ..io.poses import read_poses
    from ..io.tum import read_tum
    from ..jsonutil import jsonable

    est = read_tum(args.estimate)
    ref = read_poses(args.reference)
    report = evaluate(est, ref, max_dt=args.max_dt)
    from pathlib import Path as _Path

    health_csv = args.health or _Path(args.estimate).with_name("health.csv")
    if args.health or _Path(health_csv).is_file():  # mcl localize writes it beside the TUM
        from ..recorder import health_summary, read_health_csv

        report["health"] = health_summary(*read_health_csv(health_csv))
        report["lost_share"] = report["health"]["lost_share"]
    text = json.dumps(jsonable(report), indent=2, allow_nan=False)
    if args.out:
        from pathlib import Path

        Path(args.out).write_text(text + "\n")
    if args.plot:
        import numpy as np

        from ..plotting import plot_errors

        st, te, ye = pose_errors(est, ref, max_dt=args.max_dt)
        plot_errors(st, te, np.degrees(ye), args.plot)
    print(text)
    return 0


def cmd_diagnose(args) -> int:
    from ..jobs.diagnose import diagnose
    from ..types import Pose2D

    config = config_from_args(args)
    pose = (Pose2D(*pose_triple(args.initial_pose, "--initial-pose"))
            if args.initial_pose is not None else None)
    if getattr(args, "sim", None) is not None:
        return _diagnose_sim(args, config, pose)
    if getattr(args, "sim_poses", None) is not None or getattr(args, "pair", None):
        raise CliError("--sim-poses and --pair go with --sim SIM_RECORDING")
    with Progress("diagnose", not args.quiet) as bar:
        doc = diagnose(args.recording, args.map, args.out, poses=args.poses, initial_pose=pose,
                       config=config, progress=bar,
                       pose_interpolation=args.pose_interpolation)
    found = ", ".join(f["effect"] for f in doc["findings"]) or "nothing significant missing"
    print(f"{doc['scans']} scans in {doc['wall_s']:.1f} s: {found}; results in {args.out}/ "
          f"(diagnosis.json, report.md, report.html, profile.yaml)")
    return 0


def _diagnose_sim(args, config, pose) -> int:
    """``mcl diagnose REAL --sim SIM``: against the user's simulator recording."""
    from pathlib import Path

    from ..jobs.diagnose_sim import diagnose_sim

    if not Path(args.sim).exists():
        raise CliError(f"--sim {args.sim} does not exist")
    with Progress("diagnose", not args.quiet) as bar:
        doc = diagnose_sim(args.recording, args.map, args.out, args.sim, poses=args.poses,
                           sim_poses=args.sim_poses, pair=args.pair, initial_pose=pose,
                           config=config, progress=bar)
    found = ", ".join(f"{f['effect']} ({f['relation'].replace('_', ' ')})"
                      for f in doc["findings"]) or "nothing missing from your simulator"
    imp = doc["improvement"]
    print(f"{doc['pairing']['pairs']} pairs by {doc['pairing']['mode']} in {doc['wall_s']:.1f} "
          f"s: {found}; held out per beam RMSE {imp['before']['residual_rmse_m']:.4f} -> "
          f"{imp['after']['residual_rmse_m']:.4f} m, log-likelihood "
          f"{imp['before']['loglik_per_beam']:.3f} -> {imp['after']['loglik_per_beam']:.3f}; "
          f"results in {args.out}/ (diagnosis.json, report.md, profile.yaml)")
    return 0


def cmd_ab(args) -> int:
    from ..jobs import ab as ab_job

    config = config_from_args(args)
    pose = pose_triple(args.initial_pose, "--initial-pose") if args.initial_pose is not None \
        else None
    doc = ab_job.run_ab(args.recording, args.map, args.out, gt=args.gt, initial_pose=pose,
                        config_path=args.config, config=config,
                        global_localization=pose is None, workers=args.workers,
                        mcap=not getattr(args, "no_mcap", False))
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
    print(f"results in {args.out}/ (ab.json, report.md, report.html, with_mirror/, "
          f"without_mirror/)")
    return 0


def cmd_batch(args) -> int:
    from ..jobs.batch import batch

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
    print(f"results in {args.out}/ (results.csv, report.md, report.html, "
          f"<name>/<config>/seed<seed>/<job>/)")
    return 0 if res.n_failed == 0 else 1


def cmd_map_clean(args) -> int:
    from ..mirror_maps import clean_map_file

    info = clean_map_file(args.map, args.mirrors, args.out, max_range=args.max_range,
                          clear_free=not args.keep_free, all_tracks=args.all_tracks)
    print(f"{info['n_mirrors']} mirrors: {info['phantom_occupied']} phantom occupied and "
          f"{info['phantom_free']} phantom free cells made unknown, {info['mirror_cells']} "
          f"mirror cells marked occupied -> {info['map']}")
    return 0
