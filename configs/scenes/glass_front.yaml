# Glass mapped as walls, the worst case for a mirror detector (issue 14): two offices back to
# back (8 m x 5 m each), separated by a glass front (y = 5, transmission 0.8, mullions every
# metre: 6 cm boxes, a door x 7..8). Office B is office A reflected across the front (the same
# desks, cabinet and pillar at 10 - y), so a reflection of what the robot sees through the
# glass fits the map as well as the points as measured do. People walk in both offices;
# mixed pixels at every depth edge (the mullions). The map (maps/glass_front.yaml) has the
# glass as occupied, as an architect's plan would. No mirror: the stage must confirm none and
# fold no beam.
#   mcl simulate configs/scenes/glass_front.yaml --out out/glass_front
map: ../../maps/glass_front.yaml
seed: 5
world:
  walls:
    - [0.0, 0.0, 8.0, 0.0, 8.0, 10.0, 0.0, 10.0, 0.0, 0.0]
  boxes:
    - [1.5, 1.0, 3.0, 1.8]     # office A: desks, cabinet, pillar
    - [5.0, 1.0, 6.5, 1.8]
    - [0.0, 3.0, 0.5, 4.0]
    - [4.0, 2.9, 4.3, 3.2]
    - [1.5, 8.2, 3.0, 9.0]     # office B: the same, reflected across y = 5
    - [5.0, 8.2, 6.5, 9.0]
    - [0.0, 6.0, 0.5, 7.0]
    - [4.0, 6.8, 4.3, 7.1]
    - [0.97, 4.97, 1.03, 5.03]  # mullions
    - [1.97, 4.97, 2.03, 5.03]
    - [2.97, 4.97, 3.03, 5.03]
    - [3.97, 4.97, 4.03, 5.03]
    - [4.97, 4.97, 5.03, 5.03]
    - [5.97, 4.97, 6.03, 5.03]
    - [6.97, 4.97, 7.03, 5.03]  # the door frame
  glass_transmission: 0.8
  glass:
    - [0.0, 5.0, 0.97, 5.0]
    - [1.03, 5.0, 1.97, 5.0]
    - [2.03, 5.0, 2.97, 5.0]
    - [3.03, 5.0, 3.97, 5.0]
    - [4.03, 5.0, 4.97, 5.0]
    - [5.03, 5.0, 5.97, 5.0]
    - [6.03, 5.0, 6.97, 5.0]
effects:
  mixed_pixels: {beam_width_rad: 0.005, sub_rays: 9, edge_tol_m: 0.1}
  unmapped_objects:
    people:
      - {path: [[1.5, 3.4], [6.5, 3.4]], radius: 0.2, speed: 0.6}
      - {path: [[1.0, 6.3], [6.8, 6.3]], radius: 0.2, speed: 0.8}
      - {position: [3.5, 7.6], radius: 0.2}
route:
  waypoints: [[1.0, 2.5], [6.8, 2.5], [6.8, 4.3], [1.2, 4.3], [1.2, 2.4], [3.6, 2.4]]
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
