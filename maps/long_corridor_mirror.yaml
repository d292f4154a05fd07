image: long_corridor_mirror.pgm
resolution: 0.050000
origin: [-1.025000, -1.325000, 0.000000]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
