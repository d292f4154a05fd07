"""How many numba threads an update uses: all cores for large sets, one for small ones, capped
by ``MCL_MAX_THREADS`` (which ``mcl ab`` and ``mcl batch`` set for their worker processes)."""

from __future__ import annotations

import os

# Below this many particle-beams per update one thread is faster in practice: the second
# thread saves < 0.1 ms at 2k x 60, and when another process holds a core (any robot) OpenMP's
# spinning workers turn that into p90 latencies of several ms (benchmarks/results/core.md).
PARALLEL_MIN_WORK = 500_000


def thread_cap() -> int:
    """NUMBA_NUM_THREADS, capped by the environment's MCL_MAX_THREADS (set by ``mcl ab`` for
    its two worker processes)."""
    import numba

    cap = numba.config.NUMBA_NUM_THREADS
    env = os.environ.get("MCL_MAX_THREADS")
    if env:
        try:
            cap = min(cap, int(env) or cap)
        except ValueError:
            pass
    return cap


def threads_for(work: int, num_threads: int) -> int:
    """numba threads for an update of ``work`` particle-beams: ``num_threads`` when > 0,
    else all cores for large sets and one for small ones."""
    import numba

    if num_threads > 0:
        return num_threads
    return numba.config.NUMBA_NUM_THREADS if work >= PARALLEL_MIN_WORK else 1
