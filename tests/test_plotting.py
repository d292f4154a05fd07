"""Tests of mcl.plotting (Agg, no pyplot)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mcl.errors import TrajectoryError
from mcl.maps import OccupancyMap
from mcl.plotting import _view_limits, map_rgb, plot_errors, plot_trajectory
from mcl.trajectory import Trajectory

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _small_map(yaw: float = 0.0) -> OccupancyMap:
    data = np.zeros((50, 60), np.int8)
    data[0, :] = data[-1, :] = 100
    data[:, 0] = data[:, -1] = 100
    data[20:30, 40:50] = -1
    return OccupancyMap(data, 0.05, (-1, -1, yaw))


def _loop(n: int = 200) -> np.ndarray:
    th = np.linspace(0.0, 2.0 * math.pi, n)
    return np.column_stack([0.5 + 0.8 * np.cos(th), 0.2 + 0.6 * np.sin(th), th + math.pi / 2])


def _is_png(p) -> bool:
    data = p.read_bytes()
    return len(data) > 1000 and data[:8] == PNG_MAGIC


def test_plot_trajectory_writes_png(tmp_path):
    est = _loop()
    out = plot_trajectory(_small_map(), est, tmp_path / "sub" / "traj.png",
                          reference=est[:, :2] + 0.05, title="synthetic",
                          extra_paths={"odometry": est[:, :2] * 1.1})
    assert out == tmp_path / "sub" / "traj.png"
    assert _is_png(out)


def test_plot_trajectory_accepts_trajectory_and_nan_rows(tmp_path):
    est = _loop()
    est[50:60] = np.nan
    ref = Trajectory(np.arange(200) * 0.1, _loop())
    out = plot_trajectory(_small_map(), est, tmp_path / "t.png", reference=ref)
    assert _is_png(out)
    out = plot_trajectory(_small_map(), ref, tmp_path / "t2.png")
    assert _is_png(out)


def test_plot_trajectory_rotated_origin_and_empty_estimate(tmp_path):
    assert _is_png(plot_trajectory(_small_map(0.4), _loop(), tmp_path / "rot.png"))
    assert _is_png(plot_trajectory(_small_map(), np.zeros((0, 3)), tmp_path / "empty.png"))


def test_plot_trajectory_bad_input(tmp_path):
    with pytest.raises(TrajectoryError, match="shape"):
        plot_trajectory(_small_map(), np.zeros((5, 4)), tmp_path / "x.png")
    with pytest.raises(TrajectoryError, match="OccupancyMap"):
        plot_trajectory(np.zeros((5, 5)), np.zeros((5, 2)), tmp_path / "x.png")


def test_view_crops_big_map_only():
    big_map = (-50.0, 50.0, -50.0, 50.0)
    view, cropped = _view_limits(big_map, (0.0, 4.0, 1.0, 3.0))
    assert cropped
    assert view == pytest.approx((-1.0, 5.0, 0.0, 4.0))
    small_map = (-1.0, 2.0, -1.0, 1.5)
    view, cropped = _view_limits(small_map, (-0.3, 1.3, -0.4, 0.8))
    assert not cropped
    assert view[0] <= -1.0 and view[1] >= 2.0
    assert _view_limits(small_map, None) == (small_map, False)


def test_map_colours():
    img = map_rgb(np.array([[0, 100, -1, 50]], np.int8))
    assert img.tolist() == [[[255, 255, 255], [0, 0, 0], [205, 205, 205], [205, 205, 205]]]


def test_plot_errors_writes_png(tmp_path):
    rng = np.random.default_rng(0)
    t = 1.7e9 + 0.1 * np.arange(300)
    e = np.abs(rng.normal(0, 0.3, 300))
    y = rng.normal(0, 8.0, 300)
    assert _is_png(plot_errors(t, e, y, tmp_path / "err.png", title="errors"))
    assert _is_png(plot_errors(t, e, np.abs(y), tmp_path / "err_abs.png"))
    with pytest.raises(TrajectoryError, match="equal lengths"):
        plot_errors(t, e[:-1], y, tmp_path / "bad.png")


def test_plotting_leaves_global_matplotlib_state_alone(tmp_path):
    import matplotlib

    backend = matplotlib.get_backend()
    before = dict(matplotlib.rcParams)
    plot_trajectory(_small_map(), _loop(), tmp_path / "a.png")
    plot_errors(np.arange(5.0), np.zeros(5), np.zeros(5), tmp_path / "b.png")
    assert matplotlib.get_backend() == backend
    after = dict(matplotlib.rcParams)
    assert {k for k in before if before[k] != after[k]} == set()


def test_plot_is_fast_for_400x400_map_and_2000_poses(tmp_path):
    data = np.zeros((400, 400), np.int8)
    data[:3] = data[-3:] = 100
    omap = OccupancyMap(data, 0.05, (-1, -1, 0))
    th = np.linspace(0.0, 6.0 * math.pi, 2000)
    est = np.column_stack([9 + 7 * np.cos(th), 9 + 7 * np.sin(th), th])
    plot_trajectory(omap, est[:10], tmp_path / "warm.png")  # imports and font cache
    t0 = time.perf_counter()
    plot_trajectory(omap, est, tmp_path / "fast.png", reference=est[:, :2] + 0.1)
    elapsed = time.perf_counter() - t0
    # the budget is 1 s; the bound is loose so that a loaded CI machine does not flake
    assert elapsed < 3.0, elapsed
