"""Tiny-budget arguments shared by the tests: a short training env, training args, a short benchmark."""

from __future__ import annotations

from raukf_gym.envs.config import EnvConfig
from raukf_gym.envs.layout import N_OBS  # noqa: F401  (re-exported for the tests)

N_ACT = len(EnvConfig().action.learned())  # gamma, chi2_threshold, pf_threshold, pf_cap_deg_h, pf_refractory_s, q_max_ratio

TINY_ENV = {"episode_duration_s": 1000.0, "decision_interval_s": 100.0}  # 10 env steps per episode


def load_kernels() -> None:
    """One env reset and step: the trajectory, field and filter kernels compiled into the checkout's
    numba cache, or loaded from it (``conftest.compiled_kernels``, ``script_server.py``)."""
    import gymnasium as gym

    import raukf_gym  # noqa: F401  (registers the env)

    env = gym.make("raukf_gym/RAUKF-v2")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()


def tiny_suite_file(env_cfg: str) -> str:
    """A two-scenario validation suite of 1000-s episodes next to ``env_cfg`` (written once)."""
    import os

    import yaml

    path = os.path.join(os.path.dirname(os.path.abspath(env_cfg)), "tiny_validation.yaml")
    if not os.path.exists(path):
        suite = {
            "env_config": env_cfg,
            "seeds": 2,
            "base_seed": 1500000,
            "scenarios": [
                {"name": "nominal", "duration_s": 1000.0, "randomize": {"faults": {"probability": 0.0}}, "nominal": True},
                {"name": "gyro_step", "duration_s": 1000.0, "randomize": None,
                 "faults": [{"kind": "gyro_bias_step", "axis": "x", "t_start_s": 500.0, "duration_s": 400.0, "size": 20.0}]},
            ],
        }  # fmt: skip
        with open(path + ".tmp", "w") as fh:
            yaml.safe_dump(suite, fh)
        os.replace(path + ".tmp", path)
    return path


def train_args(env_cfg: str, **kw) -> list[str]:
    base = [
        f"env_config={env_cfg}", f"eval_suite={tiny_suite_file(env_cfg)}", "n_envs=4", "total_timesteps=256", "eval_every_steps=128", "eval_seeds=2",
        "checkpoint_every_steps=128", "progress_bar=false", "name=tiny",
        "algo_kwargs={n_steps: 32, batch_size: 64, n_epochs: 2}",
    ]  # fmt: skip
    return base + [f"{k}={v}" for k, v in kw.items()]


def as_set(overrides) -> list[str]:
    argv = []
    for o in overrides:
        argv += ["--set", o]
    return argv


#: a 1500-s benchmark with its metric windows and the paper's fault moved inside it
TINY_BENCHMARK = [
    "--set", "scenario.duration_s=1500",
    "--set", "benchmark.metrics.steady_state_s=[800,1000]",
    "--set", "benchmark.metrics.fault_window_s=[1000,1400]",
    "--set", "benchmark.metrics.false_alarm_window_s=[600,1000]",
    "--set", "benchmark.metrics.q_median_last_s=300",
    "--set", "benchmark.scenarios={nominal: {faults: []}, fault: {faults: [{kind: mag_bias_step, axis: x, t_start_s: 1000, duration_s: 100, size: 20000}]}}",
]  # fmt: skip
