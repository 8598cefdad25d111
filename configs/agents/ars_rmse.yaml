# configs/agents/ars.yaml with the reward in degrees and the larger action cost
# (train_rmse_gain_cost_2.yaml, ppo_rmse_cost's env: reward.kind rmse_gain, action cost 2.0): an
# episode's return is N (RMSE_ref - RMSE) / 1 deg, so episodes count by their error in degrees, as
# in the suite mean, and a 10 % gain on a calm 0.05-deg episode (0.75) does not pay for a
# 0.1-unit departure from action 0 held over the episode (3.2).
# raukf-gym train --config configs/agents/ars_rmse.yaml --seeds 0 1 2 --workers 3
# The thirteenth pass of issue 11, after ars.yaml's in-training validation (every seed 1.3-1.6 x
# action 0 at 512 k steps, losing on large_gyro_bias_step, while its training return rose above
# action 0's: gains on the calm episodes that count equally in episode_gain). The decision rule is
# ars.yaml's, fixed before this config trained.
name: ars_rmse
algo: ars
env_config: configs/scenarios/train_rmse_gain_cost_2.yaml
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
