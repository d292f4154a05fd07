#!/usr/bin/env python
"""The likelihood-field kernel under two code generations on the same CPU: what LLVM emits
for this machine (e.g. AVX-512 on a Zen 4 or a Xeon) and what it emits for an AVX2-only AMD
target (Zen 2 / Zen 3: no AVX-512, LLVM's Zen cost model refuses AVX2 gathers), for the current
two-pass kernel and the previous single-loop one (kept here as the reference).

    python benchmarks/bench_sensor_codegen.py [--quick]

Each code generation runs in its own subprocess with its own empty numba cache
(NUMBA_CPU_NAME / NUMBA_CPU_FEATURES), on the quickmcl lab map and 20 of its scans (60 beams),
Gaussian clouds (0.2 m, 0.1 rad) around mcl's own trajectory of the bag. Per call the CPU time of
the calling thread (1 numba thread), min and median over rounds, variants interleaved; plus
what the inner loop became (vector gathers, vector width) from the assembly numba emits.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
AVX2_FEATURES = ("+64bit,+avx,+avx2,+bmi,+bmi2,+cmov,+cx16,+cx8,+f16c,+fma,+fsgsbase,+fxsr,"
                 "+lzcnt,+mmx,+movbe,+pclmul,+popcnt,+rdrnd,+sahf,+sse,+sse2,+sse3,+sse4.1,"
                 "+sse4.2,+ssse3,+xsave,+xsaveopt,-avx512f,-avx512dq,-avx512bw,-avx512vl,"
                 "-avx512cd")
TARGETS = {"native": {}, "avx2 (znver2)": {"NUMBA_CPU_NAME": "znver2",
                                           "NUMBA_CPU_FEATURES": AVX2_FEATURES}}


def _old_kernel():
    """The single-loop kernel this project shipped before (grid-frame inputs, bounds check per
    beam, int64 indices): the reference the two-pass kernel is compared with."""
    from numba import njit, prange

    @njit(parallel=True, fastmath=True)
    def fused(particles, endpoints, table, off_value, out):
        n = particles.shape[0]
        m = endpoints.shape[0]
        h, w = table.shape
        n_chunks = (n + 255) // 256
        for ch in prange(n_chunks):
            i0 = ch * 256
            i1 = min(n, i0 + 256)
            k = i1 - i0
            px = np.empty(k)
            py = np.empty(k)
            c = np.empty(k)
            s = np.empty(k)
            acc = np.zeros(k)
            for j in range(k):
                px[j] = particles[i0 + j, 0]
                py[j] = particles[i0 + j, 1]
                c[j] = math.cos(particles[i0 + j, 2])
                s[j] = math.sin(particles[i0 + j, 2])
            for b in range(m):
                bx = endpoints[b, 0]
                by = endpoints[b, 1]
                for j in range(k):
                    gx = px[j] + c[j] * bx - s[j] * by
                    gy = py[j] + s[j] * bx + c[j] * by
                    if gx >= 0.0 and gy >= 0.0 and gx < w and gy < h:
                        acc[j] += table[int(gy), int(gx)]
                    else:
                        acc[j] += off_value
            for j in range(k):
                out[i0 + j] = acc[j]

    return fused


import numpy as np  # noqa: E402  (the old kernel's closure needs it at module level)


def _loop_profile(asm: str) -> dict:
    return {"vector_gathers": len(re.findall(r"\bv(p)?gather", asm)),
            "zmm": len(re.findall(r"%zmm", asm)), "ymm": len(re.findall(r"%ymm", asm))}


def worker(quick: bool) -> dict:
    import numba

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_nav2 import lab_inputs

    from mcl.config import Config
    from mcl.kernels.sensor import _field_sum_block, sum_field_at_endpoints_serial
    from mcl.likelihood import TERM_LOG
    from mcl.sensor import particles_to_grid

    cfg = Config()
    omap, field, scans = lab_inputs(20, cfg)  # poses: mcl's own trajectory of the bag
    numba.set_num_threads(1)
    rng = np.random.default_rng(0)
    fused = _old_kernel()
    rmax = scans[0]["beams"].range_max
    table, off = field.table(TERM_LOG, rmax)
    table = np.ascontiguousarray(table)
    padded, _ = field.padded(TERM_LOG, rmax)
    frame = field.grid_frame
    res = {"rows": []}
    for n in ([1_000, 10_000] if quick else [1_000, 10_000, 100_000]):
        inputs = []
        for sc in scans:
            p = sc["pose"] + rng.normal(size=(n, 3)) * [0.2, 0.2, 0.1]
            ends = sc["beams"].endpoints
            inputs.append((p, particles_to_grid(p, field), np.ascontiguousarray(ends),
                           np.ascontiguousarray(ends / omap.resolution)))
        m = inputs[0][2].shape[0]
        out = np.empty(n)

        def new():
            for p, _, e, _ in inputs:
                sum_field_at_endpoints_serial(p, e, frame, padded, out)

        def old():
            for _, pg, _, eg in inputs:
                fused(pg, eg, table, off, out)

        new()
        old()
        # same sums (up to end points within 1e-9 cells of a cell boundary)
        p, pg, e, eg = inputs[0]
        a, b = np.empty(n), np.empty(n)
        sum_field_at_endpoints_serial(p, e, frame, padded, a)
        fused(pg, eg, table, off, b)
        t = {"two_pass": [], "single_loop": []}
        for _ in range(5 if quick else 15):
            for name, fn in (("two_pass", new), ("single_loop", old)):
                t0 = time.thread_time()
                fn()
                t[name].append((time.thread_time() - t0) * 1e9 / (len(inputs) * n * m))
        res["rows"].append({"n": n, "beams": m, "max_abs_diff": float(np.abs(a - b).max()),
                            **{f"{k}_min": float(min(v)) for k, v in t.items()},
                            **{f"{k}_med": float(np.median(v)) for k, v in t.items()}})
    asm_new = "\n".join(_field_sum_block.inspect_asm().values())
    res["asm_two_pass"] = _loop_profile(asm_new)
    res["llvm_cpu"] = os.environ.get("NUMBA_CPU_NAME", "host")
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--_worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a._worker:
        print(json.dumps(worker(a.quick)))
        return 0
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_nav2 import cpu_info, cpu_line

    print(cpu_line(cpu_info()))
    print(f"load average: {os.getloadavg()}")
    print("\n| code generation | N | two-pass kernel (now), ns/pb min / median | single loop "
          "(before) | speed-up (min) | max abs diff |\n|---|---|---|---|---|---|")
    profiles = {}
    for name, env in TARGETS.items():
        with tempfile.TemporaryDirectory() as cache:
            e = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(ROOT), **env)
            p = subprocess.run([sys.executable, __file__, "--_worker"] +
                               (["--quick"] if a.quick else []), env=e, capture_output=True,
                               text=True)
        if p.returncode != 0:
            print(f"{name}: worker failed:\n{p.stderr[-2000:]}")
            return 1
        r = json.loads(p.stdout.strip().splitlines()[-1])
        profiles[name] = r["asm_two_pass"]
        for row in r["rows"]:
            print(f"| {name} | {row['n']:,} | {row['two_pass_min']:.2f} / "
                  f"{row['two_pass_med']:.2f} | {row['single_loop_min']:.2f} / "
                  f"{row['single_loop_med']:.2f} | "
                  f"{row['single_loop_min'] / row['two_pass_min']:.2f}x | "
                  f"{row['max_abs_diff']:.1e} |")
    for name, prof in profiles.items():
        print(f"\n{name}: two-pass block function: {prof['vector_gathers']} vector gathers, "
              f"{prof['zmm']} zmm / {prof['ymm']} ymm operands")
    return 0


if __name__ == "__main__":
    sys.exit(main())
