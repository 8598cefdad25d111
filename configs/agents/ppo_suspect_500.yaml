# ppo_dt25.yaml (PPO, a decision every 25 s, action 0 the best constant, action cost 2.0, 2 M steps)
# in the filter whose suspect lockout is 500 s (train_dt25_suspect_500_cost_2.yaml). There the
# process-fault detector answers more of the 60-120 deg/h gyro-bias steps itself, and a constant
# tuned per scenario in hindsight reaches 0.705 x the best constant (results/hindsight_bound.md).
# Its in-training validation and `raukf-gym select` run in the run's own env. The twelfth pass of
# issue 11 (results/README.md).
# raukf-gym train --config configs/agents/ppo_suspect_500.yaml --seeds 0 1 2 --workers 3
name: ppo_suspect_500
algo: ppo
env_config: configs/scenarios/train_dt25_suspect_500_cost_2.yaml
n_envs: 64
total_timesteps: 2000000      # env steps of 25 s: 50,000,000 s of filter time (ppo_q_cost_2: 1 M steps, 100,000,000 s), twice its PPO updates; a step costs 0.55 x one of 100 s here
max_minutes: 30.0             # a safety stop; results/runs/ppo_q_cost_2 ran with --set max_minutes=60 on a machine 2.2x slower than usual (29 min per seed)
seed: 0
algo_kwargs:
  learning_rate: 0.0001
  n_steps: 128                # x 64 envs = 8192 samples per update
  batch_size: 2048
  n_epochs: 10
  gamma: 0.9975               # 0.99 ** (1/4): ~400 decisions = 10000 s of filter time, ppo_q_cost_2's horizon in seconds
  gae_lambda: 0.9873          # 0.95 ** (1/4), the same in seconds
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.5        # exploration std 0.22 in action units around the warm start
lr_schedule: linear           # learning_rate decays linearly to 0 over total_timesteps
normalize_obs: true
normalize_reward: true
clip_obs: 10.0
eval_every_steps: 400000
warm_start: zero_action       # the untrained policy outputs exactly action 0
eval_suite: configs/scenarios/validation.yaml   # checkpoint selection and learning curves (never the test suite)
eval_seeds: 3                 # validation seeds per scenario
selection_tolerance: 0.03     # best model: every validation scenario within 3 % of action 0, then the lowest suite mean
checkpoint_every_steps: 400000
torch_threads: 1
progress_bar: true
