# The paper scenario (Soken & Sakai, RAUKF) and its benchmark.
# Values marked "paper" are readable in the paper; "assumed" ones are documented choices
# (docs/algorithm.md section 7). Every key is validated on load: an unknown key or an
# out-of-range value stops the run with an error naming the key and the allowed range.

scenario:
  duration_s: 40000          # from the paper's plots
  dt_s: 1.0                  # assumed
  orbit:                     # assumed: circular sun-synchronous LEO
    altitude_km: 550.0
    inclination_deg: 97.6
    raan_deg: 0.0
    arg_latitude_deg: 0.0
    epoch: "2025-01-01T00:00:00"
  field:
    truth_model: igrf        # IGRF-14 (ppigrf's coefficients)
    filter_model: igrf       # 'dipole' = model mismatch on the filter side
    backend: numba           # compiled evaluator; 'ppigrf' evaluates with ppigrf itself (same to 1e-6 nT)
    max_degree: 13
  spacecraft:
    inertia_kg_m2: [0.055, 0.055, 0.017]   # paper
    initial_attitude: lvlh                 # assumed: nadir pointing at t = 0
    initial_rate_rad_s: [0.0, -0.0011, 0.0] # assumed: orbit rate about body y (see sim/scenario.py)
    gravity_gradient: true
    substeps: 1
  gyro:
    sigma_v_rad_s05: 3.162277660168379e-07    # assumed: sqrt(10) 1e-7 (Crassidis & Markley)
    sigma_u_rad_s15: 3.1622776601683795e-10   # assumed: sqrt(10) 1e-10
    initial_bias_deg_h: [0.1, 0.1, 0.1]       # assumed
  magnetometer:
    sigma_nT: 300.0                           # paper
    bias_nT: [1400.0, 190.0, 3700.0]          # paper digits, power of ten assumed
  initial_error:                              # paper
    roll_deg: 25.0
    pitch_deg: 30.0
    yaw_deg: 25.0
  faults: []

filter:
  sigma_point_lambda: 1.0        # assumed (Crassidis & Markley's USQUE): W0 = 0.1, Wi = 0.05
  measurement_sigma_nT: 300.0
  initial_covariance:            # assumed, sized to the initial errors
    attitude_deg: 30.0
    gyro_bias_deg_h: 1.0
    mag_bias_nT: 5000.0
  initial_q:                     # paper digits read in degree units (spec section 5)
    q_q_rad2: 3.0461741978670857e-07        # 1e-3 deg^2
    q_qgb_rad2_s: -4.5692612968006284e-11   # -1.5e-7 deg^2/s
    q_gb_rad2_s2: 3.0461741978670857e-14    # 1e-10 (deg/s)^2
    q_mb_nT2: 1.0
  q_floor:                       # assumed: floors of the adapted diagonal Q
    q_q_rad2: 1.0e-16
    q_gb_rad2_s2: 1.0e-22
    q_mb_nT2: 1.0e-06
  gamma: 0.01                    # not readable; spec default (0.1 is too noisy)
  q_max_ratio: null              # beyond the paper: ceiling of the adapted Q's diagonal, x Q0 (null: none)
  alpha: 0.01                    # not readable; chi2(3) threshold 11.34
  mu: 15                         # not readable; spec default
  mu_max: 64
  oracle_q_mb_nT2: 1.0e-06
  process_fault:                 # beyond the paper: fault isolation and the process-fault response
    threshold: 25.0              # (raukf_pf; raukf_gym/filter/process_fault.py, docs/algorithm.md
    bump_gain: 2.0               # section 10). Every filter runs the detector; only raukf_pf bumps P.
    attitude_bump_gain: 3.0      # Chosen on seeds 200-247 and 300-311 (paper scenario with healthy
    bump_cap_deg_h: 60.0         # data, gyro-bias steps of 5-60 deg/h on each axis, magnetometer
    refractory_s: 1000.0         # scale, drift, stuck and bias faults), never on the benchmark's
    horizons_s: [30.0, 100.0, 300.0]   # seeds 0-20
    detect_from_horizon: 1
    min_rise_s: 20.0
    suspect_lockout_s: 1000.0
    arm_fraction: 0.25
    lockout_s: 300.0
    lock_sigma: 4.0
    noise_horizon_s: 1000.0
    start_s: 4000.0
    eps: 0.1

