# Augmented Random Search over a linear policy (agents/ars.py: every candidate of an update on the
# same episodes), in ppo_q_cost's env (train_best_constant_q_hold_cost.yaml: action 0 the best
# constant, the Q ceiling held during the start-up hold, action cost 0.5). The weights start at
# zero, so the untrained policy is the best constant exactly.
# raukf-gym train --config configs/agents/ars.yaml --seeds 0 1 2 --workers 2
# The thirteenth pass of issue 11. A first run (learning_rate 0.015, delta_std 0.03, no obs_warmup)
# was stopped at 1.28 M steps: its in-training validation ratio had risen to 1.25-1.62 x action 0.
# The rule, fixed before this config trained: the picks come from
# `raukf-gym select results/runs/ars --seeds 20 --workers 2`; if every pick is the untrained policy,
# nothing is kept and holdout 3 stays fresh; otherwise holdout 3 (validation_holdout_3.yaml, 50 seeds
# per scenario) decides: kept only if the picks' IQM suite mean is <= 0.85 x the best constant's
# and no scenario is more than 5 % worse than it (RMSE and fault-window maximum); only then a test
# campaign on seeds from 4,500,000.
name: ars
algo: ars
env_config: configs/scenarios/train_best_constant_q_hold_cost.yaml
n_envs: 128                   # 2 n_delta = 16 candidates x 8 common episodes per update
total_timesteps: 2048000      # env steps of 100 s over all slots: 80 updates of 128 episodes
max_minutes: 30.0
seed: 0
algo_kwargs:
  n_delta: 8
  n_top: 4                    # ARS V2-t: the update uses the 4 best of 8 directions
  learning_rate: 0.005        # decays linearly to 0 (lr_schedule); ~0.03 action units per update
  delta_std: 0.01             # perturbation per weight on normalised observations: ~0.06 action units over 39 inputs
  obs_warmup: true            # one rollout of action 0 fills VecNormalize's statistics before the first update
  policy_kwargs:
    with_bias: true
lr_schedule: linear
normalize_obs: true
normalize_reward: false       # ARS scales each step by the spread of the candidates' returns itself
clip_obs: 10.0
eval_every_steps: 256000
warm_start: zero_action       # zero weights: action 0 for every observation
eval_suite: configs/scenarios/validation.yaml
eval_seeds: 3
selection_tolerance: 0.03
checkpoint_every_steps: 1024000
torch_threads: 1
progress_bar: false
