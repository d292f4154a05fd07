"""Mirrors in maps: folding scans at mirrors while mapping (no phantom room is ever mapped)
and cleaning an existing map (``mcl map clean``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mcl.maps import load_map
from mcl.mirror_maps import MirrorFold, add_scan, clean_map


def cells(omap, x0, x1, y0, y1):
    c = omap.grid_to_world(np.stack(np.meshgrid(np.arange(omap.width) + 0.5,
                                                np.arange(omap.height) + 0.5), -1))
    sel = (c[..., 0] > x0) & (c[..., 0] < x1) & (c[..., 1] > y0) & (c[..., 1] < y1)
    return int((omap.occupied & sel).sum()), int((omap.free & sel).sum())


BEHIND = (8.0, 14.0, 2.5, 6.0)  # behind the mirror (x 10..11.8 at y = 2.4)
CORRIDOR = (0.0, 24.0, 0.05, 2.35)
MIRROR = (10.05, 11.75, 2.36, 2.44)


def test_dirty_map_has_a_phantom(corridor_dirty_map):
    dirty = load_map(corridor_dirty_map)
    occ, free = cells(dirty, *BEHIND)
    assert occ > 50 and free > 1000
    assert cells(dirty, *MIRROR)[0] == 0  # the beams went through: the mirror is not mapped


def test_clean_map_removes_the_phantom(corridor_dirty_map, corridor_bag):
    dirty = load_map(corridor_dirty_map)
    clean, stats = clean_map(dirty, corridor_bag.truth_json)
    assert stats["n_mirrors"] == 1 and stats["mirrors"][0]["side"] == "less free space"
    occ, free = cells(clean, *BEHIND)
    assert occ <= 0.1 * cells(dirty, *BEHIND)[0] and free == 0
    assert cells(clean, *MIRROR)[0] >= 30  # the mirror surface is an obstacle now
    assert cells(clean, *CORRIDOR) == cells(dirty, *CORRIDOR)  # the real corridor untouched


def test_clean_map_with_tracked_mirrors(corridor_dirty_map, corridor_localized):
    out, _ = corridor_localized
    dirty = load_map(corridor_dirty_map)
    clean, stats = clean_map(dirty, out / "mirrors.json")
    assert stats["mirrors"][0]["side"] == "from the track"
    assert cells(clean, *BEHIND)[0] <= 0.15 * cells(dirty, *BEHIND)[0]
    assert cells(clean, *CORRIDOR)[1] >= 0.99 * cells(dirty, *CORRIDOR)[1]


def test_mapping_with_the_mirrors_folds_the_scans(corridor_bag, corridor_dirty_map):
    """What ``mcl map build --mirrors`` does: the scans folded at the mirror before they are
    integrated (mcl.mirror_maps.add_scan on the GridMapper)."""
    from mcl.beams import base_bearings
    from mcl.io import open_recording
    from mcl.io.tum import read_tum
    from mcl.mapping import GridMapper, MappingConfig

    dirty = load_map(corridor_dirty_map)
    truth = read_tum(corridor_bag.truth_tum)
    fold = MirrorFold(corridor_bag.truth_json)
    ox, oy, _ = dirty.origin
    bounds = (ox + 1.0, ox + dirty.width * dirty.resolution - 1.0, oy + 1.0,
              oy + dirty.height * dirty.resolution - 1.0)
    mapper = GridMapper(bounds, MappingConfig())
    with open_recording(corridor_bag.recording) as rec:
        lxy = np.array([rec.laser_mount.x, rec.laser_mount.y])
        for k, f in enumerate(rec.frames()):
            pose = truth.poses[k]
            add_scan(mapper, f.scan.ranges, base_bearings(f.scan, rec.laser_mount), lxy, pose,
                     f.scan.range_min, f.scan.range_max, fold)
    built = mapper.to_map()
    assert fold.folded > 1000
    assert cells(built, *BEHIND)[0] <= 0.1 * cells(dirty, *BEHIND)[0]
    assert cells(built, *BEHIND)[1] <= 0.05 * cells(dirty, *BEHIND)[1]
    assert cells(built, *MIRROR)[0] >= 20
    assert cells(built, *CORRIDOR)[1] >= 0.95 * cells(dirty, *CORRIDOR)[1]


def test_fold_leaves_scans_without_mirror_alone():
    fold = MirrorFold([{"p1": [10.0, 2.4], "p2": [11.8, 2.4]}])
    r = np.full(8, 2.0)
    b = np.linspace(-math.pi, 0.0, 8)  # looking down, away from the mirror
    assert np.array_equal(fold(r, b, np.zeros(2), np.array([10.9, 1.0, 0.0])), r)


def test_cli_map_clean(cli, corridor_dirty_map, corridor_bag, tmp_path):
    out = tmp_path / "clean.yaml"
    p = cli(["map", "clean", corridor_dirty_map, "--mirrors", corridor_bag.truth_json,
             "--out", out])
    assert p.returncode == 0, p.stderr
    assert "phantom" in p.stdout and out.is_file() and out.with_suffix(".pgm").is_file()
    assert cells(load_map(out), *BEHIND)[0] < cells(load_map(corridor_dirty_map), *BEHIND)[0]


@pytest.mark.parametrize("content,why", [("[{]", "not valid JSON"),
                                         ('[{"p1": [1, 1]}]', "has no 'p2'")])
def test_cli_map_clean_bad_mirrors_file(cli, corridor_dirty_map, tmp_path, content, why):
    bad = tmp_path / "bad_mirrors.json"
    bad.write_text(content)
    p = cli(["map", "clean", corridor_dirty_map, "--mirrors", bad, "--out",
             tmp_path / "c.yaml"])
    assert p.returncode == 2
    assert "bad_mirrors.json" in p.stderr and why in p.stderr
    assert "Traceback" not in p.stderr


def test_cli_map_clean_refuses_to_overwrite_its_input(cli, corridor_dirty_map, corridor_bag):
    p = cli(["map", "clean", corridor_dirty_map, "--mirrors", corridor_bag.truth_json,
             "--out", corridor_dirty_map])
    assert p.returncode == 2 and "overwrite" in p.stderr
