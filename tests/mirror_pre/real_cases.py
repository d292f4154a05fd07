"""Mirror cases made from the shipped real logs (issue 14, part 2): a straight mapped wall
segment of fr079 / intel is made a mirror with :func:`mcl.sim.inject.inject_mirror` (every
beam that returned from it re-ranged as a mirror would, cast on through the map built from the
log, at the scan's GMapping reference pose carried along the odometry between reference poses;
everything else as recorded), then the log is
localized from its first reference pose with and without the mirror stage (default config),
in memory. Used by tests/mirror_pre/test_mirror_real.py and benchmarks/bench_mirror_real.py.

* :data:`CASES`: name -> (log, the rough segment the wall is fitted to
  (:func:`mcl.sim.inject.fit_wall_segment`), the scan slice the fast test uses);
* :func:`make_case` -> :class:`Case` (the injected frames, the truth, the reference, map);
* :func:`localize_frames` -> :class:`Run` (poses, ATE against the reference, the stage);
* :func:`score_case` -> the figures (endpoint RMSE and angle of the confirmed mirror against
  the injected one, false mirrors, beams folded against the re-ranged ones, ATE with /
  without).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared" / "data"
LOGS = {
    "fr079": (REPO / "data/radish/fr079.clf.bz2", REPO / "data/radish/fr079_reference_poses.txt",
              REPO / "maps/fr079.yaml"),
    "intel": (SHARED / "radish/intel.clf.bz2", SHARED / "radish/intel_reference_poses.txt",
              REPO / "maps/intel.yaml"),
}
# name: (log, rough wall segment (x1, y1, x2, y2) fitted to the map's cells, band m,
#        scans of the fast slice)
CASES = {
    # fr079's big room (x 2.5..10, y -7.5..-2.5), its south wall x 3.8..7.0 (3.2 m), seen
    # from the two loops the robot drives in the room
    "fr079_room": ("fr079", (3.8, -7.5, 7.0, -7.62), 0.15, (3150, 3520)),
    # fr079's main corridor, the south wall between the door frame at x -6.5 and the corner
    # at -3.1, 0.4 m short of each (2.4 m; a mirror ending in a corner has no depth edge at
    # that end: the image continues the wall across the corner), seen along the corridor
    # from both directions
    "fr079_corridor": ("fr079", (-6.0, -1.08, -3.6, -1.27), 0.12, (100, 320)),
    # intel: the wall x 0.75, y -4.3..-1.5 (2.8 m) east of the north-south corridor at x -1.5
    "intel_hall": ("intel", (0.75, -4.3, 0.75, -1.5), 0.15, (10140, 10330)),
    # intel's south corridor, its north wall x 1.3..4.9 (3.6 m)
    "intel_corridor": ("intel", (1.3, -18.08, 4.9, -17.94), 0.12, (780, 1040)),
}


def available(name: str) -> bool:
    return all(p.exists() for p in LOGS[CASES[name][0]])


@lru_cache(maxsize=4)
def load_log(log: str):
    """(frames, laser mount, reference Trajectory of the base, map) of a shipped log."""
    from mcl.io import open_recording
    from mcl.io.poses import read_poses
    from mcl.maps import load_map

    path, ref_path, map_path = LOGS[log]
    with open_recording(path) as rec:
        frames = list(rec.frames())
        mount = rec.laser_mount
        ref = read_poses(ref_path, mount)
        stats = rec.stats
    return frames, mount, ref, load_map(map_path), stats


@lru_cache(maxsize=4)
def scan_poses(log: str) -> np.ndarray:
    """The pose of every scan the injection uses: the reference poses carried along the
    odometry between them (mcl.sim.inject.poses_along_odometry; fr079's reference covers
    4791 of 4934 scans, intel's 910 of 13631)."""
    from mcl.sim.inject import poses_along_odometry

    frames, _, ref, _, _ = load_log(log)
    return poses_along_odometry(frames, ref)


@dataclass
class Case:
    name: str
    frames: list
    mount: object
    reference: object  # Trajectory (base, map frame)
    omap: object
    truth: object  # mcl.sim.inject.MirrorTruth
    segment: tuple


def _recording(frames, mount):
    """The frames (in memory) as a Recording with the log's mount (what the injection reads)."""
    from mcl.recording import Recording

    class Frames(Recording):
        def frames(self):
            yield from frames

    rec = Frames()
    rec.laser_mount = mount
    return rec


def make_case(name: str, scans: tuple | None = None) -> Case:
    """The injected case ``name``; ``scans`` (start, stop) a slice of the log's frames."""
    from mcl.sim.inject import fit_wall_segment, inject_mirror

    log, rough, band, _ = CASES[name]
    frames, mount, ref, omap, _ = load_log(log)
    poses = scan_poses(log)
    if scans is not None:
        frames = frames[scans[0]:scans[1]]
        poses = poses[scans[0]:scans[1]]
    seg = fit_wall_segment(omap, rough[:2], rough[2:], band_m=band)
    new, truth = inject_mirror(_recording(frames, mount), omap, poses, seg)
    return Case(name, list(new.frames()), mount, ref, omap, truth, seg)


@dataclass
class Run:
    stamps: np.ndarray
    poses: np.ndarray
    ate: dict
    stage: object | None
    rows: np.ndarray | None  # frame row of every scan the stage processed
    folded: np.ndarray | None  # (processed scans, beams)


def localize_frames(frames, omap, mount, reference, mirror: bool,
                    options: dict | None = None, seed: int | None = None) -> Run:
    """Track from the reference pose at the first frame (default config, the README's main
    job's settings; ``seed`` another particle_filter.random_seed), with or without the stage
    (recording every scan it processed)."""
    from mcl.config import Config
    from mcl.evaluation import evaluate
    from mcl.localizer import Localizer
    from mcl.recording import compensate_latency
    from mcl.trajectory import Trajectory
    from mcl.types import Pose2D
    from mirror_pre import make_stage

    config = Config()
    if seed is not None:
        config = config.replace(particle_filter={"random_seed": int(seed)})
    stage = make_stage(options or {}) if mirror else None
    if stage is not None:
        stage.record = True
    loc = Localizer(omap, config, mount, stage)
    st0 = frames[0].scan.stamp
    p0 = reference.interpolate(st0)
    if not np.isfinite(p0).all():
        p0 = reference.poses[int(np.argmin(np.abs(reference.stamps - st0)))]
    loc.set_pose(Pose2D(*p0))
    stamps, poses = [], []
    for f in compensate_latency(iter(frames), config.recording.scan_latency):
        est = loc.update(f.odom, f.scan)
        stamps.append(f.scan.stamp)
        poses.append(est.pose.as_array())
    stamps, poses = np.asarray(stamps), np.asarray(poses)
    ate = evaluate(Trajectory(stamps, poses), reference)
    rows = folded = None
    if stage is not None:
        rows = np.searchsorted(stamps, [r["stamp"] for r in stage.records])
        folded = np.array([r["folded"] for r in stage.records], dtype=bool).reshape(
            len(stage.records), -1)
    return Run(stamps, poses, ate, stage, rows, folded)


def score_case(case: Case, with_stage: Run, without: Run) -> dict:
    """The case's figures: the confirmed mirrors against the injected one
    (mirror_pre.evaluation.mirror_errors), the folded beams against the re-ranged ones
    (caught: folded re-ranged beams / re-ranged beams; other: folded beams not re-ranged /
    all such beams, the mirror's own surface left out), ATE with / without the stage."""
    from mirror_pre.evaluation import mirror_errors

    x1, y1, x2, y2 = case.segment
    err = mirror_errors(with_stage.stage.summary()["mirrors"],
                        [{"p1": [x1, y1], "p2": [x2, y2]}])
    rer = case.truth.rerange[with_stage.rows]
    surf = case.truth.surface[with_stage.rows]
    fo = with_stage.folded
    nb = min(fo.shape[1], rer.shape[1])
    fo, rer, surf = fo[:, :nb], rer[:, :nb], surf[:, :nb]
    other = ~rer & ~surf
    pm = err["per_mirror"][0]
    return {
        "case": case.name, "scans": len(case.frames), "segment": [round(v, 3) for v in
                                                                  case.segment],
        "length_m": math.dist(case.segment[:2], case.segment[2:]),
        "rerange_beams": int(case.truth.rerange.sum()),
        "scans_with_mirror": int(case.truth.rerange.any(axis=1).sum()),
        "endpoint_rmse_m": err["endpoint_rmse_m"], "angle_deg": err["angle_rmse_deg"],
        "endpoint_errors_m": pm.get("endpoint_errors_m"), "est_length_m": pm.get("length_m"),
        "matched": err["matched"], "false": err["false"],
        "false_estimates": err["false_estimates"],
        "caught_share": float((fo & rer).sum() / max(1, rer.sum())),
        "wrong_share": float((fo & other).sum() / max(1, other.sum())),
        "ate_with_m": with_stage.ate["ate_m"], "ate_without_m": without.ate["ate_m"],
        "ate_with_deg": with_stage.ate["ate_deg"], "ate_without_deg": without.ate["ate_deg"],
        "fail_with": with_stage.ate["fail_share"], "fail_without": without.ate["fail_share"],
    }


def run_case(name: str, scans: tuple | None = None, options: dict | None = None,
             seed: int | None = None) -> dict:
    """make_case, then localize_frames with and without the stage (the same ``seed``), then
    score_case."""
    case = make_case(name, scans)
    w = localize_frames(case.frames, case.omap, case.mount, case.reference, True, options, seed)
    wo = localize_frames(case.frames, case.omap, case.mount, case.reference, False, None, seed)
    r = score_case(case, w, wo)
    r["seed"] = seed
    return r
