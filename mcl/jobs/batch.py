"""``mcl batch``: the cells of a manifest (runs x configs x seeds x jobs) on Dask distributed.

    batch(manifest_path, out_dir, scheduler=None, workers=None, retries=2, progress=None)

Each cell is the single command with the same config and seed, run in a worker process:
``localize`` is :func:`mcl.jobs.localize.localize` (= ``mcl localize``), ``ab`` is
:func:`mcl.jobs.ab.run_ab` with its two runs one after the other in the worker (= ``mcl ab``;
the runs are independent, so the order changes nothing), ``diagnose`` is the diagnosis job
(= ``mcl diagnose``; it localizes the recording itself, the ground truth is not its input).
Outputs in ``DIR/<name>/<config>/seed<seed>/<job>/`` are exactly the single command's; the
batch adds ``DIR/results.csv``, ``DIR/report.md`` with its figures and its bookkeeping in
``DIR/.batch/`` (see mcl.batch.cells). A rerun skips the cells that are complete.

:func:`run_cell` is what a worker runs. Bad input (a missing or corrupt recording, a map that
cannot be read, a config the mirror stage refuses) is a failed row with the one-line error,
never an exception: exceptions are left for bugs and dying workers (Dask retries those).
"""

from __future__ import annotations

import os
import shutil
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import MclError

_CELL_LOCK = threading.Lock()  # one cell at a time per worker process


def diagnose_job():
    """The diagnosis job function (imported when a diagnose cell runs: it pulls in scipy and
    the diagnosis families, which localize cells never need)."""
    from .diagnose import diagnose

    return diagnose


def _one_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def _get(d, *keys):
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def _localize_metrics(summary: dict) -> dict:
    return {"ate_m": summary.get("ate_m"), "ate_deg": summary.get("ate_deg"),
            "fail_share": summary.get("fail_share"),
            "lost_share": _get(summary, "health", "lost_share"),
            "update_ms_median": _get(summary, "timing", "update_ms_median")}


def _ab_metrics(doc: dict, out: Path) -> dict:
    import json

    w, wo, d = doc.get("with_mirror", {}), doc.get("without_mirror", {}), doc.get("difference",
                                                                                    {})
    try:
        summary = json.loads((out / "with_mirror" / "summary.json").read_text())
    except (OSError, ValueError):
        summary = {}
    return {"ate_m": w.get("ate_m"), "ate_deg": w.get("ate_deg"),
            "fail_share": w.get("fail_share"),
            "lost_share": _get(summary, "health", "lost_share"),
            "update_ms_median": w.get("update_ms_median"),
            "ab_ate_m_with": w.get("ate_m"), "ab_ate_m_without": wo.get("ate_m"),
            "ab_ate_delta_m": d.get("ate_m"), "ab_ate_ratio": d.get("ate_ratio"),
            "ab_fail_share_with": w.get("fail_share"),
            "ab_fail_share_without": wo.get("fail_share"),
            "ab_trajectory_distance_mean_m": d.get("trajectory_distance_mean_m"),
            "ab_mirror_beam_share": w.get("mirror_beam_share")}


def _diagnose_metrics(doc: dict) -> dict:
    findings = [f.get("effect") for f in doc.get("findings", []) if isinstance(f, dict)]
    return {"diag_findings": ";".join(str(f) for f in findings),
            "diag_n_findings": len(findings), "diag_scans": doc.get("scans")}


def _run(p: dict, out: Path) -> tuple[dict, str | None]:
    """Run the cell's job; (metrics, error of a run that broke off mid-way)."""
    from ..config import from_dict
    from ..types import Pose2D

    config = from_dict(p["config"])
    pose = tuple(p["initial_pose"]) if p["initial_pose"] is not None else None
    if p["job"] == "localize":
        from .localize import localize

        res = localize(p["recording"], p["map"], out, config=config,
                       initial_pose=Pose2D(*pose) if pose else None,
                       global_localization=pose is None, gt=p["gt"], mirror=True,
                       config_path=p["config_path"], mcap=True)  # as mcl localize: run.mcap
        return _localize_metrics(res.summary), (_one_line(res.error) if res.error else None)
    if p["job"] == "ab":
        from .ab import run_ab

        doc = run_ab(p["recording"], p["map"], out, gt=p["gt"], initial_pose=pose,
                     config_path=p["config_path"], config=config,
                     global_localization=pose is None, workers=1)
        broke = [doc[k]["error"] for k in ("with_mirror", "without_mirror")
                 if doc.get(k, {}).get("error")]
        return _ab_metrics(doc, out), (broke[0] if broke else None)
    if p["job"] == "diagnose":
        doc = diagnose_job()(p["recording"], p["map"], out,
                             initial_pose=Pose2D(*pose) if pose else None, config=config)
        return _diagnose_metrics(doc), None
    raise MclError(f"unknown job {p['job']!r}")


