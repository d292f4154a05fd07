#!/usr/bin/env python
"""mcl's likelihood-field sensor update side by side with nav2_amcl's own C code.

    python benchmarks/bench_nav2.py --build /path/to/navigation2   # once: builds the library
    python benchmarks/bench_nav2.py [--quick] [--out benchmarks/results/nav2.json]

nav2_amcl's pf / map / laser sources (LGPL-2.1) are never part of this repository: ``--build``
compiles them from a navigation2 checkout, with the small ctypes shim below (ours), into
``--lib`` (default ``$MCL_NAV2_LIB`` or ``~/.cache/mcl/nav2c/libnav2amcl.so``), -O3 like nav2's
release build, no ROS. Without the library the benchmark says so and exits 0 (nothing measured).

Same map (the quickmcl lab map), the same 200 real scans of the lab bag reduced to the same 60
valid beams for both sides, the same particle sets handed to both (drawn around mcl's own
trajectory of the bag), calls interleaved scan by scan in one process. Prints the CPU model,
flags and cache sizes, the load average and how much CPU other processes used. See
benchmarks/README.md ("bench_nav2.py") for what each figure means.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import fields
from dataclasses import replace as dc_replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
LAB_DIR = ROOT.parent / "shared" / "data" / "quickmcl_lab"  # ../shared beside the checkout
DEFAULT_LIB = Path(os.environ.get("MCL_NAV2_LIB",
                                  Path.home() / ".cache" / "mcl" / "nav2c" / "libnav2amcl.so"))

# nav2_amcl sources the library is built from (paths inside a navigation2 checkout).
NAV2_C = ["map/map.c", "pf/pf.c", "pf/pf_kdtree.c", "pf/pf_pdf.c", "pf/pf_vector.c",
          "pf/eig3.c"]
NAV2_CXX = ["map/map_cspace.cpp", "sensors/laser/laser.cpp",
            "sensors/laser/likelihood_field_model.cpp",
            "sensors/laser/likelihood_field_model_prob.cpp"]

SHIM = r"""
// ctypes shim around nav2_amcl's pf / map / laser likelihood-field code (no ROS). Part of mcl's
// benchmarks/bench_nav2.py; links against nav2_amcl's LGPL sources, built outside the repo.
#include <cstdint>
#include <cstdlib>
#include "nav2_amcl/map/map.hpp"
#include "nav2_amcl/pf/pf.hpp"
#include "nav2_amcl/sensors/laser/laser.hpp"

struct Nav2 {
  map_t * map;
  pf_t * pf;
  nav2_amcl::LikelihoodFieldModel * lf;
  nav2_amcl::LikelihoodFieldModelProb * lfp;
};

static pf_vector_t zero_pose(void *) {return pf_vector_zero();}

