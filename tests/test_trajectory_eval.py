"""Tests of mcl.trajectory and mcl.evaluation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mcl.errors import TrajectoryError
from mcl.evaluation import evaluate, pose_errors
from mcl.trajectory import Trajectory, associate, wrap_angles


def _circle(n: int = 400, dt: float = 0.1, r: float = 3.0, t0: float = 100.0) -> Trajectory:
    """Counter-clockwise circle of radius r, heading along the tangent."""
    t = t0 + dt * np.arange(n)
    phi = 0.05 * np.arange(n)
    poses = np.stack([r * np.cos(phi), r * np.sin(phi), phi + math.pi / 2], axis=1)
    return Trajectory(t, poses)


def _rigid(traj: Trajectory, x: float, y: float, yaw: float) -> Trajectory:
    """T * p for every pose p (the whole trajectory moved rigidly in the map frame)."""
    c, s = math.cos(yaw), math.sin(yaw)
    p = traj.poses
    out = np.stack([x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1],
                    p[:, 2] + yaw], axis=1)
    return Trajectory(traj.stamps, out)


# -- Trajectory --------------------------------------------------------------------------------
def test_trajectory_validation():
    Trajectory(np.arange(3.0), np.zeros((3, 3)))
    assert len(Trajectory(np.zeros(0), np.zeros((0, 3)))) == 0
    with pytest.raises(TrajectoryError, match="strictly increasing"):
        Trajectory(np.array([0.0, 1.0, 1.0]), np.zeros((3, 3)))
    with pytest.raises(TrajectoryError, match=r"shape \(n, 3\)"):
        Trajectory(np.arange(3.0), np.zeros((3, 2)))
    with pytest.raises(TrajectoryError, match="3 stamps but 2 poses"):
        Trajectory(np.arange(3.0), np.zeros((2, 3)))
    bad = np.zeros((3, 3))
    bad[1, 2] = np.nan
    with pytest.raises(TrajectoryError, match="pose 1"):
        Trajectory(np.arange(3.0), bad)
    with pytest.raises(TrajectoryError, match="stamp 2 is not finite"):
        Trajectory(np.array([0.0, 1.0, np.inf]), np.zeros((3, 3)))
    with pytest.raises(TrajectoryError, match="1-D"):
        Trajectory(np.zeros((3, 1)), np.zeros((3, 3)))


def test_trajectory_wraps_yaw_and_is_read_only():
    tr = Trajectory(np.arange(2.0), np.array([[0, 0, 3 * math.pi / 2], [0, 0, math.pi]]))
    np.testing.assert_allclose(tr.yaw, [-math.pi / 2, -math.pi])
    with pytest.raises(ValueError):
        tr.poses[0, 0] = 1.0
    assert len(tr) == 2
    assert "n=2" in repr(tr)


def test_wrap_angles_range():
    a = np.array([-math.pi, math.pi, 3 * math.pi, -3 * math.pi + 1e-9, 0.5])
    w = wrap_angles(a)
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)


def test_interpolate_linear_and_outside_nan():
    tr = Trajectory(np.array([0.0, 1.0, 3.0]),
                    np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.2], [3.0, 2.0, 0.4]]))
    out = tr.interpolate(np.array([-0.1, 0.0, 0.5, 2.0, 3.0, 3.1, np.nan]))
    assert out.shape == (7, 3)
    assert np.isnan(out[[0, 5, 6]]).all()
    np.testing.assert_allclose(out[1], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(out[2], [0.5, 1.0, 0.1])
    np.testing.assert_allclose(out[3], [2.0, 2.0, 0.3])
    np.testing.assert_allclose(out[4], [3.0, 2.0, 0.4])
    np.testing.assert_allclose(tr.interpolate(0.5), [0.5, 1.0, 0.1])


def test_interpolate_across_yaw_wrap_goes_through_pi():
    tr = Trajectory(np.array([0.0, 1.0]),
                    np.array([[0.0, 0.0, math.pi - 0.1], [0.0, 0.0, -math.pi + 0.1]]))
    yaw = tr.interpolate(np.array([0.25, 0.5, 0.75]))[:, 2]
    expected = np.array([math.pi - 0.05, math.pi, math.pi + 0.05])
    # the short way round: through +-pi, not through 0
    np.testing.assert_allclose(wrap_angles(yaw - expected), 0.0, atol=1e-12)
    assert np.all(np.abs(yaw) > math.pi - 0.1)
    assert np.all(yaw >= -math.pi) and np.all(yaw < math.pi)
    # and the other direction
    rev = Trajectory(np.array([0.0, 1.0]),
                     np.array([[0.0, 0.0, -math.pi + 0.1], [0.0, 0.0, math.pi - 0.1]]))
    assert abs(wrap_angles(rev.interpolate(0.5)[2] - math.pi)) < 1e-12


def test_interpolate_single_and_empty():
    one = Trajectory(np.array([5.0]), np.array([[1.0, 2.0, 0.3]]))
    out = one.interpolate(np.array([5.0, 5.1]))
    np.testing.assert_allclose(out[0], [1.0, 2.0, 0.3])
    assert np.isnan(out[1]).all()
    empty = Trajectory(np.zeros(0), np.zeros((0, 3)))
    assert np.isnan(empty.interpolate(np.array([0.0]))).all()


def test_slice_time():
    tr = _circle(n=50, dt=0.1, t0=0.0)
    s = tr.slice_time(1.0, 2.0)
    assert len(s) == 11
    assert s.stamps[0] == pytest.approx(1.0) and s.stamps[-1] == pytest.approx(2.0)
    assert len(tr.slice_time(100.0, 200.0)) == 0
    with pytest.raises(TrajectoryError, match="t0 <= t1"):
        tr.slice_time(2.0, 1.0)


def test_cumulative_distance():
    tr = Trajectory(np.arange(3.0), np.array([[0, 0, 0], [3, 4, 0], [3, 5, 0]], float))
    np.testing.assert_allclose(tr.cumulative_distance(), [0.0, 5.0, 6.0])
    assert tr.path_length() == pytest.approx(6.0)


# -- associate -----------------------------------------------------------------------------
def _brute_associate(ta, tb, max_dt):
    """Nearest b for every a within max_dt, then per b only its nearest a (one to one)."""
    best: dict[int, tuple[float, int]] = {}
    for i, t in enumerate(ta):
        d = np.abs(tb - t)
        j = int(np.argmin(d))
        if d[j] <= max_dt and (j not in best or d[j] < best[j][0]):
            best[j] = (float(d[j]), i)
    pairs = sorted((i, j) for j, (_, i) in best.items())
    return (np.array([p[0] for p in pairs], dtype=np.int64),
            np.array([p[1] for p in pairs], dtype=np.int64))


def test_associate_with_jitter():
    rng = np.random.default_rng(1)
    ta = 10.0 + 0.1 * np.arange(300)
    tb = np.sort(ta + rng.uniform(-0.008, 0.008, ta.size))
    ia, ib = associate(ta, tb, max_dt=0.02)
    np.testing.assert_array_equal(ia, np.arange(300))
    np.testing.assert_array_equal(ib, np.arange(300))

    # larger jitter, dropped reference stamps and a faster reference: compare with brute force
    tb2 = np.sort(np.concatenate([ta + rng.uniform(-0.03, 0.03, ta.size),
                                  rng.uniform(5.0, 45.0, 200)]))
    tb2 = tb2[rng.random(tb2.size) > 0.3]
    ia2, ib2 = associate(ta, tb2, max_dt=0.02)
    ba, bb = _brute_associate(ta, tb2, 0.02)
    np.testing.assert_array_equal(ia2, ba)
    np.testing.assert_array_equal(ib2, bb)
    assert np.all(np.abs(ta[ia2] - tb2[ib2]) <= 0.02 + 1e-9)
    assert 0 < ia2.size < ta.size
    assert np.unique(ib2).size == ib2.size  # one to one


def test_associate_is_one_to_one_in_stamp_bursts():
    # intel.clf: bursts of scans stamped 1 ms apart, a reference pose for one of them
    ta = np.sort(np.concatenate([10.0 + 0.001 * np.arange(8), 11.0 + 0.001 * np.arange(5)]))
    tb = np.array([10.0031, 11.0])
    ia, ib = associate(ta, tb, max_dt=0.02)
    np.testing.assert_array_equal(ib, [0, 1])
    np.testing.assert_array_equal(ta[ia], [10.003, 11.0])


def test_associate_trajectories_and_edges():
    a = _circle(n=20, dt=0.1, t0=0.0)
    b = _circle(n=20, dt=0.1, t0=0.005)
    ia, ib = associate(a, b, max_dt=0.01)
    np.testing.assert_array_equal(ia, ib)
    ia, ib = associate(a, b, max_dt=0.001)
    assert ia.size == 0 and ib.size == 0
    ia, ib = associate(np.zeros(0), b)
    assert ia.size == 0
    with pytest.raises(TrajectoryError, match="max_dt"):
        associate(a, b, max_dt=-1.0)
    with pytest.raises(TrajectoryError, match="sorted"):
        associate(np.array([1.0, 0.0]), b)


# -- evaluation ----------------------------------------------------------------------------
def test_ate_of_constant_offset():
    ref = _circle()
    off_yaw = math.radians(2.0)
    # 0.1 m in a direction that changes along the path, +2 deg heading
    dirs = np.linspace(0.0, 4.0 * math.pi, len(ref))
    est = Trajectory(ref.stamps + 0.004, ref.poses + np.stack(
        [0.1 * np.cos(dirs), 0.1 * np.sin(dirs), np.full(len(ref), off_yaw)], axis=1))
    r = evaluate(est, ref)
    assert r["matched"] == len(ref)
    assert r["ate_m"] == pytest.approx(0.1, abs=1e-9)
    assert r["ate_deg"] == pytest.approx(2.0, abs=1e-9)
    assert r["ate_max_m"] == pytest.approx(0.1, abs=1e-9)
    assert r["ate_median_m"] == pytest.approx(0.1, abs=1e-9)
    assert r["fail_share"] == 0.0
    assert r["converged"] and r["time_to_converge_s"] == 0.0
    json.dumps(r, allow_nan=False)  # JSON-ready, no NaN


def test_heading_errors_are_wrapped():
    t = np.arange(10.0)
    ref = Trajectory(t, np.column_stack([t, np.zeros(10), np.full(10, math.pi - 0.01)]))
    est = Trajectory(t, np.column_stack([t, np.zeros(10), np.full(10, -math.pi + 0.01)]))
    stamps, trans, yaw = pose_errors(est, ref)
    np.testing.assert_allclose(stamps, t)
    np.testing.assert_allclose(trans, 0.0)
    np.testing.assert_allclose(yaw, 0.02, atol=1e-12)
    r = evaluate(est, ref)
    assert r["ate_deg"] == pytest.approx(math.degrees(0.02), abs=1e-9)
    assert r["fail_share"] == 0.0
    # and the negative direction
    _, _, yaw2 = pose_errors(ref, est)
    np.testing.assert_allclose(yaw2, -0.02, atol=1e-12)


def test_rpe_ignores_rigid_offset_but_ate_does_not():
    ref = _circle()
    est = _rigid(ref, 0.3, -0.2, math.radians(5.0))
    r = evaluate(est, ref)
    assert r["rpe_m_per_m"] == pytest.approx(0.0, abs=1e-9)
    assert r["rpe_deg_per_m"] == pytest.approx(0.0, abs=1e-9)
    assert r["rpe_segments"] > 0
    assert r["ate_m"] > 0.2
    assert r["ate_deg"] == pytest.approx(5.0, abs=1e-9)


def test_rpe_per_metre_of_scale_error():
    # straight line at 0.5 m/s; the estimate overstates distance by 10 %
    t = 0.1 * np.arange(200)
    ref = Trajectory(t, np.column_stack([0.05 * np.arange(200), np.zeros(200), np.zeros(200)]))
    est = Trajectory(t, np.column_stack([0.055 * np.arange(200), np.zeros(200), np.zeros(200)]))
    r = evaluate(est, ref, fail_m=100.0, converge_m=100.0)
    assert r["rpe_m_per_m"] == pytest.approx(0.1, rel=1e-6)
    assert r["rpe_deg_per_m"] == pytest.approx(0.0, abs=1e-9)
    # a yaw drift of 1 deg per metre along the same line
    est2 = Trajectory(t, np.column_stack([ref.poses[:, 0], np.zeros(200),
                                          np.radians(ref.poses[:, 0])]))
    r2 = evaluate(est2, ref, fail_deg=1e3, converge_rad=1e3)
    assert r2["rpe_deg_per_m"] == pytest.approx(1.0, rel=1e-6)


def test_rpe_null_when_path_too_short():
    t = np.arange(10.0)
    ref = Trajectory(t, np.column_stack([0.01 * t, np.zeros(10), np.zeros(10)]))
    r = evaluate(ref, ref)
    assert r["rpe_m_per_m"] is None and r["rpe_deg_per_m"] is None
    assert r["rpe_segments"] == 0
    json.dumps(r, allow_nan=False)


def _convergence_case(err: np.ndarray, yaw_err: np.ndarray | None = None, dt: float = 0.1):
    n = err.size
    t = 50.0 + dt * np.arange(n)
    ref = Trajectory(t, np.column_stack([0.02 * np.arange(n), np.ones(n), np.zeros(n)]))
    yaw_err = np.zeros(n) if yaw_err is None else yaw_err
    est = Trajectory(t, ref.poses + np.column_stack([np.zeros(n), err, yaw_err]))
    return est, ref, t


def test_fail_share_and_time_to_converge_on_decay():
    t_rel = 0.1 * np.arange(201)
    err = 2.0 * np.exp(-t_rel / 2.0)  # below 0.25 m from t = 2 ln 8 = 4.159 s
    est, ref, t = _convergence_case(err)
    r = evaluate(est, ref)
    expected_fail = np.count_nonzero(err > 0.5) / err.size  # t < 2 ln 4 = 2.77 s: 28 samples
    assert np.count_nonzero(err > 0.5) == 28
    assert r["fail_share"] == pytest.approx(expected_fail)
    assert r["converged"] is True
    assert r["time_to_converge_s"] == pytest.approx(4.2, abs=1e-9)
    assert r["ate_after_converge_m"] < 0.25
    assert r["ate_m"] > r["ate_after_converge_m"]


def test_time_to_converge_needs_hold_and_heading():
    n = 100
    err = np.full(n, 1.0)
    err[10:15] = 0.1  # good for 0.4 s only: not converged there
    err[40:] = 0.1
    yaw = np.zeros(n)
    yaw[40:50] = math.radians(20.0)  # heading still off until index 50
    est, ref, _ = _convergence_case(err, yaw)
    r = evaluate(est, ref)
    assert r["time_to_converge_s"] == pytest.approx(5.0, abs=1e-9)
    # heading failures count in fail_share: 35 bad in translation + 10 in heading
    assert r["fail_share"] == pytest.approx(45 / n)
    # a longer hold than the remaining good run: never converged
    r2 = evaluate(est, ref, converge_hold_s=6.0)
    assert r2["converged"] is False and r2["time_to_converge_s"] is None
    assert r2["ate_after_converge_m"] is None
    json.dumps(r2, allow_nan=False)


def test_never_converged():
    est, ref, _ = _convergence_case(np.full(50, 0.4))
    r = evaluate(est, ref)
    assert r["converged"] is False and r["time_to_converge_s"] is None
    assert r["fail_share"] == 0.0


def test_no_overlap_raises_with_spans():
    est = _circle(n=101, dt=0.1, t0=0.0)      # 0..10
    ref = _circle(n=101, dt=0.1, t0=20.0)     # 20..30
    with pytest.raises(TrajectoryError) as exc:
        evaluate(est, ref)
    msg = str(exc.value)
    assert "estimate covers 0.000..10.000" in msg
    assert "reference 20.000..30.000" in msg
    assert "do not overlap" in msg
    with pytest.raises(TrajectoryError, match="estimate covers"):
        pose_errors(est, ref)


def test_overlap_but_no_stamp_within_max_dt():
    est = _circle(n=20, dt=0.1, t0=0.05)
    ref = _circle(n=20, dt=0.1, t0=0.0)
    with pytest.raises(TrajectoryError, match="max_dt=0.02"):
        evaluate(est, ref)


def test_evaluate_rejects_bad_parameters():
    ref = _circle(n=20)
    with pytest.raises(TrajectoryError, match="rpe_delta_m"):
        evaluate(ref, ref, rpe_delta_m=0.0)
    with pytest.raises(TrajectoryError, match="fail_m"):
        evaluate(ref, ref, fail_m=float("nan"))


def test_random_estimate_metrics_consistent():
    rng = np.random.default_rng(7)
    ref = _circle(n=500)
    noise = np.column_stack([rng.normal(0, 0.05, 500), rng.normal(0, 0.05, 500),
                             rng.normal(0, 0.02, 500)])
    est = Trajectory(ref.stamps, ref.poses + noise)
    stamps, trans, yaw = pose_errors(est, ref)
    r = evaluate(est, ref)
    assert r["ate_m"] == pytest.approx(float(np.sqrt(np.mean(trans ** 2))))
    assert r["ate_max_m"] == pytest.approx(float(trans.max()))
    assert r["ate_median_m"] == pytest.approx(float(np.median(trans)))
    assert r["ate_median_m"] <= r["ate_max_m"]
    assert 0.0 < r["rpe_m_per_m"] < 1.0
