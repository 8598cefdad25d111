# configs/agents/ars_rmse.yaml on the training distribution with gyro-bias steps up to 120 deg/h
# (train_rmse_gain_cost_2_wide_gyro.yaml; only the gyro-step range differs from ars_rmse's env).
# raukf-gym train --config configs/agents/ars_rmse_wide_gyro.yaml --seeds 0 1 2 --workers 3
# The fourteenth pass of issue 11. Why: ars_rmse's and ars's final models lose on
# large_gyro_bias_step (60-120 deg/h, up to 2x the largest trained step), the scenario that holds
# about two thirds of the best constant's suite sum, and that is where the headroom is (a switch at
# the true onset reaches 0.44 x there, results/detection_triggered.md); the reward in degrees makes
# those episodes count as they count in the suite mean. PPO on this distribution
# (runs/ppo_wide_gyro_shipped) was not kept; this is the paired-candidate learner on it.
# The rule, fixed before this config trained: (a) the picks of
# `raukf-gym select results/runs/ars_rmse_wide_gyro --seeds 20 --workers 2`; (b) the three final
# models with `,fallback_nis=10` (action 0 while the slow NIS is above 10 x healthy, the thirteenth
# pass's remedy for the slow acquisitions), scored on the same 20 selection seeds by
# `raukf-gym evaluate --suite configs/scenarios/validation.yaml --seeds 20`. Holdout 3
# (validation_holdout_3.yaml, 50 seeds per scenario) is run only for a candidate that is not the
# untrained policy and, for (b), whose IQM suite mean is <= 0.85 x the best constant's with no
# scenario more than 5 % worse (RMSE and fault-window maximum) on those seeds; it is kept only if it
# meets the same targets on holdout 3; only then a test campaign on seeds from 4,500,000.
name: ars_rmse_wide_gyro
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
