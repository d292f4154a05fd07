#!/usr/bin/env python
"""Golden runs of the mirror stage: record its outputs with one version of the code, check
another version against them bit for bit.

    PYTHONPATH=<tree> python benchmarks/golden_mirror.py record DIR [--quick]
    PYTHONPATH=<tree> python benchmarks/golden_mirror.py compare DIR_BEFORE DIR_AFTER

``record`` (the tree on PYTHONPATH is the one measured; run it once with a checkout of the old
commit, e.g. ``git archive <commit> | tar -x -C /tmp/base``, and once with the new one):

* every scene of ``configs/scenes`` is simulated with a fixed seed (``mcl.jobs.simulate``, what
  ``mcl simulate`` calls) and localized from its first true pose with the mirror stage and a
  fixed seed (``mcl.jobs.localize``, what ``mcl localize`` calls): ``trajectory.tum`` and
  ``mirrors.json`` are kept, and every call of the stage (inputs, folded ranges, report);
* the real recordings: the quickmcl lab bag (global localization) and the first
  ``--fr079-scans`` scans of fr079 (from its first reference pose), the same way;
* the recorded stage inputs are replayed through fresh stages with other options (fold
  ``drop`` / ``reflect``, ``surface_from: track``, ``endpoint_mode: farthest``, thinned gaps,
  the run's mirrors as known mirrors) and with a plain scoring function (no grid: the stage
  calls it), each output kept;
* DIR/golden.json: a SHA-256 per file and per replay (the folded ranges of every scan, the
  reports, the summaries without timings), DIR/*/ the files themselves.

``compare`` prints every difference and exits 1 if there is one.
"""

from __future__ import annotations

import argparse
import bz2
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"  # ../shared beside the checkout
SCENES = ["mirror_room", "mirror_office", "corridor_mirror", "corridor_end_mirror",
          "glass_office", "control", "corner_mirror", "hall_side_mirror", "demo_office"]
SEED = 7
VARIANTS = {
    "drop": {"fold": "drop"},
    "reflect": {"fold": "reflect"},
    "track_surface": {"surface_from": "track", "fold_min_scans": 3},
    "farthest": {"endpoint_mode": "farthest", "measure_every": 1, "max_gap_points": 12,
                 "max_refine": 2, "refine_line": False},
    "no_grow": {"grow_m": 0.0, "fold_unconfirmed": False, "behind_share": 2.0},
}


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _clean(summary: dict) -> dict:
    """A stage summary without its timings (the only part that is not deterministic) and
    with the known-mirrors path relative to the run (the runs lie in different folders)."""
    out = {k: v for k, v in summary.items() if not k.startswith("stage_ms")}
    opts = out.get("options")
    if isinstance(opts, dict) and opts.get("known_mirrors"):
        out["options"] = {**opts, "known_mirrors": Path(opts["known_mirrors"]).name}
    return out


class Spy:
    """Wraps MirrorStage.process: keeps every call's inputs and outputs."""

    def __init__(self):
        self.calls = []

    def __enter__(self):
        import mirror_pre

        cls = mirror_pre.MirrorStage
        self.cls, self.orig = cls, cls.process
        spy = self

        def process(stage, r, b, lxy, pose, cov, score, stamp):
            out, rep = spy.orig(stage, r, b, lxy, pose, cov, score, stamp)
            spy.calls.append((np.array(r), np.array(b), np.array(lxy), np.array(pose),
                              np.array(cov), float(stamp), np.array(out), dict(rep)))
            spy.score = score
            return out, rep

        cls.process = process
        return self

    def __exit__(self, *exc):
        self.cls.process = self.orig


def hash_calls(outs, reports) -> dict:
    h = hashlib.sha256()
    for o in outs:
        h.update(np.ascontiguousarray(o, dtype=np.float64).tobytes())
    return {"folded": h.hexdigest(),
            "reports": sha(json.dumps(reports, sort_keys=True, default=float).encode()),
            "n": len(outs)}


def replay(calls, score, options: dict, plain: bool = False):
    from mirror_pre import make_stage

    stage = make_stage(options)
    outs, reps = [], []
    f = (lambda pts: score(pts)) if plain else score  # a plain callable: no grid attributes
    for r, b, lxy, pose, cov, stamp, _, _ in calls:
        o, rep = stage.process(r, b, lxy, pose, cov, f, stamp)
        outs.append(np.array(o))
        reps.append(rep)
    return outs, reps, _clean(stage.summary())


