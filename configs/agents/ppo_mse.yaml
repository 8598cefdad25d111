# PPO with the squared-error reward (raukf-gym train --config configs/agents/ppo_mse.yaml); the rest as ppo.yaml
name: ppo_mse
algo: ppo
env_config: configs/scenarios/train_mse.yaml   # train.yaml with reward kind relative_mse
n_envs: 64
total_timesteps: 6000000      # env steps of 100 s (decision intervals); max_minutes stops it first
max_minutes: 45.0
seed: 0
algo_kwargs:
  learning_rate: 0.0001
  n_steps: 128                # x 64 envs = 8192 samples per update
  batch_size: 2048
  n_epochs: 10
  gamma: 0.99                 # ~100 decisions = 10000 s of filter time
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.0        # start close to action 0 = the paper setting
lr_schedule: linear           # learning_rate decays linearly to 0 over total_timesteps
normalize_obs: true
normalize_reward: true
clip_obs: 10.0
eval_every_steps: 100000
eval_suite: configs/scenarios/validation.yaml   # checkpoint selection and learning curves (never the test suite)
eval_seeds: 3                 # validation seeds per scenario
selection_tolerance: 0.03     # best model: every validation scenario within 3 % of action 0, then the lowest suite mean
checkpoint_every_steps: 100000
torch_threads: 1
progress_bar: true
