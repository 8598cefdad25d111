# PPO as ppo_q_cost_2.yaml (action 0 the shipped best constant, action cost 2.0) with the reward in
# degrees (train_rmse_gain_cost_2.yaml: rmse_gain, clip 200). The ninth pass of issue 11 (results/README.md).
# raukf-gym train --config configs/agents/ppo_rmse_cost.yaml --seeds 0 1 2 --workers 3
name: ppo_rmse_cost
algo: ppo
env_config: configs/scenarios/train_rmse_gain_cost_2.yaml
n_envs: 64
total_timesteps: 1000000      # env steps of 100 s (decision intervals): 9-10 min per run here with two runs side by side (see results/README.md)
max_minutes: 30.0             # a safety stop; results/runs/ppo_q_cost_2 ran with --set max_minutes=60 on a machine 2.2x slower than usual (29 min per seed)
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
    log_std_init: -1.5        # exploration std 0.22 in action units around the warm start
lr_schedule: linear           # learning_rate decays linearly to 0 over total_timesteps
normalize_obs: true
normalize_reward: true
clip_obs: 10.0
eval_every_steps: 200000
warm_start: zero_action       # the untrained policy outputs exactly action 0
eval_suite: configs/scenarios/validation.yaml   # checkpoint selection and learning curves (never the test suite)
eval_seeds: 3                 # validation seeds per scenario
selection_tolerance: 0.03     # best model: every validation scenario within 3 % of action 0, then the lowest suite mean
checkpoint_every_steps: 200000
torch_threads: 1
progress_bar: true
