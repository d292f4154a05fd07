"""Tests of mcl.kernels.motion against NumPy transcriptions of nav2_amcl's
DifferentialMotionModel and OmniMotionModel (``odometryUpdate``), fed the same noise draws:
pf_ran_gaussian(sigma) is sigma * noise here."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcl.kernels.motion import angle_diff, sample_differential, sample_omni, slip_and_check


# -- nav2 transcription (nav2_amcl/angleutils.hpp, motion_model/*.cpp) ---------------------
def nav2_normalize(z: float) -> float:
    return math.atan2(math.sin(z), math.cos(z))


def nav2_angle_diff(a: float, b: float) -> float:
    a = nav2_normalize(a)
    b = nav2_normalize(b)
    d1 = a - b
    d2 = 2 * math.pi - abs(d1)
    if d1 > 0:
        d2 *= -1.0
    return d1 if abs(d1) < abs(d2) else d2


def ref_differential(particles, delta, old_yaw, alphas, corrected, noise):
    """DifferentialMotionModel::odometryUpdate; corrected=False: ROS 1's "diff", which passed
    the variance expression to pf_ran_gaussian as the standard deviation."""
    a1, a2, a3, a4 = alphas[:4]
    sd = math.sqrt if corrected else (lambda v: v)
    out = np.array(particles, dtype=np.float64, copy=True)
    dx, dy, dth = delta
    if math.sqrt(dy * dy + dx * dx) < 0.01:
        rot1 = 0.0
    else:
        rot1 = nav2_angle_diff(math.atan2(dy, dx), old_yaw)
    trans = math.sqrt(dx * dx + dy * dy)
    rot2 = nav2_angle_diff(dth, rot1)
    rot1_noise = min(abs(nav2_angle_diff(rot1, 0.0)), abs(nav2_angle_diff(rot1, math.pi)))
    rot2_noise = min(abs(nav2_angle_diff(rot2, 0.0)), abs(nav2_angle_diff(rot2, math.pi)))
    for i in range(len(out)):
        rot1_hat = nav2_angle_diff(
            rot1, sd(a1 * rot1_noise * rot1_noise + a2 * trans * trans) * noise[i, 0])
        trans_hat = trans - sd(a3 * trans * trans + a4 * rot1_noise * rot1_noise
                               + a4 * rot2_noise * rot2_noise) * noise[i, 1]
        rot2_hat = nav2_angle_diff(
            rot2, sd(a1 * rot2_noise * rot2_noise + a2 * trans * trans) * noise[i, 2])
        out[i, 0] += trans_hat * math.cos(out[i, 2] + rot1_hat)
        out[i, 1] += trans_hat * math.sin(out[i, 2] + rot1_hat)
        out[i, 2] += rot1_hat + rot2_hat
    return out


def ref_omni(particles, delta, old_yaw, alphas, corrected, noise):
    """OmniMotionModel::odometryUpdate (nav2 humble..rolling); ROS 1's "omni" if not
    corrected."""
    a1, a2, a3, a4, a5 = alphas
    sd = math.sqrt if corrected else (lambda v: v)
    out = np.array(particles, dtype=np.float64, copy=True)
    dx, dy, dth = delta
    trans = math.sqrt(dx * dx + dy * dy)
    rot = dth
    if corrected:  # nav2's OmniMotionModel
        trans_sd = sd(a3 * (trans * trans) + a4 * (rot * rot))
        rot_sd = sd(a1 * (rot * rot) + a2 * (trans * trans))
        strafe_sd = sd(a4 * (rot * rot) + a5 * (trans * trans))
    else:  # ROS 1 amcl "omni": other alpha pairing, variance used as the sigma
        trans_sd = sd(a3 * (trans * trans) + a1 * (rot * rot))
        rot_sd = sd(a4 * (trans * trans) + a2 * (rot * rot))
        strafe_sd = sd(a1 * (rot * rot) + a5 * (trans * trans))
    for i in range(len(out)):
        bearing = nav2_angle_diff(math.atan2(dy, dx), old_yaw) + out[i, 2]
        cb, sb = math.cos(bearing), math.sin(bearing)
        trans_hat = trans + trans_sd * noise[i, 0]
        rot_hat = rot + rot_sd * noise[i, 1]
        strafe_hat = 0 + strafe_sd * noise[i, 2]
        out[i, 0] += trans_hat * cb + strafe_hat * sb
        out[i, 1] += trans_hat * sb - strafe_hat * cb
        out[i, 2] += rot_hat
    return out


def _assert_poses_equal(got, expected, tol=1e-12):
    np.testing.assert_allclose(got[:, :2], expected[:, :2], rtol=0, atol=tol)
    dyaw = [nav2_angle_diff(a, b) for a, b in zip(got[:, 2], expected[:, 2])]
    np.testing.assert_allclose(dyaw, 0.0, rtol=0, atol=tol)
    assert np.all((got[:, 2] >= -math.pi) & (got[:, 2] <= math.pi))


def _inputs(seed, n=200):
    rng = np.random.default_rng(seed)
    particles = np.column_stack([rng.uniform(-20, 20, n), rng.uniform(-20, 20, n),
                                 rng.uniform(-math.pi, math.pi, n)])
    noise = rng.standard_normal((n, 3))
    return rng, particles, noise


DELTAS = [
    (0.3, 0.1, 0.2),  # forward with a turn
    (-0.25, -0.05, -0.1),  # backwards (for old_yaw near 0)
    (0.002, -0.003, 0.7),  # turn in place (trans < 1 cm)
    (0.0, 0.0, -3.0),  # pure rotation close to -pi
    (0.0, 0.0, 0.0),  # no motion
    (1.5, -2.0, 3.1),
    (-0.4, 0.3, -3.1),
]


# -- differential ------------------------------------------------------------------------
@pytest.mark.parametrize("corrected", [True, False])
@pytest.mark.parametrize("k", range(len(DELTAS)))
def test_differential_matches_nav2(corrected, k):
    rng, particles, noise = _inputs(k)
    alphas = np.array([0.11, 0.07, 0.23, 0.05, 0.3])
    for old_yaw in (0.0, 2.9, -3.1, float(rng.uniform(-math.pi, math.pi))):
        delta = np.array(DELTAS[k])
        got = particles.copy()
        sample_differential(got, delta, old_yaw, alphas, corrected, noise)
        expected = ref_differential(particles, delta, old_yaw, alphas, corrected, noise)
        _assert_poses_equal(got, expected)


def test_differential_legacy_uses_variance_as_sigma():
    # One particle, only alpha3 noise on a straight 2 m move: the translation error is
    # sigma * noise with sigma = alpha3 * trans^2 (legacy) or sqrt(alpha3) * trans.
    alphas = np.array([0.0, 0.0, 0.1, 0.0, 0.0])
    noise = np.array([[0.0, 1.0, 0.0]])
    delta = np.array([2.0, 0.0, 0.0])
    for corrected, sigma in ((True, math.sqrt(0.1) * 2.0), (False, 0.1 * 4.0)):
        p = np.zeros((1, 3))
        sample_differential(p, delta, 0.0, alphas, corrected, noise)
        assert p[0, 0] == pytest.approx(2.0 - sigma, abs=1e-12)
        assert p[0, 1] == 0.0 and p[0, 2] == 0.0


def _recover_differential(start, moved):
    """rot1_hat, trans_hat, rot2_hat of each particle from its start and end pose."""
    ddx = moved[:, 0] - start[:, 0]
    ddy = moved[:, 1] - start[:, 1]
    rot1 = np.arctan2(ddy, ddx) - start[:, 2]
    rot1 = (rot1 + math.pi) % (2 * math.pi) - math.pi
    trans = np.hypot(ddx, ddy)
    rot2 = (moved[:, 2] - start[:, 2] - rot1 + math.pi) % (2 * math.pi) - math.pi
    return rot1, trans, rot2


def test_differential_moments_match_the_model():
    n = 200_000
    rng = np.random.default_rng(2024)
    # small enough noise that trans_hat > 0 (6 sigma), so the recovery below is unambiguous
    a1, a2, a3, a4 = 0.05, 0.02, 0.02, 0.03
    alphas = np.array([a1, a2, a3, a4, 0.0])
    old_yaw = 0.3
    rot1, trans, rot2 = 0.2, 0.5, 0.1
    delta = np.array([trans * math.cos(old_yaw + rot1), trans * math.sin(old_yaw + rot1),
                      rot1 + rot2])
    start = np.tile([1.0, -2.0, 1.0], (n, 1))
    moved = start.copy()
    sample_differential(moved, delta, old_yaw, alphas, True, rng.standard_normal((n, 3)))
    r1, tr, r2 = _recover_differential(start, moved)
    var_r1 = a1 * rot1 ** 2 + a2 * trans ** 2
    var_tr = a3 * trans ** 2 + a4 * rot1 ** 2 + a4 * rot2 ** 2
    var_r2 = a1 * rot2 ** 2 + a2 * trans ** 2
    for x, mean, var in ((r1, rot1, var_r1), (tr, trans, var_tr), (r2, rot2, var_r2)):
        assert x.mean() == pytest.approx(mean, abs=4 * math.sqrt(var / n))
        assert x.var() == pytest.approx(var, rel=0.03)
    # the three draws are independent
    c = np.corrcoef(np.vstack([r1, tr, r2]))
    assert np.all(np.abs(c[np.triu_indices(3, 1)]) < 0.01)


def test_backwards_driving_gets_no_extra_rotation_noise():
    # Driving 0.5 m straight back: rot1 = pi, folded to 0 for the noise. The yaw and
    # translation spreads equal those of driving 0.5 m straight ahead.
    n = 100_000
    a1, a2, a3, a4 = 0.2, 0.01, 0.05, 0.2
    alphas = np.array([a1, a2, a3, a4, 0.0])
    old_yaw = 0.7
    trans = 0.5
    spreads = {}
    for sign in (1.0, -1.0):
        rng = np.random.default_rng(9)
        delta = np.array([sign * trans * math.cos(old_yaw), sign * trans * math.sin(old_yaw),
                          0.0])
        p = np.tile([0.0, 0.0, old_yaw], (n, 1))
        sample_differential(p, delta, old_yaw, alphas, True, rng.standard_normal((n, 3)))
        dyaw = (p[:, 2] - old_yaw + math.pi) % (2 * math.pi) - math.pi
        dist = np.hypot(p[:, 0], p[:, 1])
        heading = np.cos(np.arctan2(p[:, 1], p[:, 0]) - old_yaw)
        assert np.mean(np.sign(heading) == sign) > 0.999  # it does go backwards
        spreads[sign] = (dyaw.var(), dist.var())
    # yaw: rot1 and rot2 noise each a2 trans^2 (rot noise folded to 0), not a1 pi^2 + ...
    assert spreads[-1.0][0] == pytest.approx(2 * a2 * trans ** 2, rel=0.03)
    assert spreads[-1.0][0] == pytest.approx(spreads[1.0][0], rel=1e-9)
    assert spreads[-1.0][1] == pytest.approx(a3 * trans ** 2, rel=0.03)
    assert spreads[-1.0][1] == pytest.approx(spreads[1.0][1], rel=1e-9)


def test_turn_in_place_has_rot1_zero():
    # trans 5 mm < 1 cm: rot1 = 0, so the base moves along each particle's own heading and
    # the whole odometry rotation goes into rot2 (with rot1 = atan2 - old_yaw it would not).
    delta = np.array([0.003, 0.004, 0.5])
    old_yaw = 2.0
    p0 = np.array([[1.0, 1.0, 0.25], [0.0, 0.0, -1.0]])
    p = p0.copy()
    sample_differential(p, delta, old_yaw, np.zeros(5), True, np.zeros((2, 3)))
    np.testing.assert_allclose(p[:, 0], p0[:, 0] + 0.005 * np.cos(p0[:, 2]), atol=1e-15)
    np.testing.assert_allclose(p[:, 1], p0[:, 1] + 0.005 * np.sin(p0[:, 2]), atol=1e-15)
    np.testing.assert_allclose(p[:, 2], p0[:, 2] + 0.5, atol=1e-15)
    # the rotation noise comes from rot2 = 0.5 only (rot1 = 0): var = 2 a2 t^2 + a1 0.5^2
    n = 100_000
    rng = np.random.default_rng(4)
    a1, a2 = 0.1, 0.3
    q = np.zeros((n, 3))
    sample_differential(q, delta, old_yaw, np.array([a1, a2, 0.0, 0.0, 0.0]), True,
                        rng.standard_normal((n, 3)))
    assert q[:, 2].var() == pytest.approx(a1 * 0.25 + 2 * a2 * 0.005 ** 2, rel=0.03)


def test_angle_diff_matches_nav2():
    rng = np.random.default_rng(1)
    for a, b in rng.uniform(-10, 10, size=(500, 2)):
        assert angle_diff(a, b) == pytest.approx(nav2_angle_diff(a, b), abs=1e-12)
    assert abs(angle_diff(math.pi, -math.pi)) < 1e-12


# -- omni --------------------------------------------------------------------------------
@pytest.mark.parametrize("corrected", [True, False])
@pytest.mark.parametrize("k", range(len(DELTAS)))
def test_omni_matches_nav2_with_equal_alphas(corrected, k):
    # With alpha1 = alpha2 = alpha4 the alpha bug below does not show: pins the geometry
    # (bearing, strafe direction, yaw wrap) and the legacy variance-as-sigma.
    rng, particles, noise = _inputs(100 + k)
    alphas = np.array([0.15, 0.15, 0.07, 0.15, 0.31])
    for old_yaw in (0.0, -2.5, float(rng.uniform(-math.pi, math.pi))):
        delta = np.array(DELTAS[k])
        got = particles.copy()
        sample_omni(got, delta, old_yaw, alphas, corrected, noise)
        _assert_poses_equal(got, ref_omni(particles, delta, old_yaw, alphas, corrected, noise))


@pytest.mark.parametrize("corrected", [True, False])
def test_omni_matches_nav2_with_distinct_alphas(corrected):
    rng, particles, noise = _inputs(7)
    alphas = np.array([0.11, 0.07, 0.23, 0.05, 0.3])
    delta = np.array([0.3, -0.2, 0.4])
    got = particles.copy()
    sample_omni(got, delta, 0.5, alphas, corrected, noise)
    _assert_poses_equal(got, ref_omni(particles, delta, 0.5, alphas, corrected, noise))


def test_omni_moments_in_the_robot_frame():
    # Moments of the forward, strafe and yaw increments with equal alpha1/2/4 (see above).
    n = 200_000
    rng = np.random.default_rng(77)
    a, a3, a5 = 0.04, 0.1, 0.2
    alphas = np.array([a, a, a3, a, a5])
    old_yaw = -0.4
    trans, rot, heading = 0.6, 0.3, 0.5  # move 0.6 m at 0.5 rad left of the base's heading
    delta = np.array([trans * math.cos(old_yaw + heading), trans * math.sin(old_yaw + heading),
                      rot])
    th0 = 2.0
    p = np.tile([0.0, 0.0, th0], (n, 1))
    sample_omni(p, delta, old_yaw, alphas, True, rng.standard_normal((n, 3)))
    b = th0 + heading
    fwd = p[:, 0] * math.cos(b) + p[:, 1] * math.sin(b)
    side = p[:, 0] * math.sin(b) - p[:, 1] * math.cos(b)
    dyaw = p[:, 2] - th0
    var_t = a3 * trans ** 2 + a * rot ** 2
    var_r = a * rot ** 2 + a * trans ** 2
    var_s = a * rot ** 2 + a5 * trans ** 2
    for x, mean, var in ((fwd, trans, var_t), (side, 0.0, var_s), (dyaw, rot, var_r)):
        assert x.mean() == pytest.approx(mean, abs=4 * math.sqrt(var / n))
        assert x.var() == pytest.approx(var, rel=0.03)


def ref_slip(particles, u, ratio, jolt, scale):
    """The slip term as NumPy did it before the kernel: the slipping rows in order."""
    out = particles.copy()
    slip = np.flatnonzero(u < ratio)
    out[slip] += jolt * scale
    out[slip, 2] = (out[slip, 2] + np.pi) % (2 * np.pi) - np.pi
    return out


def test_slip_and_check_matches_numpy():
    rng = np.random.default_rng(23)
    p = rng.normal(0.0, 2.0, size=(5000, 3))
    u = rng.random(5000)
    jolt = rng.standard_normal((int(np.count_nonzero(u < 0.05)), 3))
    scale = np.array([0.05, 0.05, 0.15])
    expected = ref_slip(p, u, 0.05, jolt, scale)
    q = p.copy()
    assert slip_and_check(q, u, 0.05, jolt, scale)
    np.testing.assert_array_equal(q, expected)
    # no slip term (empty draws): only the check
    q = p.copy()
    assert slip_and_check(q, np.zeros(0), 0.0, np.zeros((0, 3)), scale)
    np.testing.assert_array_equal(q, p)
    for bad in (np.nan, np.inf, -np.inf):
        q = p.copy()
        q[1234, 1] = bad
        assert not slip_and_check(q, u, 0.05, jolt, scale)


def test_motion_kernels_refuse_non_contiguous_particles():
    p = np.zeros((10, 6))[:, ::2]
    with pytest.raises(ValueError, match="C-contiguous"):
        sample_differential(p, np.array([0.1, 0.0, 0.0]), 0.0, np.zeros(5), True,
                            np.zeros((10, 3)))


@pytest.mark.parametrize("omni", [False, True])
@pytest.mark.parametrize("slip_ratio", [0.0, 0.05])
def test_move_particles_is_the_stream_draws_then_the_kernels(omni, slip_ratio):
    """The fused motion step (noise drawn inside the kernel) against drawing the same noise
    from a copy of the stream, the model kernel and the NumPy slip reference: the same poses
    (to rounding: inlined into another kernel the draws may round differently in the last
    bit), the streams in the same state after; and against nav2's transcription."""
    from mcl.kernels.motion import MotionParams, move_particles
    from mcl.kernels.random import fill_normal, fill_uniform, new_state

    init = np.random.default_rng(5).normal(0.0, 2.0, size=(3000, 3))
    delta, old_yaw = np.array([0.12, -0.03, 0.2]), 0.4
    model = MotionParams(omni, True, np.array([0.2, 0.1, 0.3, 0.15, 0.05]), slip_ratio,
                         np.array([0.05, 0.05, 0.15]))
    st_k, st_n = new_state(77), new_state(77)
    got = init.copy()
    assert move_particles(got, delta, old_yaw, model, st_k)
    want = init.copy()
    noise = np.empty((len(want), 3))
    fill_normal(st_n, noise.ravel())
    (sample_omni if omni else sample_differential)(want, delta, old_yaw, model.alphas, True,
                                                   noise)
    if slip_ratio > 0.0:
        u = np.empty(len(want))
        fill_uniform(st_n, u)
        jolt = np.empty((int(np.count_nonzero(u < slip_ratio)), 3))
        fill_normal(st_n, jolt.ravel())
        assert len(jolt) > 100
        want = ref_slip(want, u, slip_ratio, jolt, model.slip_scale)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(st_k, st_n)
    # against the nav2 transcription fed those draws (polynomial sincos: ~1e-15)
    ref = (ref_omni if omni else ref_differential)(init, delta, old_yaw, model.alphas, True,
                                                   noise)
    if slip_ratio == 0.0:
        np.testing.assert_allclose(got[:, :2], ref[:, :2], atol=1e-12)
    bad = init.copy()
    bad[17, 0] = np.inf
    assert not move_particles(bad, delta, old_yaw, model, new_state(1))
