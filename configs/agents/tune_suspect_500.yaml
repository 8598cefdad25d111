# tune.yaml (the best constant, raukf-gym tune: the same trials, episodes and seeds) in
# train_suspect_500.yaml: the filter whose suspect lockout is 500 s (the twelfth pass of issue 11)
env_config: configs/scenarios/train_suspect_500.yaml
n_trials: 120
episodes: 48
base_seed: 800000
seed: 0
n_jobs: 2
