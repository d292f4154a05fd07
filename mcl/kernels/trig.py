"""sin and cos of one angle by polynomial, for loops that LLVM should vectorise.

numba calls libm's ``sin`` and ``cos`` one value at a time (no SVML in a pip install): two
calls of ~10 ns each per particle, and a loop around them cannot be vectorised. Here the
angle is reduced to [-pi/4, pi/4] by Cody-Waite (pi/2 in three parts) and evaluated with
fdlibm's minimax polynomials (``__kernel_sin`` / ``__kernel_cos``), branch-free: quadrant
selection by float compares and selects, so a loop around :func:`sincos` vectorises (4 lanes
with AVX2, 8 with AVX-512, 2 with NEON).

Accuracy (tests/kernels/test_trig.py against NumPy): within 2.3e-16 absolute of np.sin /
np.cos for |a| <= 1e5 (the filter's angles are wrapped, or a few radians off that); beyond
~1.6e6 the reduction's k * pi/2 is no longer exact and the error grows with |a|. NaN and
+-inf give NaN.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TWO_OVER_PI = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2: k * _PIO2_1 exact for |k| < 2^20
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


@njit(cache=True, inline="always", fastmath={"contract"})
def sincos(a: float) -> tuple[float, float]:
    """(sin a, cos a)."""
    k = np.floor(a * _TWO_OVER_PI + 0.5)  # np.floor stays float (math.floor: int64)
    r = ((a - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    q = k - 4.0 * np.floor(k * 0.25)  # quadrant 0..3 (NaN for non-finite a)
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    c = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5
                                                                          + z * _C6)))))
    odd = (q == 1.0) | (q == 3.0)
    sn = c if odd else s
    cs = s if odd else c
    if q >= 2.0:
        sn = -sn
    if (q == 1.0) | (q == 2.0):
        cs = -cs
    if not (q >= 0.0):  # NaN / inf argument (r is NaN too, but say so explicitly)
        sn = math.nan
        cs = math.nan
    return sn, cs
