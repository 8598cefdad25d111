"""The Gymnasium env, the vector env and the SB3 adapter."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from tiny import N_ACT, N_OBS

import raukf_gym  # noqa: F401  (registers the envs)
from raukf_gym.benchmark import run_benchmark
from raukf_gym.config import load_config
from raukf_gym.envs.config import EnvConfig
from raukf_gym.envs.raukf_env import RAUKFEnv
from raukf_gym.envs.vector_env import RAUKFVectorEnv
from raukf_gym.metrics import episode_metrics
from raukf_gym.validation import ConfigError

SHORT = dict(episode_duration_s=600.0, decision_interval_s=50.0, startup_hold_s=0.0)  # 12 env steps per episode, actions from the first


@pytest.mark.parametrize("env_id", ["raukf_gym/RAUKF-v2", "raukf_gym/RAUKFPaper-v2"])
def test_gymnasium_and_sb3_checkers_pass_without_warnings(env_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(env_id)
        check_env(env.unwrapped)
        sb3_check_env(env, warn=True)
        env_rgb = gym.make(env_id, render_mode="rgb_array")
        check_env(env_rgb.unwrapped)


def test_make_without_prior_import():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('raukf_gym:RAUKF-v2')\n"
        "obs, info = env.reset(seed=0)\n"
        "print(env.unwrapped.core.max_steps, obs.shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["200", f"({N_OBS},)"]


def _episode_length(env, action) -> tuple[int, float]:
    """Env steps until the episode ends, and the simulated time [s] it ended at."""
    env.reset(seed=0)
    for k in range(1, 100000):
        _, _, term, trunc, info = env.step(action)
        if term or trunc:
            return k, info["t_s"]
    raise AssertionError("no end")


@pytest.mark.parametrize(
    "kwargs, steps, t_end",
    [
        ({"decision_interval_s": 50.0}, 400, 20000.0),  # stopped at 10000 s
        ({"episode_duration_s": 6000.0, "decision_interval_s": 20.0}, 300, 6000.0),  # stopped at 200 steps
        ({"episode_duration_s": 40000.0}, 400, 40000.0),  # stopped at 20000 s
    ],
)
def test_the_env_config_decides_the_episode_length(kwargs, steps, t_end):
    """gym.make and make_vec run the whole episode of the env's own config (issue: both stopped at
    the registered default's 200 steps / 20000 s)."""
    env = gym.make("raukf_gym/RAUKF-v2", **kwargs)
    assert _episode_length(env, np.zeros(N_ACT, np.float32)) == (steps, t_end)
    venv = gym.make_vec("raukf_gym/RAUKF-v2", num_envs=2, vectorization_mode="vector_entry_point", **kwargs)
    venv.reset(seed=0)
    for k in range(1, steps + 1):
        _, _, term, trunc, info = venv.step(np.zeros((2, N_ACT), np.float32))
        assert (term | trunc).all() == (k == steps), k
    assert np.all(info["final_info"]["t_s"] == t_end)


def test_paper_env_runs_its_40000_s():
    env = gym.make("raukf_gym/RAUKFPaper-v2", decision_interval_s=4000.0)
    assert _episode_length(env, np.zeros(N_ACT, np.float32)) == (10, 40000.0)


def test_a_decision_interval_that_does_not_divide_the_episode_is_rejected():
    with pytest.raises(ConfigError, match=r"env.decision_interval_s = 7 must divide episode_duration_s = 20000"):
        gym.make("raukf_gym/RAUKF-v2", decision_interval_s=7.0)


def test_a_time_limit_from_make_still_applies():
    env = gym.make("raukf_gym/RAUKF-v2", decision_interval_s=2000.0, max_episode_steps=3)
    assert _episode_length(env, np.zeros(N_ACT, np.float32))[0] == 3


@pytest.mark.parametrize("shape", [(4,), (N_ACT, 4), (4, N_ACT, 1), (4 * N_ACT, 1), (1, 4 * N_ACT)])
def test_vector_env_rejects_wrong_shape_actions(shape):
    """A (2, 4) array for 4 envs used to be reshaped row-major: envs 0-1 got env 0's entries."""
    venv = RAUKFVectorEnv(num_envs=4, **SHORT)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=rf"expected \(num_envs, action_dim\) = \(4, {N_ACT}\)"):
        venv.step(np.zeros(shape, np.float32))


def _rollout(env, seed, n_steps, action_fn):
    out = []
    obs, _ = env.reset(seed=seed)
    out.append(obs)
    for k in range(n_steps):
        obs, r, term, trunc, info = env.step(action_fn(k))
        out.append((obs, r, term, trunc, info["attitude_error_deg"], info["gamma"]))
        if term or trunc:
            obs, _ = env.reset()
            out.append(obs)
    return out


def test_same_seed_same_episode_and_different_seed_differs():
    env = gym.make("raukf_gym/RAUKF-v2", **SHORT)
    act = lambda k: np.array([np.sin(k), np.cos(k), np.sin(2 * k), 0.3, -0.2, 0.5 * np.cos(3 * k)], np.float32)  # noqa: E731
    a = _rollout(env, 7, 15, act)
    b = _rollout(env, 7, 15, act)
    c = _rollout(env, 8, 15, act)
    for x, y in zip(a, b):
        for u, v in zip(x if isinstance(x, tuple) else (x,), y if isinstance(y, tuple) else (y,)):
            np.testing.assert_array_equal(u, v)
    assert not np.array_equal(a[0], c[0]) or not np.array_equal(a[1][0], c[1][0])


