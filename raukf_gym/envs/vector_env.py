"""Natively batched vector env: all sub-envs step in one compiled filter call.

``gymnasium.make_vec("raukf_gym/RAUKF-v2", num_envs=N, vectorization_mode="vector_entry_point")``
returns a :class:`RAUKFVectorEnv`. Sub-env ``i`` owns its own ``np_random`` (seeded with
``seed + i``, like ``SyncVectorEnv``), so it produces the same episodes as a single
``RAUKFEnv`` reset with ``seed + i``. Autoreset mode: ``SAME_STEP`` -- a finished sub-env is reset
inside the same ``step``; its last observation and info are in ``info["final_obs"]`` and
``info["final_info"]`` (masks ``info["_final_obs"]``, ``info["_final_info"]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from raukf_gym.envs.config import EnvConfig, PaperScenarios, draw_scenario, env_config_from, paper_env_config
from raukf_gym.envs.core import EnvCore, observation_bounds


class RAUKFVectorEnv(VectorEnv):
    """``num_envs`` RAUKF episodes stepped together (see the module docstring and ``RAUKFEnv``)."""

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        config: EnvConfig | dict | str | None = None,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        **overrides: Any,
    ):
        cfg = self._make_config(config, overrides)
        self._init(num_envs, cfg, render_mode, max_episode_steps)

    def _make_config(self, config, overrides) -> EnvConfig:
        return env_config_from(config, **overrides)

    def _init(self, num_envs: int, cfg: EnvConfig, render_mode: str | None, max_episode_steps: int | None) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs = {num_envs} must be >= 1")
        self.cfg = cfg
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.core = EnvCore(cfg, self.num_envs, self._draw)
        if max_episode_steps is not None:
            self.core.max_steps = min(self.core.max_steps, int(max_episode_steps))
        k = self.core.action_dim
        self.single_action_space = spaces.Box(-1.0, 1.0, (k,), np.float32)
        self.single_observation_space = spaces.Box(*observation_bounds(cfg), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._needs_reset = True

    def _draw(self, rng: np.random.Generator, options: dict):
        return draw_scenario(self.cfg, rng)

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every sub-env (or those in ``options["reset_mask"]``)."""
        options = dict(options or {})
        mask = np.asarray(options.pop("reset_mask", np.ones(self.num_envs, bool)), dtype=bool)
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} envs")
        ids = np.flatnonzero(mask)
        for i in ids:
            if seeds[i] is not None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        self.core.reset_slots(ids, [self._rngs[i] for i in ids], [seeds[i] for i in ids], options)
        self._needs_reset = False
        obs = self.core.reset_observation()
        info = {"t_s": np.zeros(self.num_envs), "_t_s": mask.copy()}
        return obs, info

    def step(self, actions):
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        obs, reward, term, trunc = self.core.step(np.asarray(actions, dtype=np.float64))
        info = self.core.info_dict()
        all_true = np.ones(self.num_envs, dtype=bool)
        infos: dict[str, Any] = {}
        for k, v in info.items():
            infos[k] = v
            infos[f"_{k}"] = all_true
        done = term | trunc
        if done.any():
            final_obs = np.empty(self.num_envs, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = obs[i].copy()
            infos["final_obs"] = final_obs
            infos["_final_obs"] = done.copy()
            infos["final_info"] = {**{k: v.copy() for k, v in info.items()}, **{f"_{k}": done.copy() for k in info}}
            infos["_final_info"] = done.copy()
            ids = np.flatnonzero(done)
            self.core.reset_slots(ids, [self._rngs[i] for i in ids], [None] * len(ids), None)
            fresh = self.core.reset_observation()
            obs = np.where(done[:, None], fresh, obs)
        return obs, reward, term, trunc, infos

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from raukf_gym.envs.render import error_history_frame

        return tuple(error_history_frame(self.core.history(i), self.cfg) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        pass


class RAUKFPaperVectorEnv(RAUKFVectorEnv):
    """Vector version of ``RAUKFPaper-v2``; ``fault`` as in :class:`RAUKFPaperEnv`."""

    def __init__(
        self,
        num_envs: int = 1,
        fault: bool = False,
        config: EnvConfig | dict | str | None = None,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        **overrides: Any,
    ):
        cfg = env_config_from(config, **overrides) if config is not None else paper_env_config(False, **overrides)
        self._scenarios = PaperScenarios(cfg, fault)
        self.fault = self._scenarios.fault
        self._init(num_envs, cfg, render_mode, max_episode_steps)

    def _draw(self, rng: np.random.Generator, options: dict):
        return self._scenarios(rng, options)
