# A 24 m corridor with a framed wall mirror (1.8 m wide, x 10..11.8 on the upper wall), side
# niches and a side room. The world is vector segments: the simulator casts against them (the
# mirror reflects, up to 3 bounces, and returns its own surface below 2 deg incidence); the map
# a user localizes in (maps/corridor_mirror.yaml, from maps/build_scene_maps.py) is the
# architectural one: walls and the mirror surface occupied, nothing behind the mirror.
# control.yaml is the same layout with a wall where the mirror is.
#   mcl simulate configs/scenes/corridor_mirror.yaml --out out/corridor_mirror
map: ../../maps/corridor_mirror.yaml
seed: 11
world:
  walls:
    - [15.0, 0.0, 5.0, 0.0, 5.0, -0.8, 4.0, -0.8, 4.0, 0.0, 0.0, 0.0, 0.0, 2.4, 10.0, 2.4]
    - [11.8, 2.4, 19.0, 2.4, 19.0, 3.2, 20.5, 3.2, 20.5, 2.4, 24.0, 2.4, 24.0, 0.0, 16.0, 0.0]
    - [13.5, 0.0, 13.5, -3.0, 17.5, -3.0, 17.5, 0.0]   # side room behind the door x 15..16
    - [10.0, 2.4, 10.0, 2.35]                          # mirror frame
    - [11.8, 2.4, 11.8, 2.35]
  boxes:
    - [7.0, 0.0, 7.3, 0.3]      # column against the lower wall
    - [14.0, -2.5, 14.8, -2.0]  # cabinet in the side room
  mirrors:
    - {p1: [10.0, 2.4], p2: [11.8, 2.4]}
  normal_return_deg: 2.0
  max_bounces: 3
route:
  waypoints: [[1.0, 1.2], [10.9, 1.2], [10.9, 0.7], [22.5, 0.7], [22.5, 1.6], [2.0, 1.6]]
  speed: 0.45
  turn_rate: 0.8
sensor:
  n_beams: 360
  range_max: 12.0
  noise_sigma: 0.01
  rate_hz: 10.0
  mount: [0.15, 0.0, 0.0]
odometry: {alpha1: 0.02, alpha2: 0.005, alpha3: 0.02, alpha4: 0.005, scale: 1.01,
           yaw_drift_per_m: 0.005}