@pytest.mark.parametrize("fault", [False, True])
def test_paper_policy_on_paper_env_reproduces_the_benchmark_exactly(fault):
    cfg = load_config(None, ["benchmark.seeds=1", "benchmark.base_seed=3", "benchmark.variants=[raukf]"])
    res = run_benchmark(cfg, progress=False)
    scen = res.scenarios["fault" if fault else "nominal"]
    env = gym.make("raukf_gym/RAUKFPaper-v2", fault=fault, record=True)
    env.reset(seed=3)
    done, rewards = False, []
    while not done:
        _, r, term, trunc, _ = env.step(np.zeros(N_ACT, np.float32))
        rewards.append(r)
        done = term or trunc
    assert len(rewards) == 400 and trunc
    assert all(r == 0.0 for r in rewards)  # the learner is the reference filter
    core = env.unwrapped.core
    rec = env.unwrapped.episode_records()
    m = episode_metrics(
        rec[None], scen.t_s, cfg.benchmark.metrics, scen.fault_windows, core.bf.counters[:1], core.bf.diverged[:1], pf_start_s=cfg.filter.process_fault.start_s
    )
    for key, ref in scen.per_seed["raukf"].items():
        np.testing.assert_array_equal(m[key], ref, err_msg=key)


def test_vector_env_equals_single_envs_through_autoreset():
    n, seed, steps = 3, 40, 30  # 12-step episodes: two autoresets per sub-env
    venv = gym.make_vec("raukf_gym/RAUKF-v2", num_envs=n, vectorization_mode="vector_entry_point", **SHORT)
    assert isinstance(venv.unwrapped, RAUKFVectorEnv)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    singles = [gym.make("raukf_gym/RAUKF-v2", **SHORT) for _ in range(n)]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.3, 1.3, (steps, n, N_ACT)).astype(np.float32)
    vobs, _ = venv.reset(seed=seed)
    sobs = [e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(vobs, np.stack(sobs))
    for k in range(steps):
        vobs, vr, vterm, vtrunc, vinfo = venv.step(actions[k])
        for i, e in enumerate(singles):
            o, r, term, trunc, info = e.step(actions[k, i])
            assert (r, term, trunc) == (vr[i], vterm[i], vtrunc[i])
            for key in ("attitude_error_deg", "gamma", "chi2_threshold", "q_diag", "mag_bias_error_nT"):
                src = vinfo["final_info"] if (term or trunc) else vinfo
                np.testing.assert_array_equal(src[key][i], info[key], err_msg=key)
            if term or trunc:
                np.testing.assert_array_equal(vinfo["final_obs"][i], o)
                o, _ = e.reset()
            np.testing.assert_array_equal(vobs[i], o)
    assert k == steps - 1


def test_stacked_observation_is_the_last_frames_of_the_single_env_newest_first():
    """obs_stack = 3 on the vector env through autoresets: frame j is the plain env's observation
    of j intervals ago within the same episode; a new episode repeats its first observation."""
    n, seed, steps, stack = 2, 70, 16, 3  # 12-step episodes: one autoreset per sub-env
    venv = gym.make_vec("raukf_gym/RAUKF-v2", num_envs=n, vectorization_mode="vector_entry_point", obs_stack=stack, **SHORT)
    assert venv.single_observation_space.shape == (stack * N_OBS,)
    np.testing.assert_array_equal(venv.single_observation_space.low[N_OBS : 2 * N_OBS], venv.single_observation_space.low[:N_OBS])
    singles = [gym.make("raukf_gym/RAUKF-v2", **SHORT) for _ in range(n)]
    actions = np.random.default_rng(1).uniform(-1, 1, (steps, n, N_ACT)).astype(np.float32)

    def expected(history):  # newest first, the episode's first observation repeated
        frames = history[::-1][:stack]
        return np.concatenate(frames + [frames[-1]] * (stack - len(frames)))

    vobs, _ = venv.reset(seed=seed)
    hist = [[e.reset(seed=seed + i)[0]] for i, e in enumerate(singles)]
    for i in range(n):
        np.testing.assert_array_equal(vobs[i], np.tile(hist[i][0], stack))
    resets = 0
    for k in range(steps):
        vobs, _, vterm, vtrunc, vinfo = venv.step(actions[k])
        for i, e in enumerate(singles):
            o, _, term, trunc, _ = e.step(actions[k, i])
            hist[i].append(o)
            if term or trunc:
                np.testing.assert_array_equal(vinfo["final_obs"][i], expected(hist[i]))
                hist[i] = [e.reset()[0]]
                resets += 1
            np.testing.assert_array_equal(vobs[i], expected(hist[i]), err_msg=f"step {k}, env {i}")
    assert resets == n


def test_actions_are_clipped_and_nan_raises():
    env = gym.make("raukf_gym/RAUKF-v2", **SHORT)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([5.0, -7.0, 0.0, 0.0, 0.0, 0.0], np.float32))
    assert info["gamma"] == pytest.approx(1.0) and info["chi2_threshold"] == pytest.approx(1.0) and not info["pf_on"]
    _, _, _, _, info = env.step(np.zeros(N_ACT, np.float32))
    assert info["gamma"] == 0.01 and info["chi2_threshold"] == load_config().filter.chi2_threshold and not info["pf_on"]
    _, _, _, _, info = env.step(np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0], np.float32))
    assert info["pf_on"]  # pf_threshold action > 0: the process-fault response on (clipped to 1)
    with pytest.raises(ValueError, match=r"action\[1\] \(chi2_threshold\) = nan"):
        env.step(np.array([0.0, np.nan, 0.0, 0.0, 0.0, 0.0], np.float32))
    with pytest.raises(ValueError, match=r"action\[0\] \(gamma\) = inf"):
        env.step(np.array([np.inf, 0.0, 0.0, 0.0, 0.0, 0.0], np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(N_ACT + 1, np.float32))
    venv = RAUKFVectorEnv(num_envs=2, **SHORT)
    venv.reset(seed=0)
    bad = np.zeros((2, N_ACT))
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match=r"action\[env 1, 0\]"):
        venv.step(bad)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"decision_interval_s": 0.5}, ["env.decision_interval_s", "1 <= decision_interval_s"]),
        ({"decision_interval_s": 700.0, "episode_duration_s": 600.0}, ["env.decision_interval_s", "episode_duration_s"]),
        ({"bogus": 1}, ["env.bogus", "unknown key"]),
        ({"obs_stack": 0}, ["env.obs_stack", "1 <= obs_stack <= 16"]),
        ({"reward": {"kind": "mse"}}, ["env.reward.kind", "relative_log"]),
        ({"action": {"gamma": {"lo": 0.1, "hi": 1.0}}}, ["env.action.gamma", "0.01", "out of range"]),
        ({"action": {"mu": {"learn": True, "hi": 100.0}}}, ["env.action.mu.hi", "mu_max"]),
        ({"randomize": {"mag_sigma_nT": [500.0, 100.0]}}, ["env.randomize.mag_sigma_nT", "lo <= hi"]),
        ({"randomize": {"faults": {"kinds": ["mag_melt"]}}}, ["env.randomize.faults.kinds[0]", "mag_bias_step"]),
    ],
)
def test_bad_env_configs_name_the_key(kwargs, words):
    with pytest.raises(ConfigError) as exc:
        gym.make("raukf_gym/RAUKF-v2", **kwargs)
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))


