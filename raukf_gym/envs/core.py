"""The batch engine shared by the single and the vector environment.

``EnvCore`` holds ``n`` episode slots. Each slot has a truth trajectory (row ``i`` of one
:class:`~raukf_gym.sim.trajectory.Trajectory` buffer), a learner RAUKF (filter ``i``) and, for the
relative reward, a reference RAUKF with the paper's settings on the same trajectory (filter
``n + i``). One :meth:`step` advances every filter of every slot by one decision interval in a
single compiled call; the single env is the batch of one.

Observations, rewards and infos are computed here, vectorised over slots, so that the two env
shells are thin and equal by construction.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from raukf_gym.envs.config import ACTION_NAMES, REWARD_KINDS, EnvConfig, draw_scenario
from raukf_gym.envs.layout import N_MEMORY, N_OBS, OBS_HIGH, OBS_LOW, OBS_TABLE
from raukf_gym.envs.lost_reset import LostReset
from raukf_gym.envs.post import (
    I_G,
    I_REF_RMSE,
    I_RMSE,
    I_T,
    I_THR,
    INFO_LAYOUT,
    N_INFO,
    PostFilters,
    PostOut,
    PostReward,
    PostSettings,
    PostTruth,
    map_actions,
    post_step,
)
from raukf_gym.filter import kernel as K
from raukf_gym.filter.batch import VARIANTS, BatchFilter, filter_threads, thread_pool
from raukf_gym.sim.scenario import ScenarioConfig
from raukf_gym.sim.trajectory import TRUTH_BYTES_PER_SAMPLE, Trajectory, check_fits_in_memory, generate_trajectory

#: observation entries (raukf_gym.envs.layout tables them; the env docstring reads the table)
OBS_SPEC = OBS_TABLE


def observation_bounds(cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """The observation space's low and high: the table's bounds, once per stacked frame."""
    return np.tile(OBS_LOW, cfg.obs_stack), np.tile(OBS_HIGH, cfg.obs_stack)


def cfg_pf_threshold(cfg: EnvConfig) -> float:
    """The detector's threshold while the process-fault response is off (it still reports detections)."""
    return cfg.filter.process_fault.threshold


ScenarioFn = Callable[[np.random.Generator, dict], ScenarioConfig]


def release_free_heap() -> None:
    """Give freed heap memory back to the OS (glibc ``malloc_trim``; a no-op elsewhere). Truths
    generated on several threads leave their temporaries in per-thread malloc arenas, which glibc
    keeps: without this the soak's RSS at B = 256 settled at 2.3 GB instead of 1.3 GB."""
    global _malloc_trim
    if _malloc_trim is None:
        try:
            import ctypes

            _malloc_trim = ctypes.CDLL("libc.so.6").malloc_trim
        except (OSError, AttributeError):
            _malloc_trim = False
    if _malloc_trim:
        _malloc_trim(0)


_malloc_trim = None


