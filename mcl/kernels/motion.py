"""Odometry motion models (Probabilistic Robotics Table 5.6 "sample_motion_model_odometry", with
nav2_amcl's semantics). Noise comes in as standard normal draws so the kernels are pure."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .random import fill_normal, fill_uniform
from .trig import sincos


@njit(cache=True, inline="always")
def wrap(a: float) -> float:
    """a wrapped to [-pi, pi) by arithmetic (atan2(sin, cos) costs three libm calls; np.floor
    stays float where math.floor converts to int64 and back, so the loops vectorise)."""
    return a - 2.0 * math.pi * np.floor((a + math.pi) / (2.0 * math.pi))


@njit(cache=True, inline="always")
def angle_diff(a: float, b: float) -> float:
    """Smallest signed difference a - b, in [-pi, pi) (nav2's angleutils::angle_diff)."""
    return wrap(wrap(a) - wrap(b))


@njit(cache=True, inline="always")
def _flat(a: np.ndarray) -> np.ndarray:
    """The (N, 3) C-contiguous array ``a`` as a flat view: rows at 3 i, 3 i + 1, 3 i + 2. With
    that constant stride LLVM vectorises the loops (interleaved loads and stores); through
    the 2-D index it did not (scalar code, ~9x slower at 2k particles)."""
    if not a.flags.c_contiguous:
        raise ValueError("motion kernels need C-contiguous (N, 3) particles and noise")
    return a.ravel()


@njit(cache=True)
def _sigma(variance: float, corrected: bool) -> float:
    # nav2 and ROS 1 "*-corrected" draw with the standard deviation; ROS 1's original "diff"
    # passed the variance expression itself as the standard deviation.
    return math.sqrt(variance) if corrected else variance


# Serial: a few ns per particle (the loops vectorise: polynomial sincos, no libm call), less
# than drawing its noise. A parallel variant wakes OpenMP's worker once per update: on a core
# shared with other processes that wake-up waited ~7 ms for the scheduler (median, 2k and 20k
# particles, against 0.14 / 1.1 ms serial).
@njit(cache=True)
def sample_differential(particles: np.ndarray, delta: np.ndarray, old_yaw: float,
                        alphas: np.ndarray, corrected: bool, noise: np.ndarray) -> None:
    """Move particles (N, 3) in place by the odometry increment ``delta`` = (dx, dy, dyaw) of
    the base in the odom frame since the pose with yaw ``old_yaw``. noise: (N, 3) N(0, 1).

    As nav2_amcl: rot1 is 0 for translations under 1 cm (turn in place), and the noise uses the
    rotation folded to [0, pi/2] so driving backwards is not penalised.
    """
    dx, dy = delta[0], delta[1]
    trans = math.sqrt(dx * dx + dy * dy)
    rot1 = 0.0 if trans < 0.01 else angle_diff(math.atan2(dy, dx), old_yaw)
    rot2 = angle_diff(delta[2], rot1)
    rot1_n = min(abs(angle_diff(rot1, 0.0)), abs(angle_diff(rot1, math.pi)))
    rot2_n = min(abs(angle_diff(rot2, 0.0)), abs(angle_diff(rot2, math.pi)))
    a1, a2, a3, a4 = alphas[0], alphas[1], alphas[2], alphas[3]
    s_rot1 = _sigma(a1 * rot1_n * rot1_n + a2 * trans * trans, corrected)
    s_trans = _sigma(a3 * trans * trans + a4 * rot1_n * rot1_n + a4 * rot2_n * rot2_n, corrected)
    s_rot2 = _sigma(a1 * rot2_n * rot2_n + a2 * trans * trans, corrected)
    # rot1, rot2 are in [-pi, pi): angle_diff(rot, d) = wrap(rot - d), one wrap instead of
    # three (the same angle; nav2 normalises each argument first)
    p = _flat(particles)
    z = _flat(noise)
    for i in range(particles.shape[0]):
        r1 = wrap(rot1 - s_rot1 * z[3 * i])
        tr = trans - s_trans * z[3 * i + 1]
        r2 = wrap(rot2 - s_rot2 * z[3 * i + 2])
        th = p[3 * i + 2]
        sn, cs = sincos(th + r1)
        p[3 * i] += tr * cs
        p[3 * i + 1] += tr * sn
        p[3 * i + 2] = wrap(th + r1 + r2)


@njit(cache=True)
def sample_omni(particles: np.ndarray, delta: np.ndarray, old_yaw: float, alphas: np.ndarray,
                corrected: bool, noise: np.ndarray) -> None:
    """Omnidirectional model. ``corrected``: nav2_amcl's OmniMotionModel (standard deviations
    sqrt(a3 t^2 + a4 r^2) along, sqrt(a1 r^2 + a2 t^2) in rotation, sqrt(a4 r^2 + a5 t^2)
    across); otherwise ROS 1 amcl's original "omni" (a3 t^2 + a1 r^2, a4 t^2 + a2 r^2,
    a1 r^2 + a5 t^2, the variances used as standard deviations)."""
    dx, dy = delta[0], delta[1]
    trans = math.sqrt(dx * dx + dy * dy)
    rot = delta[2]
    a1, a2, a3, a4, a5 = alphas[0], alphas[1], alphas[2], alphas[3], alphas[4]
    t2 = trans * trans
    r2 = rot * rot
    if corrected:
        s_trans = math.sqrt(a3 * t2 + a4 * r2)
        s_rot = math.sqrt(a1 * r2 + a2 * t2)
        s_strafe = math.sqrt(a4 * r2 + a5 * t2)
    else:
        s_trans = a3 * t2 + a1 * r2
        s_rot = a4 * t2 + a2 * r2
        s_strafe = a1 * r2 + a5 * t2
    bearing0 = angle_diff(math.atan2(dy, dx), old_yaw)
    p = _flat(particles)
    z = _flat(noise)
    for i in range(particles.shape[0]):
        th = p[3 * i + 2]
        sb, cb = sincos(bearing0 + th)
        tr = trans + s_trans * z[3 * i]
        ro = rot + s_rot * z[3 * i + 1]
        st = s_strafe * z[3 * i + 2]
        p[3 * i] += tr * cb + st * sb
        p[3 * i + 1] += tr * sb - st * cb
        p[3 * i + 2] = wrap(th + ro)


@njit(cache=True)
def slip_and_check(particles: np.ndarray, u: np.ndarray, ratio: float, jolt: np.ndarray,
                   scale: np.ndarray) -> bool:
    """The slip term after a motion step, and the set's finiteness, in one pass.

    Particle i slips when ``u[i] < ratio`` (u: (N,) uniform draws, or empty for no slip term):
    the k-th slipping particle moves by ``jolt[k] * scale`` (jolt (K, 3) N(0, 1), K the number
    of slipping particles; scale (3,) standard deviations x, y, yaw) and its yaw is wrapped to
    [-pi, pi). Returns whether every pose is finite afterwards."""
    k = 0
    finite = True
    for i in range(particles.shape[0]):
        if u.shape[0] > 0 and u[i] < ratio:
            particles[i, 0] += jolt[k, 0] * scale[0]
            particles[i, 1] += jolt[k, 1] * scale[1]
            particles[i, 2] = (particles[i, 2] + jolt[k, 2] * scale[2] + math.pi) % (
                2.0 * math.pi) - math.pi
            k += 1
        x, y, a = particles[i, 0], particles[i, 1], particles[i, 2]
        if not (abs(x) < math.inf and abs(y) < math.inf and abs(a) < math.inf):
            finite = False
    return finite


class MotionParams(NamedTuple):
    """The motion model as :func:`move_particles` reads it (mcl.config.MotionConfig)."""

    omni: bool  # robot_model_type omni (else differential)
    corrected: bool  # nav2's "-corrected" semantics (standard deviations)
    alphas: np.ndarray  # (5,) alpha1..alpha5
    slip_ratio: float  # share of particles that also get the slip term (0: none)
    slip_scale: np.ndarray  # (3,) slip standard deviations x, y, yaw


@njit(cache=True)
def _all_finite(a: np.ndarray) -> bool:
    """Whether every entry of the C-contiguous array ``a`` is finite (a vectorised pass)."""
    f = _flat(a)
    ok = True
    for k in range(f.size):
        ok &= abs(f[k]) < math.inf
    return ok


@njit(cache=True)
def move_particles(particles: np.ndarray, delta: np.ndarray, old_yaw: float,
                   model: MotionParams, stream: np.ndarray) -> bool:
    """The whole motion step in one call, its noise drawn from ``stream`` (a kernels.random
    state, advanced): ``noise`` (N, 3) standard normals, the model (sample_differential /
    sample_omni) with them, then with ``slip_ratio`` > 0 N uniforms ``u`` and, for the K
    particles with ``u < slip_ratio`` in order, (K, 3) normals ``jolt``, applied as
    :func:`slip_and_check` does. Moves ``particles`` (N, 3) in place; returns whether every
    pose is finite afterwards.

    The draws fill a buffer first, so the model's loop still vectorises. One kernel call per
    update instead of three NumPy draws and two kernels."""
    n = particles.shape[0]
    noise = np.empty((n, 3))
    fill_normal(stream, _flat(noise))
    if model.omni:
        sample_omni(particles, delta, old_yaw, model.alphas, model.corrected, noise)
    else:
        sample_differential(particles, delta, old_yaw, model.alphas, model.corrected, noise)
    ratio = model.slip_ratio
    if ratio > 0.0:
        u = np.empty(n)
        fill_uniform(stream, u)
        slipping = np.empty(n, dtype=np.int64)
        k = 0
        for i in range(n):
            if u[i] < ratio:
                slipping[k] = i
                k += 1
        jolt = _flat(noise)[:3 * k]
        fill_normal(stream, jolt)
        sc = model.slip_scale
        for j in range(k):
            i = slipping[j]
            particles[i, 0] += jolt[3 * j] * sc[0]
            particles[i, 1] += jolt[3 * j + 1] * sc[1]
            particles[i, 2] = (particles[i, 2] + jolt[3 * j + 2] * sc[2] + math.pi) % (
                2.0 * math.pi) - math.pi
    return _all_finite(particles)