def test_reward_bounded_and_divergence_terminates_with_penalty():
    env = RAUKFEnv(**SHORT)
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(5):
        _, r, term, _, _ = env.step(rng.uniform(-1, 1, N_ACT).astype(np.float32))
        assert np.isfinite(r) and abs(r) <= env.cfg.reward.clip_value
    env.core.bf.P[0] = -np.eye(9)  # force a numerical failure of the learner only
    obs, r, term, trunc, info = env.step(np.zeros(N_ACT, np.float32))
    assert term and not trunc and info["diverged"]
    # episode_gain: -clip for this interval and every scored interval left (12 steps, scored from step 3)
    assert env.cfg.reward.kind == "episode_gain" and r == -50.0 * (9 - 2)
    env = RAUKFEnv(reward={"kind": "relative_log"}, **SHORT)
    env.reset(seed=1)
    env.core.bf.P[0] = -np.eye(9)
    obs, r, term, trunc, info = env.step(np.zeros(N_ACT, np.float32))
    assert term and r == env.cfg.reward.divergence_penalty
    assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(N_ACT, np.float32))


def test_harm_weight_scales_only_losses_to_the_paper_policy():
    rng = np.random.default_rng(4)
    sequences = [rng.uniform(-1, 1, (6, N_ACT)), np.full((6, N_ACT), -0.5)]  # here: beats the paper, loses to it
    rewards = {}
    for w in (1.0, 4.0):
        env = RAUKFEnv(reward={"kind": "relative_log", "harm_weight": w, "clip": 100.0}, **SHORT)
        r = []
        for actions in sequences:
            env.reset(seed=4)
            r += [env.step(a.astype(np.float32))[1] for a in actions]
        rewards[w] = np.array(r)
    r1, r4 = rewards[1.0], rewards[4.0]
    assert (r1 < 0).any() and (r1 > 0).any()  # the check covers both signs
    np.testing.assert_allclose(r4, np.where(r1 < 0, 4.0 * r1, r1), rtol=1e-12)
    with pytest.raises(ConfigError, match="harm_weight"):
        RAUKFEnv(reward={"harm_weight": 0.5}, **SHORT)


def test_startup_hold_runs_the_paper_settings_until_it_ends():
    env = RAUKFEnv(**{**SHORT, "startup_hold_s": 150.0})  # 50-s decisions: the first three are held
    env.reset(seed=5)
    for k in range(5):
        _, r, _, _, info = env.step(np.array([1.0, -1.0, 1.0, 0.0, 0.0, 0.0], np.float32))
        held = k < 3
        assert (info["gamma"] == 0.01) == held and (info["chi2_threshold"] == pytest.approx(11.3449, abs=1e-4)) == held
        assert info["pf_on"] != held  # the process-fault response stays off while held
        if held:
            assert r == 0.0  # the learner is the paper filter on the same trajectory
    assert info["gamma"] == pytest.approx(1.0) and info["chi2_threshold"] == pytest.approx(1.0)
    # the Q ceiling is not held: in force from the first decision, alongside the held paper settings
    from raukf_gym.envs.layout import OBS_TABLE

    names = [e.name for e in OBS_TABLE]
    env.reset(seed=5)
    obs, r, _, _, info = env.step(np.array([1.0, -1.0, 1.0, 0.0, 0.0, 1.0], np.float32))
    assert info["gamma"] == 0.01 and env.core.bf.q_max_ratio[0] == pytest.approx(0.25) and np.isinf(env.core.bf.q_max_ratio[1])
    assert obs[names.index("q_max_ratio")] == pytest.approx(1.0)
    assert np.all(info["q_diag"] <= 0.25 * np.diag(env.cfg.filter.initial_q.matrix()) * (1 + 1e-15))


