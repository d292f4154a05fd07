"""mirror_pre.measurement (method steps 3-4): the measurement row of a verified gap and the
line's transform to the map frame with its covariance, against NumPy references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from kernel_inputs import B, N, U, scan_of, step_options
from reference import line_to_map_ref, line_to_robot_ref

from mirror_pre.measurement import MEAS, line_to_map, measure_gap


def test_line_to_map_is_the_reference_and_inverts():
    """measurement.line_to_map (diagonal Sigma_R) against the NumPy reference, and back."""
    rng = np.random.default_rng(1)
    for _ in range(50):
        pose = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-3, 3)])
        a = rng.normal(size=(3, 3)) * 0.05
        p = a @ a.T
        alpha, rho = rng.uniform(-math.pi, math.pi), rng.uniform(0.1, 5.0)
        s11, s22 = rng.uniform(1e-5, 1e-2, 2)
        got = line_to_map(alpha, rho, s11, s22, pose, p)
        ag, rg, sg = line_to_map_ref(alpha, rho, np.diag([s11, s22]), pose, p)
        assert got[0] == pytest.approx(ag, abs=1e-12) and got[1] == pytest.approx(rg, abs=1e-9)
        assert np.allclose([got[2], got[3], got[4]], [sg[0, 0], sg[0, 1], sg[1, 1]],
                           rtol=1e-9, atol=1e-15)
        ar, rr = line_to_robot_ref(got[0], got[1], pose)
        assert abs(math.remainder(ar - alpha, 2 * math.pi)) < 1e-12
        assert rr == pytest.approx(rho, abs=1e-9)


def test_line_to_map_covariance_is_the_jacobian_propagation():
    """Sigma_G = J_x P J_x^T + J_M Sigma_R J_M^T, against finite differences of the kernel."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(3, 3))
    p = a @ a.T * 1e-3
    sr = np.diag(rng.uniform(1e-4, 1e-3, 2))
    pose = np.array([4.0, -1.0, 0.7])
    ar, rr = 0.2, 2.5

    def f(v):  # (alpha_R, rho_R, x, y, theta) -> (alpha_G, rho_G)
        g = line_to_map(v[0], v[1], sr[0, 0], sr[1, 1], v[2:], p)
        return np.array([g[0], g[1]])

    v0 = np.array([ar, rr, *pose])
    jac = np.empty((2, 5))
    for k in range(5):
        h = np.zeros(5)
        h[k] = 1e-6
        jac[:, k] = (f(v0 + h) - f(v0 - h)) / 2e-6
    full = np.zeros((5, 5))
    full[:2, :2] = sr
    full[2:, 2:] = p
    want = jac @ full @ jac.T
    _, _, caa, car, crr = line_to_map(ar, rr, sr[0, 0], sr[1, 1], pose, p)
    assert np.allclose([[caa, car], [car, crr]], want, rtol=1e-5, atol=1e-12)


def _measure_ref(r, u, lx, ly, pose, cov, i, ju, line, d, sa, sr, f):
    """The measurement of measurement.measure_gap, in plain Python (line_to_map_ref)."""
    n = r.size
    j = ju % n
    pi = np.array([lx, ly]) + r[i] * u[i]
    pj = np.array([lx, ly]) + r[j] * u[j]
    alpha, rho = math.atan2(line[1], line[0]), line[2]
    nrm = np.array([math.cos(alpha), math.sin(alpha)])
    cl = rho - nrm @ [lx, ly]

    def crossing(k, fallback):
        den = nrm @ u[k]
        t = cl / den if abs(den) > 1e-9 else -1.0
        return np.array([lx, ly]) + t * u[k] if t > 0 and math.isfinite(t) else fallback

    qa, qb = crossing((i + 1) % n, pi), crossing((ju - 1) % n, pj)
    if np.all(np.isfinite(d)):
        sig = np.diag([sa ** 2 + d[2] ** 2, sr ** 2 + d[0] ** 2 + d[1] ** 2])
    else:
        sig = np.diag([(f * sa) ** 2, (f * sr) ** 2])
    ag, rg, sg = line_to_map_ref(alpha, rho, sig, pose, cov)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    R = np.array([[c, -s], [s, c]])
    pts = [pose[:2] + R @ p for p in (qa, qb, pi, pj)]

    def weight(q):
        rng_ = np.hypot(*(q - [lx, ly]))
        cos = abs(nrm @ (q - [lx, ly])) / rng_
        a = rng_ * 0.0175 / max(cos, 0.1)
        return 1.0 / (0.02 ** 2 + a * a)

    return [ag, rg, sg[0, 0], sg[0, 1], sg[1, 1], *np.concatenate(pts), weight(qa),
            weight(qb)]


@pytest.mark.parametrize("seed", range(5))
def test_measurement_row_matches_the_reference(seed):
    rng = np.random.default_rng(seed)
    r = rng.uniform(1.0, 6.0, N)
    pose = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-3, 3)])
    a = rng.normal(0, 0.01, (3, 3))
    cov = a @ a.T + np.diag([1e-4, 1e-4, 1e-5])
    opt = step_options(sigma_alpha_deg=3.0, sigma_rho=0.2, no_icp_factor=2.0)["measure"]
    scan = scan_of(r, laser=(0.15, 0.0), pose=pose, cov=cov)
    i = int(rng.integers(0, N - 40))
    ju = i + int(rng.integers(5, 40))
    phi = B[(i + ju) // 2] + rng.normal(0, 0.3)
    line = np.array([math.cos(phi), math.sin(phi), rng.uniform(0.5, 3.0)])
    for d in (rng.normal(0, 0.05, 3), np.full(3, np.nan)):
        row = np.zeros(len(MEAS))
        measure_gap(scan.nb, opt.nb, (i, ju), line, d, (0.7, 5), row)
        ref = _measure_ref(r, U, 0.15, 0.0, pose, cov, i, ju, line, d, math.radians(3.0), 0.2,
                           2.0)
        assert np.allclose(row[2:17], ref, rtol=1e-9, atol=1e-9)
        assert row[MEAS.index("finite")] == 1.0
        assert row[MEAS.index("i")] == i and row[MEAS.index("j")] == ju % N
        assert row[MEAS.index("score")] == 0.7 and row[MEAS.index("candidate")] == 5
