args:
  name: ars_rmse_retuned_flatline
  algo: ars
  env_config: configs/scenarios/train_rmse_gain_cost_2_retuned_flatline.yaml
  obs_stack: 0
  n_envs: 128
  total_timesteps: 2048000
  max_minutes: 45.0
  seed: 1
  algo_kwargs:
    n_delta: 8
    n_top: 4
    learning_rate: 0.005
    delta_std: 0.01
    obs_warmup: true
    policy_kwargs:
      with_bias: true
  lr_schedule: linear
  normalize_obs: true
  normalize_reward: false
  clip_obs: 10.0
  eval_every_steps: 256000
  eval_suite: configs/scenarios/validation_flatline.yaml
  eval_seeds: 3
  selection_tolerance: 0.03
  warm_start: zero_action
  checkpoint_every_steps: 1024000
  torch_threads: 1
  progress_bar: false
env:
  scenario:
    duration_s: 40000.0
    dt_s: 1.0
    orbit:
      altitude_km: 550.0
      inclination_deg: 97.6
      raan_deg: 0.0
      arg_latitude_deg: 0.0
      epoch: '2025-01-01T00:00:00'
    field:
      truth_model: igrf
      filter_model: igrf
      backend: numba
      max_degree: 13
    spacecraft:
      inertia_kg_m2:
      - 0.055
      - 0.055
      - 0.017
      initial_attitude: lvlh
      initial_rate_rad_s:
      - 0.0
      - -0.0011
      - 0.0
      gravity_gradient: true
      substeps: 1
    gyro:
      sigma_v_rad_s05: 3.162277660168379e-07
      sigma_u_rad_s15: 3.1622776601683795e-10
      initial_bias_deg_h:
      - 0.1
      - 0.1
      - 0.1
    magnetometer:
      sigma_nT: 300.0
      bias_nT:
      - 1400.0
      - 190.0
      - 3700.0
    initial_error:
      roll_deg: 25.0
      pitch_deg: 30.0
      yaw_deg: 25.0
    faults: []
  filter:
    sigma_point_lambda: 1.0
    measurement_sigma_nT: 300.0
    initial_covariance:
      attitude_deg: 30.0
      gyro_bias_deg_h: 1.0
      mag_bias_nT: 5000.0
    initial_q:
      q_q_rad2: 3.046174197867086e-07
      q_qgb_rad2_s: -4.5692612968006284e-11
      q_gb_rad2_s2: 3.046174197867086e-14
      q_mb_nT2: 1.0
    q_floor:
      q_q_rad2: 1.0e-16
      q_gb_rad2_s2: 1.0e-22
      q_mb_nT2: 1.0e-06
    gamma: 0.01
    q_max_ratio: null
    alpha: 0.01
    mu: 15
    mu_max: 64
    flatline_samples: 5
    oracle_q_mb_nT2: 1.0e-06
    process_fault:
      threshold: 25.0
      bump_gain: 2.0
      attitude_bump_gain: 3.0
      bump_cap_deg_h: 60.0
      refractory_s: 1000.0
      horizons_s:
      - 30.0
      - 100.0
      - 300.0
      detect_from_horizon: 1
      min_rise_s: 20.0
      suspect_lockout_s: 1000.0
      isolation_margin: 0.0
      isolation_zp: 4.0
      isolation_long: false
      single_axis_level: 0.0
      arm_fraction: 0.25
      lockout_s: 300.0
      lock_sigma: 4.0
      noise_horizon_s: 1000.0
      start_s: 4000.0
      eps: 0.1
      glr: false
      glr_threshold: 30.0
      glr_onsets: 12
      glr_spacing_s: 20.0
      glr_min_age_s: 20.0
      glr_margin: -1000000000.0
  randomize:
    orbits:
    - altitude_km: 550.0
      inclination_deg: 97.6
      raan_deg: 0.0
      arg_latitude_deg: 0.0
      epoch: '2025-01-01T00:00:00'
    - altitude_km: 450.0
      inclination_deg: 51.6
      raan_deg: 120.0
      arg_latitude_deg: 0.0
      epoch: '2025-01-01T00:00:00'
    - altitude_km: 700.0
      inclination_deg: 98.2
      raan_deg: 240.0
      arg_latitude_deg: 0.0
      epoch: '2025-01-01T00:00:00'
    - altitude_km: 600.0
      inclination_deg: 75.0
      raan_deg: 60.0
      arg_latitude_deg: 0.0
      epoch: '2024-06-01T00:00:00'
    initial_error_deg:
    - 0.0
    - 40.0
    mag_bias_nT:
    - 0.0
    - 5000.0
    mag_sigma_nT:
    - 150.0
    - 900.0
    gyro_noise_scale:
    - 0.3
    - 3.0
    gyro_bias_deg_h:
    - 0.0
    - 1.0
    tumble_rad_s:
    - 0.0
    - 0.003
    faults:
      probability: 0.6
      kinds:
      - mag_bias_step
      - mag_drift
      - mag_noise
      - mag_spikes
      - mag_stuck
      - mag_scale
      - gyro_bias_step
      - gyro_bias_ramp
      kind_weights:
        gyro_bias_step: 3.0
        gyro_bias_ramp: 3.0
      axes:
      - x
      - y
      - z
      start_fraction:
      - 0.3
      - 0.8
      duration_s:
      - 50.0
      - 500.0
      gyro_duration_s:
      - 500.0
      - 8000.0
      bias_step_nT:
      - 2000.0
      - 30000.0
      drift_nT_s:
      - 10.0
      - 200.0
      noise_nT:
      - 1000.0
      - 10000.0
      spike_nT:
      - 3000.0
      - 30000.0
      scale:
      - 0.05
      - 0.5
      gyro_bias_step_deg_h:
      - 1.0
      - 120.0
      gyro_bias_ramp_deg_h_h:
      - 1.0
      - 60.0
  episode_duration_s: 20000.0
  decision_interval_s: 100.0
  startup_hold_s: 4000.0
  filter_knows_mag_sigma: false
  action:
    gamma:
      learn: true
      lo: 0.0001
      hi: 1.0
      log: true
      center: 0.02551420489367035
      off_at_zero: false
      hold: true
      hold_value: paper
    chi2_threshold:
      learn: true
      lo: 1.0
      hi: 1000.0
      log: true
      center: 1.7976069887063564
      off_at_zero: false
      hold: true
      hold_value: paper
    mu:
      learn: false
      lo: 2.0
      hi: 60.0
      log: false
      center: null
      off_at_zero: false
      hold: true
      hold_value: paper
    pf_threshold:
      learn: true
      lo: 10.0
      hi: 1000.0
      log: true
      center: 25.134720359663493
      off_at_zero: false
      hold: true
      hold_value: paper
    pf_cap_deg_h:
      learn: true
      lo: 5.0
      hi: 300.0
      log: true
      center: 63.028543584261136
      off_at_zero: false
      hold: true
      hold_value: paper
    pf_refractory_s:
      learn: true
      lo: 100.0
      hi: 10000.0
      log: true
      center: 251.4682809462418
      off_at_zero: false
      hold: true
      hold_value: paper
    q_max_ratio:
      learn: true
      lo: 0.25
      hi: 10000.0
      log: true
      center: 5.369420854591604
      off_at_zero: false
      hold: true
      hold_value: center
  reward:
    kind: rmse_gain
    reference: action_zero
    score_from_fraction: 0.25
    clip: 200.0
    harm_weight: 4.0
    error_floor_deg: 0.001
    divergence_penalty: -20.0
    nees_weight: 0.0
    action_cost: 2.0
    mag_bias_weight: 0.0
  obs_stack: 1
  lost_reset:
    enabled: false
    nis_ratio: 30.0
    for_s: 300.0
    cooldown_s: 3000.0
    gyro_bias_sigma_deg_h: 30.0
    field_gate_nT: 8000.0
    field_lookback_s: 0.0
    after_s: 0.0
  record: false