def test_hold_value_center_holds_the_q_ceiling_at_action_zeros_value():
    """hold_value: center keeps action 0's value in force during the start-up hold (the Q ceiling of
    train_best_constant_q_hold.yaml), then the action's; hold_value: paper (the default) the paper's."""
    from raukf_gym.envs.config import ActionConfig, ActionParam

    ceiling = ActionParam(True, 0.25, 10000.0, True, 7.0, False, True, "center")
    env = RAUKFEnv(**{**SHORT, "startup_hold_s": 150.0}, action=dataclasses_replace(ActionConfig(), q_max_ratio=ceiling))
    env.reset(seed=5)
    for k in range(5):
        _, r, _, _, info = env.step(np.array([1.0, -1.0, 1.0, 0.0, 0.0, 1.0], np.float32))
        assert env.core.bf.q_max_ratio[0] == pytest.approx(7.0 if k < 3 else 10000.0)
        assert np.isinf(env.core.bf.q_max_ratio[1])  # the paper reference: no ceiling
    env = RAUKFEnv(**{**SHORT, "startup_hold_s": 150.0}, action=dataclasses_replace(ActionConfig(), q_max_ratio=dataclasses_replace(ceiling, hold_value="paper")))
    env.reset(seed=5)
    env.step(np.array([1.0, -1.0, 1.0, 0.0, 0.0, 1.0], np.float32))
    assert np.isinf(env.core.bf.q_max_ratio[0])  # held at the paper's: none
    with pytest.raises(ConfigError, match="hold_value"):
        RAUKFEnv(action={"q_max_ratio": {"hold_value": "action"}}, **SHORT)


def test_log_error_reward_runs_without_reference():
    env = RAUKFEnv(reward={"kind": "log_error"}, **SHORT)
    env.reset(seed=2)
    assert env.core.bf.n == 1
    _, r, *_ = env.step(np.zeros(N_ACT, np.float32))
    assert np.isfinite(r)


def test_render_rgb_array():
    env = gym.make("raukf_gym/RAUKF-v2", render_mode="rgb_array", **SHORT)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(N_ACT, np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0


def test_observation_has_no_truth_and_stays_in_bounds():
    env = RAUKFEnv(**SHORT)
    obs, _ = env.reset(seed=5)
    assert env.observation_space.contains(obs)
    for _ in range(12):
        obs, _, term, trunc, _ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
    # the same measurements with another truth give the same observation: nothing of the truth leaks
    a = RAUKFEnv(**SHORT)
    a.reset(seed=5)
    b = RAUKFEnv(**SHORT)
    b.reset(seed=5)
    b.core.traj.q_BI_true[:] = a.core.traj.q_BI_true[:, ::-1]
    b.core.traj.gyro_bias_true_rad_s[:] = 0.0
    for _ in range(3):
        oa, *_ = a.step(np.zeros(N_ACT, np.float32))
        ob, *_ = b.step(np.zeros(N_ACT, np.float32))
        np.testing.assert_array_equal(oa, ob)


def test_options_variant_and_fault():
    env = gym.make("raukf_gym/RAUKFPaper-v2", episode_duration_s=40000.0)
    _, info = env.reset(seed=0, options={"fault": True})
    assert info["scenario"].faults and info["scenario"].faults[0].size == 20000.0
    _, info = env.reset(seed=0)
    assert not info["scenario"].faults
    env.reset(seed=0, options={"variant": "ukf"})
    assert not env.unwrapped.core.bf.q_adapt[0] and env.unwrapped.core.bf.q_adapt[1]
    with pytest.raises(ValueError, match="variant"):
        env.reset(seed=0, options={"variant": "ekf"})


def test_sb3_adapter_conventions():
    from raukf_gym.envs.sb3 import SB3VecEnvAdapter

    venv = SB3VecEnvAdapter(RAUKFVectorEnv(num_envs=2, **SHORT))
    venv.seed(11)
    obs = venv.reset()
    assert obs.shape == (2, N_OBS)
    single = RAUKFEnv(**SHORT)
    np.testing.assert_array_equal(obs[1], single.reset(seed=12)[0])
    for _ in range(12):
        obs, rew, dones, infos = venv.step(np.zeros((2, N_ACT), np.float32))
    assert dones.all() and rew.dtype == np.float32
    assert all("terminal_observation" in i and i["TimeLimit.truncated"] for i in infos)
    assert venv.get_attr("render_mode") == [None, None]


def test_ppo_trains_a_few_thousand_steps_on_the_vector_env(tmp_path):
    from stable_baselines3 import PPO

    from raukf_gym.envs.sb3 import SB3VecEnvAdapter

    venv = SB3VecEnvAdapter(RAUKFVectorEnv(num_envs=8, **SHORT))
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=256, n_epochs=2, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=3072)
    assert model.num_timesteps >= 3072
    model.save(tmp_path / "ppo")
    loaded = PPO.load(tmp_path / "ppo", device="cpu")
    obs = venv.reset()
    a1, _ = loaded.predict(obs, deterministic=True)
    a2, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a1, a2)


def test_env_config_defaults_are_consistent():
    cfg = EnvConfig()
    assert cfg.max_episode_steps == 200 and cfg.interval_steps == 100
    # no registered limit: each env's config sets its own length (200 and 400 steps by default)
    assert gym.spec("raukf_gym/RAUKF-v2").max_episode_steps is None
    assert gym.make("raukf_gym/RAUKFPaper-v2").unwrapped.core.max_steps == 400


def test_train_yaml_is_the_registered_default():
    import os

    from raukf_gym.envs.config import env_config_from

    path = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "scenarios", "train.yaml")
    assert env_config_from(path) == EnvConfig()


