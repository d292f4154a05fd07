# A featureless 24 m x 2 m corridor whose far end is a 1.6 m mirror (0.2 m of frame each side),
# driven up and back. Along the corridor the side walls give no constraint; the end wall is the
# only landmark along it and, with a 12 m scanner, it is only in range near the far end, where
# it is the mirror: without the stage the filter sees the phantom corridor behind it, with the
# stage the mirror surface (folded beams) anchors the along-corridor position.
# Odometry overestimates distance by 2 %.
#   mcl simulate configs/scenes/corridor_end_mirror.yaml --out out/corridor_end_mirror
map: ../../maps/corridor_end_mirror.yaml
seed: 3
world:
  walls:
    - [24.0, 1.8, 24.0, 2.0, 0.0, 2.0, 0.0, 0.0, 24.0, 0.0, 24.0, 0.2]
  mirrors:
    - [24.0, 0.2, 24.0, 1.8]
  normal_return_deg: 2.0
  max_bounces: 3
route:
  waypoints: [[2.0, 1.0], [22.0, 1.0], [22.0, 1.3], [2.0, 1.3]]
  speed: 0.5
  turn_rate: 0.8
sensor:
  n_beams: 360
  range_max: 12.0
  noise_sigma: 0.02
  rate_hz: 10.0
  mount: [0.15, 0.0, 0.0]
odometry: {alpha1: 0.02, alpha2: 0.005, alpha3: 0.02, alpha4: 0.005, scale: 1.02,
           yaw_drift_per_m: 0.002}
