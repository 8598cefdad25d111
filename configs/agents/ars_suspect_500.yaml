# configs/agents/ars.yaml in the filter whose process-fault detector locks itself out for 500 s
# instead of 1000 s after a suspected measurement fault (train_best_constant_q_hold_cost_suspect_500
# .yaml): there the best constant answers the 60-120 deg/h gyro-bias steps the shipped filter holds
# back (0.698 x itself over the validation suite, results/rise_time.md), and ars.yaml's final models
# lost 1-16 % on exactly those steps.
# raukf-gym train --config configs/agents/ars_suspect_500.yaml --seeds 0 1 2 --workers 3
# The rule, fixed before it trained (the thirteenth pass): picks from `select --seeds 20` in that
# filter, then the final models with and without `,fallback_nis=10` on the same 20 seeds; a
# configuration whose IQM is within 3 % of the constant on every scenario and at most 0.85 x over
# the suite goes to the third holdout in that filter (50 seeds per scenario: IQM at most 0.85 x,
# no scenario more than 5 % worse on RMSE and fault-window maximum); otherwise nothing is kept.
name: ars_suspect_500
algo: ars
env_config: configs/scenarios/train_best_constant_q_hold_cost_suspect_500.yaml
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