def test_train_mse_yaml_differs_from_train_yaml_only_in_the_reward():
    import dataclasses
    import os

    from raukf_gym.envs.config import env_config_from

    path = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "scenarios", "train_mse.yaml")
    cfg = env_config_from(path)
    assert cfg.reward.kind == "relative_mse"
    assert dataclasses.replace(cfg, reward=EnvConfig().reward) == EnvConfig()


def test_relative_mse_reward_is_zero_for_the_paper_action_and_bounded():
    env = RAUKFEnv(reward={"kind": "relative_mse", "clip": 50.0}, **SHORT)
    env.reset(seed=6)
    assert all(env.step(np.zeros(N_ACT, np.float32))[1] == 0.0 for _ in range(4))
    rng = np.random.default_rng(6)
    r = np.array([env.step(rng.uniform(-1, 1, N_ACT).astype(np.float32))[1] for _ in range(6)])
    assert np.all(np.isfinite(r)) and np.all(np.abs(r) <= 50.0) and np.any(r != 0.0)


def test_the_filter_is_not_told_the_true_noise():
    """RAUKF-v2: the true magnetometer noise is drawn from 150-900 nT (0.5-3x), the filter's R stays
    built for the nominal 300 nT; filter_knows_mag_sigma (a truth input) is off by default."""
    venv = RAUKFVectorEnv(num_envs=16, episode_duration_s=200.0)
    venv.reset(seed=0)
    sig = np.array([sc.magnetometer.sigma_nT for sc in venv.core.scenarios])
    assert np.all((sig >= 150.0) & (sig <= 900.0)) and sig.std() > 50.0
    np.testing.assert_array_equal(venv.core.bf.R, np.broadcast_to(np.eye(3) * 300.0**2, venv.core.bf.R.shape))
    assert not EnvConfig().filter_knows_mag_sigma
    told = RAUKFVectorEnv(num_envs=4, episode_duration_s=200.0, filter_knows_mag_sigma=True)
    told.reset(seed=0)
    np.testing.assert_allclose(told.core.bf.R[:4, 0, 0], [sc.magnetometer.sigma_nT**2 for sc in told.core.scenarios])


def test_elapsed_time_is_bounded_for_long_episodes():
    """The elapsed-time entry saturates at 10000 s: an 80000-s episode stays in the range of 20000-s training."""
    from raukf_gym.envs.core import OBS_SPEC

    j = [o[0] for o in OBS_SPEC].index("elapsed_time")
    env = RAUKFEnv(episode_duration_s=80000.0, decision_interval_s=10000.0, startup_hold_s=0.0)
    env.reset(seed=0)
    vals = [env.step(np.zeros(N_ACT, np.float32))[0][j] for _ in range(8)]
    assert vals[0] == pytest.approx(1.0) and np.all(np.array(vals) == vals[0])  # 10000 s and after: 1


def test_process_fault_entries_of_the_observation():
    from raukf_gym.envs.core import OBS_SPEC

    names = [o[0] for o in OBS_SPEC]
    env = RAUKFEnv(**SHORT)
    obs, _ = env.reset(seed=1)
    assert obs[names.index("pf_threshold")] == 0.0  # the paper filter: response off
    a = np.zeros(N_ACT, np.float32)
    a[env.cfg.action.learned().index("pf_threshold")] = 0.5
    obs, *_ = env.step(a)
    assert obs[names.index("pf_threshold")] == pytest.approx(0.5, abs=1e-6)
    for n in ("pf_z_30", "pf_z_100", "pf_z_300", "mag_residual_rms"):
        assert np.isfinite(obs[names.index(n)])


def _episode(env, actions, seed):
    """Return and per-step (agent, reference) interval MSEs of one episode with fixed actions."""
    env.reset(seed=seed)
    ret, mse, done = 0.0, [], False
    while not done:
        _, r, term, trunc, info = env.step(np.asarray(actions, np.float32))
        ret += r
        mse.append((info["attitude_rmse_deg"] ** 2, info["reference_attitude_rmse_deg"] ** 2))
        done = term or trunc
    return ret, np.array(mse)


def test_episode_gain_return_is_n_times_one_minus_the_mse_ratio_over_the_window():
    """The default reward: the return is N (1 - MSE / MSE_ref) over the intervals from T/4, by hand
    from the infos, so it is monotone in the episode's RMSE over the evaluation's window."""
    env = RAUKFEnv(episode_duration_s=2000.0, decision_interval_s=100.0, startup_hold_s=0.0)
    assert env.cfg.reward.kind == "episode_gain" and env.cfg.reward.reference == "paper"
    results = []
    for actions in ([0.0] * N_ACT, [0.3, -0.4, 0.8, 0.0, 0.0, 0.0], [-0.5, 0.5, 0.0, 0.0, 0.0, 0.4], [0.6, -0.9, 0.0, 0.0, 0.0, 0.0]):
        ret, mse = _episode(env, actions, seed=3)
        window = mse[5:]  # 20 steps; scored from step 5 (T/4)
        expected = len(window) * (1.0 - window[:, 0].mean() / window[:, 1].mean())
        np.testing.assert_allclose(ret, expected, rtol=1e-9, atol=1e-9)
        results.append((ret, np.sqrt(window[:, 0].mean())))
    assert results[0][0] == 0.0  # the paper action is the reference
    returns, rmse = np.array(results).T
    assert len(set(np.round(rmse, 6))) == 4 and list(np.argsort(-returns)) == list(np.argsort(rmse))  # higher return <=> lower RMSE


