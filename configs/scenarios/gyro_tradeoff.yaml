# Gyro-bias steps against healthy data (benchmarks/gyro_step_tradeoff.py): what any setting that
# beats the paper on healthy data costs when the gyro bias steps. Format: configs/README.md.
env_config: configs/scenarios/train.yaml
seeds: 10
base_seed: 1000000
scenarios:
  - name: train_like_nominal
    duration_s: 20000.0
    randomize: {faults: {probability: 0.0}}
    nominal: true
  - name: train_gyro_bias_step              # the training distribution's gyro-bias steps (1-20 deg/h)
    duration_s: 20000.0
    randomize: {faults: {probability: 1.0, kinds: [gyro_bias_step]}}
  - name: large_gyro_bias_step              # as in test.yaml (20-60 deg/h)
    duration_s: 20000.0
    randomize: {faults: {probability: 1.0, kinds: [gyro_bias_step], duration_s: [2000.0, 8000.0], gyro_bias_step_deg_h: [20.0, 60.0]}}
