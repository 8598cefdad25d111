"""Gymnasium environments; registered on ``import raukf_gym``."""

from __future__ import annotations

import gymnasium

from raukf_gym.envs.config import EnvConfig, paper_env_config

ENV_IDS = ("raukf_gym/RAUKF-v0", "raukf_gym/RAUKFPaper-v0")


def register_envs() -> None:
    """Register ``raukf_gym/RAUKF-v0`` and ``raukf_gym/RAUKFPaper-v0`` (and the namespace-free
    aliases ``RAUKF-v0``, ``RAUKFPaper-v0``, so that ``gymnasium.make("raukf_gym:RAUKF-v0")``
    works without importing the package first)."""
    specs = {
        "RAUKF-v0": (
            "raukf_gym.envs.raukf_env:RAUKFEnv",
            "raukf_gym.envs.vector_env:RAUKFVectorEnv",
            EnvConfig().max_episode_steps,
        ),
        "RAUKFPaper-v0": (
            "raukf_gym.envs.raukf_env:RAUKFPaperEnv",
            "raukf_gym.envs.vector_env:RAUKFPaperVectorEnv",
            None,  # set below: 40000 s / 100 s
        ),
    }
    for name, (entry, vector_entry, steps) in specs.items():
        if steps is None:
            steps = paper_env_config().max_episode_steps
        for env_id in (f"raukf_gym/{name}", name):
            if env_id not in gymnasium.registry:
                gymnasium.register(id=env_id, entry_point=entry, vector_entry_point=vector_entry, max_episode_steps=steps)