def test_rmse_gain_return_is_n_times_the_rmse_difference_in_degrees():
    """rmse_gain: the return is N (RMSE_ref - RMSE) / 1 deg over the intervals from T/4, by hand
    from the infos; unlike episode_gain it is not relative, so two episodes weigh in by their
    RMSE difference in degrees, as they weigh in a suite's mean RMSE."""
    env = RAUKFEnv(episode_duration_s=2000.0, decision_interval_s=100.0, startup_hold_s=0.0, reward={"kind": "rmse_gain", "clip": 1000.0})
    assert env.cfg.reward.reference == "paper"  # the paper filter's start-up errors move c RMSE by more than the default clip of 50
    results = []
    for actions in ([0.0] * N_ACT, [0.3, -0.4, 0.8, 0.0, 0.0, 0.0], [-0.5, 0.5, 0.0, 0.0, 0.0, 0.4], [0.6, -0.9, 0.0, 0.0, 0.0, 0.0]):
        ret, mse = _episode(env, actions, seed=3)
        window = mse[5:]  # 20 steps; scored from step 5 (T/4)
        rmse, rmse_ref = np.sqrt(window[:, 0].mean()), np.sqrt(window[:, 1].mean())
        np.testing.assert_allclose(ret, len(window) * (rmse_ref - rmse), rtol=1e-9, atol=1e-9)
        results.append((ret, rmse))
    assert results[0][0] == 0.0  # the paper action is the reference
    returns, rmse = np.array(results).T
    assert len(set(np.round(rmse, 6))) == 4 and list(np.argsort(-returns)) == list(np.argsort(rmse))
    env.reset(seed=1)
    env.core.bf.P[0] = -np.eye(9)  # a diverged learner: -clip for this and every scored interval left, as episode_gain
    _, r, term, _, info = env.step(np.zeros(N_ACT, np.float32))
    assert term and info["diverged"] and r == -1000.0 * 15


def test_train_best_constant_yaml_centres_action_zero_on_the_tuned_setting():
    import dataclasses
    import json
    import os

    from raukf_gym.envs.config import env_config_from

    root = os.path.join(os.path.dirname(__file__), "..", "..")
    cfg = env_config_from(os.path.join(root, "configs", "scenarios", "train_best_constant.yaml"))
    best = json.load(open(os.path.join(root, "results", "tuning", "best_constant.json")))["values"]
    centers = cfg.centers()
    assert {k: centers[k] for k in best} == best  # exactly the shipped tuning result
    assert cfg.reward.reference == "action_zero" and cfg.reward.kind == "episode_gain"
    assert dataclasses.replace(cfg, action=EnvConfig().action, reward=EnvConfig().reward) == EnvConfig()


def test_train_rmse_gain_yaml_is_train_best_constant_with_the_reward_in_degrees():
    import dataclasses
    import os

    from raukf_gym.envs.config import env_config_from

    root = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "scenarios")
    cfg = env_config_from(os.path.join(root, "train_rmse_gain.yaml"))
    base = env_config_from(os.path.join(root, "train_best_constant.yaml"))
    assert cfg.reward.kind == "rmse_gain" and cfg.reward.reference == "action_zero" and cfg.reward.clip_value == 200.0
    assert dataclasses.replace(cfg, reward=base.reward) == base


def test_train_best_constant_q_hold_yaml_differs_only_in_holding_the_q_ceiling_at_its_centre():
    import dataclasses
    import os

    from raukf_gym.envs.config import env_config_from

    root = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "scenarios")
    cfg = env_config_from(os.path.join(root, "train_best_constant_q_hold.yaml"))
    base = env_config_from(os.path.join(root, "train_best_constant.yaml"))
    assert cfg.action.q_max_ratio == dataclasses.replace(base.action.q_max_ratio, hold=True, hold_value="center")
    assert dataclasses.replace(cfg, action=base.action) == base


def test_wide_gyro_yamls_differ_only_in_the_gyro_step_range_and_their_centres():
    import dataclasses
    import json
    import os

    from raukf_gym.envs.config import env_config_from

    root = os.path.join(os.path.dirname(__file__), "..", "..")
    scen = os.path.join(root, "configs", "scenarios")
    wide = env_config_from(os.path.join(scen, "train_wide_gyro.yaml"))
    assert wide.randomize.faults.gyro_bias_step_deg_h == (1.0, 120.0)
    narrow_faults = dataclasses.replace(wide.randomize.faults, gyro_bias_step_deg_h=(1.0, 60.0))
    assert dataclasses.replace(wide, randomize=dataclasses.replace(wide.randomize, faults=narrow_faults)) == EnvConfig()
    learner = env_config_from(os.path.join(scen, "train_wide_gyro_cost_2.yaml"))
    base = env_config_from(os.path.join(scen, "train_best_constant_q_hold_cost_2.yaml"))
    best = json.load(open(os.path.join(root, "results", "tuning_wide_gyro", "best_constant.json")))["values"]
    assert {k: learner.centers()[k] for k in best} == best  # action 0 is the constant tuned on the wide distribution
    assert learner.randomize == wide.randomize
    same_centres = {k: dataclasses.replace(getattr(learner.action, k), center=getattr(base.action, k).center) for k in best}
    assert dataclasses.replace(learner, randomize=base.randomize, action=dataclasses.replace(learner.action, **same_centres)) == base
    shipped = env_config_from(os.path.join(scen, "train_wide_gyro_shipped_cost_2.yaml"))  # action 0 the shipped constant
    assert shipped.randomize == wide.randomize and dataclasses.replace(shipped, randomize=base.randomize) == base