extern "C" {

// occ: (h, w), row 0 at the map origin, nav_msgs/OccupancyGrid values (0 free, 100 occupied,
// -1 unknown), converted as AmclNode::convertMap does. The model constructors run
// map_update_cspace (nav2's distance field).
void * nav2_new(int w, int h, double res, double ox, double oy, const int8_t * occ,
  double max_occ_dist, double z_hit, double z_rand, double sigma_hit, int max_samples,
  int max_beams)
{
  Nav2 * n = new Nav2;
  map_t * map = map_alloc();
  map->size_x = w;
  map->size_y = h;
  map->scale = res;
  map->origin_x = ox + (map->size_x / 2) * map->scale;
  map->origin_y = oy + (map->size_y / 2) * map->scale;
  map->cells = static_cast<map_cell_t *>(malloc(sizeof(map_cell_t) * w * h));
  for (int i = 0; i < w * h; i++) {
    map->cells[i].occ_state = occ[i] == 0 ? -1 : (occ[i] == 100 ? +1 : 0);
  }
  n->map = map;
  n->lf = new nav2_amcl::LikelihoodFieldModel(z_hit, z_rand, sigma_hit, max_occ_dist,
      max_beams, map);
  n->lfp = new nav2_amcl::LikelihoodFieldModelProb(z_hit, z_rand, sigma_hit, max_occ_dist,
      false, 0.5, 0.3, 0.9, max_beams, map);
  n->pf = pf_alloc(max_samples, max_samples, 0.001, 0.1, zero_pose);
  return n;
}

// map_update_cspace alone (the distance field build), e.g. to time it.
void nav2_update_cspace(void * h, double max_occ_dist)
{
  map_update_cspace(static_cast<Nav2 *>(h)->map, max_occ_dist);
}

void nav2_occ_dist(void * h, float * out)
{
  Nav2 * n = static_cast<Nav2 *>(h);
  for (int i = 0; i < n->map->size_x * n->map->size_y; i++) {out[i] = n->map->cells[i].occ_dist;}
}

void nav2_set_particles(void * h, const double * poses, const double * weights, int count)
{
  Nav2 * n = static_cast<Nav2 *>(h);
  pf_sample_set_t * set = n->pf->sets + n->pf->current_set;
  set->sample_count = count;
  for (int i = 0; i < count; i++) {
    for (int k = 0; k < 3; k++) {set->samples[i].pose.v[k] = poses[3 * i + k];}
    set->samples[i].weight = weights ? weights[i] : 1.0 / count;
  }
}

int nav2_get_particles(void * h, double * poses, double * weights)
{
  Nav2 * n = static_cast<Nav2 *>(h);
  pf_sample_set_t * set = n->pf->sets + n->pf->current_set;
  for (int i = 0; i < set->sample_count; i++) {
    if (poses) {for (int k = 0; k < 3; k++) {poses[3 * i + k] = set->samples[i].pose.v[k];}}
    if (weights) {weights[i] = set->samples[i].weight;}
  }
  return set->sample_count;
}

// One sensor update (LikelihoodFieldModel::sensorUpdate, prob = 0, or
// LikelihoodFieldModelProb::sensorUpdate, prob = 1, without beam skipping): ranges (m) and
// bearings (rad) in the laser frame, laser pose in the base frame; every beam is used when
// count <= max_beams. Includes pf_update_sensor's weight normalisation. Returns the total
// weight before normalisation (with unit weights in, the sum of nav2's factors p).
double nav2_sensor_update(void * h, int prob, const double * ranges, const double * bearings,
  int count, double range_max, double lx, double ly, double lyaw)
{
  Nav2 * n = static_cast<Nav2 *>(h);
  nav2_amcl::LaserData data;
  data.range_count = count;
  data.range_max = range_max;
  data.ranges = new double[count][2];
  for (int i = 0; i < count; i++) {data.ranges[i][0] = ranges[i]; data.ranges[i][1] = bearings[i];}
  pf_vector_t lp = pf_vector_zero();
  lp.v[0] = lx; lp.v[1] = ly; lp.v[2] = lyaw;
  nav2_amcl::Laser * laser = prob ? static_cast<nav2_amcl::Laser *>(n->lfp) :
    static_cast<nav2_amcl::Laser *>(n->lf);
  laser->SetLaserPose(lp);
  data.laser = laser;
  n->pf->w_slow = n->pf->w_fast = 0.0;  // so that pf_update_sensor stores total / count
  laser->sensorUpdate(n->pf, &data);
  return n->pf->w_slow * (n->pf->sets + n->pf->current_set)->sample_count;
}

// pf_update_resample (KLD-sized, its linear-search draw, kd-tree and cluster stats) with the
// recovery averages equal (no random particles); returns the new sample count.
int nav2_resample(void * h, int min_samples, int max_samples)
{
  Nav2 * n = static_cast<Nav2 *>(h);
  n->pf->min_samples = min_samples;
  n->pf->max_samples = max_samples;
  n->pf->w_slow = n->pf->w_fast = 1.0;
  pf_update_resample(n->pf, NULL);
  return n->pf->sets[n->pf->current_set].sample_count;
}

void nav2_seed(long s) {srand48(s);}

}  // extern "C"
"""


# ----------------------------------------------------------------------------- machine
def cpu_info() -> dict:
    """CPU model, the SIMD flags that matter here, cache sizes (sysfs), core count."""
    model, flags = platform.processor(), []
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and model in ("", platform.processor()):
                model = line.split(":", 1)[1].strip()
            if line.startswith("flags"):
                flags = line.split(":", 1)[1].split()
                break
    except OSError:
        pass
    keep = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512dq", "avx512bw", "avx512vl")
    caches = {}
    base = Path("/sys/devices/system/cpu/cpu0/cache")
    for d in sorted(base.glob("index*")) if base.exists() else []:
        try:
            lvl = (d / "level").read_text().strip()
            typ = (d / "type").read_text().strip()
            caches[f"L{lvl}{'d' if typ == 'Data' else 'i' if typ == 'Instruction' else ''}"] = \
                (d / "size").read_text().strip()
        except OSError:
            continue
    try:
        import llvmlite.binding as ll
        ll.initialize_native_target()
        llvm_cpu = ll.get_host_cpu_name()
    except Exception:  # noqa: BLE001 - informational only
        llvm_cpu = "?"
    return {"model": model, "simd_flags": [f for f in keep if f in flags], "caches": caches,
            "cpus": os.cpu_count(), "llvm_cpu": llvm_cpu,
            "machine": platform.machine()}


def cpu_line(c: dict) -> str:
    caches = ", ".join(f"{k} {v}" for k, v in c["caches"].items())
    return (f"CPU: {c['model']} ({c['machine']}, {c['cpus']} cpus, LLVM target {c['llvm_cpu']}); "
            f"SIMD: {' '.join(c['simd_flags'])}; caches per core: {caches}")


class Foreign:
    """CPU used by other processes (cores) between two snapshots, from /proc/stat."""

    def __init__(self) -> None:
        self.t = self._snap()

    @staticmethod
    def _snap():
        try:
            f = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
            busy = sum(int(x) for x in f[:3]) + sum(int(x) for x in f[5:8])
        except OSError:
            busy = 0
        return time.perf_counter(), busy / os.sysconf("SC_CLK_TCK"), time.process_time()

    def cores(self) -> float:
        w0, b0, p0 = self.t
        w1, b1, p1 = self._snap()
        return max(0.0, ((b1 - b0) - (p1 - p0)) / max(w1 - w0, 1e-9))


# ----------------------------------------------------------------------------- nav2 library
def build(nav2_src: Path, lib: Path) -> Path:
    """Compile nav2_amcl's pf/map/laser sources from a navigation2 checkout plus the shim into
    ``lib`` (C files with the C compiler, as nav2's CMake does; -O3, HAVE_DRAND48)."""
    src = Path(nav2_src) / "nav2_amcl"
    if not (src / "src" / "pf" / "pf.c").exists():
        raise SystemExit(f"error: {nav2_src} is not a navigation2 checkout "
                         "(no nav2_amcl/src/pf/pf.c)")
    lib.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="nav2c_", dir=lib.parent))
    (work / "shim.cpp").write_text(SHIM)
    inc = ["-I", str(src / "include")]
    flags = ["-O3", "-fPIC", "-DHAVE_DRAND48", "-DNDEBUG", "-w"]
    objs = []
    for rel, cc in [(r, "gcc") for r in NAV2_C] + [(r, "g++") for r in NAV2_CXX] + \
            [(str(work / "shim.cpp"), "g++")]:
        path = Path(rel) if rel.startswith("/") else src / "src" / rel
        obj = work / (path.name + ".o")
        subprocess.run([cc, *flags, *inc, "-c", str(path), "-o", str(obj)], check=True)
        objs.append(str(obj))
    subprocess.run(["g++", "-shared", "-o", str(lib), *objs], check=True)
    commit = subprocess.run(["git", "-C", str(nav2_src), "rev-parse", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    (lib.parent / "BUILD_INFO.txt").write_text(
        f"navigation2 {commit or '(not a git checkout)'} from {nav2_src}\n"
        f"gcc flags: {' '.join(flags)}\n")
    return lib


class Nav2Lib:
    def __init__(self, path: Path) -> None:
        L = ctypes.CDLL(str(path))
        dp = ctypes.POINTER(ctypes.c_double)
        L.nav2_new.restype = ctypes.c_void_p
        L.nav2_new.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_double, ctypes.c_double,
                               ctypes.c_double, ctypes.c_void_p, ctypes.c_double,
                               ctypes.c_double, ctypes.c_double, ctypes.c_double,
                               ctypes.c_int, ctypes.c_int]
        L.nav2_update_cspace.argtypes = [ctypes.c_void_p, ctypes.c_double]
        L.nav2_occ_dist.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        L.nav2_set_particles.argtypes = [ctypes.c_void_p, dp, dp, ctypes.c_int]
        L.nav2_get_particles.argtypes = [ctypes.c_void_p, dp, dp]
        L.nav2_get_particles.restype = ctypes.c_int
        L.nav2_sensor_update.argtypes = [ctypes.c_void_p, ctypes.c_int, dp, dp, ctypes.c_int,
                                         ctypes.c_double, ctypes.c_double, ctypes.c_double,
                                         ctypes.c_double]
        L.nav2_sensor_update.restype = ctypes.c_double
        L.nav2_resample.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
        L.nav2_resample.restype = ctypes.c_int
        L.nav2_seed.argtypes = [ctypes.c_long]
        self.L = L


def _dp(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


class Nav2Filter:
    """nav2's map (+ distance field), particle filter and likelihood-field models."""

    def __init__(self, lib: Nav2Lib, omap, laser, max_samples: int, max_beams: int) -> None:
        self.L = lib.L
        self.map = omap
        data = np.ascontiguousarray(omap.data, dtype=np.int8)
        self._data = data
        ox, oy, _ = omap.origin
        t = time.perf_counter()
        self.h = self.L.nav2_new(omap.width, omap.height, omap.resolution, ox, oy,
                                 data.ctypes.data, laser.laser_likelihood_max_dist,
                                 laser.z_hit, laser.z_rand, laser.sigma_hit, max_samples,
                                 max_beams)
        self.build_s = time.perf_counter() - t  # map conversion + map_update_cspace
        self.max_samples = max_samples

    def set_particles(self, poses: np.ndarray, weights: np.ndarray | None = None) -> None:
        p = np.ascontiguousarray(poses, dtype=np.float64)
        w = None if weights is None else np.ascontiguousarray(weights, dtype=np.float64)
        self.L.nav2_set_particles(self.h, _dp(p), None if w is None else _dp(w), len(p))

    def weights(self, n: int) -> np.ndarray:
        w = np.empty(n)
        self.L.nav2_get_particles(self.h, None, _dp(w))
        return w

    def sensor_update(self, beams, prob: bool = False) -> float:
        """The same beams mcl uses: ranges along base-frame bearings from the laser position
        (the laser's yaw is already in the bearings)."""
        r = np.ascontiguousarray(beams.ranges, dtype=np.float64)
        b = np.ascontiguousarray(beams.bearings, dtype=np.float64)
        return self.L.nav2_sensor_update(self.h, int(prob), _dp(r), _dp(b), len(r),
                                         beams.range_max, float(beams.laser_xy[0]),
                                         float(beams.laser_xy[1]), 0.0)

    def occ_dist(self) -> np.ndarray:
        out = np.empty((self.map.height, self.map.width), dtype=np.float32)
        self.L.nav2_occ_dist(self.h, out.ctypes.data)
        return out


# ----------------------------------------------------------------------------- inputs
def lab_inputs(n_scans: int, cfg):
    """The lab map, n_scans real scans spread over the bag (60 valid beams each, as the
    filter selects them) and mcl's own pose estimate at each (a tracking run over the bag
    from global localization, 2000-5000 particles)."""
    from mcl.beams import select_beams
    from mcl.config import RecordingConfig
    from mcl.io import open_recording
    from mcl.likelihood import LikelihoodField
    from mcl.localizer import Localizer
    from mcl.maps import load_map

    omap = load_map(LAB_DIR / "lab.yaml")
    field = LikelihoodField(omap, cfg.laser)
    with open_recording(LAB_DIR / "test_drive.bag", RecordingConfig()) as rec:
        mount = rec.laser_mount
        frames = [f for f in rec.frames() if f.scan is not None]
    run_cfg = cfg.replace(particle_filter={"min_particles": 2000, "max_particles": 5000})
    loc = Localizer(omap, run_cfg, mount, field=field)
    loc.start_global()
    poses = []
    for f in frames:
        est = loc.update(f.odom, f.scan, force=True)
        poses.append(None if est.pose is None else (est.pose.x, est.pose.y, est.pose.yaw))
    # skip the first 10 % (global localization still converging)
    pick = np.linspace(len(frames) // 10, len(frames) - 1, n_scans).astype(int)
    scans = []
    for k in pick:
        if poses[k] is None:
            continue
        f = frames[k]
        beams = select_beams(f.scan, f.scan.ranges.astype(np.float64), mount, cfg.laser,
                             keep_no_return=False)
        scans.append({"index": int(k), "pose": np.array(poses[k]), "beams": beams})
    return omap, field, scans


def cloud(pose: np.ndarray, n: int, rng) -> np.ndarray:
    """A tracking cloud: N(pose, diag(0.15 m, 0.15 m, 0.08 rad)^2)."""
    p = pose + rng.normal(size=(n, 3)) * np.array([0.15, 0.15, 0.08])
    p[:, 2] = (p[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return p


# ----------------------------------------------------------------------------- sections
def med(xs) -> float:
    return float(np.median(np.asarray(xs, dtype=np.float64)))


def bench_sensor(nav2: Nav2Filter, field, cfg, scans, ns, quick: bool, budget_s: float) -> list:
    """Per N: for each scan one call of each variant, in turn (interleaved); ns per
    particle-beam (wall), medians; ratios are medians of the per-scan ratios."""
    import numba

    from mcl.kernels.sensor import sum_field_at_endpoints, sum_field_at_endpoints_serial
    from mcl.likelihood import TERM_LOG
    from mcl.sensor import LikelihoodFieldModel

    m_nav2 = LikelihoodFieldModel(field, dc_replace(cfg.laser, combination="nav2"))
    m_log = LikelihoodFieldModel(field, dc_replace(cfg.laser, combination="tempered_log"))
    n_threads = numba.config.NUMBA_NUM_THREADS
    rows = []
    rng = np.random.default_rng(17)
    for n in ns:
        # nav2 costs ~60 ns/pb: bound each N's run time, at least 20 scans
        est_nav2 = n * 60 * 70e-9
        k = int(min(len(scans), max(20, budget_s / max(est_nav2 * 2.5, 1e-9))))
        sub = scans[:: max(1, len(scans) // k)][:k]
        t = {v: [] for v in ("nav2", "nav2_prob", "mcl_nav2", "mcl_log", "kernel_1t",
                             "mcl_log_2t", "kernel_2t", "kernel_1t_wall", "mcl_log_1t_wall")}
        fg = Foreign()
        for s in sub:
            p = cloud(s["pose"], n, rng)
            b = s["beams"]
            m = b.size
            padded, _ = field.padded(TERM_LOG, b.range_max)
            out = np.empty(n)
            ends = np.ascontiguousarray(b.endpoints)
            frame = field.grid_frame

            def one(fn, clock=time.thread_time):
                t0 = clock()
                fn()
                return (clock() - t0) * 1e9 / (n * m)

            def wall(fn):
                return one(fn, time.perf_counter)

            nav2.set_particles(p)
            t["nav2"].append(one(lambda: nav2.sensor_update(b)))
            nav2.set_particles(p)
            t["nav2_prob"].append(one(lambda: nav2.sensor_update(b, prob=True)))
            numba.set_num_threads(1)
            t["mcl_nav2"].append(one(lambda: m_nav2.log_likelihood(p, b)))
            t["mcl_log"].append(one(lambda: m_log.log_likelihood(p, b)))
            t["kernel_1t"].append(one(lambda: sum_field_at_endpoints_serial(
                p, ends, frame, padded, out)))
            if n_threads >= 2:
                t["mcl_log_1t_wall"].append(wall(lambda: m_log.log_likelihood(p, b)))
                t["kernel_1t_wall"].append(wall(lambda: sum_field_at_endpoints(
                    p, ends, frame, padded, out)))
                numba.set_num_threads(2)
                t["mcl_log_2t"].append(wall(lambda: m_log.log_likelihood(p, b)))
                t["kernel_2t"].append(wall(lambda: sum_field_at_endpoints(
                    p, ends, frame, padded, out)))
                numba.set_num_threads(n_threads)
        row = {"n": n, "scans": len(sub), "beams": int(sub[0]["beams"].size),
               "foreign_cores": fg.cores()}
        for v, xs in t.items():
            if xs:
                row[f"{v}_ns_pb"] = med(xs)
                row[f"{v}_ns_pb_min"] = float(np.min(xs))
        for v in ("mcl_nav2", "mcl_log", "kernel_1t"):
            row[f"ratio_{v}"] = med(np.array(t["nav2"]) / np.array(t[v]))
        row["ratio_mcl_log_vs_nav2_prob"] = med(np.array(t["nav2_prob"]) / np.array(t["mcl_log"]))
        if t["kernel_2t"]:
            row["speedup_2t_kernel"] = med(np.array(t["kernel_1t_wall"]) /
                                           np.array(t["kernel_2t"]))
            row["speedup_2t_model"] = med(np.array(t["mcl_log_1t_wall"]) /
                                          np.array(t["mcl_log_2t"]))
        rows.append(row)
        print(f"  N={n}: {len(sub)} scans, nav2 {row['nav2_ns_pb']:.1f} ns/pb, mcl nav2 rule "
              f"{row['mcl_nav2_ns_pb']:.2f}, mcl log {row['mcl_log_ns_pb']:.2f}, kernel "
              f"{row['kernel_1t_ns_pb']:.2f}; ratio {row['ratio_mcl_nav2']:.1f}x / "
              f"{row['ratio_mcl_log']:.1f}x", file=sys.stderr)
    return rows


def bench_overhead(field, cfg, scans, reps: int) -> dict:
    """Per-call cost of LikelihoodFieldModel.log_likelihood at 8 particles (the time around
    the kernel: Python, allocation, dispatch), 1 numba thread, min and median."""
    import numba

    from mcl.sensor import LikelihoodFieldModel

    model = LikelihoodFieldModel(field, cfg.laser)
    b = scans[0]["beams"]
    p = cloud(scans[0]["pose"], 8, np.random.default_rng(3))
    numba.set_num_threads(1)
    model.log_likelihood(p, b)
    xs = []
    for _ in range(reps):
        t0 = time.perf_counter()
        model.log_likelihood(p, b)
        xs.append((time.perf_counter() - t0) * 1e6)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    return {"particles": 8, "beams": int(b.size), "median_us": med(xs),
            "min_us": float(np.min(xs))}


def bench_threads(field, scans, ns, rounds: int) -> list:
    """2 vs 1 numba threads, back to back: the threaded kernel on one scan's inputs, 1 and 2
    threads alternating call by call (no nav2 call in between, so OpenMP's worker is awake:
    the figure an otherwise idle machine gives). Wall clock, medians and minima."""
    import numba

    from mcl.kernels.sensor import sum_field_at_endpoints
    from mcl.likelihood import TERM_LOG

    rows = []
    if numba.config.NUMBA_NUM_THREADS < 2:
        return rows
    s = scans[len(scans) // 2]
    padded, _ = field.padded(TERM_LOG, s["beams"].range_max)
    ends = np.ascontiguousarray(s["beams"].endpoints)
    for n in ns:
        p = cloud(s["pose"], n, np.random.default_rng(n))
        out = np.empty(n)
        t = {1: [], 2: []}
        fg = Foreign()
        for _ in range(rounds):
            for k in (1, 2):
                numba.set_num_threads(k)
                t0 = time.perf_counter()
                sum_field_at_endpoints(p, ends, field.grid_frame, padded, out)
                t[k].append(time.perf_counter() - t0)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        rows.append({"n": n, "rounds": rounds, "t1_ms": med(t[1]) * 1e3,
                     "t2_ms": med(t[2]) * 1e3, "speedup_median": med(t[1]) / med(t[2]),
                     "speedup_min": float(np.min(t[1]) / np.min(t[2])),
                     "foreign_cores": fg.cores()})
    return rows


def bench_agreement(nav2: Nav2Filter, field, cfg, scans, n: int) -> dict:
    """nav2's weights vs mcl's nav2 combination on the same particles (relative difference
    of the per-particle factor p = 1 + sum pz^3), and the two distance fields."""
    from mcl.sensor import LikelihoodFieldModel

    model = LikelihoodFieldModel(field, dc_replace(cfg.laser, combination="nav2"))
    rng = np.random.default_rng(5)
    rel = []
    for s in scans[:20]:
        p = cloud(s["pose"], n, rng)
        nav2.set_particles(p, np.ones(n))
        total = nav2.sensor_update(s["beams"])
        p_nav2 = nav2.weights(n) * total  # nav2's factor p = 1 + sum pz^3 per particle
        p_mcl = np.exp(model.log_likelihood(p, s["beams"]))
        rel.append(np.abs(p_mcl - p_nav2) / p_nav2)
    rel = np.concatenate(rel)
    d_nav2 = nav2.occ_dist()
    d_mcl = field.dist_m
    over = d_nav2 > d_mcl + 1e-6
    return {"particles_per_scan": n, "scans": min(20, len(scans)),
            "weight_rel_diff_median": med(rel), "weight_rel_diff_max": float(rel.max()),
            "dist_cells_nav2_over": float(over.mean()),
            "dist_max_over_m": float((d_nav2 - d_mcl).max())}


def bench_resample(nav2: Nav2Filter, field, cfg, scans, ns) -> list:
    """Fixed N (min = max = N): nav2's pf_update_resample vs mcl's ParticleSet.resample on the
    same weights (from nav2's sensor update of a lab scan)."""
    from mcl.filter import ParticleSet

    rows = []
    rng = np.random.default_rng(11)
    for n, reps in ns:
        s = scans[len(scans) // 2]
        p = cloud(s["pose"], n, rng)
        nav2.set_particles(p)
        nav2.sensor_update(s["beams"])
        w = nav2.weights(n)
        pf_cfg = dc_replace(cfg.particle_filter, min_particles=n, max_particles=n)
        t_nav2, t_mcl = [], []
        clock = time.thread_time  # CPU time: both run on the calling thread
        for _ in range(reps):
            nav2.set_particles(p, w)
            t0 = clock()
            nav2.L.nav2_resample(nav2.h, n, n)
            t_nav2.append(clock() - t0)
            ps = ParticleSet(pf_cfg, np.random.default_rng(1))
            ps.reset(p)
            ps.weights = w.copy()
            t0 = clock()
            ps.resample(lambda k: np.zeros((k, 3)))
            t_mcl.append(clock() - t0)
        rows.append({"n": n, "reps": reps, "nav2_ms": med(t_nav2) * 1e3,
                     "mcl_ms": med(t_mcl) * 1e3,
                     "ratio": med(np.array(t_nav2) / np.array(t_mcl))})
    return rows


def bench_field(lib: Nav2Lib, cfg, sizes) -> list:
    """Distance field build: nav2's convertMap + map_update_cspace vs mcl's LikelihoodField +
    its padded log table, on the lab map and synthetic maps (bench_core.synthetic_map)."""
    from bench_core import synthetic_map

    from mcl.likelihood import TERM_LOG, LikelihoodField
    from mcl.maps import load_map

    rows = []
    for name in sizes:
        if name == "lab":
            omap = load_map(LAB_DIR / "lab.yaml")
        else:
            h, w = (int(v) for v in name.split("x"))
            omap = synthetic_map(h, w)
        t0, c0 = time.perf_counter(), time.process_time()
        lf = LikelihoodField(omap, cfg.laser)
        lf.padded(TERM_LOG, 30.0)
        t_mcl, c_mcl = time.perf_counter() - t0, time.process_time() - c0
        c0 = time.process_time()
        nv = Nav2Filter(lib, omap, cfg.laser, 16, 60)
        c_nav2 = time.process_time() - c0
        rows.append({"map": name if name != "lab" else f"lab {omap.height}x{omap.width}",
                     "nav2_s": nv.build_s, "mcl_s": t_mcl, "nav2_cpu_s": c_nav2,
                     "mcl_cpu_s": c_mcl, "ratio": nv.build_s / t_mcl,
                     "ratio_cpu": c_nav2 / c_mcl})
    return rows


# ----------------------------------------------------------------------------- report
def report(res: dict) -> str:
    c = res["cpu"]
    lines = ["# mcl vs nav2_amcl (C, -O3), side by side", "", cpu_line(c), "",
             f"load average at start / end: {res['load_start']} / {res['load_end']}; "
             f"numba threads available: {res['numba_threads']}", ""]
    lines += ["## Sensor update, ns per particle-beam", "",
              "One thread: CPU time of the calling thread per call (`time.thread_time`: what "
              "the call costs, not what it waited for on a loaded machine), medians over the "
              "scans; ratios are medians of the per-scan ratios. 2T vs 1T: wall-clock, the "
              "same call with 1 and 2 numba threads in turn.", "",
              "| N | scans | nav2 LikelihoodFieldModel | mcl, nav2 rule | ratio | nav2 "
              "LikelihoodFieldModelProb | mcl, sum log pz (default) | ratio | mcl kernel alone "
              "1T | 2T vs 1T (kernel / model) | other processes |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["sensor"]:
        two = (f"{r['speedup_2t_kernel']:.2f}x / {r['speedup_2t_model']:.2f}x"
               if "speedup_2t_kernel" in r else "-")
        lines.append(
            f"| {r['n']:,} | {r['scans']} | {r['nav2_ns_pb']:.1f} | {r['mcl_nav2_ns_pb']:.2f} | "
            f"{r['ratio_mcl_nav2']:.1f}x | {r['nav2_prob_ns_pb']:.1f} | {r['mcl_log_ns_pb']:.2f} "
            f"| {r['ratio_mcl_log_vs_nav2_prob']:.1f}x | {r['kernel_1t_ns_pb']:.2f} | {two} | "
            f"{r['foreign_cores']:.2f} cores |")
    if res.get("threads"):
        lines += ["", "2 vs 1 numba threads, back to back (no nav2 call between, OpenMP's worker "
                  "awake): the threaded kernel, wall clock", "",
                  "| N | 1 thread | 2 threads | speed-up median / min-based | other processes |",
                  "|---|---|---|---|---|"]
        for r in res["threads"]:
            lines.append(f"| {r['n']:,} | {r['t1_ms']:.2f} ms | {r['t2_ms']:.2f} ms | "
                         f"{r['speedup_median']:.2f}x / {r['speedup_min']:.2f}x | "
                         f"{r['foreign_cores']:.2f} cores |")
        lines.append("")
        lines.append("In the interleaved rounds above the worker sleeps through nav2's call and "
                     "has to be woken for each threaded call; on a loaded core that wake-up "
                     "waits for the scheduler (milliseconds), which is what the 2T column there "
                     "shows.")
    o = res["overhead"]
    lines += ["", f"Per-call overhead (`LikelihoodFieldModel.log_likelihood`, {o['particles']} "
              f"particles x {o['beams']} beams, 1 thread): median {o['median_us']:.1f} us, "
              f"min {o['min_us']:.1f} us.", ""]
    a = res["agreement"]
    lines += ["## Agreement with nav2 (combination: nav2, same particles)", "",
              f"Per-particle factor p = 1 + sum pz^3: median relative difference "
              f"{a['weight_rel_diff_median']:.2e},"
              f" max {a['weight_rel_diff_max']:.2e} ({a['scans']} scans x "
              f"{a['particles_per_scan']} particles). nav2's distance field exceeds the exact "
              f"one in {100 * a['dist_cells_nav2_over']:.1f} % of cells (by up to "
              f"{a['dist_max_over_m']:.3f} m).", ""]
    if "agreement_nav2_placement" in res:
        b = res["agreement_nav2_placement"]
        lines += [f"With `field_grid: nav2` (nav2's cell placement and distance field): median "
                  f"{b['weight_rel_diff_median']:.2e}, max {b['weight_rel_diff_max']:.2e}.", ""]
    lines += ["## Resampling, fixed N (min = max = N)", "",
              "| N | nav2 pf_update_resample | mcl ParticleSet.resample | ratio |",
              "|---|---|---|---|"]
    for r in res["resample"]:
        lines.append(f"| {r['n']:,} | {r['nav2_ms']:.2f} ms | {r['mcl_ms']:.2f} ms | "
                     f"{r['ratio']:.0f}x |")
    lines += ["", "## Distance field build", "",
              "CPU seconds (process time: all of mcl's threads summed, nav2 is single-threaded) "
              "and wall seconds; the lab map's mcl figure includes no compilation (warm).", "",
              "| map | nav2 convertMap + map_update_cspace, CPU / wall | mcl LikelihoodField + "
              "table, CPU / wall | ratio CPU / wall |", "|---|---|---|---|"]
    for r in res["field"]:
        lines.append(f"| {r['map']} | {r['nav2_cpu_s']:.3f} / {r['nav2_s']:.3f} s | "
                     f"{r['mcl_cpu_s']:.3f} / {r['mcl_s']:.3f} s | {r['ratio_cpu']:.1f}x / "
                     f"{r['ratio']:.1f}x |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", metavar="NAVIGATION2_DIR",
                    help="build the nav2_amcl library from this navigation2 checkout, then exit")
    ap.add_argument("--lib", default=str(DEFAULT_LIB), help="the built library (.so)")
    ap.add_argument("--quick", action="store_true",
                    help="fewer scans, no 100k particles, smaller maps (~1-2 min)")
    ap.add_argument("--scans", type=int, default=200, help="lab scans (default 200)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "nav2.json"))
    a = ap.parse_args(argv)
    lib_path = Path(a.lib)
    if a.build:
        print(f"built {build(Path(a.build), lib_path)}")
        return 0
    cpu = cpu_info()
    print(cpu_line(cpu))
    if not lib_path.exists():
        print(f"nav2_amcl library not found at {lib_path}: nothing measured. Build it with\n"
              f"  python benchmarks/bench_nav2.py --build /path/to/navigation2\n"
              f"(see benchmarks/README.md, 'bench_nav2.py').")
        return 0
    if not (LAB_DIR / "test_drive.bag").exists():
        print(f"lab bag not found under {LAB_DIR}: nothing measured.")
        return 0
    import numba

    from mcl.config import Config

    lib = Nav2Lib(lib_path)
    lib.L.nav2_seed(42)
    cfg = Config()
    res = {"cpu": cpu, "load_start": [round(x, 2) for x in os.getloadavg()],
           "numba_threads": numba.config.NUMBA_NUM_THREADS}
    t = time.perf_counter()
    omap, field, scans = lab_inputs(60 if a.quick else a.scans, cfg)
    print(f"inputs: {len(scans)} lab scans, {scans[0]['beams'].size} beams, "
          f"{time.perf_counter() - t:.1f} s", file=sys.stderr)
    ns = [1_000, 5_000, 20_000] if a.quick else [1_000, 5_000, 20_000, 100_000]
    nav2 = Nav2Filter(lib, omap, cfg.laser, max(ns), 60)
    # warm both sides (JIT, page faults)
    bench_sensor(nav2, field, cfg, scans[:3], [1_000], True, 0.0)
    res["sensor"] = bench_sensor(nav2, field, cfg, scans, ns, a.quick,
                                 8.0 if a.quick else 40.0)
    res["threads"] = bench_threads(field, scans, [20_000, 100_000], 10 if a.quick else 30)
    res["overhead"] = bench_overhead(field, cfg, scans, 300 if a.quick else 2000)
    res["agreement"] = bench_agreement(nav2, field, cfg, scans, 2000)
    from mcl.likelihood import LikelihoodField
    if "field_grid" in {f.name for f in fields(cfg.laser)}:
        lf_nav2 = LikelihoodField(omap, dc_replace(cfg.laser, field_grid="nav2"))
        res["agreement_nav2_placement"] = bench_agreement(
            nav2, lf_nav2, cfg.replace(laser={"field_grid": "nav2"}), scans, 2000)
    res["resample"] = bench_resample(nav2, field, cfg, scans,
                                     [(10_000, 3)] if a.quick else [(10_000, 5), (100_000, 1)])
    res["field"] = bench_field(lib, cfg, ["lab", "1000x1000"] if a.quick
                               else ["lab", "4000x4000", "4000x12000"])
    res["load_end"] = [round(x, 2) for x in os.getloadavg()]
    text = report(res)
    print(text)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1, default=float))
    out.with_suffix(".md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
