"""The Gymnasium environment: an agent sets the RAUKF's adaptation parameters online."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from raukf_gym.envs.config import EnvConfig, PaperScenarios, draw_scenario, env_config_from, paper_env_config
from raukf_gym.envs.core import OBS_SPEC, EnvCore, observation_bounds


def _obs_table() -> str:
    rows = ["| Num | Observation | Min | Max | Meaning and normalisation |", "|---|---|---|---|---|"]
    for i, e in enumerate(OBS_SPEC):
        rows.append(f"| {i} | {e.name} | {e.low:g} | {e.high:g} | {e.doc} |")
    return "\n    ".join(rows)


class RAUKFEnv(gym.Env):
    """## Description

    A nanosatellite estimates its attitude with a Robust Adaptive Unscented Kalman Filter
    (USQUE with magnetometer bias, gyro-driven; Soken & Sakai). The RAUKF adapts its process
    noise Q with a low-pass factor gamma and scales its measurement noise R when a chi-square
    fault test exceeds a threshold. The agent sets gamma and the threshold (optionally the window
    length mu) every decision interval; the filter then runs ``decision_interval_s`` of 1 s
    samples. The truth (orbit, IGRF-14 field, rigid-body attitude, gyro, magnetometer, faults)
    is generated for the whole episode at reset and never depends on the agent.

    ``raukf_gym/RAUKF-v2`` draws a scenario per episode (orbit, initial errors, biases, noise
    levels, one fault from the fault library with random type, axis, time and size; see
    :class:`raukf_gym.envs.config.ScenarioDistribution`). ``raukf_gym/RAUKFPaper-v2`` is the
    paper scenario (40000 s); ``fault=True`` (make kwarg) or ``reset(options={"fault": True})``
    adds the paper's fault. With the paper policy it reproduces ``raukf-gym benchmark`` exactly
    for the same seed.

    ## Action Space

    ``Box(-1, 1, (k,), float32)``, one entry per learned parameter, in this order:

    | Num | Action | -1 | 0 | +1 | Mapping |
    |---|---|---|---|---|---|
    | 0 | gamma (Q low-pass factor, eq. 1) | 1e-4 | 0.01 | 1 | log scale on each side of 0 |
    | 1 | chi2_threshold (fault test, eq. 11) | 1 | 11.34 | 1000 | log scale on each side of 0 |
    | (-) | mu (R window, eq. 5; not learned by default) | 2 | 15 | 60 | linear on each side, rounded |
    | 2 | pf_threshold (process-fault detection) | off | off | 10 | a <= 0: the response off; a > 0: 1000 (a -> 0+) .. 10 (a = 1), log |
    | 3 | pf_cap_deg_h (largest gyro-bias bump) [deg/h] | 5 | 60 | 300 | log scale on each side of 0 |
    | 4 | pf_refractory_s (time between detections) [s] | 100 | 1000 | 10000 | log scale on each side of 0 |
    | 5 | q_max_ratio (ceiling of the adapted Q's diagonal, multiple of Q0's) | none | none | 0.25 | a <= 0: no ceiling; a > 0: 1e4 (a -> 0+) .. 0.25 (a = 1), log |

    Action 0 is exactly the paper filter (the filter config's gamma, threshold and mu, the
    process-fault response off, no Q ceiling), so a policy that outputs zeros is the paper policy and a fresh
    Gaussian policy starts around it. The response (:mod:`raukf_gym.filter.process_fault`) bumps
    the gyro-bias and attitude covariance when its detector declares a gyro-bias change; with it
    off the detector still runs (at the filter config's threshold) and its statistics are observed.
    Ranges, centres and which entries are learned come from ``EnvConfig.action``; a parameter that
    is not learned stays at the filter config value and is left out of the action. A range whose
    ``lo`` or ``hi`` equals its ``center`` is one-sided: every action on that side gives the centre.
    Values outside [-1, 1] are clipped; NaN or inf raise ``ValueError`` naming the entry.

    The Q ceiling (beyond the paper) answers an R that is too small: the filter's R is built for
    300 nT while the episode's noise may be 3x that, and the Q adaptation then reads the excess
    innovations as process noise and grows Q until the filter is lost.

    Lost-filter reset (beyond the paper, ``EnvConfig.lost_reset``, off by default and in every
    registered env): between decision intervals a filter whose slow mean NIS has stayed high while
    the raw field magnitude looked healthy restarts its covariances (:mod:`raukf_gym.envs.lost_reset`);
    ``info["lost_resets"]`` counts them. Flight data only, for the learner and the reward's
    reference filter alike.

    Start-up hold: decisions that begin before ``startup_hold_s`` (4000 s) run the paper
    settings of the held parameters (``action.*.hold``: all but the Q ceiling) whatever the action
    (the observation's "in force" entries show them). While the filter acquires a large initial
    error, a low threshold or a large gamma can make it converge to a wrong attitude; the learned
    tuner engages once the acquisition is over. 0 disables it. The Q ceiling is in force from the
    first decision: with R too small the paper's Q adaptation is lost within that first hour.

    ## Observation Space

    ``Box(low, high, (38,), float32)``, only what a flight computer has (no truth); every entry
    is clipped to its bounds. Entries 20-25 carry memory across intervals (the MLP policies of
    stable-baselines3 have none), entries 26-36 the fault isolation, 37 the Q ceiling in force. A gyro-bias step barely raises the NIS (the attitude error grows
    about the field direction, which one vector cannot see) but moves the gyro-bias estimate:
    entries 23-25 show that movement, in units of the estimate's own 1-sigma:

    OBS_TABLE

    Frame stacking (``obs_stack`` = S > 1, default 1): the observation is the last S of these,
    newest first, ``(38 S,)``; entry ``38 j + i`` is entry ``i`` of ``j`` intervals ago, and a new
    episode fills every frame with its first observation.

    ## Rewards

    Per decision interval with learner errors ``e_k`` [deg] and the reference RAUKF errors
    ``e_k^ref`` on the same trajectory (run in the same compiled batch; ``reward.reference``:
    the paper settings, or the settings action 0 maps to), floored at ``error_floor_deg`` (1e-3):

    - ``episode_gain`` (default): the episode's return is ``N (1 - MSE / MSE_ref)`` over the
      intervals from ``score_from_fraction`` x T on (the evaluation's RMSE window), ``N`` their
      number, ``MSE`` the mean of the scored intervals' mean squared errors; each reward is the
      increment of that running figure (clipped to ``clip``), and a diverged filter gets
      ``-clip`` times the scored intervals left. Monotone in the episode's RMSE; a loss to the
      reference is a negative return.
    - ``rmse_gain``: the return is ``N (RMSE_ref - RMSE) / 1 deg`` over the same window (each
      reward the increment of ``c (RMSE_ref,c - RMSE_c)`` over the first ``c`` scored intervals,
      clipped to ``clip``; divergence as for ``episode_gain``). In degrees rather than relative to
      the reference, so the expected return is ``N`` times the gain in the mean episode RMSE, the
      quantity a suite averages: a 1-deg episode counts 25 times a 0.04-deg one.
    - ``relative_log``: ``d = mean_k log10 e_k^ref - mean_k log10 e_k``,
      ``r = clip(d if d >= 0 else harm_weight * d, -5, 5)`` with ``harm_weight`` = 4.
      Positive when the agent beats the paper settings; the scenario's own difficulty (and the
      30 deg start-up transient) cancels out. Losing to the paper settings costs 4x what beating
      them earns, so gains on healthy data cannot pay for a worse response to a fault.
    - ``relative_mse``: ``d = (mean_k (e_k^ref)^2 - mean_k e_k^2) / S``, ``S`` the paper
      filter's mean squared error over this episode's intervals after the start-up hold (at least
      ``error_floor_deg^2``); ``r = clip(d if d >= 0 else harm_weight * d, -clip, clip)``. An
      interval counts as it counts in the episode's RMSE, so a bad fault response outweighs many
      small gains on healthy data (configs/scenarios/train_mse.yaml: clip 50, harm_weight 1).
    - ``log_error``: ``r = clip(-mean_k log10 e_k, -5, 5)``.

    Optional terms: ``- nees_weight |log10(mean NEES / 3)|`` and
    ``- mag_bias_weight log10(1 + RMS |b_m error| / 10 nT)``, each capped at 6, and
    ``- action_cost mean(a^2)`` (the clipped action, so at most ``action_cost``).
    A step on which the filter diverges returns ``divergence_penalty`` (-20). Every reward is
    finite and bounded.

    ## Starting State

    A new truth trajectory (seeded by ``np_random``; the paper env uses the reset seed itself as
    the trajectory seed) and a filter at the scenario's initial attitude error, zero bias
    estimates, the configured P0 and the paper's initial (mistuned) Q; the parameters in force are
    the filter config's until the first action.

    ## Episode End

    - Termination: the learner filter diverged (a failed Cholesky after jitter, or a non-finite
      state).
    - Truncation: the episode's simulated time is used up (``max_episode_steps`` =
      ``episode_duration_s / decision_interval_s``: 200 steps of 100 s for RAUKF-v2 (20000 s), 400 for
      RAUKFPaper-v2 (40000 s)).

    ## Info

    ``t_s``, ``attitude_error_deg`` (end of interval), ``attitude_rmse_deg`` (interval),
    ``reference_attitude_rmse_deg``, ``mag_bias_error_nT (3,)``, ``gyro_bias_error_deg_h (3,)``,
    ``nis_mean``, ``nees_mean``, ``fault_active`` (truth), ``fault_detected``, ``q_diag (9,)``,
    ``gamma``, ``chi2_threshold``, ``mu``, ``diverged``.

    ## Arguments

    ``gymnasium.make("raukf_gym/RAUKF-v2", config=None, render_mode=None, **overrides)``:
    ``config`` is an :class:`EnvConfig`, a mapping or a YAML path; ``overrides`` replace
    top-level fields (``decision_interval_s=20``, ``record=True``, ...). ``RAUKFPaper-v2`` also
    takes ``fault``. ``render_mode="rgb_array"`` renders the error history.

    ## Version History

    - v2: the Q ceiling joins the action (entry 5, not held during the start-up) and the
      observation (entry 37); ``action.*.hold`` says which parameters the start-up hold fixes.
    - v1: the process-fault response joins the action (entries 2-4) and its statistics the
      observation (entries 26-36); the filter's R is the nominal one while the true noise is
      drawn 0.5-3x (no truth reaches the filter); gyro-bias ramps and steps to 60 deg/h,
      magnetometer scale faults; the elapsed-time entry saturates at 10000 s; no registered
      time limit (the config decides the episode length).
    - v0: initial version (26 observations, 2 actions, the filter told the true noise).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, config: EnvConfig | dict | str | None = None, render_mode: str | None = None, **overrides: Any):
        self.cfg = env_config_from(config, **overrides)
        self._setup(render_mode)

    def _setup(self, render_mode: str | None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} not in {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.core = EnvCore(self.cfg, 1, self._draw)
        k = self.core.action_dim
        if k == 0:
            raise ValueError("env.action: at least one of gamma, chi2_threshold, mu must have learn: true")
        self.action_space = spaces.Box(-1.0, 1.0, (k,), np.float32)
        self.observation_space = spaces.Box(*observation_bounds(self.cfg), dtype=np.float32)
        self._needs_reset = True

    def _draw(self, rng: np.random.Generator, options: dict):
        return draw_scenario(self.cfg, rng)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.core.reset_slot(0, self.np_random, seed, options)
        self._needs_reset = False
        obs = self.core.reset_observation()[0]
        return obs, {"t_s": 0.0, "scenario": self.core.scenarios[0]}

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode ends)")
        a = np.asarray(action, dtype=np.float64)
        if a.shape not in (self.action_space.shape, (1,) + self.action_space.shape):
            raise ValueError(f"action shape {a.shape} != {self.action_space.shape}")
        obs, reward, term, trunc = self.core.step(a.reshape(1, -1))
        if term[0] or trunc[0]:
            self._needs_reset = True
        return obs[0], float(reward[0]), bool(term[0]), bool(trunc[0]), self.core.info_dict(0)

    def episode_records(self) -> np.ndarray:
        """Per-step filter records of the current episode, ``(steps, kernel.N_REC)`` (needs ``record=True``)."""
        return self.core.episode_records(0)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from raukf_gym.envs.render import error_history_frame

        return error_history_frame(self.core.history(0), self.cfg)


class RAUKFPaperEnv(RAUKFEnv):
    """The paper scenario (see :class:`RAUKFEnv`); ``fault`` picks the paper's fault by default."""

    def __init__(self, fault: bool = False, config: EnvConfig | dict | str | None = None, render_mode: str | None = None, **overrides: Any):
        self.cfg = env_config_from(config, **overrides) if config is not None else paper_env_config(False, **overrides)
        self._scenarios = PaperScenarios(self.cfg, fault)
        self.fault = self._scenarios.fault
        self._setup(render_mode)

    def _draw(self, rng: np.random.Generator, options: dict):
        return self._scenarios(rng, options)


RAUKFEnv.__doc__ = RAUKFEnv.__doc__.replace("OBS_TABLE", _obs_table())
RAUKFPaperEnv.__doc__ = RAUKFEnv.__doc__