def test_train_lost_reset_cost_2_yaml_is_ppo_q_cost_2_env_with_the_reset_of_train_lost_reset():
    import dataclasses
    import os

    from raukf_gym.envs.config import env_config_from

    scen = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "scenarios")
    learner = env_config_from(os.path.join(scen, "train_lost_reset_cost_2.yaml"))
    base = env_config_from(os.path.join(scen, "train_best_constant_q_hold_cost_2.yaml"))
    reset = env_config_from(os.path.join(scen, "train_lost_reset.yaml"))
    assert learner.lost_reset.enabled and learner.lost_reset == reset.lost_reset
    assert dataclasses.replace(learner, lost_reset=base.lost_reset) == base  # nothing else differs


def test_train_dt25_yamls_are_their_bases_with_a_decision_every_25_s():
    import dataclasses
    import os

    from raukf_gym.envs.config import env_config_from

    scen = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "scenarios")
    for name, base_name in (("train_dt25_cost_2.yaml", "train_best_constant_q_hold_cost_2.yaml"), ("train_dt25.yaml", "train.yaml")):
        cfg = env_config_from(os.path.join(scen, name))
        base = env_config_from(os.path.join(scen, base_name))
        assert (cfg.decision_interval_s, base.decision_interval_s) == (25.0, 100.0)
        assert dataclasses.replace(cfg, decision_interval_s=100.0) == base  # nothing else differs
        assert cfg.max_episode_steps == 4 * base.max_episode_steps


def test_a_constant_action_runs_the_same_filter_at_any_decision_interval():
    """The tenth pass of issue 11 scores the constant in a 25-s env as the suites score it at 100 s:
    with the same action on every decision, the interval must not change a single estimate."""
    import dataclasses
    import os

    from raukf_gym.envs.config import env_config_from
    from raukf_gym.evaluation import run_episodes

    class Zero:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((obs.shape[0], 6)), state

    path = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "scenarios", "train_dt25_cost_2.yaml")
    dt25 = env_config_from(path, episode_duration_s=3000.0, startup_hold_s=1000.0, record=True)
    seeds = [11, 12, 13]
    core25, recs25 = run_episodes(dt25, Zero(), seeds)
    core100, recs100 = run_episodes(dataclasses.replace(dt25, decision_interval_s=100.0), Zero(), seeds)
    assert (core25.max_steps, core100.max_steps, core25.action_dim) == (120, 30, 6)
    for a, b in zip(recs25, recs100):
        assert a.shape == b.shape == (3000, a.shape[1])
        np.testing.assert_array_equal(a, b)
    moved = Zero()
    moved.predict = lambda obs, state=None, episode_start=None, deterministic=True: (np.full((obs.shape[0], 6), 0.5), state)
    _, recs_moved = run_episodes(dt25, moved, seeds)
    assert not np.array_equal(recs_moved[0], recs25[0])  # the records do see the action


def test_the_one_sided_env_is_the_dt25_env_whose_closed_side_is_the_constant_exactly():
    """train_dt25_one_sided.yaml (the eleventh pass of issue 11) is train_dt25_cost_2.yaml with each
    range cut at action 0's value on the side that slows the answer to a process fault, and no action
    cost. Any action on the closed side runs the constant's filter to the last bit; the open side moves
    it; the observation stays finite while the start-up hold keeps the paper values below the range."""
    import dataclasses
    import os

    from raukf_gym.envs.config import env_config_from
    from raukf_gym.evaluation import run_episodes

    scen = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "scenarios")
    one = env_config_from(os.path.join(scen, "train_dt25_one_sided.yaml"))
    base = env_config_from(os.path.join(scen, "train_dt25_cost_2.yaml"))
    assert (one.reward.action_cost, base.reward.action_cost) == (0.0, 2.0)
    assert dataclasses.replace(one, action=base.action, reward=base.reward) == base  # nothing else differs
    up, down = ("gamma", "chi2_threshold", "pf_cap_deg_h", "q_max_ratio"), ("pf_threshold", "pf_refractory_s")
    for name in up + down:
        p, q = getattr(one.action, name), getattr(base.action, name)
        assert p.center == q.center and (p.lo, p.hi) == ((p.center, q.hi) if name in up else (q.lo, p.center))
    assert one.centers() == base.centers()

    class Fixed:
        def __init__(self, a):
            self.a = np.asarray(a, float)

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.broadcast_to(self.a, (obs.shape[0], 6)).copy(), state

    short = dict(episode_duration_s=2000.0, startup_hold_s=500.0, record=True)
    closed = [-0.7, -0.2, 0.5, -0.4, 0.6, -1.0]  # the closed side of every parameter
    seeds = [21, 22]
    _, recs_zero = run_episodes(env_config_from(os.path.join(scen, "train_dt25_one_sided.yaml"), **short), Fixed(np.zeros(6)), seeds)
    core, recs_closed = run_episodes(env_config_from(os.path.join(scen, "train_dt25_one_sided.yaml"), **short), Fixed(closed), seeds)
    for a, b in zip(recs_zero, recs_closed):
        np.testing.assert_array_equal(a, b)
    _, recs_open = run_episodes(env_config_from(os.path.join(scen, "train_dt25_one_sided.yaml"), **short), Fixed(-np.asarray(closed)), seeds)
    assert not np.array_equal(recs_open[0], recs_zero[0])
    env = gym.make("raukf_gym/RAUKF-v2", config=env_config_from(os.path.join(scen, "train_dt25_one_sided.yaml"), episode_duration_s=2000.0, startup_hold_s=500.0))
    obs, _ = env.reset(seed=3)
    for _ in range(30):  # through the hold (paper gamma 0.01 < lo) and after it
        obs, _, _, _, _ = env.step(np.asarray(closed, np.float32))
        assert np.all(np.isfinite(obs))


