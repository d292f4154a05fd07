"""Sparse reference poses filled in along the odometry (mcl.diagnosis.poses): the path meets
every anchor, follows the driven curve between them far closer than straight interpolation,
and dense references are taken as they are."""

from __future__ import annotations

import numpy as np
import pytest

from mcl.diagnosis.poses import along_odometry, scan_poses
from mcl.errors import TrajectoryError


def drive(seed: int = 0):
    """A 60 s drive at 10 Hz (arcs and turns in place), its odometry with scale error,
    heading drift and noise, in a frame rotated and shifted from the map."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 60.0, 0.1)
    v = 0.4 + 0.2 * np.sin(t / 7.0)
    w = 0.6 * np.sin(t / 3.0) + 0.3 * np.sign(np.sin(t / 11.0))
    yaw = np.cumsum(w) * 0.1
    x = np.cumsum(v * np.cos(yaw)) * 0.1
    y = np.cumsum(v * np.sin(yaw)) * 0.1
    truth = np.column_stack([x, y, yaw])
    # odometry: 2 % scale, 0.01 rad/m drift, noise, expressed in another frame
    dv = v * 1.02 * (1 + 0.01 * rng.standard_normal(t.size))
    dw = w * 1.01 + 0.01 * v + 0.005 * rng.standard_normal(t.size)
    oyaw = np.cumsum(dw) * 0.1 + 0.7
    ox = 3.0 + np.cumsum(dv * np.cos(oyaw)) * 0.1
    oy = -1.0 + np.cumsum(dv * np.sin(oyaw)) * 0.1
    return t, truth, np.column_stack([ox, oy, oyaw])


def err(p, q):
    dyaw = (p[:, 2] - q[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return np.hypot(p[:, 0] - q[:, 0], p[:, 1] - q[:, 1]), np.abs(dyaw)


@pytest.mark.parametrize("every", [10, 30])
def test_along_odometry_meets_the_anchors_and_follows_the_path(every):
    t, truth, odom = drive()
    k = np.arange(0, t.size, every)
    got = along_odometry(t[k], truth[k], t, t, odom)
    e_xy, e_yaw = err(got, truth)
    assert np.allclose(got[k, :2], truth[k, :2], atol=1e-9)
    assert np.allclose(e_yaw[k], 0.0, atol=1e-9)
    lin = np.column_stack([np.interp(t, t[k], truth[k, 0]), np.interp(t, t[k], truth[k, 1]),
                           np.interp(t, t[k], np.unwrap(truth[k, 2]))])
    l_xy, l_yaw = err(lin, truth)
    inner = slice(0, k[-1])
    # 1 s anchors: about 1 cm / 3 mrad along the odometry; straight: several times more
    assert np.percentile(e_xy[inner], 95) < 0.3 * np.percentile(l_xy[inner], 95)
    assert np.percentile(e_yaw[inner], 95) < 0.3 * np.percentile(l_yaw[inner], 95)
    assert np.percentile(e_xy[inner], 95) < 0.02 * every / 10


def test_scan_poses_modes():
    t, truth, odom = drive()
    k = np.arange(0, t.size, 20)
    st, ps, note = scan_poses(t[k], truth[k], t, odom)
    assert st.size == k[-1] + 1 and "odometry" in note
    st, ps, note = scan_poses(t[k], truth[k], t, odom, "linear")
    assert st.size == k.size and "straight" in note
    st, ps, note = scan_poses(t[k], truth[k], t, None)
    assert st.size == k.size and "no odometry" in note
    # dense: taken as it is, without remark
    st, ps, note = scan_poses(t, truth, t, odom)
    assert st.size == t.size and note is None
    with pytest.raises(TrajectoryError, match="choose one of"):
        scan_poses(t, truth, t, odom, "spline")
    with pytest.raises(TrajectoryError, match="needs a recording with odometry"):
        scan_poses(t[k], truth[k], t, None, "odometry")
    with pytest.raises(TrajectoryError, match="strictly increasing"):
        along_odometry(t[k][::-1], truth[k], t, t, odom)
