"""Augmented Random Search on paired episodes: every candidate of an update runs the same episodes.

ARS (Mania, Guy and Recht, "Simple random search provides a competitive approach to
reinforcement learning", 2018; sb3-contrib's :class:`~sb3_contrib.ARS`) perturbs the policy's
weights along ``n_delta`` random directions, runs each ``w + delta`` and ``w - delta``, and moves
``w`` along the ``n_top`` best directions by their return differences, scaled by the returns'
spread. sb3-contrib runs each candidate on whatever episodes the env draws next, so a
difference between ``w + delta`` and ``w - delta`` mixes the direction's effect with the
difference between the episodes; here the effect of one setting change on an episode's RMSE is a
few percent while RMSE varies by orders of magnitude between episodes.

:class:`PairedARS` runs all ``2 n_delta`` candidates of an update at once, on common random
numbers: the vector env's ``n_envs`` slots are ``2 n_delta`` groups of ``E = n_envs / (2 n_delta)``
slots, slot ``j`` of every group reset with the update's episode seed ``j``, and a candidate's
return is its group's mean episode return. The env's reward (``episode_gain`` or ``rmse_gain``
against action 0) is already paired with the reference filter on the same episode; pairing the candidates as well
leaves only the directions' effects in the differences. Episode seeds are
``1e9 + 1e7 * seed + E * update + j``: above every suite's seeds, distinct per training seed.

``guard_nis_jump=J`` puts the NIS-jump guard of evaluation's ``,nis_jump=J``
(:class:`raukf_gym.evaluation.JumpGuardPolicy`, on the raw observations) on every candidate's
actions during the rollouts, so that the search prices its settings under the guard that a
campaign puts on top; the validation during training and ``raukf-gym select`` score the models,
and the action-0 reference, with it too (:func:`raukf_gym.agents.train.scored_policy`).

One update costs ``n_envs`` episodes (the first twice with ``obs_warmup``); ``num_timesteps``
counts env steps (decisions) of all slots.
The callback runs every env step (checkpoints, validation, the time budget: a ``False`` from it
ends training after the update in progress). Observation normalisation (``VecNormalize``) keeps
updating during the rollouts, as in ARS V2.
"""

from __future__ import annotations

import copy

import numpy as np
import torch as th
from sb3_contrib import ARS


