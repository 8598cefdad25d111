"""Gymnasium environments; registered on ``import raukf_gym``."""

from __future__ import annotations

import gymnasium

ENV_IDS = ("raukf_gym/RAUKF-v2", "raukf_gym/RAUKFPaper-v2")


def register_envs() -> None:
    """Register ``raukf_gym/RAUKF-v2`` and ``raukf_gym/RAUKFPaper-v2`` (and the namespace-free
    aliases ``RAUKF-v2``, ``RAUKFPaper-v2``, so that ``gymnasium.make("raukf_gym:RAUKF-v2")``
    works without importing the package first).

    No ``max_episode_steps`` is registered: an episode's length is its config's
    ``episode_duration_s / decision_interval_s`` and the env truncates it itself, so
    ``gymnasium.make(id, decision_interval_s=50)`` runs the whole episode (a registered limit would
    be the default config's and cut other configs short). ``make(..., max_episode_steps=N)`` still
    adds Gymnasium's TimeLimit for a shorter limit.
    """
    specs = {
        "RAUKF-v2": ("raukf_gym.envs.raukf_env:RAUKFEnv", "raukf_gym.envs.vector_env:RAUKFVectorEnv"),
        "RAUKFPaper-v2": ("raukf_gym.envs.raukf_env:RAUKFPaperEnv", "raukf_gym.envs.vector_env:RAUKFPaperVectorEnv"),
    }
    for name, (entry, vector_entry) in specs.items():
        for env_id in (f"raukf_gym/{name}", name):
            if env_id not in gymnasium.registry:
                gymnasium.register(id=env_id, entry_point=entry, vector_entry_point=vector_entry)