def test_train_rmse_gain_cost_2_yaml_is_ppo_q_cost_2_env_with_the_reward_in_degrees():
    import dataclasses
    import os

    from raukf_gym.envs.config import env_config_from

    scen = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "scenarios")
    learner = env_config_from(os.path.join(scen, "train_rmse_gain_cost_2.yaml"))
    base = env_config_from(os.path.join(scen, "train_best_constant_q_hold_cost_2.yaml"))
    assert (learner.reward.kind, learner.reward.clip, learner.reward.action_cost) == ("rmse_gain", 200.0, 2.0)
    assert dataclasses.replace(learner, reward=dataclasses.replace(learner.reward, kind="episode_gain", clip=None)) == base


def test_action_cost_subtracts_its_weight_times_the_mean_squared_clipped_action():
    """The same episode with and without action_cost: the filter runs the same (identical infos),
    and every reward drops by exactly action_cost * mean(clip(a)^2); action 0 pays nothing."""
    kw = dict(episode_duration_s=1000.0, decision_interval_s=100.0, startup_hold_s=200.0)
    plain, costly = RAUKFEnv(**kw), RAUKFEnv(**kw, reward={"action_cost": 0.5})
    plain.reset(seed=4)
    costly.reset(seed=4)
    rng = np.random.default_rng(0)
    for k in range(10):
        a = np.zeros(N_ACT, np.float32) if k == 0 else rng.uniform(-1.5, 1.5, N_ACT).astype(np.float32)  # beyond [-1, 1]: clipped
        _, r0, *_, info0 = plain.step(a)
        _, r1, *_, info1 = costly.step(a)
        assert info1["attitude_error_deg"] == info0["attitude_error_deg"]
        assert r1 == pytest.approx(r0 - 0.5 * np.mean(np.clip(a.astype(np.float64), -1, 1) ** 2), abs=1e-12)
        assert (r1 == r0) == (k == 0)
    with pytest.raises(ConfigError, match="action_cost"):
        RAUKFEnv(reward={"action_cost": -1.0})


def test_train_best_constant_q_hold_cost_yaml_differs_only_in_the_action_cost():
    import dataclasses
    import os

    from raukf_gym.envs.config import env_config_from

    root = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "scenarios")
    cfg = env_config_from(os.path.join(root, "train_best_constant_q_hold_cost.yaml"))
    base = env_config_from(os.path.join(root, "train_best_constant_q_hold.yaml"))
    assert cfg.reward.action_cost == 0.5
    assert dataclasses.replace(cfg, reward=dataclasses.replace(cfg.reward, action_cost=0.0)) == base


def test_action_zero_reference_is_the_constant_policy_at_the_centres():
    """With reference action_zero, action 0 earns exactly 0 and runs what a ConstantPolicy at the
    centres runs on the paper-centred env (the reference filter is that policy's filter)."""
    from raukf_gym.envs.config import ActionConfig, ActionParam

    values = {"gamma": 0.03, "chi2_threshold": 2.5, "pf_threshold": 20.0, "pf_cap_deg_h": 50.0, "pf_refractory_s": 700.0, "q_max_ratio": 2.0}
    base = EnvConfig().action
    centred = ActionConfig(
        gamma=dataclasses_replace(base.gamma, center=values["gamma"]),
        chi2_threshold=dataclasses_replace(base.chi2_threshold, center=values["chi2_threshold"]),
        mu=base.mu,
        pf_threshold=ActionParam(True, 10.0, 1000.0, True, values["pf_threshold"], False),
        pf_cap_deg_h=dataclasses_replace(base.pf_cap_deg_h, center=values["pf_cap_deg_h"]),
        pf_refractory_s=dataclasses_replace(base.pf_refractory_s, center=values["pf_refractory_s"]),
        q_max_ratio=ActionParam(True, 0.25, 1e4, True, values["q_max_ratio"], False, False),
    )
    kw = dict(episode_duration_s=3000.0, decision_interval_s=100.0, startup_hold_s=500.0)
    env = RAUKFEnv(action=centred, reward={"reference": "action_zero"}, **kw)
    ret, mse = _episode(env, [0.0] * N_ACT, seed=11)
    assert ret == 0.0 and np.array_equal(mse[:, 0], mse[:, 1])
    paper = RAUKFEnv(**kw)  # paper-centred: the same settings as actions
    a = [float(getattr(paper.cfg.action, k).to_action(v, paper.cfg.centers()[k])) for k, v in values.items()]
    _, mse_paper_env = _episode(paper, a, seed=11)
    # the settings round-trip through the action mapping (1e-16 relative), which the filter amplifies
    np.testing.assert_allclose(mse_paper_env[:, 0], mse[:, 0], rtol=1e-6)
    moved, _ = _episode(env, [0.4, -0.3, 0.2, 0.0, 0.1, 0.0], seed=11)
    assert moved != 0.0


def dataclasses_replace(obj, **kw):
    import dataclasses

    return dataclasses.replace(obj, **kw)


def test_vector_env_reset_mask_may_select_no_env():
    """A reset of no sub-env changes nothing (the batched truth generation has no work)."""
    from raukf_gym.envs.vector_env import RAUKFVectorEnv

    venv = RAUKFVectorEnv(3)
    obs0, _ = venv.reset(seed=1)
    obs, info = venv.reset(options={"reset_mask": np.zeros(3, bool)})
    assert not info["_t_s"].any()
    np.testing.assert_array_equal(obs, obs0)