benchmark:
  seeds: 20
  base_seed: 1
  display_seed: 0
  variants: [ukf, aukf, rukf, raukf, oracle, raukf_pf]
  scenarios:
    nominal:
      faults: []
    fault:                       # paper: +20000 nT on the x magnetometer, 30000-30200 s
      faults:
        - {kind: mag_bias_step, axis: x, t_start_s: 30000.0, duration_s: 200.0, size: 20000.0}
    # robustness (beyond the paper): the same seeds under faults and noise the paper does not test
    gyro_step_1: &gyro_step
      group: robustness
      label: gyro-bias step 1 deg/h at 20000 s (axis x, y, z by seed)
      faults: [{kind: gyro_bias_step, axis: x, t_start_s: 20000.0, duration_s: 20000.0, size: 1.0}]
      fault_axis_per_seed: true
      metrics: {steady_state_s: [20000.0, 40000.0], fault_window_s: [20000.0, 40000.0], false_alarm_window_s: [10000.0, 20000.0]}
    gyro_step_5:
      <<: *gyro_step
      label: gyro-bias step 5 deg/h at 20000 s (axis x, y, z by seed)
      faults: [{kind: gyro_bias_step, axis: x, t_start_s: 20000.0, duration_s: 20000.0, size: 5.0}]
    gyro_step_20:
      <<: *gyro_step
      label: gyro-bias step 20 deg/h at 20000 s (axis x, y, z by seed)
      faults: [{kind: gyro_bias_step, axis: x, t_start_s: 20000.0, duration_s: 20000.0, size: 20.0}]
    gyro_step_60:
      <<: *gyro_step
      label: gyro-bias step 60 deg/h at 20000 s (axis x, y, z by seed)
      faults: [{kind: gyro_bias_step, axis: x, t_start_s: 20000.0, duration_s: 20000.0, size: 60.0}]
    r_mismatch_150: {group: robustness, label: "true magnetometer noise 150 nT, filter R for 300 nT", mag_sigma_nT: 150.0}
    r_mismatch_600: {group: robustness, label: "true magnetometer noise 600 nT, filter R for 300 nT", mag_sigma_nT: 600.0}
    r_mismatch_900: {group: robustness, label: "true magnetometer noise 900 nT, filter R for 300 nT", mag_sigma_nT: 900.0}
    mag_bias_300:
      group: robustness
      label: magnetometer bias step 300 nT (1 sigma) for 2000 s at 20000 s (axis x, y, z by seed)
      faults: [{kind: mag_bias_step, axis: x, t_start_s: 20000.0, duration_s: 2000.0, size: 300.0}]
      fault_axis_per_seed: true
      metrics: {steady_state_s: [20000.0, 40000.0], fault_window_s: [20000.0, 23500.0], false_alarm_window_s: [10000.0, 20000.0]}
    mag_scale:
      group: robustness
      label: magnetometer scale fault +30 % for 1000 s at 30000 s (axis x, y, z by seed)
      faults: [{kind: mag_scale, axis: x, t_start_s: 30000.0, duration_s: 1000.0, size: 0.3}]
      fault_axis_per_seed: true
      metrics: {steady_state_s: [30000.0, 40000.0], fault_window_s: [30000.0, 32500.0], false_alarm_window_s: [10000.0, 30000.0]}
  metrics:
    steady_state_s: [10000.0, 30000.0]
    fault_window_s: [30000.0, 31500.0]
    q_median_last_s: 10000.0
    reconvergence_deg: 0.1
    reconvergence_hold_s: 100.0
    false_alarm_window_s: [10000.0, 30000.0]
  out_dir: null                # null: a new runs/benchmark__<time> (--out DIR names one)
