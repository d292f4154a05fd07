# Demo recording: a 2-minute drive through the synthetic office (maps/demo_office.yaml).
# `mcl simulate configs/scenes/demo_office.yaml --out demo/` writes the bag and ground truth.
map: ../../maps/demo_office.yaml
seed: 7
route:
  waypoints: [[2.0, 9.5], [9.0, 9.5], [10.5, 10.2], [10.5, 13.5], [14.2, 13.5], [14.2, 18.0],
              [10.0, 18.0], [10.5, 9.5], [21.5, 9.5], [21.5, 7.0], [25.0, 5.0], [21.5, 7.0], [21.5, 9.5],
              [28.5, 9.5]]
  speed: 0.5
  turn_rate: 0.8
sensor:
  n_beams: 360
  range_max: 12.0
  noise_sigma: 0.01
  rate_hz: 10.0
  mount: [0.15, 0.0, 0.0]
odometry:
  alpha1: 0.02
  alpha2: 0.005
  alpha3: 0.02
  alpha4: 0.005
  scale: 1.01
  yaw_drift_per_m: 0.005
