"""Rasterizes the maps of the segment scenes (configs/scenes/*.yaml with world walls) into
maps/<scene>.yaml + .pgm: the architectural map a user localizes in (walls, mirrors and glass
occupied, free space reachable from the route, unknown elsewhere, nothing behind mirrors), 0.05 m
cells (mcl.sim.rasterize_world). Deterministic; run from the repo root:

    python maps/build_scene_maps.py            # all segment scenes
    python maps/build_scene_maps.py --check    # exit 1 if a committed map is out of date
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from mcl.maps import load_map, save_map
from mcl.sim import load_scene, rasterize_world

ROOT = Path(__file__).resolve().parent.parent
SCENES = ("corridor_mirror", "control", "mirror_room", "glass_office", "mirror_office",
          "corridor_end_mirror", "hall_side_mirror", "corner_mirror", "glass_front",
          "glass_partitions", "long_corridor_mirror")


def scene_raster(name: str):
    scene = load_scene(ROOT / "configs" / "scenes" / f"{name}.yaml")
    target = scene.map_path()
    target = target.resolve() if target is not None else None
    if target is None or target.parent != (ROOT / "maps").resolve():
        raise SystemExit(f"{name}: the scene's map must be maps/{name}.yaml")
    return rasterize_world(scene.world, scene.route.waypoints, resolution=0.05), target


def main(argv: list[str]) -> int:
    check = "--check" in argv
    stale = []
    for name in SCENES:
        omap, target = scene_raster(name)
        if check:
            ok = target.exists()
            if ok:
                old = load_map(target)
                ok = (old.data.shape == omap.data.shape and np.array_equal(old.data, omap.data)
                      and np.allclose(old.origin, omap.origin, atol=1e-6))
            if not ok:
                stale.append(name)
            continue
        save_map(omap, target)
        print(f"{target.relative_to(ROOT)}: {omap.width} x {omap.height} cells")
    if stale:
        print(f"out of date: {', '.join(stale)} (run python maps/build_scene_maps.py)")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
