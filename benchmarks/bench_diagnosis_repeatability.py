"""How much of the real logs' residual spread is persistent (the map's) and how much is not
(the sensor's, or anything else new in every scan): the scan-to-scan repeatability of the
residual at the same surface spot.

    python benchmarks/bench_diagnosis_repeatability.py [--logs fr079 intel] [--scans 1500]

Each log as recorded, with its reference poses and shipped map, through `mcl diagnose`'s own
reading of the scans and poses (the diagnosis itself is not run). On at most 300 scans: the
residuals of the reliable beams (real minus simulated range) with each scan's rigid pose error
taken out (mcl.diagnosis.model.scan_part, 3.5 robust sigma inliers), then grouped by where the
simulated beam meets the map (bins of EPS m, and of 5 deg of incidence), one beam per bin and
scan; the within-bin standard deviation over bins seen by two or more scans is the part that
changes between scans at the same spot (a per-surface map error, of any shape at that scale,
is the same in every scan and drops out). Prints it next to the plain robust spread.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.machine import cpu_model  # noqa: E402
from benchmarks.real_logs import REFERENCED_LOGS  # noqa: E402

EPS = (0.005, 0.01, 0.02, 0.05)


class _Got(Exception):
    pass


def observations(name: str, n: int):
    """The Observations and map `mcl diagnose` would diagnose (first ``n`` scans)."""
    import mcl.jobs.diagnose as job
    from mcl.config import Config
    from mcl.io import open_recording
    from mcl.sim.inject import InjectedRecording

    rec_path, map_path, poses = REFERENCED_LOGS[name]
    src = open_recording(rec_path, Config().recording)
    with src:
        frames = list(src.frames())[:n]

    def grab(obs, omap, *a, **k):
        raise _Got(obs, omap)

    keep = job.diagnose_arrays
    job.diagnose_arrays = grab
    try:
        job.diagnose(InjectedRecording(frames, src), map_path,
                     Path(tempfile.mkdtemp(prefix="mcl_rep_")), poses=poses)
    except _Got as g:
        return g.args
    finally:
        job.diagnose_arrays = keep
    raise RuntimeError("diagnose did not reach the diagnosis")


def repeatability(obs, omap) -> dict:
    from mcl.diagnosis.model import Context, Model, fit_scans, residuals, scan_part
    from mcl.diagnosis.residuals import MapCaster

    ctx = Context(obs, MapCaster(omap), skip_motion=not obs.has_odometry)
    idx = fit_scans(np.arange(obs.n_scans))
    r, mask, sim = residuals(ctx, Model(), idx)
    use = mask & np.isfinite(r)
    rr, si = r[use], np.nonzero(use)[0]
    s0 = 1.4826 * float(np.median(np.abs(rr - np.median(rr))))
    inl = (np.abs(rr - np.median(rr)) < 3.5 * s0).astype(float)
    pose, _ = scan_part(rr, si, sim["jac_mount"][use], inl, r.shape[0])
    e = rr - pose
    s1 = 1.4826 * float(np.median(np.abs(e - np.median(e))))
    ok = np.abs(e - np.median(e)) < 3.5 * s1
    xy, inc = sim["hit_xy"][use][ok], np.degrees(np.nan_to_num(sim["incidence"][use][ok]))
    e, si = e[ok], si[ok]
    out = {"robust_sigma_m": s0, "robust_sigma_pose_out_m": s1}
    for eps in EPS:
        key = np.stack([np.floor(xy[:, 0] / eps), np.floor(xy[:, 1] / eps),
                        np.floor(inc / 5.0)], 1).astype(np.int64)
        _, b = np.unique(key, axis=0, return_inverse=True)
        b = b.ravel()
        _, one = np.unique(b * (int(si.max()) + 1) + si, return_index=True)  # one per scan
        b, ee = b[one], e[one]
        n = np.bincount(b)
        m = np.bincount(b, ee) / np.maximum(n, 1)
        two = n[b] >= 2
        dev = ee[two] - m[b[two]]
        out[f"within_{1000 * eps:.0f}mm_m"] = math.sqrt(float((dev ** 2).sum())
                                                       / max(int((n[n >= 2] - 1).sum()), 1))
        out[f"beams_{1000 * eps:.0f}mm"] = int(two.sum())
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--logs", nargs="+", default=list(REFERENCED_LOGS))
    ap.add_argument("--scans", type=int, default=1500)
    args = ap.parse_args()
    print(f"CPU: {cpu_model()}", flush=True)
    for name in args.logs:
        if not REFERENCED_LOGS[name][0].exists():
            print(f"{name}: missing, skipped")
            continue
        res = repeatability(*observations(name, args.scans))
        print(name, ", ".join(f"{k} {1000 * v:.1f} mm" if k.endswith("_m") else f"{k} {v}"
                              for k, v in res.items()), flush=True)


if __name__ == "__main__":
    main()
