# Effective defaults of mcl (nav2_amcl names and defaults where nav2 has the parameter).
# Every run writes its effective config beside its results (DIR/config.yaml).
# Differences from nav2 by design: pf_z is a confidence (nav2 uses it as the z-value),
# combination tempered_log (nav2: 1 + sum pz^3; set combination: nav2 to reproduce it);
# measured on the radish logs and the simulated scenes (benchmarks/results/defaults.md):
# update_min_d 0.1 / update_min_a 0.05 (nav2 0.25 / 0.2) plus update_min_scan_change 0.05,
# slip_ratio 0.05 (nav2 has no slip term) and sigma_hit 0.08 (nav2 0.2); random particles
# (when recovery_alpha_* are set) come from recovery_candidates poses weighed against the
# scan (nav2: uniform).
# Valid ranges are in the comments (mcl/config.py checks them; out of range is an error).
particle_filter:
  min_particles: 500  # integer >= 1
  max_particles: 2000  # [min_particles, 1e8], and memory: about 160 B each
  pf_err: 0.05  # (0, 1]
  pf_z: 0.99  # (0, 1) confidence
  kld_bin_xy: 0.5  # [0.001, 100] m
  kld_bin_theta: 0.17453292519943295  # [0.001, 2 pi] rad
  resample_interval: 1  # [1, 1e6]
  resampler: systematic
  selective_resampling: false
  resample_ess_ratio: 0.5  # [0, 1]
  min_ess_ratio: 0.0  # [0, 1]
  global_candidates: 200000  # [0, 1e8] (0: nav2's uniform start), memory: about 160 B each
  recovery_alpha_slow: 0.0  # [0, 1], <= recovery_alpha_fast
  recovery_alpha_fast: 0.0  # [0, 1]
  recovery_candidates: 20000  # [0, 1e8], memory: about 160 B each
  update_min_d: 0.1  # [0, 1000] m
  update_min_a: 0.05  # [0, 100] rad
  update_min_scan_change: 0.05  # [0, 100] m (0: off)
  random_seed: 0  # integer; negative (nav2's -1): from entropy, summary.json seed_used
  converged_cluster_weight: 0.8  # [0, 1]
  converged_xy_std: 0.3  # (0, 1000] m
  converged_yaw_std: 0.2  # (0, 2 pi] rad
  initial_cov_xx: 0.25  # [0, 1e6] m^2
  initial_cov_yy: 0.25  # [0, 1e6] m^2
  initial_cov_aa: 0.06853891945200942  # [0, 100] rad^2
  num_threads: 0  # [0, 4096] (0: auto)
motion:
  robot_model_type: differential
  alpha1: 0.2  # [0, 100]
  alpha2: 0.2  # [0, 100]
  alpha3: 0.2  # [0, 100]
  alpha4: 0.2  # [0, 100]
  alpha5: 0.2  # [0, 100]
  slip_ratio: 0.05  # [0, 1]
  slip_yaw: 0.15  # [0, 2 pi] rad
  slip_xy: 0.05  # [0, 10] m
laser:
  laser_model_type: likelihood_field
  z_hit: 0.5  # [0, 1]
  z_short: 0.05  # [0, 1]
  z_max: 0.05  # [0, 1]
  z_rand: 0.5  # [0, 1]; z_hit + z_rand > 0
  sigma_hit: 0.08  # [1e-4, 10] m
  lambda_short: 0.1  # [0.001, 1000] 1/m
  laser_likelihood_max_dist: 2.0  # (0, 100] m
  max_beams: 60  # [1, 100000]
  laser_min_range: -1.0  # [-1e4, 1e4] m (<= 0: the scan's range_min)
  laser_max_range: 100.0  # [-1e4, 1e4] m (<= 0: the scan's range_max)
  do_beamskip: false
  beam_skip_distance: 0.5  # (0, 100] m
  beam_skip_threshold: 0.3  # [0, 1]
  beam_skip_error_threshold: 0.9  # [0, 1]
  combination: tempered_log
  laser_tempering: 0.2  # (0, 1]
  unknown_space: free
  field_grid: exact    # nav2: nav2_amcl's cell placement and distance field (exact comparisons)
recording:
  scan_topic: ''
  odom_topic: ''
  odom_source: auto
  odom_frame_id: odom
  base_frame_id: base_link
  laser_pose: null  # null or [x, y, yaw], each within +-100 (m, m, rad)
  laser_upside_down: null
  carmen_beam_convention: gmapping
  carmen_odom_sign: auto
  max_odom_gap: 0.5  # (0, 3600] s
  scan_latency: 0.0  # [-1, 1] s
# Is it lost? (mcl.health; no nav2 equivalent) Per scan: fit = share of the valid beams whose
# end point at the estimate lies within max(fit_sigmas * sigma_hit, fit_min_dist) m of mapped
# structure. fit < fit_ok (or below its running level by max(fit_drop, fit_drop_sigmas std))
# for lost_after s and lost_min_scans scans: the scan is matched against the whole map (probe_*); lost when it fits clearly better >= probe_min_dist m / probe_min_angle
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
  fit_drop: 0.05
  fit_drop_sigmas: 3.0
  min_valid_beams: 10
  lost_after: 0.4
  lost_min_scans: 3
  probe_candidates: 50000
  probe_margin: 0.1
  probe_min_dist: 2.0
  probe_min_angle: 0.5
  probe_every: 0.5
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
