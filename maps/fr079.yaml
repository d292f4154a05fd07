image: fr079.pgm
resolution: 0.050000
origin: [-29.300000, -15.350000, 0.000000]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
