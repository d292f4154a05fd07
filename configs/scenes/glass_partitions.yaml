# Glass partitions mapped as walls (issue 14): a 12 m x 8 m office split into three 4 m bays by
# glass partitions at x = 4 and x = 8 (transmission 0.8, mullions every metre, a door y 3.5..4.5
# in each). The layout is symmetric about both partitions (bay 1 and bay 3 are bay 2
# reflected), so a reflected fit through either looks as good as the points as measured.
# People walk in the side bays and one stands in the middle one; mixed pixels at the depth
# edges. The map (maps/glass_partitions.yaml) has the glass as occupied. No mirror.
#   mcl simulate configs/scenes/glass_partitions.yaml --out out/glass_partitions
map: ../../maps/glass_partitions.yaml
seed: 9
world:
  walls:
    - [0.0, 0.0, 12.0, 0.0, 12.0, 8.0, 0.0, 8.0, 0.0, 0.0]
  boxes:
    - [4.5, 1.0, 5.3, 1.8]     # bay 2: desks and cabinets, symmetric about x = 6
    - [6.7, 1.0, 7.5, 1.8]
    - [4.3, 7.4, 5.0, 8.0]
    - [7.0, 7.4, 7.7, 8.0]
    - [2.7, 1.0, 3.5, 1.8]     # bay 1 = bay 2 reflected across x = 4
    - [0.5, 1.0, 1.3, 1.8]
    - [3.0, 7.4, 3.7, 8.0]
    - [0.3, 7.4, 1.0, 8.0]
    - [10.7, 1.0, 11.5, 1.8]   # bay 3 = bay 2 reflected across x = 8
    - [8.5, 1.0, 9.3, 1.8]
    - [11.0, 7.4, 11.7, 8.0]
    - [8.3, 7.4, 9.0, 8.0]
    - [3.97, 0.97, 4.03, 1.03]  # mullions and door frames
    - [3.97, 1.97, 4.03, 2.03]
    - [3.97, 2.97, 4.03, 3.03]
    - [3.97, 3.47, 4.03, 3.53]
    - [3.97, 4.47, 4.03, 4.53]
    - [3.97, 4.97, 4.03, 5.03]
    - [3.97, 5.97, 4.03, 6.03]
    - [3.97, 6.97, 4.03, 7.03]
    - [7.97, 0.97, 8.03, 1.03]
    - [7.97, 1.97, 8.03, 2.03]
    - [7.97, 2.97, 8.03, 3.03]
    - [7.97, 3.47, 8.03, 3.53]
    - [7.97, 4.47, 8.03, 4.53]
    - [7.97, 4.97, 8.03, 5.03]
    - [7.97, 5.97, 8.03, 6.03]
    - [7.97, 6.97, 8.03, 7.03]
  glass_transmission: 0.8
  glass:
    - [4.0, 0.0, 4.0, 0.97]
    - [4.0, 1.03, 4.0, 1.97]
    - [4.0, 2.03, 4.0, 2.97]
    - [4.0, 3.03, 4.0, 3.47]
    - [4.0, 4.53, 4.0, 4.97]
    - [4.0, 5.03, 4.0, 5.97]
    - [4.0, 6.03, 4.0, 6.97]
    - [4.0, 7.03, 4.0, 8.0]
    - [8.0, 0.0, 8.0, 0.97]
    - [8.0, 1.03, 8.0, 1.97]
    - [8.0, 2.03, 8.0, 2.97]
    - [8.0, 3.03, 8.0, 3.47]
    - [8.0, 4.53, 8.0, 4.97]
    - [8.0, 5.03, 8.0, 5.97]
    - [8.0, 6.03, 8.0, 6.97]
    - [8.0, 7.03, 8.0, 8.0]
effects:
  mixed_pixels: {beam_width_rad: 0.005, sub_rays: 9, edge_tol_m: 0.1}
  unmapped_objects:
    people:
      - {path: [[1.8, 2.8], [1.8, 6.6]], radius: 0.2, speed: 0.6}
      - {path: [[10.9, 2.6], [10.9, 6.6]], radius: 0.2, speed: 0.7}
      - {position: [7.2, 5.6], radius: 0.2}
route:
  waypoints: [[6.0, 0.7], [6.0, 6.9], [5.0, 6.9], [5.0, 4.0], [10.0, 4.0], [10.0, 6.5],
              [10.0, 4.0], [2.2, 4.0], [2.2, 2.6]]
  speed: 0.4
  turn_rate: 0.8
sensor:
  n_beams: 360
  range_max: 12.0
  noise_sigma: 0.01
  rate_hz: 10.0
  mount: [0.15, 0.0, 0.0]
odometry: {alpha1: 0.02, alpha2: 0.005, alpha3: 0.02, alpha4: 0.005, scale: 1.01,
           yaw_drift_per_m: 0.005}
