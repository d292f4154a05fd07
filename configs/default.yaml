# Effective defaults of mcl (nav2_amcl names and defaults where nav2 has the parameter).
# Every run writes its effective config beside its results (DIR/config.yaml).
# Differences from nav2 by design: pf_z is a confidence (nav2 uses it as the z-value),
# combination tempered_log (nav2: 1 + sum pz^3; set combination: nav2 to reproduce it);
# measured on the radish logs and the simulated scenes (benchmarks/results/defaults.md):
# update_min_d 0.1 / update_min_a 0.05 (nav2 0.25 / 0.2) plus update_min_scan_change 0.05,
# slip_ratio 0.05 (nav2 has no slip term) and sigma_hit 0.08 (nav2 0.2); random particles
# (when recovery_alpha_* are set) come from recovery_candidates poses weighed against the
# scan (nav2: uniform).
particle_filter:
  min_particles: 500
  max_particles: 2000
  pf_err: 0.05
  pf_z: 0.99
  kld_bin_xy: 0.5
  kld_bin_theta: 0.17453292519943295
  resample_interval: 1
  resampler: systematic
  selective_resampling: false
  resample_ess_ratio: 0.5
  min_ess_ratio: 0.0
  global_candidates: 200000
  recovery_alpha_slow: 0.0
  recovery_alpha_fast: 0.0
  recovery_candidates: 20000
  update_min_d: 0.1
  update_min_a: 0.05
  update_min_scan_change: 0.05
  random_seed: 0
  converged_cluster_weight: 0.8
  converged_xy_std: 0.3
  converged_yaw_std: 0.2
  initial_cov_xx: 0.25
  initial_cov_yy: 0.25
  initial_cov_aa: 0.06853891945200942
  num_threads: 0
motion:
  robot_model_type: differential
  alpha1: 0.2
  alpha2: 0.2
  alpha3: 0.2
  alpha4: 0.2
  alpha5: 0.2
  slip_ratio: 0.05
  slip_yaw: 0.15
  slip_xy: 0.05
laser:
  laser_model_type: likelihood_field
  z_hit: 0.5
  z_short: 0.05
  z_max: 0.05
  z_rand: 0.5
  sigma_hit: 0.08
  lambda_short: 0.1
  laser_likelihood_max_dist: 2.0
  max_beams: 60
  laser_min_range: -1.0
  laser_max_range: 100.0
  do_beamskip: false
  beam_skip_distance: 0.5
  beam_skip_threshold: 0.3
  beam_skip_error_threshold: 0.9
  combination: tempered_log
  laser_tempering: 0.2
  unknown_space: free
  field_grid: exact    # nav2: nav2_amcl's cell placement and distance field (exact comparisons)
recording:
  scan_topic: ''
  odom_topic: ''
  odom_source: auto
  odom_frame_id: odom
  base_frame_id: base_link
  laser_pose: null
  laser_upside_down: null
  carmen_beam_convention: gmapping
  carmen_odom_sign: auto
  max_odom_gap: 0.5
  scan_latency: 0.0
# Is it lost? (mcl.health; no nav2 equivalent) Per scan: fit = share of the valid beams whose
# end point at the estimate lies within max(fit_sigmas * sigma_hit, fit_min_dist) m of mapped
# structure. fit < fit_ok for lost_after s and lost_min_scans scans: the scan is matched against
# the whole map (probe_*); lost when it fits clearly better >= probe_min_dist m / probe_min_angle
# rad away, still so along the odometry on confirm_scans scans over confirm_after s; or when
# fit < fit_lost for nowhere_after s; or at once off the map. Lost -> ok after ok_after s of
# fit >= fit_ok with a converged cluster. Recovery (on by default): sensor resetting from the
# probe's matches and reset_candidates scan-weighted poses. Odometry beyond max_odom_abs m, or
# faster than max_odom_speed m/s / max_odom_turn_rate rad/s between scans, is a skipped frame
# (benchmarks/results/health.md).
health:
  fit_sigmas: 3.0
  fit_min_dist: 0.1
  fit_ok: 0.8
  min_valid_beams: 10
  lost_after: 0.7
  lost_min_scans: 3
  probe_candidates: 50000
  probe_margin: 0.1
  probe_min_dist: 1.0
  probe_min_angle: 0.5
  probe_every: 1.0
  confirm_scans: 3
  confirm_after: 0.5
  fit_lost: 0.3
  nowhere_after: 5.0
  ok_after: 1.0
  ok_min_scans: 3
  recovery: true
  reset_candidates: 50000
  reset_share: 0.5
  inject_share: 0.1
  reset_every: 2.0
  max_odom_abs: 1000000.0
  max_odom_speed: 10.0
  max_odom_turn_rate: 20.0
mirror: {}
