# A 6 m x 5 m room whose walls are mostly mirrors (14 of 22 m: the whole lower wall, most of
# the right and upper walls, part of the left), with a column and a cabinet to reflect. Facing
# mirrors (lower/upper) send beams bouncing: after 3 reflections a beam returns nothing.
#   mcl simulate configs/scenes/mirror_room.yaml --out out/mirror_room
map: ../../maps/mirror_room.yaml
seed: 5
world:
  walls:
    - [0.5, 0.0, 0.0, 0.0, 0.0, 1.0]
    - [5.5, 0.0, 6.0, 0.0, 6.0, 0.5]
    - [6.0, 4.5, 6.0, 5.0, 4.0, 5.0]
    - [0.5, 5.0, 0.0, 5.0, 0.0, 2.5]
  boxes:
    - [3.8, 2.8, 4.4, 3.4]   # column
    - [0.0, 3.5, 0.5, 4.5]   # cabinet against the left wall
  mirrors:
    - [0.5, 0.0, 5.5, 0.0]
    - [6.0, 0.5, 6.0, 4.5]
    - [4.0, 5.0, 0.5, 5.0]
    - [0.0, 2.5, 0.0, 1.0]
  normal_return_deg: 2.0
  max_bounces: 3
route:
  waypoints: [[1.2, 1.0], [5.0, 1.0], [5.0, 4.0], [1.5, 4.0], [1.5, 2.0], [3.2, 2.0],
              [3.2, 4.3]]
  speed: 0.3
  turn_rate: 0.8
sensor:
  n_beams: 360
  range_max: 12.0
  noise_sigma: 0.01
  rate_hz: 10.0
  mount: [0.15, 0.0, 0.0]
odometry: {alpha1: 0.02, alpha2: 0.005, alpha3: 0.02, alpha4: 0.005, scale: 1.01,
           yaw_drift_per_m: 0.005}