class EnvCore:
    """``n`` episode slots advanced together (see the module docstring)."""

    def __init__(self, cfg: EnvConfig, n: int, scenario_fn: ScenarioFn | None = None):
        self.cfg = cfg
        self.n = int(n)
        self.scenario_fn = scenario_fn or (lambda rng, options: draw_scenario(cfg, rng))
        self.use_reference = cfg.reward.uses_reference
        self.learned = cfg.action.learned()
        self.n_samples = cfg.n_samples
        self.interval = cfg.interval_steps
        self.max_steps = cfg.max_episode_steps
        N = self.n_samples
        per_sample = TRUTH_BYTES_PER_SAMPLE + (K.N_REC * 8 if cfg.record else 0) + (8 if cfg.lost_reset.enabled else 0)
        check_fits_in_memory(
            self.n * (N + 1) * per_sample,
            f"{self.n} env(s) of episode_duration_s = {cfg.episode_duration_s:g} (truth for the whole episode{', records' if cfg.record else ''})",
        )
        z = lambda *shape: np.zeros(shape)  # noqa: E731
        self.traj = Trajectory(
            t_s=np.tile(np.arange(N + 1) * cfg.scenario.dt_s, (self.n, 1)),
            q_BI_true=z(self.n, N + 1, 4),
            omega_BI_B_rad_s=z(self.n, N + 1, 3),
            r_I_km=z(self.n, N + 1, 3),
            b_ref_I_nT=z(self.n, N + 1, 3),
            b_ref_filter_I_nT=z(self.n, N + 1, 3),
            gyro_rad_s=z(self.n, N, 3),
            mag_nT=z(self.n, N + 1, 3),
            gyro_bias_true_rad_s=z(self.n, N + 1, 3),
            mag_bias_true_nT=z(self.n, 3),
            fault_code=np.zeros((self.n, N + 1), dtype=np.int8),
            fault_mask=np.zeros((self.n, N + 1), dtype=bool),
            q_BI_est0=z(self.n, 4),
            seed=np.zeros(self.n, dtype=np.int64),
        )
        n_f = 2 * self.n if self.use_reference else self.n
        self.bf = BatchFilter(n_f, cfg.filter, cfg.scenario.dt_s)
        self.bf.traj_idx[:] = np.arange(n_f) % self.n
        self.bf.err_floor_deg = cfg.reward.error_floor_deg
        self.learner = np.arange(self.n)
        #: the supervisor that re-initialises lost filters (cfg.lost_reset; None when off)
        self.lost_reset = LostReset(cfg, self.bf, self.n, N) if cfg.lost_reset.enabled else None
        f = cfg.filter
        self.fixed = cfg.paper_values()  # ACTION_NAMES order: the paper filter, process-fault response off
        self.centers = cfg.centers()
        self._params = np.array([np.full(self.n, v) for v in self.fixed.values()])  # (N_ACTION_ROWS, n), ACTION_NAMES rows
        self.params = {k: self._params[j] for j, k in enumerate(self.fixed)}
        # in force during startup_hold_s on the held rows: the paper value, or action 0's (hold_value: center)
        self._hold_params = np.array([self._held_value(cfg, k, v) for k, v in self.fixed.items()])
        self._hold_steps = float(cfg.startup_hold_steps)
        self._mu_max = float(cfg.filter.mu_max)
        self._learned_rows = np.array([ACTION_NAMES.index(k) for k in self.learned], dtype=np.int64)
        P0, Q0 = f.initial_P(), f.initial_q.matrix()
        self.log_p0 = np.log10(np.diag(P0)).reshape(3, 3).mean(axis=1)
        self.log_q0 = np.log10(np.diag(Q0)).reshape(3, 3).mean(axis=1)
        self.env_step = np.zeros(self.n, dtype=np.int64)
        self.scenarios: list[ScenarioConfig | None] = [None] * self.n
        self.records: list[list[np.ndarray]] = [[] for _ in range(self.n)]
        # render history per slot and env step: t_s, RMS error, reference RMS error, gamma, threshold
        self._history = np.full((self.n, self.max_steps, 5), np.nan)
        a = cfg.action
        rows = [(getattr(a, k), self.centers[k]) for k in ACTION_NAMES]
        self._act = np.array([[p.lo, p.hi, float(p.log), c, float(p.off_at_zero), float(p.hold)] for p, c in rows])  # post.AC_* columns
        self._obs_low = OBS_LOW.astype(np.float64)
        self._obs_high = OBS_HIGH.astype(np.float64)
        self._obs = np.zeros((self.n, N_OBS))
        # frame stacking (cfg.obs_stack): frame 0 is the newest; a slot marked fresh refills every frame
        self.obs_stack = int(cfg.obs_stack)
        self._frames = np.zeros((self.n, self.obs_stack, N_OBS), dtype=np.float32)
        self._fresh = np.ones(self.n, dtype=bool)
        self._reward = np.zeros(self.n)
        self._info = np.zeros((self.n, N_INFO))
        self._zero_stats = np.zeros((n_f, K.N_STATS))
        self._rows = np.arange(self.n)
        self._hist_cols = np.array([I_T, I_RMSE, I_REF_RMSE, I_G, I_THR])
        # per slot, between env steps: the columns of raukf_gym.envs.layout.MEMORY_TABLE
        self._memory = np.zeros((self.n, N_MEMORY))
        self._post_args: tuple | None = None
        # the reference filters (rows n..2n-1) run the paper settings, or with reference
        # action_zero the settings action 0 maps to (mapped like a learner's, start-up hold included)
        self._ref_action_zero = self.use_reference and cfg.reward.reference == "action_zero"
        self._ref_params = self._params.copy()
        self._zero_actions = np.zeros((self.n, len(self.learned)))
        rw = cfg.reward
        self._reward_kind = REWARD_KINDS.index(rw.kind)
        first_scored = int(math.ceil(rw.score_from_fraction * self.max_steps - 1e-9))  # the first env step whose interval starts in the window
        self._score_from = float(first_scored * self.interval)
        self._n_scored = float(self.max_steps - first_scored)

    # ------------------------------------------------------------------ reset
    @staticmethod
    def _held_value(cfg: EnvConfig, name: str, paper: float) -> float:
        """The value of parameter ``name`` during the start-up hold (used only where it is held)."""
        p = getattr(cfg.action, name)
        return float(p.to_value(0.0, paper)) if p.hold_value == "center" else paper

    def reset_slot(self, i: int, rng: np.random.Generator, seed: int | None, options: dict | None) -> None:
        """Start a new episode in slot ``i``: draw its scenario with ``rng``, generate its truth.

        ``options``: ``scenario`` (a :class:`ScenarioConfig` to use instead of a draw),
        ``traj_seed`` (the truth's seed), ``variant`` (the learner's filter variant, default
        ``raukf``; ``ukf``, ``aukf``, ``rukf`` and ``oracle`` serve the reference policies), and
        for the paper env ``fault``.
        """
        self.reset_slots([i], [rng], [seed], options)

    def reset_slots(self, ids, rngs, seeds, options: dict | None) -> None:
        """:meth:`reset_slot` for several slots: the draws run in slot order, each with its own
        ``rng``, then the truths are generated on the filter threads (each truth depends only on
        its scenario and seed, so the result is the same on any number of threads)."""
        plans = [self._plan_reset(int(i), rng, seed, options) for i, rng, seed in zip(ids, rngs, seeds)]
        threads = max(1, min(filter_threads(), len(plans)))  # no plans (an all-false reset mask): nothing to do
        for lo in range(0, len(plans), threads):  # `threads` truths in memory at a time
            group = plans[lo : lo + threads]
            if threads > 1:
                trajs = list(thread_pool(threads).map(lambda p: generate_trajectory(p[1], p[2]), group))
            else:
                trajs = [generate_trajectory(p[1], p[2]) for p in group]
            for plan, tr in zip(group, trajs):
                self._install(plan, tr)
        if threads > 1:
            release_free_heap()

    def _plan_reset(self, i: int, rng: np.random.Generator, seed: int | None, options: dict | None) -> tuple:
        """Slot i's next episode: (slot, scenario, truth seed, learner variant); raises on bad options."""
        options = dict(options or {})
        sc = options.pop("scenario", None)
        if sc is None:
            sc = self.scenario_fn(rng, options)
        if not isinstance(sc, ScenarioConfig):
            raise ValueError(f"options['scenario'] must be a ScenarioConfig, got {type(sc).__name__}")
        if sc.n_steps != self.n_samples or sc.dt_s != self.cfg.scenario.dt_s:
            raise ValueError(
                f"scenario has {sc.n_steps} samples of {sc.dt_s} s; this env needs {self.n_samples} of {self.cfg.scenario.dt_s} s"
            )
        traj_seed = options.pop("traj_seed", None)
        if traj_seed is None:
            # The paper env reproduces the benchmark: its episode with seed s is the truth of seed s.
            traj_seed = seed if (self.cfg.randomize is None and seed is not None) else int(rng.integers(0, 2**31 - 1))
        variant = options.pop("variant", "raukf")
        if variant not in VARIANTS:
            raise ValueError(f"options['variant'] = {variant!r}: allowed {sorted(VARIANTS)}")
        return i, sc, int(traj_seed), variant

    def _install(self, plan: tuple, tr: Trajectory) -> None:
        """Copy a generated truth into its slot and restart the slot's filters."""
        i, sc, _, variant = plan
        for f in dataclasses.fields(Trajectory):
            getattr(self.traj, f.name)[i] = getattr(tr, f.name)[0]
        self.scenarios[i] = sc
        idx = [i, self.n + i] if self.use_reference else [i]
        variants = [variant, "raukf"] if self.use_reference else [variant]
        self.bf.reset(idx, np.repeat(tr.q_BI_est0, len(idx), axis=0), variants, traj_idx=[i] * len(idx), scenario=sc)
        if self.cfg.filter_knows_mag_sigma:
            self.bf.R[idx] = np.eye(3) * sc.magnetometer.sigma_nT**2
        if self.lost_reset is not None:
            self.lost_reset.install(idx, i, tr.mag_nT[0], tr.b_ref_filter_I_nT[0])
        for k, v in self.fixed.items():
            self.params[k][i] = v
        self.env_step[i] = 0
        self._memory[i] = 0.0
        self._fresh[i] = True
        self.records[i] = []
        self._history[i] = np.nan

    # ------------------------------------------------------------------ actions
    @property
    def action_dim(self) -> int:
        return len(self.learned)

    def apply_action(self, actions: np.ndarray) -> None:
        """Map actions ``(n, k)`` in [-1, 1] to the learners' parameters (clipped; NaN/inf raise)."""
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.n, self.action_dim):
            # a reshape would hand one env's action to another
            raise ValueError(f"actions have shape {a.shape}; expected (num_envs, action_dim) = ({self.n}, {self.action_dim})")
        # ranges were validated with the config: the kernel writes the settings without re-checking them
        n = self.n  # learners are filter rows 0..n-1
        bf = self.bf
        limits = (self._mu_max, bf.dt_s, cfg_pf_threshold(self.cfg))
        out = (bf.gamma, bf.chi2_threshold, bf.mu, bf.pf_param[:n], bf.q_max_ratio)
        bad = map_actions(a, self._learned_rows, self._act, self._params, bf.step, self._hold_steps, self._hold_params, out, limits)
        if self._ref_action_zero:
            out = (bf.gamma[n:], bf.chi2_threshold[n:], bf.mu[n:], bf.pf_param[n:], bf.q_max_ratio[n:])
            map_actions(self._zero_actions, self._learned_rows, self._act, self._ref_params, bf.step[n:], self._hold_steps, self._hold_params, out, limits)
        if bad >= 0:
            env, j = divmod(bad, self.action_dim)
            where = f"env {env}, " if self.n > 1 else ""
            raise ValueError(f"action[{where}{j}] ({self.learned[j]}) = {a[env, j]} is not finite")

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray):
        """One decision interval for every slot. Returns obs, reward, terminated, truncated;
        :meth:`info_dict` then gives the step's info."""
        self.apply_action(actions)
        out = self.bf.run(self.traj, self.interval, record=self.cfg.record)
        if self.lost_reset is not None:  # before the observation, which then shows the restarted P
            self.lost_reset.after_interval(out.stats, self.bf.step - out.steps)
        self.env_step += 1
        if self.cfg.record:
            for i in range(self.n):
                self.records[i].append(out.rec[i, : int(out.steps[i])].copy())
        obs, reward = self._post(out.stats, True)
        if self.cfg.reward.action_cost > 0.0:
            reward -= self.cfg.reward.action_cost * np.mean(np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0) ** 2, axis=1)
        terminated = self.bf.diverged[: self.n].copy()
        truncated = ~terminated & ((self.env_step >= self.max_steps) | (self.bf.step[: self.n] >= self.n_samples))
        k = np.minimum(self.env_step, self.max_steps) - 1
        self._history[self._rows, k] = self._info[:, self._hist_cols]
        return obs, reward, terminated, truncated

    def reset_observation(self) -> np.ndarray:
        """Observations ``(n, N_OBS)`` before any interval: healthy defaults for the innovation
        entries, the field magnitude of the first reading."""
        obs, _ = self._post(self._zero_stats, False)
        return obs

    def _post_bundles(self) -> tuple:
        """The post-processing's argument bundles: views of arrays that are only written in place
        (built once; the numba call then only types them)."""
        if self._post_args is None:
            cfg, rw, tr, bf, p = self.cfg, self.cfg.reward, self.traj, self.bf, self.params
            self._post_args = (
                PostFilters(bf.P, bf.Q, bf.q_hat, bf.beta, bf.bm, bf.step, bf.diverged, bf.pf_state),
                PostTruth(tr.q_BI_true, tr.gyro_bias_true_rad_s, tr.mag_bias_true_nT, tr.fault_mask, tr.mag_nT),
                PostSettings(
                    p["gamma"], p["chi2_threshold"], p["mu"], p["pf_threshold"], p["pf_cap_deg_h"], p["pf_refractory_s"], p["q_max_ratio"], self._act,
                    self.log_p0, self.log_q0,
                ),
                PostReward(
                    self.interval, cfg.scenario.dt_s, cfg.decision_interval_s, self._reward_kind, rw.clip_value, rw.harm_weight, rw.nees_weight,
                    rw.mag_bias_weight, rw.divergence_penalty, self._hold_steps, rw.error_floor_deg, self._score_from, self._n_scored,
                ),
                PostOut(self._memory, self._obs_low, self._obs_high, self._obs, self._reward, self._info),
            )
        return self._post_args

    def _post(self, stats: np.ndarray, have_stats: bool):
        filters, truth, settings, reward, out = self._post_bundles()
        post_step(self.n, have_stats, self.use_reference, stats, filters, truth, settings, reward, out)
        obs = self._obs.astype(np.float32)
        if self.obs_stack > 1:
            obs = self._stack(obs, have_stats)
        return obs, self._reward.copy()

    def _stack(self, obs: np.ndarray, have_stats: bool) -> np.ndarray:
        """Frame stacking: after an interval every slot's frames shift by one; before any
        interval (a reset) only the fresh slots change, each filling every frame with ``obs``."""
        f = self._frames
        if have_stats:
            f[:, 1:] = f[:, :-1].copy()
            f[:, 0] = obs
        if self._fresh.any():  # a new episode (stepped before its reset observation: its first observation)
            f[self._fresh] = obs[self._fresh, None, :]
            self._fresh[:] = False
        return f.reshape(self.n, -1).copy()

    def info_dict(self, i: int | None = None) -> dict:
        """The last step's info: arrays over slots, or Python values of slot ``i``."""
        f = self._info
        out = {}
        if i is None:
            for name, (c, w, kind) in INFO_LAYOUT.items():
                v = f[:, c] if w == 1 else f[:, c : c + w]
                out[name] = v.astype(bool) if kind == "b" else v.copy()
            if self.lost_reset is not None:
                out["lost_resets"] = self.lost_reset.count[: self.n].copy()
            return out
        row = f[i].tolist()  # Python floats in one call (the single env's per-step path)
        for name, (c, w, kind) in INFO_LAYOUT.items():
            if w == 1:
                out[name] = bool(row[c]) if kind == "b" else row[c]
            else:
                out[name] = f[i, c : c + w].copy()
        if self.lost_reset is not None:
            out["lost_resets"] = int(self.lost_reset.count[i])
        return out

    def history(self, i: int = 0) -> np.ndarray:
        """Slot ``i``'s episode so far, one row per env step: t_s, RMS error, reference RMS error,
        gamma, threshold (what ``render`` draws)."""
        return self._history[i, : min(int(self.env_step[i]), self.max_steps)]

    # ------------------------------------------------------------------ evaluation helpers
    def episode_records(self, i: int = 0) -> np.ndarray:
        """Per-step records ``(steps, kernel.N_REC)`` of slot ``i``'s episode so far (needs ``record``)."""
        if not self.cfg.record:
            raise RuntimeError("per-step records need the env config 'record: true'")
        if not self.records[i]:
            return np.zeros((0, K.N_REC))
        return np.concatenate(self.records[i])
