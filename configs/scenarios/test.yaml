# Held-out test suite (format: configs/README.md). Every policy runs every scenario on the same
# seeds (paired). The paper scenarios are fixed; the others draw per seed from a distribution
# with faults, sizes or horizons that the training distribution (train.yaml) never produces.
env_config: configs/scenarios/train.yaml   # action ranges, decision interval and filter of training
seeds: 10
base_seed: 1000000                          # training seeds come from np_random streams of 0..N-1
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
  - name: train_like_nominal                # the training distribution without faults, held-out seeds
    duration_s: 20000.0
    randomize: {faults: {probability: 0.0}}
    nominal: true
  - name: unseen_scale_factor               # fault type never trained on
    duration_s: 20000.0
    randomize: {faults: {probability: 1.0, kinds: [mag_scale], duration_s: [200.0, 1000.0]}}
  - name: unseen_dropout_and_zero           # fault types never trained on
    duration_s: 20000.0
    randomize: {faults: {probability: 1.0, kinds: [mag_dropout, mag_zero], duration_s: [100.0, 600.0]}}
  - name: large_gyro_bias_step              # 1-3x the largest trained gyro-bias step, longer
    duration_s: 20000.0
    randomize: {faults: {probability: 1.0, kinds: [gyro_bias_step], duration_s: [2000.0, 8000.0], gyro_bias_step_deg_h: [20.0, 60.0]}}
  - name: large_bias_step                   # 2-3x the largest trained size
    duration_s: 20000.0
    randomize: {faults: {probability: 1.0, kinds: [mag_bias_step], bias_step_nT: [60000.0, 90000.0]}}
  - name: long_horizon                      # 4x the trained horizon, training distribution
    duration_s: 80000.0
    randomize: {faults: {start_fraction: [0.5, 0.9]}}
    rmse_window_s: [10000.0, 80000.0]