def run_cell(payload: dict) -> dict:
    """One cell in a worker process: clear its folder, run its job, return its results row
    (``status`` ok or failed with the one-line ``error``)."""
    with _CELL_LOCK:
        os.environ["MCL_MAX_THREADS"] = os.environ.get("MCL_MAX_THREADS") or "1"
        t0, c0 = time.perf_counter(), time.process_time()
        started = time.time()
        out = Path(payload["out_dir"])
        row = {"status": "ok", "error": None,
               "worker": f"{socket.gethostname()}:{os.getpid()}"}
        try:
            if out.exists():  # a partial run (an earlier attempt, an interrupted batch)
                shutil.rmtree(out)
            out.mkdir(parents=True, exist_ok=True)
            metrics, broke = _run(payload, out)
            row.update(metrics)
            if broke:
                row.update(status="failed", error=broke)
        except MclError as e:
            row.update(status="failed", error=_one_line(e))
        except ValueError as e:  # MirrorConfigError (mirror_pre) on a bad mirror section
            row.update(status="failed", error=f"mirror section: {_one_line(e)}")
        except OSError as e:  # e.g. the output folder cannot be written
            row.update(status="failed", error=f"{type(e).__name__}: {_one_line(e)}")
        row["wall_s"] = time.perf_counter() - t0
        row["cpu_s"] = time.process_time() - c0  # this process's CPU time (all its threads)
        row["started"], row["finished"] = started, time.time()  # epoch s, the worker's clock
        return row


@dataclass
class BatchResult:
    rows: list[dict]
    out_dir: Path
    n_cells: int = 0
    n_ok: int = 0
    n_failed: int = 0
    n_skipped: int = 0  # complete from an earlier run
    wall_s: float = 0.0
    scheduler: str = ""
    workers: int = 0
    hosts: int = 0
    startup_s: float = 0.0
    run_s: float = 0.0
    resubmitted: int = 0
    notes: list[str] = field(default_factory=list)
    files: dict = field(default_factory=dict)


def batch(manifest_path: str | Path, out_dir: str | Path, scheduler: str | None = None,
          workers: int | None = None, retries: int = 2, progress=None,
          numba_cache: str | None = None) -> BatchResult:
    """Run every cell of the manifest that is not complete yet; write ``results.csv`` and
    ``report.md``. Raises ManifestError (bad manifest) or SchedulerError (no cluster);
    failed cells are rows, not exceptions."""
    from ..batch.cells import CellStore, Digests, cell_key, expand
    from ..batch.manifest import load_manifest
    from ..batch.report import write_report
    from ..batch.run import execute

    t0 = time.perf_counter()
    if retries < 0:
        raise MclError(f"--retries must be >= 0, got {retries}")
    if workers is not None and workers < 1:
        raise MclError(f"--workers must be >= 1, got {workers}")
    manifest = load_manifest(manifest_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    store = CellStore(out)
    cells = expand(manifest)
    digests = Digests(store.state / "digests.json")
    keys = [cell_key(c, digests) for c in cells]
    digests.save()
    base = [{"name": c.run.name, "config": c.config_name, "seed": c.seed, "job": c.job,
             "out_dir": str(c.rel)} for c in cells]
    rows: list[dict | None] = [None] * len(cells)
    todo: list[int] = []
    for i, (c, k) in enumerate(zip(cells, keys)):
        prev = store.complete(c, k)
        if prev is not None:
            rows[i] = {**prev, **base[i], "cached": True}
        else:
            store.forget(c)
            todo.append(i)

    def on_result(j: int, row: dict) -> None:
        i = todo[j]
        rows[i] = {**row, **base[i], "cached": False}
        store.record(cells[i], keys[i], rows[i])

    res = BatchResult([], out, n_cells=len(cells), n_skipped=len(cells) - len(todo))
    if todo:
        tasks = [cells[i].payload(out) for i in todo]
        o = execute(tasks, run_cell, on_result, scheduler=scheduler, workers=workers,
                    retries=retries, progress=progress, numba_cache=numba_cache)
        res.scheduler, res.workers, res.hosts = o.scheduler, o.workers, o.hosts
        res.startup_s, res.run_s, res.resubmitted = o.startup_s, o.run_s, o.resubmitted
        res.notes += o.notes
    elif progress is not None:
        progress(len(cells), len(cells))
    res.rows = [r for r in rows if r is not None]
    res.n_ok = sum(r["status"] == "ok" for r in res.rows)
    res.n_failed = len(res.rows) - res.n_ok
    res.wall_s = time.perf_counter() - t0
    res.files = write_report(out, res.rows, manifest, res)
    return res
