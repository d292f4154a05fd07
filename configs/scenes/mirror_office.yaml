# Two offices side by side (6 m x 5 m each). The left one's right wall is a 4.4 m mirror; through
# it the robot sees its own office reflected, and that image lands 15 cm short of the right
# office's far wall, which the map has: the mirror image looks like plausible structure.
#   mcl simulate configs/scenes/mirror_office.yaml --out out/mirror_office
map: ../../maps/mirror_office.yaml
seed: 7
world:
  walls:
    - [6.0, 4.7, 6.0, 5.0, 0.0, 5.0, 0.0, 0.0, 6.0, 0.0, 6.0, 0.3]
    - [6.1, 0.0, 12.15, 0.0, 12.15, 5.0, 6.1, 5.0, 6.1, 0.0]
  boxes:
    - [3.8, 2.8, 4.4, 3.4]
    - [0.0, 3.5, 0.5, 4.5]
  mirrors:
    - [6.0, 0.3, 6.0, 4.7]
  normal_return_deg: 2.0
  max_bounces: 3
route:
  waypoints: [[1.2, 1.0], [5.0, 1.0], [5.0, 4.0], [1.5, 4.0], [1.5, 2.0], [3.2, 2.0], [3.2, 4.3]]
  speed: 0.3
  turn_rate: 0.8
sensor:
  n_beams: 360
  range_max: 12.0
  noise_sigma: 0.02
  rate_hz: 10.0
  mount: [0.15, 0.0, 0.0]
odometry: {alpha1: 0.02, alpha2: 0.005, alpha3: 0.02, alpha4: 0.005, scale: 1.01,
           yaw_drift_per_m: 0.005}
