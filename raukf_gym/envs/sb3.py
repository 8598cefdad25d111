"""stable-baselines3 ``VecEnv`` over the natively batched :class:`RAUKFVectorEnv`.

SB3 does not take Gymnasium vector envs; this adapter gives it the batch directly (no
per-sub-env Python objects). SB3 conventions: ``reset()`` returns observations only (infos in
``reset_infos``); a finished sub-env is reset in the same step, its last observation is in
``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]`` says whether it
was truncated rather than terminated. Seeds set with ``seed(s)`` apply at the next ``reset``
(``s + i`` for sub-env ``i``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from raukf_gym.envs.vector_env import RAUKFVectorEnv


class SB3VecEnvAdapter(VecEnv):
    """Wrap a :class:`RAUKFVectorEnv` (or make one: ``SB3VecEnvAdapter.make(num_envs, **env_kwargs)``)."""

    def __init__(self, venv: RAUKFVectorEnv):
        self.venv = venv
        self._actions: np.ndarray | None = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    @classmethod
    def make(cls, num_envs: int, env_id: str = "raukf_gym/RAUKF-v2", **kwargs: Any) -> SB3VecEnvAdapter:
        import gymnasium

        venv = gymnasium.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
        return cls(venv.unwrapped if hasattr(venv, "unwrapped") else venv)

    def reset(self):
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        opts = self._options[0] if self._options and self._options[0] else None
        obs, info = self.venv.reset(seed=seeds, options=opts)
        self.reset_infos = self._split_infos(info, np.ones(self.num_envs, bool))
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, reward, term, trunc, info = self.venv.step(self._actions)
        dones = term | trunc
        all_envs = np.ones(self.num_envs, bool)
        infos = self._split_infos(info, all_envs)
        if dones.any():
            final = self._split_infos(info["final_info"], all_envs)
            for i in np.flatnonzero(dones):
                infos[i] = final[i]
                infos[i]["terminal_observation"] = info["final_obs"][i]
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
        return obs, reward.astype(np.float32), dones, infos

    @staticmethod
    def _split_infos(info: dict, mask: np.ndarray) -> list[dict]:
        n = len(mask)
        out: list[dict] = [{} for _ in range(n)]
        for k, v in info.items():
            if k.startswith("_") or k in ("final_obs", "final_info"):
                continue
            m = info.get(f"_{k}", mask)
            for i in range(n):
                if m[i]:
                    out[i][k] = v[i]
        return out

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        fn = getattr(self.venv, method_name)
        return [fn(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs
