"""The Dask driver of ``mcl batch``: the only module that imports Dask.

:func:`execute` runs one task per cell on a Dask distributed cluster and hands each result to a
callback as it arrives. The cluster is a ``LocalCluster`` (``workers`` processes of one thread
each on this machine) unless ``scheduler`` names an existing one (``tcp://HOST:PORT``, a
scheduler JSON file, or whatever dask-jobqueue started).

Workers: every worker gets the :class:`WorkerEnv` plugin, which caps the localizer at one
numba thread (``MCL_MAX_THREADS=1``; parallelism comes from the processes) and points numba at
one cache folder per machine (``NUMBA_CACHE_DIR``; see :func:`default_numba_cache`), so the
kernels are compiled once per machine and loaded from there by every other worker process. A
worker process runs one cell at a time (a process-wide lock in the cell function guards
workers started with more than one thread).

Faults:

* a task that raises (a bug, not bad input: the cell function turns bad input into a failed
  row) is retried by Dask (``retries=``);
* a worker that dies mid-cell: the scheduler hands the cell to another worker. On the embedded
  cluster ``distributed.scheduler.allowed-failures`` is 0, so every death comes back here as
  ``KilledWorker`` and the cell is resubmitted, ``retries`` times at most; an external
  scheduler first reschedules by its own ``allowed-failures`` (Dask's default 3) and then this
  driver adds ``retries`` more;
* a lost scheduler: the Client reconnects by itself (Dask retries for
  ``distributed.comm.timeouts.connect``); tasks the scheduler forgot come back cancelled and
  are resubmitted once the client is connected again (each counts as an attempt). When the
  client cannot reconnect, the remaining cells are failed rows with that error: a rerun of the
  batch resumes them.
"""

from __future__ import annotations

import os
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import MclError

WORKER_WAIT_S = float(os.environ.get("MCL_BATCH_WORKER_TIMEOUT", "300"))
RECONNECT_WAIT_S = 120.0


class SchedulerError(MclError):
    """The Dask scheduler cannot be reached, or no worker joined it in time."""


