# SAC on the RAUKF-v2 vector env (raukf-gym train --config configs/agents/sac.yaml)
name: sac_main
algo: sac
env_config: configs/scenarios/train.yaml
n_envs: 16
total_timesteps: 300000
max_minutes: 45.0
seed: 0
algo_kwargs:
  learning_rate: 0.0003
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs:
    net_arch: [64, 64]
normalize_obs: true
normalize_reward: true
clip_obs: 10.0
eval_every_steps: 50000
eval_suite: configs/scenarios/validation.yaml   # checkpoint selection and learning curves (never the test suite)
eval_seeds: 3                 # validation seeds per scenario
selection_tolerance: 0.03     # best model: every validation scenario within 3 % of action 0, then the lowest suite mean
checkpoint_every_steps: 50000
torch_threads: 1
progress_bar: true
