# validation.yaml (the validation suite's scenarios and seeds) in train_flatline.yaml's env: the filter
# with the flat-line check. The suite on whose seeds runs/ars_rmse_wide_gyro_flatline is validated
# during training and selected, and on whose first 20 seeds the twenty-first pass of issue 11
# scores its candidates (results/README.md). Part of the validation suite.
env_config: configs/scenarios/train_flatline.yaml
seeds: 10
base_seed: 1500000
scenario_seed_stride: 1000                  # scenario k: seeds 1500000 + 1000 k + i, its own draws (with shared draws one draw,
                                            # seed 1500003, held 85 % of the best constant's suite sum: results/suite_headroom.md)
scenarios:
  - name: paper_nominal
    duration_s: 40000.0
    randomize: null                         # the paper scenario (configs/paper.yaml)
    rmse_window_s: [10000.0, 30000.0]
    nominal: true
  - name: paper_fault
    duration_s: 40000.0
    randomize: null
    faults:
      - {kind: mag_bias_step, axis: x, t_start_s: 30000.0, duration_s: 200.0, size: 20000.0}
    rmse_window_s: [10000.0, 30000.0]
  - name: train_like_nominal                # the training distribution without faults
    duration_s: 20000.0
    randomize: {faults: {probability: 0.0}}
    nominal: true
  - name: r_mismatch                        # true magnetometer noise 2-3x the filter's nominal 300 nT, no fault
    duration_s: 20000.0
    randomize: {mag_sigma_nT: [600.0, 900.0], faults: {probability: 0.0}}
    nominal: true
  - name: gyro_bias_step                    # trained sizes (1-60 deg/h), trained durations
    duration_s: 20000.0
    randomize: {faults: {probability: 1.0, kinds: [gyro_bias_step]}}
  - name: gyro_bias_ramp                    # trained rates (1-60 deg/h per hour)
    duration_s: 20000.0
    randomize: {faults: {probability: 1.0, kinds: [gyro_bias_ramp]}}
  - name: mag_scale_fault                   # trained sizes (scale factor error 5-50 %)
    duration_s: 20000.0
    randomize: {faults: {probability: 1.0, kinds: [mag_scale]}}
  - name: unseen_dropout_and_zero           # fault types never trained on
    duration_s: 20000.0
    randomize: {faults: {probability: 1.0, kinds: [mag_dropout, mag_zero], duration_s: [100.0, 600.0]}}
  - name: large_gyro_bias_step              # 1-2x the largest trained gyro-bias step
    duration_s: 20000.0
    randomize: {faults: {probability: 1.0, kinds: [gyro_bias_step], gyro_bias_step_deg_h: [60.0, 120.0]}}
  - name: large_bias_step                   # 2-3x the largest trained magnetometer-bias step
    duration_s: 20000.0
    randomize: {faults: {probability: 1.0, kinds: [mag_bias_step], bias_step_nT: [60000.0, 90000.0]}}
  - name: long_horizon                      # 4x the trained horizon, training distribution
    duration_s: 80000.0
    randomize: {faults: {start_fraction: [0.5, 0.9]}}
    rmse_window_s: [10000.0, 80000.0]