def default_numba_cache() -> str | None:
    """The numba cache folder of this machine: ``$NUMBA_CACHE_DIR`` when set; else None
    (numba's own default, ``__pycache__`` beside mcl's sources: one per installation, shared
    by every process on the machine) where the sources are writable; else
    ``$XDG_CACHE_HOME/mcl/numba`` (``~/.cache/mcl/numba``)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    src = Path(__file__).resolve().parents[1]
    if os.access(src / "kernels", os.W_OK):
        return None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "mcl", "numba")


def worker_env(numba_cache: str | None) -> dict[str, str]:
    env = {"MCL_MAX_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    if numba_cache:
        env["NUMBA_CACHE_DIR"] = numba_cache
    return env


def _make_plugin(env: dict[str, str]):
    from distributed.diagnostics.plugin import WorkerPlugin

    class WorkerEnv(WorkerPlugin):
        """Sets the cell environment in a worker process before its first cell.

        ``NUMBA_CACHE_DIR`` is only set where numba is not imported yet (numba reads it at
        import; a worker of the embedded cluster has it from its environment already); a
        worker that already has ``NUMBA_CACHE_DIR`` keeps its own."""

        name = "mcl-batch-env"

        def __init__(self, env: dict[str, str]) -> None:
            self.env = dict(env)

        def setup(self, worker) -> None:
            import sys

            env = dict(self.env)
            if "NUMBA_CACHE_DIR" not in env:  # decided on the worker's machine
                cache = default_numba_cache()
                if cache:
                    env["NUMBA_CACHE_DIR"] = cache
            for k, v in env.items():
                if k == "NUMBA_CACHE_DIR":
                    if "numba" in sys.modules or os.environ.get(k):
                        continue
                    try:
                        Path(v).mkdir(parents=True, exist_ok=True)
                    except OSError:
                        continue  # not writable on this machine: numba's default
                os.environ[k] = v

    return WorkerEnv(env)


@dataclass
class Outcome:
    """What :func:`execute` reports about the run (results go to the callback)."""

    scheduler: str = ""
    workers: int = 0
    hosts: int = 0
    embedded: bool = True
    startup_s: float = 0.0  # until the cluster had a worker
    run_s: float = 0.0  # from the first submit to the last result
    resubmitted: int = 0
    notes: list[str] = field(default_factory=list)


def _failed_row(task: dict, msg: str, attempts: int) -> dict:
    return {"status": "failed", "error": msg, "attempts": attempts, "worker": None}


def execute(tasks: list[dict], fn: Callable[[dict], dict],
            on_result: Callable[[int, dict], None], scheduler: str | None = None,
            workers: int | None = None, retries: int = 2,
            progress: Callable[[int, int | None], None] | None = None,
            numba_cache: str | None = None) -> Outcome:
    """Run ``fn(task)`` for every task on the cluster; ``on_result(i, row)`` gets each row
    (the task's own, or a failed row when its worker died more than ``retries`` times or the
    scheduler was lost). ``workers``: processes of the embedded cluster (default: the CPU
    count); with ``scheduler`` it is the number of workers to wait for (default 1)."""
    import dask
    from distributed import Client, LocalCluster, as_completed
    from distributed.client import FutureCancelledError

    try:
        from distributed.scheduler import KilledWorker
    except ImportError:  # pragma: no cover - older distributed
        from distributed import KilledWorker

    out = Outcome()
    t0 = time.perf_counter()
    # an explicit cache folder (argument or the client's NUMBA_CACHE_DIR) goes to every
    # worker; else each worker's machine picks its own (default_numba_cache, in the plugin)
    env = worker_env(numba_cache or os.environ.get("NUMBA_CACHE_DIR"))
    cluster = None
    settings = {"distributed.scheduler.allowed-failures": 0,
                "distributed.admin.system-monitor.gil.enabled": False,
                "distributed.logging.distributed": "error"}
    with dask.config.set(settings):
        try:
            if scheduler:
                out.embedded = False
                kw = ({"scheduler_file": scheduler} if scheduler.endswith(".json")
                      and Path(scheduler).is_file() else {"address": scheduler})
                try:
                    client = Client(**kw, timeout="20s", set_as_default=False)
                except (OSError, TimeoutError, ValueError) as e:
                    why = str(e).splitlines()[0].strip("'\"") if str(e) else repr(e)
                    raise SchedulerError(f"cannot connect to the Dask scheduler {scheduler}: "
                                         f"{why}") from None
            else:
                n = max(1, int(workers or os.cpu_count() or 1))
                # the worker processes inherit these before they import numba
                saved = {k: os.environ.get(k) for k in env}
                os.environ.update(env)
                try:
                    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           host="127.0.0.1", dashboard_address=None,
                                           silence_logs=50)
                finally:
                    for k, v in saved.items():
                        if v is None:
                            os.environ.pop(k, None)
                        else:
                            os.environ[k] = v
                client = Client(cluster, set_as_default=False)
            try:
                return _drive(client, tasks, fn, on_result, scheduler, workers, retries,
                              progress, env, out, t0, as_completed, KilledWorker,
                              FutureCancelledError)
            finally:
                try:
                    client.close(timeout=10)
                except Exception:  # noqa: BLE001 - closing a broken client must not mask
                    pass
        finally:
            if cluster is not None:
                try:
                    cluster.close(timeout=20)
                except Exception:  # noqa: BLE001
                    pass


def _drive(client, tasks, fn, on_result, scheduler, workers, retries, progress, env, out, t0,
           as_completed, KilledWorker, FutureCancelledError) -> Outcome:
    want = 1 if scheduler else max(1, int(workers or os.cpu_count() or 1))
    if scheduler and workers:
        want = max(1, int(workers))
    try:
        client.wait_for_workers(want, timeout=WORKER_WAIT_S)
    except TimeoutError:
        raise SchedulerError(f"no worker joined the scheduler {scheduler or '(embedded)'} "
                             f"within {WORKER_WAIT_S:.0f} s (MCL_BATCH_WORKER_TIMEOUT)") from None
    client.register_plugin(_make_plugin(env))
    info = client.scheduler_info()
    ws = info.get("workers", {})
    out.scheduler = info.get("address", str(scheduler))
    out.workers = len(ws)
    out.hosts = len({w.get("host") for w in ws.values()})
    many = [a for a, w in ws.items() if int(w.get("nthreads", 1)) > 1]
    if many:
        out.notes.append(f"{len(many)} worker(s) have more than one thread; each runs one "
                         f"cell at a time (start workers with --nthreads 1)")
    out.startup_s = time.perf_counter() - t0
    t_run = time.perf_counter()

    attempts = [0] * len(tasks)
    tag = uuid.uuid4().hex[:8]

    def submit(i: int):
        attempts[i] += 1
        return client.submit(fn, tasks[i], key=f"mcl-cell-{tag}-{i}-{attempts[i]}",
                             pure=False, retries=retries)

    futures = {}
    for i in range(len(tasks)):
        futures[submit(i)] = i
    done = 0
    if progress is not None:
        progress(0, len(tasks))
    pending = as_completed(list(futures), loop=client.loop)
    for fut in pending:
        i = futures.pop(fut)
        row = None
        try:
            row = fut.result()
        except KilledWorker as e:
            if attempts[i] <= retries:
                out.resubmitted += 1
                nf = submit(i)
                futures[nf] = i
                pending.add(nf)
                continue
            row = _failed_row(tasks[i], f"the worker died while running the cell, "
                              f"{attempts[i]} time(s) ({e.__class__.__name__})", attempts[i])
        except (FutureCancelledError, OSError, TimeoutError) as e:
            # the scheduler forgot the task (restart / reconnect) or the connection broke
            if attempts[i] <= retries and _reconnected(client):
                out.resubmitted += 1
                nf = submit(i)
                futures[nf] = i
                pending.add(nf)
                continue
            row = _failed_row(tasks[i], f"lost the Dask scheduler: {type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else ''}".rstrip(": "),
                              attempts[i])
        except Exception as e:  # noqa: BLE001 - a bug in the cell, after Dask's retries
            msg = str(e).splitlines()[0] if str(e) else ""
            row = _failed_row(tasks[i], f"internal error: {type(e).__name__}: {msg}",
                              attempts[i])
        finally:
            fut.release()
        row.setdefault("attempts", attempts[i])
        row["attempts"] = attempts[i]
        on_result(i, row)
        done += 1
        if progress is not None:
            progress(done, len(tasks))
    out.run_s = time.perf_counter() - t_run
    return out


def _reconnected(client) -> bool:
    """Wait (bounded) until the client is connected to a scheduler again and the scheduler
    has a worker (workers of a restarted scheduler may have to be started anew)."""
    deadline = time.monotonic() + RECONNECT_WAIT_S
    while time.monotonic() < deadline:
        status = getattr(client, "status", "running")
        if status == "running":
            try:
                client.wait_for_workers(1, timeout=WORKER_WAIT_S)
            except (TimeoutError, OSError):
                return False
            return True
        if status in ("closed", "closing"):
            return False
        time.sleep(0.5)
    return False
