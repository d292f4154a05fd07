# Control for corridor_mirror.yaml: the same corridor, niches, side room, route, sensor and seed,
# with a plain wall (still framed) where the mirror is. Differences between the two recordings
# are the mirror's doing.
#   mcl simulate configs/scenes/control.yaml --out out/control
map: ../../maps/control.yaml
seed: 11
world:
  walls:
    - [15.0, 0.0, 5.0, 0.0, 5.0, -0.8, 4.0, -0.8, 4.0, 0.0, 0.0, 0.0, 0.0, 2.4, 10.0, 2.4]
    - [11.8, 2.4, 19.0, 2.4, 19.0, 3.2, 20.5, 3.2, 20.5, 2.4, 24.0, 2.4, 24.0, 0.0, 16.0, 0.0]
    - [13.5, 0.0, 13.5, -3.0, 17.5, -3.0, 17.5, 0.0]   # side room behind the door x 15..16
    - [10.0, 2.4, 10.0, 2.35]                          # frame (of the mirror in corridor_mirror)
    - [11.8, 2.4, 11.8, 2.35]
    - [10.0, 2.4, 11.8, 2.4]                           # wall instead of the mirror
  boxes:
    - [7.0, 0.0, 7.3, 0.3]      # column against the lower wall
    - [14.0, -2.5, 14.8, -2.0]  # cabinet in the side room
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
