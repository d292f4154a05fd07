"""Maps from known poses (mcl map build): the counting kernel against a NumPy reference, the
hit-ratio classification, a map rebuilt from a simulated drive against the map it was
simulated in, pose files that do not match, and the CLI."""

import math
from pathlib import Path

import numpy as np
import pytest

from mcl.errors import TrajectoryError
from mcl.jobs.localize import localize as run_localize
from mcl.jobs.mapping import build_map
from mcl.jobs.simulate import simulate as simulate_scene
from mcl.kernels.mapping import count_beams
from mcl.mapping import GridMapper, MappingConfig, match_poses
from mcl.maps import load_map
from mcl.recording import Frame, compensate_latency
from mcl.types import Pose2D, Scan

MAP = Path(__file__).resolve().parents[1] / "maps" / "demo_office.yaml"


def ref_count_beams(shape, ox, oy, ends, hit, margin=0.0):
    """Cells a segment crosses, from all its crossings of grid lines (exact): the cell of the
    midpoint of each piece between consecutive crossings; misses for all but the end cell, a
    hit (or a miss) there. A return's beam stops counting misses at the first cell it leaves
    later than ``margin`` before its end."""
    hits = np.zeros(shape, np.int32)
    misses = np.zeros(shape, np.int32)
    h, w = shape
    for (ex, ey), hk in zip(ends, hit):
        dx, dy = ex - ox, ey - oy
        ts = [0.0, 1.0]
        for lo, d, n in ((ox, dx, w), (oy, dy, h)):
            if d != 0.0:
                for g in range(-10, n + 11):
                    t = (g - lo) / d
                    if 0.0 < t < 1.0:
                        ts.append(t)
        ts = np.unique(ts)
        mids = 0.5 * (ts[:-1] + ts[1:])
        end = (int(math.floor(ex)), int(math.floor(ey)))
        length = math.hypot(dx, dy)
        for t, t_exit in zip(mids, ts[1:]):
            c = (int(math.floor(ox + t * dx)), int(math.floor(oy + t * dy)))
            if c == end:
                break
            if hk and t_exit * length > length - margin + 1e-9:
                break
            if 0 <= c[0] < w and 0 <= c[1] < h:
                misses[c[1], c[0]] += 1
        if 0 <= end[0] < w and 0 <= end[1] < h:
            (hits if hk else misses)[end[1], end[0]] += 1
    return hits, misses


@pytest.mark.parametrize("seed,margin", [(0, 0.0), (1, 0.0), (2, 0.0), (3, 0.7), (4, 2.5)])
def test_count_beams_matches_reference(seed, margin):
    rng = np.random.default_rng(seed)
    shape = (23, 31)
    ox, oy = rng.uniform(3.3, 20.7), rng.uniform(3.3, 18.7)
    ends = np.column_stack([rng.uniform(-5, 36, 40), rng.uniform(-5, 28, 40)]) + 0.123
    hit = rng.random(40) < 0.7
    hits = np.zeros(shape, np.int32)
    misses = np.zeros(shape, np.int32)
    count_beams(hits, misses, ox, oy, ends, hit, margin)
    rh, rm = ref_count_beams(shape, ox, oy, ends, hit, margin)
    np.testing.assert_array_equal(hits, rh)
    np.testing.assert_array_equal(misses, rm)


def test_hit_ratio_keeps_walls_crossed_at_grazing_incidence():
    cfg = MappingConfig(resolution=1.0, margin=0.0)
    m = GridMapper((0.0, 10.0, 0.0, 10.0), cfg)
    m.hits[5, 5], m.misses[5, 5] = 1, 3  # hit once, crossed 3 times: 25 %: not occupied
    m.hits[5, 6], m.misses[5, 6] = 2, 3  # 40 %: a wall
    m.misses[5, 7] = 4
    omap = m.to_map()
    assert omap.free[5, 5] and omap.occupied[5, 6] and omap.free[5, 7]
    assert omap.unknown[0, 0]