class PairedARS(ARS):
    """sb3-contrib's ARS with every candidate of an update on the same ``n_envs / (2 n_delta)`` episodes."""

    def __init__(self, *args, obs_warmup: bool = False, guard_nis_jump: float | None = None, **kwargs):
        self._stop_requested = False
        self.obs_warmup = obs_warmup  # before the first update, one rollout of action 0 fills VecNormalize's statistics
        # the NIS-jump guard (raukf_gym.evaluation.JumpGuardPolicy, ``,nis_jump=J``) on every candidate's actions
        # during the rollouts, so that the search prices its settings with the guard that evaluation puts on top
        self.guard_nis_jump = None if guard_nis_jump is None else float(guard_nis_jump)
        if self.guard_nis_jump is not None and not self.guard_nis_jump > 1.0:
            raise ValueError(f"guard_nis_jump = {guard_nis_jump!r}: allowed a jump ratio > 1 (the shipped guard: 6.3)")
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        # here, not in __init__: a loaded model gets its saved n_delta only after construction
        n_envs = getattr(self, "n_envs", None)  # None: loaded without an env (prediction only)
        if n_envs is not None and n_envs % self.pop_size:
            raise ValueError(f"n_envs = {n_envs} must be a multiple of 2 n_delta = {self.pop_size} (each candidate runs n_envs / (2 n_delta) episodes)")

    @property
    def episodes_per_candidate(self) -> int:
        return self.n_envs // self.pop_size

    def episode_seeds(self, update: int) -> list[int]:
        """The episode seeds of update ``update`` (one per slot of a candidate's group)."""
        e = self.episodes_per_candidate
        base = 1_000_000_000 + 10_000_000 * int(self.seed or 0) + e * int(update)
        return [base + j for j in range(e)]

    def set_parameters(self, load_path_or_dict, exact_match: bool = True, device="auto") -> None:
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)
        # the search continues from the saved policy (sb3-contrib keeps the weights it was built with)
        self.weights = th.nn.utils.parameters_to_vector(self.policy.parameters()).detach()

    def evaluate_candidates(self, candidate_weights: th.Tensor, callback, async_eval=None) -> th.Tensor:
        if async_eval is not None:
            raise ValueError("PairedARS runs every candidate in the one vector env; async_eval is not supported")
        e, pop = self.episodes_per_candidate, self.pop_size
        if self.obs_warmup and self._n_updates == 0 and self._vec_normalize_env is not None:
            # without it the first update sees observations normalised by the reset observations alone
            # (often +-clip_obs), and a perturbation of delta_std per weight moves the action by up to
            # delta_std x clip_obs x sqrt(n_obs + 1)
            self._rollout(th.zeros(pop, self.n_params), callback)
        returns, lengths = self._rollout(candidate_weights, callback)
        # as ARS: ep_rew_mean is this update's, over every candidate's episodes
        self.ep_info_buffer = [{"r": float(r), "l": int(n)} for r, n in zip(returns, lengths, strict=True)]
        return th.as_tensor(returns.reshape(pop, e).mean(axis=1), dtype=th.float32, device=self.device)

    def _guard(self):
        """A fresh :class:`~raukf_gym.evaluation.JumpGuardPolicy` for this env (None without ``guard_nis_jump``):
        only its :meth:`~raukf_gym.evaluation.JumpGuardPolicy.guard` is used, on the raw observations."""
        if self.guard_nis_jump is None:
            return None
        from raukf_gym.evaluation import JumpGuardPolicy

        cfg = self.env.unwrapped.venv.cfg
        return JumpGuardPolicy(_NoPolicy(), self.guard_nis_jump, cfg.action.learned(), cfg.decision_interval_s, cfg.startup_hold_s)

    def _raw_obs(self, obs: np.ndarray) -> np.ndarray:
        return self._vec_normalize_env.get_original_obs() if self._vec_normalize_env is not None else obs

    def _rollout(self, candidate_weights: th.Tensor, callback) -> tuple[np.ndarray, np.ndarray]:
        """Every candidate on this update's episodes: (return, length) of each slot's first episode."""
        env, e, pop = self.env, self.episodes_per_candidate, self.pop_size
        seeds = self.episode_seeds(self._n_updates)
        env.unwrapped._seeds = [seeds[i % e] for i in range(self.n_envs)]  # slot i: group i // e, episode i % e
        obs = env.reset()
        guard = self._guard()
        starts = np.ones(self.n_envs, dtype=bool)
        policy = copy.deepcopy(self.policy)
        returns = np.zeros(self.n_envs)
        lengths = np.zeros(self.n_envs, dtype=np.int64)
        running = np.ones(self.n_envs, dtype=bool)
        actions = np.empty((self.n_envs, *self.action_space.shape), dtype=np.float32)
        callback.on_rollout_start()
        while running.any():
            for c in range(pop):
                group = slice(c * e, (c + 1) * e)
                policy.load_from_vector(candidate_weights[c].cpu())
                actions[group], _ = policy.predict(obs[group], deterministic=True)
            if guard is not None:
                guard.guard(actions, self._raw_obs(obs), starts)
            obs, rewards, dones, _ = env.step(actions)
            starts = dones
            returns += np.where(running, rewards, 0.0)
            lengths += running
            running &= ~dones  # a slot's first episode ends it; the autoreset episode is not scored
            self.num_timesteps += self.n_envs
            if not callback.on_step():
                self._stop_requested = True
        callback.on_rollout_end()
        return returns, lengths

    def learn(self, total_timesteps: int, callback=None, log_interval: int = 1, tb_log_name: str = "ARS", reset_num_timesteps: bool = True,
              async_eval=None, progress_bar: bool = False):  # fmt: skip
        # ARS.learn with the callback's stop honoured between updates
        total_steps, callback = self._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        callback.on_training_start(locals(), globals())
        self._stop_requested = False
        while self.num_timesteps < total_steps and not self._stop_requested:
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            self._do_one_update(callback, async_eval)
            if log_interval is not None and self._n_updates % log_interval == 0:
                self.dump_logs()
        callback.on_training_end()
        return self


class _NoPolicy:
    """The inner policy of the rollouts' guard: its ``guard`` is called, never its ``predict``."""

    variant = "raukf"
    name = "ars"

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        raise NotImplementedError("the rollouts call the guard's guard() only")
