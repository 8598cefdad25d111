# Issue 11 item 5's memory: ppo_q_cost_2.yaml (its env, budget, hyperparameters and selection) with
# sb3-contrib's RecurrentPPO, an LSTM of 64 cells before the actor's [64, 64] MLP. The critic has no
# LSTM (enable_critic_lstm: false), as ppo_q_cost_2's critic has no memory: the pair differs only in the
# actor's memory, and a critic LSTM cost 24 % more time per step here (results/README.md).
# raukf-gym train --config configs/agents/rppo_q_cost_2.yaml --seeds 0 1 2 --workers 3
name: rppo_q_cost_2
algo: recurrent_ppo
env_config: configs/scenarios/train_best_constant_q_hold_cost_2.yaml
n_envs: 64
total_timesteps: 1000000      # env steps of 100 s (decision intervals)
max_minutes: 30.0             # a safety stop; results/runs/rppo_q_cost_2 ran three seeds at once on two cores with --set max_minutes=60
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
    lstm_hidden_size: 64
    enable_critic_lstm: false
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