def test_map_rebuilt_from_simulated_drive_matches_the_map(demo, demo_map, tmp_path):
    info = build_map(demo.recording, demo.truth_tum, tmp_path / "rebuilt.yaml")
    assert info["scans_used"] == info["scans"] > 1000
    rebuilt = load_map(tmp_path / "rebuilt.yaml")
    # Every occupied cell of the rebuilt map lies on (or next to) an occupied cell of the map.
    from scipy import ndimage

    truth_occ = ndimage.binary_dilation(demo_map.occupied, iterations=1)
    ys, xs = np.nonzero(rebuilt.occupied)
    world = rebuilt.grid_to_world(np.column_stack([xs + 0.5, ys + 0.5]))
    g = np.floor(demo_map.world_to_grid(world)).astype(int)
    inside = (g[:, 0] >= 0) & (g[:, 1] >= 0) & (g[:, 0] < demo_map.width) & (
        g[:, 1] < demo_map.height)
    on_wall = truth_occ[g[inside, 1], g[inside, 0]]
    assert inside.mean() > 0.99 and on_wall.mean() > 0.97
    # And what the robot saw of the walls is there: the map's filled boxes and thick walls are
    # only ever seen on their surfaces, about a quarter of their cells.
    assert rebuilt.occupied.sum() > 0.2 * demo_map.occupied.sum()


def test_poses_that_do_not_match_the_recording(demo, tmp_path):
    bad = tmp_path / "far.tum"
    bad.write_text("10.0 0 0 0 0 0 0 1\n11.0 1 0 0 0 0 0 1\n")
    with pytest.raises(TrajectoryError, match="do not match the recording"):
        build_map(demo.recording, bad, tmp_path / "m.yaml")
    with pytest.raises(TrajectoryError):
        match_poses(np.array([]), np.array([1.0]), 0.01)


