# A 16 m x 3 m hallway whose upper wall is a 6 m mirror in its middle (x 5-11), a few boxes along
# the lower wall; driven up and back. The image of the hallway lies beyond the mapped wall, where
# the map has nothing: the run without the stage is not hurt much, the stage must catch the
# images and do no harm.
#   mcl simulate configs/scenes/hall_side_mirror.yaml --out out/hall_side_mirror
map: ../../maps/hall_side_mirror.yaml
seed: 11
world:
  walls:
    - [0.0, 0.0, 16.0, 0.0, 16.0, 3.0, 11.0, 3.0]
    - [5.0, 3.0, 0.0, 3.0, 0.0, 0.0]
  boxes:
    - [3.0, 0.0, 3.4, 0.4]
    - [8.0, 0.0, 8.5, 0.3]
    - [13.0, 0.0, 13.3, 0.5]
  mirrors:
    - [5.0, 3.0, 11.0, 3.0]
  normal_return_deg: 2.0
  max_bounces: 3
route:
  waypoints: [[1.0, 1.5], [15.0, 1.5], [15.0, 2.0], [1.0, 2.0]]
  speed: 0.5
  turn_rate: 0.8
sensor: {n_beams: 360, range_max: 12.0, noise_sigma: 0.02, rate_hz: 10.0, mount: [0.15, 0.0, 0.0]}
odometry: {alpha1: 0.02, alpha2: 0.005, alpha3: 0.02, alpha4: 0.005, scale: 1.01, yaw_drift_per_m: 0.003}
