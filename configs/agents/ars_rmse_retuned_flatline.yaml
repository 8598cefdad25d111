# configs/agents/ars_rmse_wide_gyro_flatline.yaml with action 0 centred on the re-tuned constant
# (train_rmse_gain_cost_2_retuned_flatline.yaml), validated and selected on validation_flatline.yaml.
# raukf-gym train --config configs/agents/ars_rmse_retuned_flatline.yaml --seeds 0 1 2 --workers 3
# The twenty-second pass of issue 11: the learned filter of a pair whose second filter is the
# guarded shipped constant; the rule is in results/README.md.
name: ars_rmse_retuned_flatline
algo: ars
env_config: configs/scenarios/train_rmse_gain_cost_2_retuned_flatline.yaml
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
eval_suite: configs/scenarios/validation_flatline.yaml
eval_seeds: 3
selection_tolerance: 0.03
checkpoint_every_steps: 1024000
torch_threads: 1
progress_bar: false
