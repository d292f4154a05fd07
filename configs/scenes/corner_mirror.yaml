# An L-shaped pair of 2 m corridors (along x to 10 m, then up along y to 10 m) whose outer corner is
# cut by a 1.4 m mirror at 45 degrees (a corner safety mirror): from the first corridor the
# mirror shows the second one, which the map has, so the images land near mapped walls.
#   mcl simulate configs/scenes/corner_mirror.yaml --out out/corner_mirror
map: ../../maps/corner_mirror.yaml
seed: 12
world:
  walls:
    - [1.0, 0.0, 0.0, 0.0, 0.0, 2.0, 8.0, 2.0, 8.0, 10.0, 10.0, 10.0, 10.0, 1.0]
    - [1.0, 0.0, 9.0, 0.0]
  boxes:
    - [4.0, 0.0, 4.4, 0.3]
    - [9.6, 5.0, 10.0, 5.4]
  mirrors:
    - [9.0, 0.0, 10.0, 1.0]
  normal_return_deg: 2.0
  max_bounces: 3
route:
  waypoints: [[1.0, 1.0], [9.0, 1.0], [9.0, 9.0], [9.0, 1.2], [1.0, 1.2]]
  speed: 0.4
  turn_rate: 0.8
sensor: {n_beams: 360, range_max: 12.0, noise_sigma: 0.02, rate_hz: 10.0, mount: [0.15, 0.0, 0.0]}
odometry: {alpha1: 0.02, alpha2: 0.005, alpha3: 0.02, alpha4: 0.005, scale: 1.01, yaw_drift_per_m: 0.003}
