#!/usr/bin/env python
"""Cost of the mirror stage against the sensor update it precedes (2,000 particles x 60
beams, mcl's LikelihoodFieldModel), side by side, on simulated recordings of the shipped
scenes and (``--real``) on real recordings.

    python benchmarks/bench_mirror.py [--quick] [--scenes corridor_mirror,mirror_room,control]
                                      [--real [fr079,intel,lab]] [--real-scans 600]
                                      [--out benchmarks/results/mirror.json] [--baseline DIR]

Real recordings (``--real``): fr079 (ships, data/radish), intel (../shared/data/radish, the
shipped maps/intel.yaml) and the quickmcl lab bag (../shared/data/quickmcl_lab), localized with
the stage as ``mcl localize`` does (default config; fr079 and intel tracked from their first
reference pose, the lab bag by global localization) for their first ``--real-scans`` scans;
then timed as below. They hold no mirror: the stage's cost there is pure overhead.

Per scene: the scene is simulated (mcl.sim, in memory), localized once with the stage to
record the stage's inputs at every filter update (the scan, the predicted pose and
covariance), then replayed: for every recorded update, in the same loop, back to back,

* ``stage``: ``MirrorStage.process`` (a fresh stage fed the updates in order, so its tracks
  evolve as in the run; numba kernels on one thread, as the stage is sequential), handed
  ``LikelihoodField.score_points`` as the localizer does (it carries its grid: the stage
  scores inside its kernels);
* ``sensor 1T`` / ``sensor 2T``: ``LikelihoodFieldModel.log_likelihood`` for 2,000 particles
  drawn around the pose with the filter's spread, on the 60 beams ``mcl.beams.select_beams``
  picked in the recording run from the stage's output, with numba on 1 and on 2 threads.

Each is repeated ``--reps`` times per update and the minimum kept (the machine is shared: the
minimum is the cost, the rest is other people's load); figures are medians over the updates,
and ``ratio`` is the median of the per-update ratios stage / sensor. Writes a markdown report
next to the JSON. Targets (issue 14): stage <= 0.5x the 1-thread sensor update on the
real recordings, <= 1x in mirror_room.

``--baseline DIR``: DIR holds another version of the ``mirror_pre`` package (``DIR/mirror_pre``,
e.g. ``git archive <commit> mirror_pre | tar -x -C DIR``); it is timed in the same loop on the
same inputs (a fresh stage of its own, replayed after each replay of the stage), so that
before / after figures come from one run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from benchmarks.real_logs import REAL_LOGS  # noqa: E402


class _Capture:
    """While active: every ``MirrorStage.process`` call's inputs and the beams the localizer
    then picks for its sensor update (``mcl.localizer.select_beams``), one entry per filter
    update that ran the stage."""

    def __enter__(self):
        import mcl.localizer as loc_mod
        from mirror_pre import stage as stage_mod

        self.inputs, self.beams = [], []
        self._stage_mod, self._loc_mod = stage_mod, loc_mod
        orig_process = self._orig_process = stage_mod.MirrorStage.process
        orig_select = self._orig_select = loc_mod.select_beams
        cap = self

        def process(stage, r, b, lxy, pose, cov, score, stamp):
            cap.inputs.append((np.array(r), np.array(b), np.array(lxy), np.array(pose),
                               np.array(cov), float(stamp)))
            return orig_process(stage, r, b, lxy, pose, cov, score, stamp)

        def select(*a, **k):
            bs = orig_select(*a, **k)
            if len(cap.beams) < len(cap.inputs):
                cap.beams.append(bs)
            return bs

        stage_mod.MirrorStage.process = process
        loc_mod.select_beams = select
        return self

    def __exit__(self, *exc):
        self._stage_mod.MirrorStage.process = self._orig_process
        self._loc_mod.select_beams = self._orig_select
        n = min(len(self.inputs), len(self.beams))
        self.inputs, self.beams = self.inputs[:n], self.beams[:n]


def record_inputs(scene_name: str):
    """A simulated scene localized once with the stage: (map, [(stage inputs), ...],
    [the sensor update's BeamSet per update])."""
    from mcl.config import Config
    from mcl.localizer import Localizer
    from mcl.sim import load_scene, scene_map, simulate
    from mcl.types import Pose2D
    from mirror_pre import make_stage

    scene = load_scene(ROOT / "configs" / "scenes" / f"{scene_name}.yaml")
    omap = scene_map(scene)
    run = simulate(scene, omap)
    with _Capture() as cap:
        stage = make_stage({})
        loc = Localizer(omap, Config(), run.mount, stage)
        loc.set_pose(Pose2D(*run.truth_poses[0]))
        ot = np.array([o.stamp for o in run.odom])
        for scan in run.scans:
            i = int(np.argmin(np.abs(ot - scan.stamp)))
            loc.update(run.odom[i].pose, scan)
    return omap, cap.inputs, cap.beams, len(run.scans)


# the real recordings (--real): recording, map, reference poses for the start (None: global
# localization, as `mcl localize` without --initial-pose); the table benchmarks/real_logs.py holds
REAL = REAL_LOGS


def record_real(name: str, max_scans: int):
    """A real recording (REAL) localized with the stage for its first ``max_scans`` scans
    (0: all), as `mcl localize` does (default config, tracking from the first reference pose
    or global localization): like record_inputs."""
    from mcl.config import Config
    from mcl.io import open_recording
    from mcl.io.poses import read_poses
    from mcl.localizer import Localizer
    from mcl.maps import load_map
    from mcl.recording import compensate_latency
    from mcl.types import Pose2D
    from mirror_pre import make_stage

    log, map_path, refs = REAL[name]
    if not log.exists():
        raise SystemExit(f"bench_mirror: {name}: {log} not found (../shared/data beside the "
                         "checkout)")
    cfg = Config()
    omap = load_map(map_path)
    n = 0
    with _Capture() as cap, open_recording(log, cfg.recording) as rec:
        loc = Localizer(omap, cfg, rec.laser_mount, make_stage({}))
        if refs is not None:
            loc.set_pose(Pose2D(*read_poses(refs, rec.laser_mount).poses[0]))
        else:
            loc.start_global()
        for frame in compensate_latency(rec.frames(), cfg.recording.scan_latency):
            loc.update(frame.odom, frame.scan)
            n += 1
            if max_scans and n >= max_scans:
                break
    return omap, cap.inputs, cap.beams, n


def load_baseline(path: str):
    """make_stage of the mirror_pre package in ``path``/mirror_pre, imported under another
    name (its modules import each other relatively)."""
    import importlib.util

    init = Path(path) / "mirror_pre" / "__init__.py"
    if not init.is_file():
        raise SystemExit(f"bench_mirror: no mirror_pre package in {path}")
    spec = importlib.util.spec_from_file_location(
        "mirror_pre_baseline", init, submodule_search_locations=[str(init.parent)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules["mirror_pre_baseline"] = mod
    spec.loader.exec_module(mod)
    return mod.make_stage


def bench_scene(name: str, reps: int, n_particles: int = 2000, baseline=None,
                real_scans: int | None = None) -> dict:
    """One scene (simulated) or, with ``real_scans`` (0: all scans), one REAL recording."""
    import numba

    from mcl.config import Config
    from mcl.likelihood import LikelihoodField
    from mcl.sensor import LikelihoodFieldModel
    from mirror_pre import make_stage

    t0 = time.perf_counter()
    if real_scans is None:
        omap, inputs, beam_sets, n_scans = record_inputs(name)
    else:
        omap, inputs, beam_sets, n_scans = record_real(name, real_scans)
    if not inputs:
        raise SystemExit(f"bench_mirror: {name}: the stage never ran")
    cfg = Config()
    field = LikelihoodField(omap, cfg.laser)
    model = LikelihoodFieldModel(field, cfg.laser)
    rng = np.random.default_rng(0)
    stage = make_stage({})
    st_ms, s1_ms, s2_ms, ratio, ratio2 = [], [], [], [], []
    beams_per = []
    for (r, b, lxy, pose, cov, stamp), beams in zip(inputs, beam_sets):
        # the stage, once (it is stateful): replayed from scratch below, the minimum kept
        numba.set_num_threads(1)
        t = time.perf_counter()
        stage.process(r, b, lxy, pose, cov, field.score_points, stamp)
        ts = (time.perf_counter() - t) * 1e3
        beams_per.append(beams.ranges.size)
        std = np.sqrt(np.clip(np.diag(cov), 1e-6, None))
        parts = pose + rng.normal(0.0, 1.0, size=(n_particles, 3)) * std
        best = {}
        for threads in (1, 2):
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
            model.log_likelihood(parts, beams)
            tm = []
            for _ in range(reps):
                t = time.perf_counter()
                model.log_likelihood(parts, beams)
                tm.append((time.perf_counter() - t) * 1e3)
            best[threads] = min(tm)
        numba.set_num_threads(1)
        st_ms.append(ts)
        s1_ms.append(best[1])
        s2_ms.append(best[2])
        ratio.append(ts / best[1])
        ratio2.append(ts / best[2])
    # the stage again, replayed from scratch several times: min per update (each round: a
    # replay of the stage, then one of the baseline on the same inputs)
    def replay(factory):
        stage = factory({})
        times = []
        for r, b, lxy, pose, cov, stamp in inputs:
            t = time.perf_counter()
            stage.process(r, b, lxy, pose, cov, field.score_points, stamp)
            times.append((time.perf_counter() - t) * 1e3)
        return times, stage

    replays = [st_ms]
    base_replays = []
    if baseline is not None:  # its first pass compiles or loads its kernels: not timed
        replay(baseline)
    for _ in range(max(reps // 3, 1)):
        times, stage = replay(make_stage)
        replays.append(times)
        if baseline is not None:
            base_replays.append(replay(baseline)[0])
    st_min = np.min(np.array(replays), axis=0)
    s1 = np.array(s1_ms)
    s2 = np.array(s2_ms)
    summ = stage.summary()
    extra = {}
    if base_replays:
        b_min = np.min(np.array(base_replays), axis=0)
        extra = {"baseline_stage_ms_median": float(np.median(b_min)),
                 "baseline_stage_ms_p90": float(np.percentile(b_min, 90)),
                 "baseline_ratio_1t_median": float(np.median(b_min / s1)),
                 "speedup_median": float(np.median(b_min / st_min))}
    return {
        "scene": name, "real": real_scans is not None, "updates": len(inputs),
        "scans": n_scans,
        "beams_per_scan": int(r.size), "beams_used_median": float(np.median(beams_per)),
        "particles": n_particles,
        "stage_ms_median": float(np.median(st_min)),
        "stage_ms_p90": float(np.percentile(st_min, 90)),
        "stage_ms_max": float(np.max(st_min)),
        "sensor_1t_ms_median": float(np.median(s1)),
        "sensor_2t_ms_median": float(np.median(s2)),
        "ratio_1t_median": float(np.median(st_min / s1)),
        "ratio_2t_median": float(np.median(st_min / s2)),
        "ratio_1t_p90": float(np.percentile(st_min / s1, 90)),
        "stage_below_sensor_share_1t": float(np.mean(st_min < s1)),
        "mirrors_tracked": summ["n_tracks"], "mirrors_confirmed": summ["n_confirmed"],
        "candidates_per_scan": summ["candidates"] / max(summ["scans"], 1),
        "wall_s": time.perf_counter() - t0,
        **extra,
    }


def report(results: list[dict], meta: dict) -> str:
    lines = ["# Mirror stage cost vs the sensor update", "",
             f"{meta['when']}; {meta['cpu']}, {meta['cores']} cores; Python "
             f"{meta['python']}, numpy {meta['numpy']}, numba {meta['numba']}; load average "
             f"at start {meta['load']}. Sensor update: LikelihoodFieldModel.log_likelihood, "
             "2,000 particles x 60 beams (the beams the localizer picked); stage: "
             "MirrorStage.process on the full scan, one thread; real recordings (name without "
             "a scene file) localized as `mcl localize` does, their first scans. Figures: "
             "medians over the filter updates of the minimum over repetitions.", "",
             "| scene | updates | candidates / scan | confirmed mirrors | stage ms (p90) | "
             "sensor ms 1T | sensor ms 2T | stage / sensor 1T | stage / sensor 2T | "
             "updates with stage < sensor 1T |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(
            f"| {r['scene']} | {r['updates']} | {r['candidates_per_scan']:.1f} | "
            f"{r['mirrors_confirmed']} | {r['stage_ms_median']:.3f} "
            f"({r['stage_ms_p90']:.3f}) | {r['sensor_1t_ms_median']:.3f} | "
            f"{r['sensor_2t_ms_median']:.3f} | {r['ratio_1t_median']:.2f} | "
            f"{r['ratio_2t_median']:.2f} | {r['stage_below_sensor_share_1t']:.0%} |")
    if any("baseline_stage_ms_median" in r for r in results):
        lines += ["", f"Baseline: {meta.get('baseline_label')}, timed in the same run on the same "
                  "inputs:", "",
                  "| scene | baseline stage ms (p90) | stage ms (p90) | baseline / sensor 1T | "
                  "stage / sensor 1T | speed-up |", "|---|---|---|---|---|---|"]
        for r in results:
            if "baseline_stage_ms_median" not in r:
                continue
            lines.append(
                f"| {r['scene']} | {r['baseline_stage_ms_median']:.3f} "
                f"({r['baseline_stage_ms_p90']:.3f}) | {r['stage_ms_median']:.3f} "
                f"({r['stage_ms_p90']:.3f}) | {r['baseline_ratio_1t_median']:.2f} | "
                f"{r['ratio_1t_median']:.2f} | {r['speedup_median']:.1f}x |")
    lines += ["", "Targets (issue 14): stage <= 0.5x the 1-thread sensor update on the real "
              "recordings, <= 1x in mirror_room.", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", default="corridor_mirror,mirror_room,control",
                    help="simulated scenes (configs/scenes), comma-separated ('' for none)")
    ap.add_argument("--real", nargs="?", const=",".join(REAL), default="",
                    help="also the real recordings, comma-separated (default all of "
                         f"{','.join(REAL)}; fr079 ships, the others from ../shared/data)")
    ap.add_argument("--real-scans", type=int, default=600,
                    help="scans per real recording (0: all; default 600)")
    ap.add_argument("--reps", type=int, default=9)
    ap.add_argument("--quick", action="store_true", help="3 repetitions")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "mirror.json"))
    ap.add_argument("--baseline", default=None,
                    help="a directory holding another mirror_pre package to time alongside")
    ap.add_argument("--baseline-label", default="the mirror_pre package given by --baseline",
                    help="what the baseline is, for the report (no machine paths there)")
    args = ap.parse_args(argv)
    reps = 3 if args.quick else args.reps
    import numba
    from machine import cpu_model

    meta = {"when": time.strftime("%Y-%m-%d %H:%M:%S"), "cpu": cpu_model(),
            "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "numba": numba.__version__,
            "load": [round(v, 2) for v in os.getloadavg()],
            "baseline_label": args.baseline_label}
    baseline = load_baseline(args.baseline) if args.baseline else None
    results = [bench_scene(s.strip(), reps, baseline=baseline)
               for s in args.scenes.split(",") if s.strip()]
    for name in (s.strip() for s in args.real.split(",") if s.strip()):
        if name not in REAL:
            ap.error(f"--real: unknown recording {name!r} (known: {', '.join(REAL)})")
        results.append(bench_scene(name, reps, baseline=baseline,
                                   real_scans=max(args.real_scans, 0)))
    if not results:
        ap.error("nothing to run: give --scenes and/or --real")
    text = report(results, meta)
    print(text)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"meta": meta, "results": results}, indent=2))
    out.with_suffix(".md").write_text(text)
    return 0 if all(math.isfinite(r["stage_ms_median"]) for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
