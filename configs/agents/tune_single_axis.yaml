# tune.yaml (the best constant, raukf-gym tune: the same trials, episodes and seeds) in
# train_single_axis.yaml: the filter with the detector's single-axis isolation (the sixteenth pass
# of issue 11)
env_config: configs/scenarios/train_single_axis.yaml
n_trials: 120
episodes: 48
base_seed: 800000
seed: 0
n_jobs: 2