def test_map_build_cli(demo, tmp_path, capsys):
    from mcl.cli import main

    out = tmp_path / "cli.yaml"
    assert main(["map", "build", str(demo.recording), "--poses", str(demo.truth_tum),
                 "--out", str(out), "--quiet", "--resolution", "0.1"]) == 0
    assert load_map(out).resolution == pytest.approx(0.1)
    assert main(["map", "build", str(demo.recording), "--poses", str(tmp_path / "none.tum"),
                 "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0]
    assert main(["map", "build", str(demo.recording), "--poses", str(demo.truth_tum),
                 "--out", str(out), "--resolution", "0", "--quiet"]) == 2


def _frames(stamps, xs):
    scan = dict(ranges=np.ones(4, np.float32), angle_min=0.0, angle_increment=0.1,
                range_min=0.1, range_max=10.0)
    return [Frame(i, Scan(stamp=t, **scan), Pose2D(x, 0.0, 0.0))
            for i, (t, x) in enumerate(zip(stamps, xs))]


def test_compensate_latency_interpolates_odometry_earlier():
    frames = _frames([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 2.0, 3.0])
    out = list(compensate_latency(iter(frames), 0.25))
    assert [f.index for f in out] == [0, 1, 2, 3]
    np.testing.assert_allclose([f.odom.x for f in out], [0.0, 0.75, 1.75, 2.75])
    early = list(compensate_latency(iter(frames), -0.5))  # needs the next frame's odometry
    np.testing.assert_allclose([f.odom.x for f in early], [0.5, 1.5, 2.5, 3.0])
    assert list(compensate_latency(iter(frames), 0.0)) == frames


def test_evaluate_cli(demo_cli_run, demo, tmp_path, capsys):
    import json

    from mcl.cli import main

    est = demo_cli_run.out / "trajectory.tum"
    assert main(["evaluate", str(est), "--ref", str(demo.truth_tum), "--out",
                 str(tmp_path / "e.json"), "--plot", str(tmp_path / "e.png")]) == 0
    report = json.loads((tmp_path / "e.json").read_text())
    assert report["ate_m"] < 0.06 and report["fail_share"] == 0.0
    assert (tmp_path / "e.png").stat().st_size > 1000


def test_scan_latency_config_reaches_the_replay(demo, tmp_path):
    from mcl.config import Config

    base = run_localize(demo.recording, MAP, tmp_path / "a",
                         initial_pose=demo.initial_pose, mirror=False)
    late = run_localize(demo.recording, MAP, tmp_path / "b",
                         config=Config().replace(recording={"scan_latency": 0.3}),
                         initial_pose=demo.initial_pose, mirror=False)
    # Odometry taken 0.3 s earlier: the poses between updates lag behind (the robot drives at
    # 0.5 m/s), so the trajectories differ, and the effective config records the setting.
    assert np.abs(late.poses[:, :2] - base.poses[:, :2]).max() > 0.05
    assert "scan_latency: 0.3" in (tmp_path / "b" / "config.yaml").read_text()


def test_map_build_with_mirrors_drops_the_phantom_rooms(tmp_path):
    import json

    from mcl.errors import ConfigError

    scene = Path(__file__).resolve().parents[1] / "configs" / "scenes" / "mirror_room.yaml"
    info = simulate_scene(scene, tmp_path / "sim")
    truth = json.loads((tmp_path / "sim" / "truth.json").read_text())
    mirrors = [{"p1": m["p1"], "p2": m["p2"], "confirmed": True, "n_scans": 10}
               for m in truth["mirrors"]]
    (tmp_path / "mirrors.json").write_text(json.dumps(mirrors))
    rec, poses = info["recording"], tmp_path / "sim" / "truth.tum"
    raw = build_map(rec, poses, tmp_path / "raw.yaml")
    clean = build_map(rec, poses, tmp_path / "clean.yaml", mirrors=tmp_path / "mirrors.json")
    # Without the mirrors the map holds the virtual rooms behind them and is far larger.
    assert clean["width"] * clean["height"] < 0.5 * raw["width"] * raw["height"]
    assert clean["mirror_beams_folded"] > 0 and raw["mirror_beams_folded"] == 0
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ConfigError, match="mirrors"):
        build_map(rec, poses, tmp_path / "x.yaml", mirrors=tmp_path / "bad.json")


@pytest.mark.parametrize("margin", [0.0, 0.2])
def test_hit_margin_keeps_noisy_walls_in_place(margin):
    """A wall at x = 5 m seen head-on with 3 cm range noise: counting misses up to each return
    erases the wall's near cells with the longer readings, so the mapped wall moves away from
    the sensor; the hit margin keeps it where it is."""
    rng = np.random.default_rng(0)
    cfg = MappingConfig(resolution=0.05, margin=0.0, hit_margin=margin)
    m = GridMapper((0.0, 6.0, -3.0, 3.0), cfg)
    bearings = np.radians(np.linspace(-20, 20, 81))
    for y in np.linspace(-1.0, 1.0, 41):
        ranges = 5.0 / np.cos(bearings) + rng.normal(0.0, 0.03, bearings.size)
        m.add(ranges, bearings, np.zeros(2), np.array([0.0, y, 0.0]), 0.01, 30.0)
    occ = m.to_map().data == 100
    xs = m.origin[0] + (np.arange(occ.shape[1]) + 0.5) * cfg.resolution
    ys = m.origin[1] + (np.arange(occ.shape[0]) + 0.5) * cfg.resolution
    band = occ[np.abs(ys) < 1.0][:, (xs > 4.5) & (xs < 5.5)]
    centre = (band * xs[(xs > 4.5) & (xs < 5.5)]).sum(1) / band.sum(1)
    bias = float(np.median(centre) - 5.0)  # centre of the mapped wall band
    if margin == 0.0:
        assert bias > 0.01, bias  # the near tail of the noise is erased, the far tail kept
    else:
        assert abs(bias) < 0.005, bias  # both tails kept: the band is centred on the wall
