# A long, plain corridor (32 m x 2.2 m) with a framed wall mirror (1.8 m, x 15..16.8 on the upper
# wall), three door niches and nothing else, driven to the far end, turned round (a U-turn) and
# back: the aperture case of issue 14 -- along the corridor only the niches, the mirror frame and
# the ends tell the filter where it is; across it every wall beam does. 1 cm range noise.
# The map (maps/long_corridor_mirror.yaml, from maps/build_scene_maps.py) is the architectural one:
# walls and the mirror surface occupied, nothing behind the mirror.
#   mcl simulate configs/scenes/long_corridor_mirror.yaml --out out/long_corridor_mirror
map: ../../maps/long_corridor_mirror.yaml
seed: 5
world:
  walls:
    - [0.0, 0.0, 6.0, 0.0, 6.0, -0.3, 7.0, -0.3, 7.0, 0.0, 24.0, 0.0, 24.0, -0.3, 25.0, -0.3,
       25.0, 0.0, 32.0, 0.0, 32.0, 2.2, 29.0, 2.2, 29.0, 2.5, 28.0, 2.5, 28.0, 2.2, 16.8, 2.2]
    - [15.0, 2.2, 0.0, 2.2, 0.0, 0.0]
    - [15.0, 2.2, 15.0, 2.15]   # mirror frame
    - [16.8, 2.2, 16.8, 2.15]
  mirrors:
    - {p1: [15.0, 2.2], p2: [16.8, 2.2]}
  normal_return_deg: 2.0
  max_bounces: 3
route:
  waypoints: [[1.0, 1.2], [30.5, 1.2], [30.5, 0.8], [1.5, 0.8]]
  speed: 0.6
  turn_rate: 0.8
sensor:
  n_beams: 360
  range_max: 12.0
  noise_sigma: 0.01
  rate_hz: 10.0
  mount: [0.15, 0.0, 0.0]
odometry: {alpha1: 0.02, alpha2: 0.005, alpha3: 0.02, alpha4: 0.005, scale: 1.01,
           yaw_drift_per_m: 0.005}