def run_one(name, recording, map_path, out, init, gt=None):
    from mcl.config import Config
    from mcl.jobs.localize import localize

    cfg = Config().replace(particle_filter={"random_seed": SEED})
    with Spy() as spy:
        localize(recording, map_path, out, config=cfg, initial_pose=init,
                 global_localization=init is None, gt=gt, mirror=True)
    calls = spy.calls
    res = {}
    for f in ("trajectory.tum", "mirrors.json"):
        p = out / f
        res[f] = sha(p.read_bytes()) if p.exists() else None
    summ = json.loads((out / "summary.json").read_text())
    res["stage_summary"] = sha(json.dumps(_clean(summ.get("mirror", {})), sort_keys=True)
                               .encode())
    outs = [c[6] for c in calls]
    res["run_stage"] = hash_calls(outs, [c[7] for c in calls])
    np.savez_compressed(out / "stage_out.npz", *outs)
    res["n_beams_changed"] = int(sum(int(np.sum(~(np.asarray(c[6]) == np.asarray(c[0]))))
                                     for c in calls))
    score = spy.score if calls else None
    variants = dict(VARIANTS)
    mj = out / "mirrors.json"
    if mj.exists() and json.loads(mj.read_text()):
        variants["known"] = {"known_mirrors": str(mj)}
    for vname, opts in variants.items():
        o, reps, summary = replay(calls, score, opts)
        res[f"replay_{vname}"] = {**hash_calls(o, reps),
                                  "summary": sha(json.dumps(summary, sort_keys=True,
                                                            default=str).encode()),
                                  "n_changed": int(sum(int(np.sum(~(a == c[0])))
                                                       for a, c in zip(o, calls)))}
    o, reps, summary = replay(calls, score, {}, plain=True)
    res["replay_plain_score"] = {**hash_calls(o, reps),
                                 "summary": sha(json.dumps(summary, sort_keys=True,
                                                           default=str).encode())}
    print(f"{name}: {len(calls)} stage calls, {res['n_beams_changed']} beams changed, "
          f"mirrors.json {res['mirrors.json'] and res['mirrors.json'][:12]}", flush=True)
    return res


def fr079_prefix(n_scans: int, dst: Path) -> Path:
    src = ROOT / "data" / "radish" / "fr079.clf.bz2"
    lines, k = [], 0
    with bz2.open(src, "rt") as fh:
        for line in fh:
            if line.startswith("FLASER"):
                if k == n_scans:
                    break
                k += 1
            lines.append(line)
    p = dst / "fr079_prefix.clf"
    p.write_text("".join(lines))
    return p


def record(dst: Path, quick: bool, fr079_scans: int) -> None:
    from mcl.jobs.simulate import simulate
    from mcl.types import Pose2D

    dst.mkdir(parents=True, exist_ok=True)
    golden = {}
    scenes = SCENES[:2] if quick else SCENES
    for s in scenes:
        sim = dst / "sim" / s
        info = simulate(ROOT / "configs" / "scenes" / f"{s}.yaml", sim, seed=SEED,
                        overwrite=True)
        golden[s] = run_one(s, info["recording"], ROOT / "maps" / f"{s}.yaml", dst / s,
                            Pose2D(*info["initial_pose"]), gt=sim / "truth.tum")
    if not quick:
        lab = DATA / "quickmcl_lab"
        if (lab / "test_drive.bag").exists():
            golden["lab"] = run_one("lab", lab / "test_drive.bag", lab / "lab.yaml",
                                    dst / "lab", None)
        clf = fr079_prefix(fr079_scans, dst)
        golden["fr079"] = run_one("fr079", clf, ROOT / "maps" / "fr079.yaml", dst / "fr079",
                                  Pose2D(0.0412, -0.0011, 0.0))
    (dst / "golden.json").write_text(json.dumps(golden, indent=2, sort_keys=True))


def compare(a: Path, b: Path) -> int:
    ga = json.loads((a / "golden.json").read_text())
    gb = json.loads((b / "golden.json").read_text())
    bad = 0

    def walk(x, y, path):
        nonlocal bad
        if isinstance(x, dict) and isinstance(y, dict):
            for k in sorted(set(x) | set(y)):
                walk(x.get(k), y.get(k), f"{path}/{k}")
        elif x != y:
            bad += 1
            print(f"DIFFERS {path}: {x} vs {y}")

    walk(ga, gb, "")
    n = sum(1 for _ in json.dumps(ga).split('"folded"')) - 1
    print(f"{n} stage output sets compared, {bad} difference(s)")
    return 1 if bad else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("dir", type=Path)
    r.add_argument("--quick", action="store_true", help="two scenes, no real data")
    r.add_argument("--fr079-scans", type=int, default=600)
    c = sub.add_parser("compare")
    c.add_argument("before", type=Path)
    c.add_argument("after", type=Path)
    a = ap.parse_args()
    if a.cmd == "record":
        import mirror_pre

        print(f"mirror_pre from {Path(mirror_pre.__file__).parent}", flush=True)
        record(a.dir, a.quick, a.fr079_scans)
        return 0
    return compare(a.before, a.after)


if __name__ == "__main__":
    sys.exit(main())
