"""Draws maps/demo_office.pgm + .yaml: a synthetic 30 m x 20 m office floor (our own work,
Apache-2.0), the map the demo recording is simulated in. Deterministic; run from the repo root:

    python maps/build_demo_office.py
"""

from pathlib import Path

import numpy as np

RES = 0.05
ORIGIN = (-2.0, -2.0)
W_M, H_M = 34.0, 24.0
WALL = 0.15


def main() -> None:
    w, h = int(round(W_M / RES)), int(round(H_M / RES))
    img = np.full((h, w), 205, dtype=np.uint8)  # unknown outside the building

    def cells(x0, y0, x1, y1):
        ix0 = int(round((min(x0, x1) - ORIGIN[0]) / RES))
        ix1 = int(round((max(x0, x1) - ORIGIN[0]) / RES))
        iy0 = int(round((min(y0, y1) - ORIGIN[1]) / RES))
        iy1 = int(round((max(y0, y1) - ORIGIN[1]) / RES))
        return slice(h - iy1, h - iy0), slice(ix0, ix1)  # image row 0 is the top

    def fill(x0, y0, x1, y1, v):
        img[cells(x0, y0, x1, y1)] = v

    def wall(x0, y0, x1, y1):
        if x0 == x1:
            fill(x0 - WALL / 2, y0, x0 + WALL / 2, y1, 0)
        else:
            fill(x0, y0 - WALL / 2, x1, y0 + WALL / 2, 0)

    fill(0, 0, 30, 20, 254)
    for x0, y0, x1, y1 in [(0, 0, 30, 0), (0, 20, 30, 20), (0, 0, 0, 20), (30, 0, 30, 20)]:
        wall(x0, y0, x1, y1 + (WALL / 2 if x0 == x1 else 0))
    # Corridor walls at y = 8 and y = 11 with doors (gaps of 1 m).
    doors_low = [(3.0, 4.0), (12.5, 13.5), (21.0, 22.0), (27.0, 28.0)]
    doors_high = [(5.5, 6.5), (10.0, 11.0), (18.0, 19.0), (25.0, 26.0)]
    for y, doors in ((8.0, doors_low), (11.0, doors_high)):
        x = 0.0
        for d0, d1 in doors:
            wall(x, y, d0, y)
            x = d1
        wall(x, y, 30.0, y)
    # Room partitions.
    for x in (10.0, 18.0):
        wall(x, 0.0, x, 8.0)
    for x in (8.0, 15.0, 22.0):
        wall(x, 11.0, x, 20.0)
    # Furniture and pillars (asymmetric so that global localization has a unique answer).
    for box in [(1.0, 1.0, 3.0, 2.0), (6.0, 5.5, 8.5, 6.5), (12.0, 2.0, 13.0, 5.0),
                (15.5, 0.5, 17.5, 1.5), (20.0, 3.0, 24.0, 4.0), (26.5, 5.0, 27.5, 7.0),
                (1.0, 17.0, 2.5, 19.0), (4.0, 13.0, 5.0, 14.0), (11.0, 15.0, 13.5, 16.0),
                (17.0, 18.5, 20.0, 19.5), (24.0, 13.0, 25.0, 17.0), (28.0, 18.0, 29.5, 19.5),
                (14.8, 8.25, 15.2, 8.65), (7.3, 10.3, 7.7, 10.7)]:
        fill(*box, 0)
    # An L-shaped counter in the big lower-right room.
    fill(19.0, 6.0, 22.0, 6.3, 0)
    fill(19.0, 6.0, 19.3, 7.5, 0)

    out = Path(__file__).with_name("demo_office.pgm")
    out.write_bytes(f"P5\n# demo office, mcl project\n{w} {h}\n255\n".encode() + img.tobytes())
    out.with_suffix(".yaml").write_text(
        "image: demo_office.pgm\nresolution: 0.050000\n"
        f"origin: [{ORIGIN[0]:.6f}, {ORIGIN[1]:.6f}, 0.000000]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n")


if __name__ == "__main__":
    main()
