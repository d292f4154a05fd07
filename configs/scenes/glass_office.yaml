# A 14 m x 8 m office: an open area with desks below three meeting rooms (y 5..8). Rooms A and B
# are behind glass partitions (transmission 0.7: a beam passes with probability 0.7, else the
# pane returns it), room C behind a plain wall; doors are gaps. The map (maps/glass_office.yaml)
# has the glass as occupied, as an architect's plan would.
#   mcl simulate configs/scenes/glass_office.yaml --out out/glass_office
map: ../../maps/glass_office.yaml
seed: 3
world:
  walls:
    - [0.0, 0.0, 14.0, 0.0, 14.0, 8.0, 0.0, 8.0, 0.0, 0.0]
    - [9.0, 8.0, 9.0, 5.0, 11.5, 5.0]     # room C: side wall and front wall up to its door
    - [12.5, 5.0, 14.0, 5.0]
  boxes:
    - [2.0, 1.5, 3.5, 2.3]     # desks
    - [6.0, 1.5, 7.5, 2.3]
    - [10.0, 1.5, 11.5, 2.3]
    - [7.8, 2.8, 8.2, 3.2]     # pillar
    - [1.5, 6.2, 2.8, 7.0]     # table in room A
    - [8.2, 7.2, 8.9, 7.9]     # cabinet in room B
    - [10.5, 6.5, 12.0, 7.3]   # table in room C
  glass_transmission: 0.7
  glass:
    - [0.0, 5.0, 3.5, 5.0]     # room A front, door x 3.5..4.5
    - [4.5, 5.0, 5.0, 5.0]
    - [5.0, 5.0, 5.0, 8.0]     # between rooms A and B
    - [5.0, 5.0, 6.0, 5.0]     # room B front, door x 6..7
    - [7.0, 5.0, 9.0, 5.0]
route:
  waypoints: [[1.0, 3.8], [12.8, 3.8], [12.8, 0.8], [1.0, 0.8], [1.0, 3.8], [4.0, 3.8],
              [4.0, 6.6]]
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
