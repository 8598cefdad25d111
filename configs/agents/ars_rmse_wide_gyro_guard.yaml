# configs/agents/ars_rmse_wide_gyro.yaml with the NIS-jump guard in the search's rollouts
# (algo_kwargs.guard_nis_jump: 6.3, the shipped guard of `,nis_jump=6.3`; agents/ars.py).
# raukf-gym train --config configs/agents/ars_rmse_wide_gyro_guard.yaml --set max_minutes=60 --seeds 0 1 2 --workers 3
# The nineteenth pass of issue 11. Why: every learner so far was trained without the guard that
# evaluation then put on top, so the search priced its calm settings against large gyro-bias
# steps that the guard answers. On the 20 selection seeds the eight ars_rmse_wide_gyro runs with
# the guard are 0.3925 deg against 0.377 for the guard on the constant (results/validation_ars8):
# the learned part costs more on large_gyro_bias_step (2.19 against 1.96 deg) than it gains on
# the other ten scenarios. Here the rollouts carry the guard, so the search sees what its
# settings do under it. The validation during training (metrics.csv) and select score the
# models without the guard.
# The rule, fixed before this config trained (results/README.md, the nineteenth pass): the three
# final models with `,fallback_nis=10,nis_jump=6.3`, scored by `raukf-gym evaluate --suite
# configs/scenarios/validation.yaml --seeds 20` beside paper, the constant and the guarded
# constant; the fourth holdout (validation_holdout_4.yaml, 50 seeds per scenario) is run only if
# all four targets of summary.md pass there, and a test campaign on seeds from 4,500,000 only if
# all four pass on the holdout too.
name: ars_rmse_wide_gyro_guard
algo: ars
env_config: configs/scenarios/train_rmse_gain_cost_2_wide_gyro.yaml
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
  guard_nis_jump: 6.3         # the shipped NIS-jump guard (,nis_jump=6.3) on every candidate's actions in the rollouts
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
