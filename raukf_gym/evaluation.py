"""Paired-seed Monte-Carlo evaluation of policies over a scenario suite.

A suite (``configs/scenarios/test.yaml``, format in ``configs/README.md``) names scenarios; each
policy runs every scenario on the same seeds, so every policy meets the same truth, noise and
faults (paired). The episodes run on :class:`raukf_gym.envs.core.EnvCore`, the engine behind the
Gymnasium envs, all seeds of a (scenario, policy) job in one batch, jobs in a process pool.

Per run: attitude RMSE over the scenario's RMSE window, whole-episode RMSE, fault-window maximum
error, reconvergence time, NEES, fault-test detection delay and false-alarm rate. Per scenario
and policy: mean, 95 % confidence interval (Student t), and the paired difference from the paper
policy with a Wilcoxon signed-rank test.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from raukf_gym.atomic import write_csv_atomic, write_json_atomic, write_text_atomic
from raukf_gym.envs.config import ACTION_NAMES, OFF_AT_ZERO_NAMES, EnvConfig, ScenarioDistribution, draw_scenario, env_config_from
from raukf_gym.envs.layout import ELAPSED_CAP_S, ELAPSED_SCALE_S, N_OBS, O_ELAPSED, O_NIS_MEAN, O_NIS_SLOW, O_PF_LOCKED, O_R_MEAN, O_R_RMS
from raukf_gym.envs.lost_reset import latch_faulty
from raukf_gym.metrics import LOST_BOUND_DEG, LOST_ERROR_DEG
from raukf_gym.paths import resolve_input
from raukf_gym.sim.faults import FaultConfig
from raukf_gym.validation import ConfigError, from_mapping, param

DEFAULT_BEST_CONSTANT = "results/tuning/best_constant.json"


# ---------------------------------------------------------------------------------------------
# suite files
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SuiteScenario:
    """One scenario of a suite (see configs/README.md)."""

    name: str = param("scenario", doc="unique name (file names, tables)")
    duration_s: float = param(20000.0, lo=1.0, hi=1e6, doc="[s] episode length")
    randomize: ScenarioDistribution | None = param(None, doc="per-seed distribution; null = the base scenario itself")
    faults: tuple[FaultConfig, ...] = param(default_factory=tuple, doc="fixed faults; replace any drawn fault")
    rmse_window_s: tuple[float, ...] | None = param(None, lo=0.0, length=2, doc="[s] RMSE window; null = [duration/4, duration]")
    fault_tail_s: float = param(1500.0, lo=0.0, doc="[s] fault window = fault start .. fault end + tail")
    nominal: bool = param(False, doc="no faults: the table shows the ratio to the oracle UKF")

    def check(self, where: str) -> None:
        if self.rmse_window_s is not None:
            a, b = self.rmse_window_s
            if not a < b <= self.duration_s:
                raise ConfigError(f"{where}.rmse_window_s = [{a}, {b}] must satisfy start < end <= duration_s = {self.duration_s}")
        for i, f in enumerate(self.faults):
            if f.t_start_s >= self.duration_s:
                raise ConfigError(f"{where}.faults[{i}].t_start_s = {f.t_start_s} is out of range: allowed < duration_s = {self.duration_s}")
        if self.nominal and (self.faults or (self.randomize is not None and self.randomize.faults.probability > 0)):
            raise ConfigError(f"{where}.nominal: true, but the scenario has faults")

    def window(self) -> tuple[float, float]:
        return tuple(self.rmse_window_s) if self.rmse_window_s is not None else (self.duration_s / 4.0, self.duration_s)


@dataclass(frozen=True)
class SuiteConfig:
    """A scenario suite: the env the policies were trained in, seeds, and the scenarios."""

    env_config: str = param("configs/scenarios/train.yaml", doc="EnvConfig YAML of the training env (relative to the repo)")
    seeds: int = param(10, lo=1, hi=10000, doc="paired seeds per scenario")
    base_seed: int = param(1_000_000, lo=0, hi=2**31 - 1, doc="first seed (held out: training seeds come from np_random)")
    scenario_seed_stride: int = param(
        0, lo=0, hi=10**6,
        doc="0: every scenario runs seeds base_seed + i (one draw shared by all scenarios); S > 0: scenario k runs base_seed + k S + i "
        "(independent draws per scenario, at most S seeds each). Policies are paired either way",
    )  # fmt: skip
    scenarios: tuple[SuiteScenario, ...] = param(default_factory=tuple)

    def check(self, where: str) -> None:
        if not self.scenarios:
            raise ConfigError(f"{where}.scenarios must hold at least one scenario")
        if self.scenario_seed_stride and self.seeds > self.scenario_seed_stride:
            raise ConfigError(f"{where}.seeds = {self.seeds} is out of range: allowed at most scenario_seed_stride = {self.scenario_seed_stride}")
        names = [s.name for s in self.scenarios]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"{where}.scenarios: duplicate names {dup}")

    def scenario_seeds(self, scenario: str, n: int | None = None) -> list[int]:
        """The episode seeds of one scenario (by name): ``n`` of them (default ``seeds``)."""
        n = self.seeds if n is None else n
        if self.scenario_seed_stride == 0:
            return [self.base_seed + i for i in range(n)]
        if n > self.scenario_seed_stride:
            raise ConfigError(f"--seeds {n} is out of range: this suite allows at most {self.scenario_seed_stride} (scenario_seed_stride)")
        k = [s.name for s in self.scenarios].index(scenario)
        return [self.base_seed + k * self.scenario_seed_stride + i for i in range(n)]

    def all_seeds(self, n: int | None = None) -> set[int]:
        """Every seed the suite runs with ``n`` seeds per scenario (default ``seeds``)."""
        return {s for sc in self.scenarios for s in self.scenario_seeds(sc.name, n)}


def load_suite(path: str) -> SuiteConfig:
    """Load and validate a suite file, its env config and every scenario's env config."""
    from raukf_gym.config import read_yaml

    suite = from_mapping(SuiteConfig, dict(read_yaml(path)), "suite")
    for sc in suite.scenarios:
        scenario_env_config(suite, sc)  # a scenario the env cannot run fails here, before any episode
    return suite


def scenario_env_config(suite: SuiteConfig, sc: SuiteScenario, base: EnvConfig | None = None) -> EnvConfig:
    """The training env config (``base``, default the suite's ``env_config``) with this scenario's
    duration and randomisation; per-step records on; log-error reward (the evaluation needs no
    reference filter)."""
    base = base or env_config_from(resolve_input(suite.env_config))
    return env_config_from(
        base,
        episode_duration_s=sc.duration_s,
        randomize=sc.randomize,
        record=True,
        reward=dataclasses.replace(base.reward, kind="log_error"),
    )


#: EnvConfig fields a learned policy's training env must share with the suite's env: the physics,
#: the filter and the decision timing (the action mapping is the run's own; reward and episode
#: length do not act on the filter)
SHARED_ENV_FIELDS = ("scenario", "filter", "decision_interval_s", "startup_hold_s", "filter_knows_mag_sigma")


# ---------------------------------------------------------------------------------------------
# policies from names
# ---------------------------------------------------------------------------------------------


class LearnedPolicy:
    """A saved SB3 policy of a run directory (``model.zip`` or ``best_model.zip``) with the
    VecNormalize statistics it was trained with, verified against the run's manifest
    (:mod:`raukf_gym.policy_io`)."""

    variant = "raukf"

    def __init__(self, run_dir: str, name: str | None = None, which: str = "final"):
        from raukf_gym.policy_io import load_model, load_vecnormalize, read_policy_files

        files = read_policy_files(run_dir, which)
        self.run_dir = run_dir
        self.train_env = _run_env_config(run_dir)
        self.train_seed = _run_seed(run_dir)
        self.model = load_model(files)
        vn = load_vecnormalize(files)
        self.obs_rms = None
        if vn is not None and vn.norm_obs:
            self.obs_rms = (vn.obs_rms.mean.copy(), vn.obs_rms.var.copy(), vn.clip_obs, vn.epsilon)
        self.name = name or f"learned({os.path.basename(os.path.normpath(run_dir))})"

    def adapt_env(self, env_cfg: EnvConfig) -> EnvConfig:
        """The suite's env for this scenario with the action mapping and the frame stacking the
        model was trained with (its action 0 may sit elsewhere, e.g. at the best constant setting)."""
        return env_cfg if self.train_env is None else dataclasses.replace(env_cfg, action=self.train_env.action, obs_stack=self.train_env.obs_stack)

    def check_spaces(self, env_cfg: EnvConfig, spec: str) -> None:
        """The model must take this env's observation and give its action, and have been trained
        on the same physics, filter and decision timing (else a one-line error)."""
        from raukf_gym.envs.core import observation_bounds

        if self.train_env is not None:
            differ = [f for f in SHARED_ENV_FIELDS if getattr(self.train_env, f) != getattr(env_cfg, f)]
            if differ:
                raise ConfigError(
                    f"policy {spec!r}: trained in an env whose {', '.join(differ)} differ from the suite's env_config; evaluate it on a suite of its own env"
                )
            env_cfg = self.adapt_env(env_cfg)
        obs_shape = tuple(self.model.observation_space.shape or ())
        act_shape = tuple(self.model.action_space.shape or ())
        want_obs, want_act = observation_bounds(env_cfg)[0].shape, (len(env_cfg.action.learned()),)
        if obs_shape != want_obs or act_shape != want_act:
            raise ConfigError(
                f"policy {spec!r}: the model takes observations {obs_shape} and gives actions {act_shape}; "
                f"this env has observations {want_obs} and actions {want_act} (trained on another env version?)"
            )

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.obs_rms is None:
            return obs
        mean, var, clip, eps = self.obs_rms
        return np.clip((obs - mean) / np.sqrt(var + eps), -clip, clip).astype(np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.model.predict(self.normalize(np.asarray(observation, dtype=np.float32)), state=state, episode_start=episode_start, deterministic=deterministic)


class _OnPolicy:
    """What wraps a policy (``inner``) and reports as it: its variant, training seed and name with
    ``option=value`` added, its env (``adapt_env``) and its check of the spaces."""

    option = ""

    def _wrap(self, inner, value: float) -> None:
        self.inner = inner
        self.variant = inner.variant
        self.train_seed = getattr(inner, "train_seed", None)
        self.name = f"{inner.name},{self.option}={value:g}"

    def adapt_env(self, env_cfg: EnvConfig) -> EnvConfig:
        return self.inner.adapt_env(env_cfg) if hasattr(self.inner, "adapt_env") else env_cfg

    def check_spaces(self, env_cfg: EnvConfig, spec: str) -> None:
        if hasattr(self.inner, "check_spaces"):
            self.inner.check_spaces(env_cfg, spec)


class _GuardedPolicy(_OnPolicy):
    """A policy with a guard on its action: on every row of a batch of observations that
    :meth:`mask` selects, the entries ``_cols`` (every entry when None) take ``_value``. The guard
    reads the observation only, never truth (the newest frame's entries when frames are stacked).
    :meth:`lost` is the slow mean NIS (``nis_mean_slow``: log10(mean NIS / 3) low-passed with a
    1000-s time constant) at or above ``log10(nis_ratio)``, the trigger of the fallback and the
    recovery; :class:`JumpGuardPolicy` reads ``nis_ratio`` as the jump of the interval NIS over
    that slow mean instead. Subclasses set ``option`` (the spec's option name) and :meth:`mask`."""

    _cols: list[int] | None = None
    _value = 0.0

    def __init__(self, inner, nis_ratio: float):
        self.nis_ratio = float(nis_ratio)
        self._i_slow = O_NIS_SLOW
        self._threshold = math.log10(self.nis_ratio)
        self._wrap(inner, self.nis_ratio)

    def lost(self, obs: np.ndarray) -> np.ndarray:
        """Rows of a 2-D batch whose slow mean NIS is at or above the trigger."""
        return obs[:, self._i_slow] >= self._threshold

    def mask(self, observation, episode_start=None) -> np.ndarray:
        raise NotImplementedError

    def guard(self, rows: np.ndarray, observation, episode_start=None) -> np.ndarray:
        """``rows`` (a 2-D batch of actions, changed in place and returned) with ``_cols`` at
        ``_value`` on the rows :meth:`mask` selects for ``observation``; one call a decision."""
        cols = self._cols if self._cols is not None else list(range(rows.shape[1]))
        rows[np.ix_(self.mask(observation, episode_start), cols)] = self._value
        return rows

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = self.inner.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)
        rows = np.array(np.atleast_2d(action), dtype=np.float32)  # a copy; one row for a single observation
        return self.guard(rows, observation, episode_start).reshape(np.shape(action)), state


class FallbackPolicy(_GuardedPolicy):
    """A learned policy that hands control back to action 0 (the setting it was trained around,
    e.g. the best constant) on every interval where the filter's own innovations say it is lost:
    the slow mean NIS at or above ``log10(nis_ratio)``. It is the baseline fallback of safe policy
    improvement (Laroche et al., ICML 2019) applied to a filter that has been far from the truth for
    a long time, where the learner's settings are the least trusted. Written
    ``model:RUN_DIR[@best],fallback_nis=R``; tried on the validation suite and not kept
    (results/README.md)."""

    option = "fallback_nis"

    def mask(self, observation, episode_start=None) -> np.ndarray:
        """Which rows of a batch of observations hand control to action 0."""
        return self.lost(np.atleast_2d(np.asarray(observation, dtype=np.float32)))


class RecoverPolicy(_GuardedPolicy):
    """A policy whose gamma and chi2_threshold go to the top of their action ranges (+1: gamma 1
    and threshold 1000 in the shipped ranges, the fastest Q adaptation and no R scaling) on every
    interval where the filter looks lost while the magnetometer looks healthy: the slow mean NIS at
    or above ``log10(nis_ratio)``, and the field-magnitude residual, which does not depend on the
    attitude (only on the magnetometer-bias estimate), near its healthy values (``mag_residual_rms`` within a factor of 2 of healthy,
    ``|mag_residual_mean|`` < 2). A lost attitude with a healthy magnetometer is what a large
    gyro-bias step leaves behind; R scaling then discards the very measurements that would pull the
    filter back (the clairvoyant switch of results/suite_headroom.md). Written ``,recover_nis=R``
    after a ``model:`` or ``best_constant`` spec; tried on the validation suite (results/README.md).

    ``latched=True`` (``,recover_latched_nis=R``): the magnetometer must have looked healthy on
    every interval since the filter was last below the trigger, not only on the current one. A
    magnetometer fault shows in the field magnitude at its onset, before the slow NIS rises; once
    the filter has absorbed part of the bias the magnitude can look healthy again while the NIS is
    still high, and the gate of the current interval alone then drops R scaling in the middle of
    the fault. The latch is kept per row of the batch and cleared at ``episode_start``."""

    option = "recover_nis"
    _value = 1.0
    RMS_GATE = 0.3  # |log10 RMS of the field-magnitude residual| below this: within 2 x of healthy
    MEAN_GATE = 2.0  # |mean normalised field-magnitude residual| below this

    def __init__(self, inner, nis_ratio: float, action_names: Sequence[str], latched: bool = False):
        self.option = "recover_latched_nis" if latched else "recover_nis"
        missing = [n for n in ("gamma", "chi2_threshold") if n not in action_names]
        if missing:
            raise ConfigError(f"{self.option} needs a policy that sets gamma and chi2_threshold; this one does not set {', '.join(missing)}")
        super().__init__(inner, nis_ratio)
        self._cols = [list(action_names).index(n) for n in ("gamma", "chi2_threshold")]
        self.latched = bool(latched)
        self._faulty_since_healthy: np.ndarray | None = None  # per row, latched gate only

    @classmethod
    def magnetometer_healthy(cls, obs: np.ndarray) -> np.ndarray:
        """Rows of a 2-D batch whose field-magnitude residual is near its healthy values."""
        return (np.abs(obs[:, O_R_RMS]) < cls.RMS_GATE) & (np.abs(obs[:, O_R_MEAN]) < cls.MEAN_GATE)

    def mask(self, observation, episode_start=None) -> np.ndarray:
        """Which rows of a batch of observations take the recovery settings."""
        obs = np.atleast_2d(np.asarray(observation, dtype=np.float32))
        magnetometer_healthy = self.magnetometer_healthy(obs)
        lost = self.lost(obs)
        if not self.latched:
            return lost & magnetometer_healthy
        self._faulty_since_healthy = faulty = latch_faulty(self._faulty_since_healthy, magnetometer_healthy, lost, episode_start)
        return lost & ~faulty


def field_magnitude_healthy(obs: np.ndarray, mean_gate: float, rms_gate: float) -> np.ndarray:
    """Rows of a 2-D batch of observations whose field-magnitude residual passes a gate:
    ``|mag_residual_mean|`` < ``mean_gate`` and ``mag_residual_rms`` < ``rms_gate``."""
    return (np.abs(obs[:, O_R_MEAN]) < mean_gate) & (obs[:, O_R_RMS] < rms_gate)


class JumpGuardPolicy(_GuardedPolicy):
    """A policy whose chi2_threshold goes to the top of its action range (+1: 1000 in the shipped
    range, no R scaling) for ``WINDOW_S`` after the filter's interval mean NIS has jumped to at
    least ``nis_ratio`` times its own slow mean (entries ``nis_mean`` - ``nis_mean_slow`` >=
    log10(nis_ratio)) on ``CONFIRM`` consecutive intervals with the field magnitude healthy
    (``|mag_residual_mean|`` < ``MEAN_GATE``, ``mag_residual_rms`` < ``RMS_GATE``) on each, and
    only from the end of the start-up hold. It drops at once on an interval whose field magnitude
    is not healthy. Observation only, never truth.

    Why: a large gyro-bias step turns the attitude away from the one the magnetometer sees, the
    NIS rises over a few hundred seconds, and the chi-square test reads it as a measurement fault:
    R scaling then discards the very measurements that would pull the filter back, and the
    process-fault detector locks itself out for 1000 s (results/rise_time.md). The jump is against
    the slow mean, not against the healthy 3, so an R that is too small (a NIS several times 3
    on every interval) does not trigger it. A magnetometer fault shows in the field magnitude,
    which does not depend on the attitude; the second interval and the gate on each keep most
    faults that enter mid-interval from taking the threshold off. Not all: a zeroed or stuck axis
    whose field component is small leaves the magnitude healthy and gets through, and a NIS that
    rises slowly triggers the guard too late to help (the third holdout, results/README.md, where
    it was tried and not kept). The constants were chosen on development seeds (7,000,000 + 1000 k
    + i and 7,200,000 + 1000 k + i, the validation suite's scenarios), not on a suite
    (``benchmarks/jump_guard.py``). Written ``,nis_jump=J`` after a ``model:`` spec (alone or with
    ``,fallback_nis=F``: the fallback acts first, the guard on top) or after ``best_constant``. The
    state (consecutive count, decisions left) is kept per row of the batch, advances once per
    :meth:`predict` (one call a decision) and is cleared at ``episode_start``.

    ``need_lockout=True`` (``,nis_jump_locked=J``): a trigger also needs the process-fault
    detector's measurement-fault lockout on during the interval (entry ``pf_locked`` > 0). The
    guard stands in for the detector where the detector has taken the NIS rise for a measurement
    fault and locked itself out; where the detector is free it answers a step itself, and the
    guard on top of its answer lost on trained-size steps, and a stuck axis that the detector took
    for a process fault got through the magnitude gate (development seeds,
    ``benchmarks/jump_guard.py``)."""

    option = "nis_jump"
    _value = 1.0
    MEAN_GATE = 0.5  # |mean normalised field-magnitude residual| below this
    RMS_GATE = 0.7  # log10 RMS of the normalised field-magnitude residual below this (5 x nominal; an R mismatch of 3 x stays healthy)
    CONFIRM = 2  # consecutive intervals with the jump and a healthy field magnitude
    WINDOW_S = 1000.0  # [s] the threshold stays at the top this long after the last trigger

    def __init__(self, inner, nis_ratio: float, action_names: Sequence[str], decision_interval_s: float, startup_hold_s: float, need_lockout: bool = False):
        self.option = "nis_jump_locked" if need_lockout else "nis_jump"
        if "chi2_threshold" not in action_names:
            raise ConfigError(f"{self.option} needs a policy that sets chi2_threshold; this one does not")
        if startup_hold_s > ELAPSED_CAP_S:
            raise ConfigError(
                f"{self.option} reads the end of the start-up hold from the elapsed-time entry, which saturates at {ELAPSED_CAP_S:g} s; "
                f"startup_hold_s = {startup_hold_s:g}"
            )
        super().__init__(inner, nis_ratio)
        self.need_lockout = bool(need_lockout)
        self._cols = [list(action_names).index("chi2_threshold")]
        self._window = int(math.ceil(self.WINDOW_S / decision_interval_s - 1e-9))
        # the elapsed-time entry at the end of the hold, less half a decision interval (float32 observations)
        t_on_s = max(startup_hold_s - 0.5 * decision_interval_s, 0.0)
        self._elapsed_on = math.log10(1.0 + t_on_s / ELAPSED_SCALE_S) / math.log10(1.0 + ELAPSED_CAP_S / ELAPSED_SCALE_S)
        self._run: np.ndarray | None = None  # per row: consecutive intervals with the gated jump
        self._left: np.ndarray | None = None  # per row: decisions the guard stays on
        self.decisions_on = self.decisions = 0

    def mask(self, observation, episode_start=None) -> np.ndarray:
        """Which rows of a batch of observations take the threshold at the top of its range."""
        obs = np.atleast_2d(np.asarray(observation, dtype=np.float32))
        n = obs.shape[0]
        if self._run is None or self._run.shape[0] != n:
            self._run, self._left = np.zeros(n, np.int64), np.zeros(n, np.int64)
        new = None if episode_start is None else np.broadcast_to(np.asarray(episode_start, bool), (n,))
        if new is not None:
            self._run[new] = 0
            self._left[new] = 0
        jump = obs[:, O_NIS_MEAN] - obs[:, O_NIS_SLOW] >= self._threshold
        healthy = field_magnitude_healthy(obs, self.MEAN_GATE, self.RMS_GATE)
        self._run = np.where(jump & healthy, self._run + 1, 0)
        candidate = (self._run >= self.CONFIRM) & (obs[:, O_ELAPSED] >= self._elapsed_on)
        if self.need_lockout:
            candidate &= obs[:, O_PF_LOCKED] > 0.0
        trigger = self._confirm(obs, candidate, new)
        self._left = np.where(trigger, self._window, np.where(healthy, self._left, 0))
        on = self._left > 0
        self._left = np.maximum(self._left - 1, 0)
        self.decisions_on += int(on.sum())
        self.decisions += n
        return on

    def _confirm(self, obs: np.ndarray, trigger: np.ndarray, new: np.ndarray | None) -> np.ndarray:
        """The rows whose trigger stands (all of them here; :class:`VetoedJumpGuardPolicy` vetoes
        some); ``new``: the rows whose episode starts here (None: no row's)."""
        return trigger


class VetoedJumpGuardPolicy(JumpGuardPolicy):
    """:class:`JumpGuardPolicy` whose every trigger a learned classifier may veto: the trigger
    stands only where ``veto_trees`` (:class:`raukf_gym.trees.BoostedTrees` on this interval's
    observation and the previous one's, ``2 N_OBS`` features) gives a probability above
    ``VETO_BELOW`` that taking the threshold off lowers the episode's RMSE. The classifier is fitted
    on rollouts of the training distribution (``benchmarks/rollout_veto.py``); it reads the
    observation only. The previous observation is kept per row and set to the current one at
    ``episode_start``."""

    VETO_BELOW = 0.5  # the trigger stands where the classifier's probability is above this

    def __init__(
        self,
        inner,
        nis_ratio: float,
        action_names: Sequence[str],
        decision_interval_s: float,
        startup_hold_s: float,
        veto_trees,
        label: str = "veto",
        need_lockout: bool = False,
    ):
        super().__init__(inner, nis_ratio, action_names, decision_interval_s, startup_hold_s, need_lockout=need_lockout)
        if veto_trees.n_features != 2 * N_OBS:
            raise ConfigError(f"the veto classifier takes {veto_trees.n_features} features; this observation gives 2 x {N_OBS}")
        self.veto_trees = veto_trees
        self.name += f",{label}"
        self._prev: np.ndarray | None = None
        self.triggers = self.vetoed = 0

    def _confirm(self, obs: np.ndarray, trigger: np.ndarray, new: np.ndarray | None) -> np.ndarray:
        if obs.shape[1] != N_OBS:
            raise ValueError(f"the veto reads one observation of {N_OBS} entries a row (no frame stacking); got {obs.shape[1]}")
        if self._prev is None or self._prev.shape != obs.shape:
            self._prev = obs.copy()
        if new is not None:
            self._prev[new] = obs[new]
        out = trigger.copy()
        if trigger.any():
            rows = np.nonzero(trigger)[0]
            stands = self.veto_trees.probability(np.concatenate([obs[rows], self._prev[rows]], axis=1)) > self.VETO_BELOW
            out[rows[~stands]] = False
            self.triggers += len(rows)
            self.vetoed += int((~stands).sum())
        self._prev = obs.copy()
        return out


class CrossCheckedPair(_OnPolicy):
    """Two filters on the same measurements, one reported estimate: the learned policy's filter
    (``first``, with its fallback) and a second one run by the best constant (``second``, with the
    spec's guard, if any). At every sample the estimate is the first filter's while its attitude
    estimate is within ``tolerance_deg`` of the second's, and the second's otherwise (also where
    either has no estimate). Neither filter reads the other, so the pair is the two runs of the
    same episode with the output chosen sample by sample (:func:`cross_checked_records`); the
    choice reads the two estimates only, never truth. Written ``,crosscheck_deg=T`` after a
    ``model:`` spec; the spec's ``,nis_jump=J`` (or ``,nis_jump_locked=J``) then guards the second
    filter only.

    Why: the learned settings gain a few per cent in calm and on slow changes, but any policy that
    changes a trajectory redraws the few episodes in which the detector mistakes a fault's onset
    (results/README.md, the twentieth pass). Where the two filters agree, the learned estimate is
    at most ``tolerance_deg`` from the constant's, so it can cost at most that much at any sample;
    where they disagree, the reported estimate is the constant's, with its losses and no new ones.
    The error of the pair is at most the second filter's plus ``tolerance_deg`` at every sample
    (the triangle inequality of the rotation angle). A flight system runs both filters (twice the
    filter cost) and compares their quaternions.

    ``select_window_s`` W (``,select_window_s=W`` after ``crosscheck_deg``): where the two
    disagree, the estimate is the one of the filter whose innovations (``REC_INNOV``, measured
    minus predicted field) had the smaller mean square over the W s before the sample, not the
    second's. Both filters see the same measurements, so the noise adds the same to both; what
    differs is how well each predicted the field, i.e. its own estimate (the residual-based choice
    of a multiple-model filter bank, here without weights). A filter that has followed a faulty
    measurement predicts it better too, so in a magnetometer fault the choice can take the wrong
    one (the twenty-second pass's losses, results/README.md). Why: a cross-check tells that the two
    filters disagree, not which one is right (the twenty-first pass); the bound above no longer
    holds with it."""

    option = "crosscheck_deg"

    def __init__(self, first, second, tolerance_deg: float, select_window_s: float | None = None):
        self.first, self.second = first, second
        self.tolerance_deg = float(tolerance_deg)
        self.select_window_s = None if select_window_s is None else float(select_window_s)
        self._wrap(first, self.tolerance_deg)  # its env and spaces are the learned filter's
        if self.select_window_s is not None:
            self.name += f",select_window_s={self.select_window_s:g}"

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        raise TypeError("a cross-checked pair is two filters, not one policy: run it with run_scenario, which runs both")


def attitude_difference_deg(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """The rotation angle between two attitude estimates ``(..., 4)`` (unit quaternions, either
    sign) [deg], by :func:`raukf_gym.quaternion.error_angles_batch`; NaN where either is NaN."""
    from raukf_gym.quaternion import error_angles_batch

    a = np.ascontiguousarray(q_a, dtype=float).reshape(-1, 4)
    b = np.ascontiguousarray(q_b, dtype=float).reshape(-1, 4)
    angle = np.empty(a.shape[0])
    error_angles_batch(a, b, angle, np.empty((a.shape[0], 3)))
    return np.degrees(angle).reshape(np.shape(q_a)[:-1])


def nan_padded(rec: np.ndarray, n_samples: int) -> np.ndarray:
    """``rec (steps, N_REC)`` with NaN rows up to ``n_samples``: a run that stopped early (numerical
    divergence) has no estimate for the rest of the episode, and those samples count as lost
    (:mod:`raukf_gym.metrics`); they do not drop out of its scores."""
    from raukf_gym.filter import kernel as K

    return rec if rec.shape[0] >= n_samples else np.concatenate([rec, np.full((n_samples - rec.shape[0], K.N_REC), np.nan)])


def trailing_mean_square(e: np.ndarray, window: int) -> np.ndarray:
    """``(n, 3)`` innovations -> ``(n,)``: at sample k the mean of ``|e|^2`` over the samples
    ``k - window .. k - 1`` that have one (the samples before k only; NaN where none has)."""
    sq = np.sum(np.asarray(e, dtype=float) ** 2, axis=1)
    ok = np.isfinite(sq)
    total = np.concatenate([[0.0], np.cumsum(np.where(ok, sq, 0.0))])
    count = np.concatenate([[0], np.cumsum(ok)])
    k = np.arange(len(sq))
    lo = np.maximum(k - int(window), 0)
    n = count[k] - count[lo]
    return np.where(n > 0, (total[k] - total[lo]) / np.maximum(n, 1), np.nan)


def cross_checked_records(
    rec_first: np.ndarray, rec_second: np.ndarray, tolerance_deg: float, n_samples: int, select_window: int | None = None
) -> tuple[np.ndarray, float]:
    """The pair's records ``(n_samples, N_REC)``: each sample's row from the first filter where its
    estimate (``REC_Q_HAT``) is within ``tolerance_deg`` of the second's, else from the second (or,
    with ``select_window`` samples, else from the one whose innovations had the smaller mean square
    over that many samples before it, :func:`trailing_mean_square`; the second where either has
    none); and the share of samples from the first. A run that stopped early (numerical divergence)
    has no estimate for the rest of the episode and its rows there are NaN: where the first
    stopped, the second's rows are taken; where the second stopped, its NaN rows are (lost, as
    :func:`run_metrics` counts it: the pair answers for its second filter's divergence), except
    that with ``select_window`` the first's are taken while the window still holds samples of
    the second and the comparison favours the first."""
    from raukf_gym.filter import kernel as K

    a, b = nan_padded(rec_first, n_samples), nan_padded(rec_second, n_samples)
    first = attitude_difference_deg(a[:, K.REC_Q_HAT : K.REC_Q_HAT + 4], b[:, K.REC_Q_HAT : K.REC_Q_HAT + 4]) <= tolerance_deg  # NaN: False
    if select_window is not None:
        ms_a = trailing_mean_square(a[:, K.REC_INNOV : K.REC_INNOV + 3], select_window)
        ms_b = trailing_mean_square(b[:, K.REC_INNOV : K.REC_INNOV + 3], select_window)
        first |= np.isfinite(a[:, K.REC_Q_HAT]) & (ms_a <= ms_b)  # NaN compares False: the second
    return np.where(first[:, None], a, b), float(np.mean(first)) if first.size else 0.0


#: options after a ``model:`` spec's run directory (``model:RUN_DIR[@best],fallback_nis=R``) or
#: after ``best_constant[:FILE]`` (the recovery options and the guards): (low, high], low excluded; one at a
#: time, except that one guard (nis_jump or nis_jump_locked) may join one of the others, and a model's
#: crosscheck_deg (:class:`CrossCheckedPair`) any of them
MODEL_OPTIONS = {
    "fallback_nis": (1.0, 1e6),
    "recover_nis": (1.0, 1e6),
    "recover_latched_nis": (1.0, 1e6),
    "nis_jump": (1.0, 1e6),
    "nis_jump_locked": (1.0, 1e6),
    "crosscheck_deg": (0.0, 180.0),
    "select_window_s": (0.0, 1e6),
}
CONSTANT_OPTIONS = ("recover_nis", "recover_latched_nis", "nis_jump", "nis_jump_locked")
JUMP_GUARD_OPTIONS = ("nis_jump", "nis_jump_locked")
#: options that may join the others (one of each group at most)
PAIR_OPTIONS = ("crosscheck_deg", "select_window_s")


def _allowed_options(names: Sequence[str]) -> str:
    return ", ".join(f"{k}=R ({MODEL_OPTIONS[k][0]:g} < R <= {MODEL_OPTIONS[k][1]:g})" for k in names)


def _parse_options(spec: str, parts: Sequence[str], names: Sequence[str]) -> dict[str, float]:
    """``k=v`` parts of a spec, each an option of ``names`` in its range; else a one-line ConfigError."""
    options: dict[str, float] = {}
    for part in parts:
        k, eq, v = part.partition("=")
        k = k.strip()
        if not eq or k not in names:
            raise ConfigError(
                f"policy {spec!r}: {part.strip()!r} is not an option; allowed: {_allowed_options(names)} "
                "(a path whose last comma is followed by NAME=VALUE: end it with /)"
            )
        lo, hi = MODEL_OPTIONS[k]
        try:
            x = float(v)
        except ValueError:
            raise ConfigError(f"policy {spec!r}: {k} = {v.strip()!r} is not a number") from None
        if not (lo < x <= hi):
            raise ConfigError(f"policy {spec!r}: {k} = {v.strip()} is out of range: allowed {lo:g} < {k} <= {hi:g}")
        options[k] = x
    for group in ([k for k in options if k not in (*JUMP_GUARD_OPTIONS, *PAIR_OPTIONS)], [k for k in options if k in JUMP_GUARD_OPTIONS]):
        if len(group) > 1:
            raise ConfigError(f"policy {spec!r}: {' and '.join(group)} are alternatives; give one")
    return options


#: one option part of a spec, NAME=VALUE (a value without "@" or "/", so no part of a path)
_OPTION_PART = re.compile(r"\s*[A-Za-z_]\w*\s*=[^@/]*")


def _split_options(body: str) -> tuple[str, list[str]]:
    """``PATH[,NAME=VALUE ...]`` -> (PATH, the NAME=VALUE parts). The options are the trailing
    comma-separated parts of that form, so a path may hold commas (``runs/lr=3,seed=1@best``);
    only a path whose last comma is followed by NAME=VALUE alone reads as one with an option."""
    parts = body.split(",")
    k = len(parts)
    while k > 1 and _OPTION_PART.fullmatch(parts[k - 1]):
        k -= 1
    return ",".join(parts[:k]), parts[k:]


def split_model_spec(spec: str) -> tuple[str, str, dict[str, float]]:
    """``model:RUN_DIR[@best][,fallback_nis=R | ,recover_nis=R | ,recover_latched_nis=R][,nis_jump=J | ,nis_jump_locked=J]`` -> (run directory, ``""`` or
    ``"best"``, options). The directory is returned as written and may hold commas; a malformed
    spec raises a one-line ConfigError."""
    head, opts = _split_options(spec.split(":", 1)[1])
    path, which = (head[: -len("@best")], "best") if head.endswith("@best") else (head, "")
    at_tail = path.rpartition("@")[2]
    if "@" in path and "/" not in at_tail:
        raise ConfigError(f"policy {spec!r}: @{at_tail} is not allowed; use model:RUN_DIR (final model) or model:RUN_DIR@best")
    if not path:
        raise ConfigError(f"policy {spec!r}: needs a run directory (model:RUN_DIR or model:RUN_DIR@best)")
    return path, which, _parse_options(spec, opts, tuple(MODEL_OPTIONS))


def split_constant_spec(spec: str) -> tuple[str, dict[str, float]]:
    """``best_constant[:FILE][,recover_nis=R | ,recover_latched_nis=R][,nis_jump=J | ,nis_jump_locked=J]`` -> (the file or ``""``, options).
    The file may hold commas."""
    head, opts = _split_options(spec)
    name, _, path = head.partition(":")
    if name != "best_constant":
        raise ConfigError(f"policy {spec!r}: {name.partition(',')[2]!r} is not an option; allowed: {_allowed_options(CONSTANT_OPTIONS)}")
    return path, _parse_options(spec, opts, CONSTANT_OPTIONS)


def _run_config(run_dir: str) -> dict:
    import yaml

    from raukf_gym.config import safe_load_yaml

    try:
        with open(os.path.join(run_dir, "config.yaml")) as fh:
            return safe_load_yaml(fh) or {}
    except (OSError, yaml.YAMLError):
        return {}


def _run_env_config(run_dir: str) -> EnvConfig | None:
    """The env a run was trained in (its config.yaml), or None for a run without one."""
    env = _run_config(run_dir).get("env")
    if not env:
        return None
    try:
        return env_config_from(env)
    except ConfigError as exc:
        raise ConfigError(f"{run_dir}: its config.yaml holds an env this version cannot build ({exc})") from None


def _run_seed(run_dir: str) -> int | None:
    seed = (_run_config(run_dir).get("args") or {}).get("seed")
    return int(seed) if seed is not None else None


def run_dirs_of(path: str) -> list[str]:
    """``path`` itself if it is a training run (holds config.yaml), else the runs directly inside
    it (a multi-seed training: ``raukf-gym train --seeds``), ordered by training seed."""
    if os.path.isfile(os.path.join(path, "config.yaml")):
        return [path]
    if not os.path.isdir(path):
        return []
    runs = [os.path.join(path, d) for d in sorted(os.listdir(path)) if os.path.isfile(os.path.join(path, d, "config.yaml"))]
    seeds = {r: _run_seed(r) for r in runs}
    return sorted(runs, key=lambda r: (seeds[r] is None, seeds[r] or 0, r))


POLICY_SPECS = (
    "paper, ukf, q_only, r_only, oracle, process_fault, random, "
    "constant:gamma=G,chi2_threshold=T[,mu=M,pf_threshold=Z,pf_cap_deg_h=C,pf_refractory_s=S,q_max_ratio=R], "
    "best_constant[:FILE][,recover_nis=R | ,recover_latched_nis=R][,nis_jump=J | ,nis_jump_locked=J], "
    "model:RUN_DIR[@best][,fallback_nis=R | ,recover_nis=R | ,recover_latched_nis=R][,nis_jump=J | ,nis_jump_locked=J][,crosscheck_deg=T[,select_window_s=W]]"
)


def _constant_kwargs(spec: str) -> dict[str, float]:
    body = spec.split(":", 1)[1]
    kw: dict[str, float] = {}
    for part in body.split(","):
        k, eq, v = part.partition("=")
        k = k.strip()
        if not eq or k not in ACTION_NAMES:
            raise ConfigError(
                f"policy {spec!r}: {part.strip()!r} must be gamma=G, chi2_threshold=T, mu=M, pf_threshold=Z, pf_cap_deg_h=C, pf_refractory_s=S or q_max_ratio=R"
            )
        try:
            x = float(v)
        except ValueError:
            raise ConfigError(f"policy {spec!r}: {k} = {v.strip()!r} is not a number") from None
        if not np.isfinite(x) and not (k in OFF_AT_ZERO_NAMES and x == np.inf):
            raise ConfigError(f"policy {spec!r}: {k} = {v.strip()!r} must be finite (pf_threshold=inf: the response off; q_max_ratio=inf: no Q ceiling)")
        kw[k] = x
    for k in ("gamma", "chi2_threshold"):
        if k not in kw:
            raise ConfigError(f"policy {spec!r}: needs {k}=... (constant:gamma=G,chi2_threshold=T)")
    return kw


def _recover(spec: str, policy, options: dict[str, float], action_names: Sequence[str]):
    """``policy`` inside a :class:`RecoverPolicy` if ``options`` asks for one, else ``policy``."""
    latched = "recover_latched_nis" in options
    if not latched and "recover_nis" not in options:
        return policy
    try:
        return RecoverPolicy(policy, options["recover_latched_nis" if latched else "recover_nis"], action_names, latched=latched)
    except ConfigError as exc:
        raise ConfigError(f"policy {spec!r}: {exc}") from None


def _jump_guard(spec: str, policy, options: dict[str, float], action_names: Sequence[str], env_cfg: EnvConfig):
    """``policy`` inside a :class:`JumpGuardPolicy` if ``options`` asks for one, else ``policy``."""
    option = next((k for k in JUMP_GUARD_OPTIONS if k in options), None)
    if option is None:
        return policy
    try:
        return JumpGuardPolicy(policy, options[option], action_names, env_cfg.decision_interval_s, env_cfg.startup_hold_s, need_lockout=option == "nis_jump_locked")
    except ConfigError as exc:
        raise ConfigError(f"policy {spec!r}: {exc}") from None


def policy_from_spec(spec: str, env_cfg: EnvConfig):
    """``paper | ukf | q_only | r_only | oracle | random | constant:gamma=G,chi2_threshold=T
    | best_constant[:PATH][,recover_nis=R | ,recover_latched_nis=R][,nis_jump=J | ,nis_jump_locked=J]
    | model:RUN_DIR[@best][,fallback_nis=R | ,recover_nis=R | ,recover_latched_nis=R][,nis_jump=J | ,nis_jump_locked=J]``
    (``@best``: the run's held-out-selected model; the options: :class:`FallbackPolicy`, :class:`RecoverPolicy`,
    :class:`JumpGuardPolicy`).

    Every malformed spec raises :class:`ConfigError` naming it and the allowed forms."""
    from raukf_gym.policies import REFERENCE_POLICIES, make_policy

    if spec.startswith("model:"):
        path, which, options = split_model_spec(spec)
        if not os.path.isdir(resolve_input(path)):
            raise ConfigError(f"policy {spec!r}: model {path}: no such run directory")
        runs = run_dirs_of(resolve_input(path))
        if len(runs) != 1:
            raise ConfigError(
                f"policy {spec!r}: {path} is not a training run (no config.yaml)"
                if not runs
                else f"policy {spec!r}: {path} holds {len(runs)} runs; one policy is one run here (expand_specs takes sets)"
            )
        pol = LearnedPolicy(runs[0], which=which or "final")
        pol.check_spaces(env_cfg, spec)
        own_env = pol.adapt_env(env_cfg)
        names = own_env.action.learned()
        if "select_window_s" in options and "crosscheck_deg" not in options:
            raise ConfigError(f"policy {spec!r}: select_window_s chooses between the two filters of a cross-checked pair; give crosscheck_deg=T with it")
        guarded = FallbackPolicy(pol, options["fallback_nis"]) if "fallback_nis" in options else _recover(spec, pol, options, names)
        if "crosscheck_deg" in options:
            # the guard goes to the second filter, the best constant (CrossCheckedPair)
            backup = policy_from_spec(",".join(["best_constant", *(f"{k}={options[k]!r}" for k in JUMP_GUARD_OPTIONS if k in options)]), env_cfg)
            return CrossCheckedPair(guarded, backup, options["crosscheck_deg"], options.get("select_window_s"))
        return _jump_guard(spec, guarded, options, names, own_env)
    if spec == "best_constant" or spec.startswith(("best_constant:", "best_constant,")):
        path, options = split_constant_spec(spec)
        path = path or DEFAULT_BEST_CONSTANT
        try:
            with open(resolve_input(path)) as fh:
                best = json.load(fh)
            values = {k: float(v) for k, v in (best.get("values") or {"gamma": best["gamma"], "chi2_threshold": best["chi2_threshold"]}).items()}
            gamma, thr = values.pop("gamma"), values.pop("chi2_threshold")
        except FileNotFoundError:
            raise ConfigError(f"policy {spec!r}: {path} not found (raukf-gym tune writes it; or name one: best_constant:FILE)") from None
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"policy {spec!r}: {path} is not a best-constant file with gamma and chi2_threshold ({type(exc).__name__})") from None
        try:
            p = make_policy("constant", env_cfg, gamma=gamma, chi2_threshold=thr, **values)
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"policy {spec!r}: {exc}") from None
        p.name = "best_constant"
        names = env_cfg.action.learned()
        return _jump_guard(spec, _recover(spec, p, options, names), options, names, env_cfg)
    if spec.startswith("constant:"):
        kw = _constant_kwargs(spec)
        try:
            return make_policy("constant", env_cfg, **kw)
        except ValueError as exc:  # outside the action range
            raise ConfigError(f"policy {spec!r}: {exc}") from None
    if spec not in REFERENCE_POLICIES:
        raise ConfigError(f"policy {spec!r} is not known: allowed {POLICY_SPECS}")
    return make_policy(spec, env_cfg)


def policy_labels(specs: Sequence[str]) -> dict[str, str]:
    """Table names: ``learned`` for the one model (``learned:<run>[@best]`` when there are several),
    ``best_constant``, else the spec itself."""
    dup = sorted({s for s in specs if list(specs).count(s) > 1})
    if dup:
        raise ValueError(f"policies named twice, they would get the same table name: {dup}")
    models = [s for s in specs if s.startswith("model:")]
    out = {}
    for spec in specs:
        if spec.startswith("model:"):
            out[spec] = "learned" if len(models) == 1 else "learned:" + os.path.basename(os.path.normpath(spec[6:]))
        elif spec.startswith("best_constant"):
            options = _split_options(spec)[1]
            out[spec] = ",".join(["best_constant", *options])
        else:
            out[spec] = spec
    if len(set(out.values())) != len(out):
        raise ValueError(f"policies with the same table name: {specs}")
    return out


# ---------------------------------------------------------------------------------------------
# running
# ---------------------------------------------------------------------------------------------


def run_episodes(env_cfg: EnvConfig, policy, seeds: Sequence[int], scenario_fn=None, on_step=None) -> tuple[Any, list[np.ndarray]]:
    """All ``seeds`` of one scenario for one policy in one batch; returns (core, per-seed records).
    ``on_step(core)``, if given, runs after every decision interval (to read what was in force)."""
    from gymnasium.utils import seeding

    from raukf_gym.envs.core import EnvCore

    core = EnvCore(env_cfg, len(seeds), scenario_fn)
    for i, s in enumerate(seeds):
        rng = seeding.np_random(int(s))[0]
        core.reset_slot(i, rng, int(s), {"variant": getattr(policy, "variant", "raukf")})
    obs = core.reset_observation()
    done = np.zeros(len(seeds), bool)
    episode_start = np.ones(len(seeds), bool)
    state = None
    for _ in range(core.max_steps):
        action, state = policy.predict(obs, state=state, episode_start=episode_start, deterministic=True)
        obs, _, term, trunc = core.step(np.asarray(action, dtype=np.float64))
        if on_step is not None:
            on_step(core)
        episode_start[:] = False
        done |= term | trunc
        if done.all():
            break
    return core, [core.episode_records(i) for i in range(len(seeds))]


def run_metrics(sc: SuiteScenario, core, recs: list[np.ndarray]) -> list[dict]:
    """One row of metrics per seed."""
    from raukf_gym.filter import kernel as K
    from raukf_gym.metrics import MetricWindows, episode_metrics, lost_filled

    rows = []
    dt = core.cfg.scenario.dt_s
    w0, w1 = sc.window()
    n = core.n_samples
    t = (np.arange(n) + 1) * dt
    for i, rec in enumerate(recs):
        scen = core.scenarios[i]
        rec = nan_padded(rec, n)
        fw = [(f.t_start_s, f.t_start_s + f.duration_s) for f in scen.faults]
        if fw:
            f0, f1 = min(a for a, _ in fw), max(b for _, b in fw)
            fault_window = (f0, min(f1 + sc.fault_tail_s, sc.duration_s))
            healthy = (w0, f0) if f0 > w0 else (min(f1 + sc.fault_tail_s, w1 - dt), w1)
        else:
            fault_window = (w0, w1)
            healthy = (w0, w1)
        windows = MetricWindows(
            steady_state_s=(w0, w1),
            fault_window_s=fault_window,
            q_median_last_s=min(10000.0, sc.duration_s),
            false_alarm_window_s=healthy if healthy[0] < healthy[1] else (w0, w1),
        )
        m = episode_metrics(rec[None], t, windows, fw, core.bf.counters[i : i + 1], core.bf.diverged[i : i + 1])
        err = lost_filled(rec[:, K.REC_ERR])
        rows.append(
            {
                "attitude_rmse_deg": float(m["ss_rmse_deg"][0]),
                "whole_rmse_deg": float(np.sqrt(np.mean(err**2))),
                "fault_window_max_deg": float(m["fault_window_max_deg"][0]) if fw else float("nan"),
                "reconvergence_s": float(m["reconvergence_s"][0]),
                "nees_mean": float(m["nees_mean"][0]),
                "detection_delay_s": float(m["detection_delay_s"][0]),
                "false_alarm_rate": float(m["false_alarm_rate"][0]),
                "final_error_deg": float(m["final_error_deg"][0]),
                "diverged": bool(core.bf.diverged[i]),
                "lost": bool(m["lost"][0]),
                "lost_resets": int(core.lost_reset.count[i]) if core.lost_reset is not None else 0,
                "fault_kind": scen.faults[0].kind if scen.faults else "",
            }
        )
    return rows


def scenario_job(suite: SuiteConfig, scenario: str, spec: str, label: str, seeds: list[int], train_seed: int | None = None) -> list[dict]:
    """One (scenario, policy run) job of a campaign: small arguments in, metrics rows out."""
    sc = next(s for s in suite.scenarios if s.name == scenario)
    rows = run_scenario(suite, sc, lambda env_cfg: policy_from_spec(spec, env_cfg), label, seeds)
    for r in rows:
        r["train_seed"] = "" if train_seed is None else int(train_seed)
    return rows


def scenario_draw(env_cfg: EnvConfig, faults: Sequence[FaultConfig] = ()):
    """The ``scenario_fn`` of :func:`run_episodes` for a suite scenario: each seed's draw from
    ``env_cfg``'s distribution, its faults replaced by the scenario's fixed ``faults`` if it has any."""

    def scenario_fn(rng, options):
        s = draw_scenario(env_cfg, rng)
        return dataclasses.replace(s, faults=tuple(faults)) if faults else s

    return scenario_fn


def _run_pair(sc: SuiteScenario, pair: CrossCheckedPair, env_cfg: EnvConfig, seeds: Sequence[int]) -> list[dict]:
    """Both filters of a :class:`CrossCheckedPair` on ``seeds`` (the same truth, noise and faults:
    the learned policy's env differs from the scenario's in its action mapping only), and the
    metrics of the reported estimate. Divergence, lost resets and the counters are the second
    filter's, whose rows the pair takes wherever the first has none."""
    first_cfg = pair.adapt_env(env_cfg)
    core_first, recs_first = run_episodes(first_cfg, pair.first, seeds, scenario_draw(first_cfg, sc.faults))
    core, recs_second = run_episodes(env_cfg, pair.second, seeds, scenario_draw(env_cfg, sc.faults))
    if core_first.scenarios != core.scenarios:
        raise RuntimeError("the two filters of a cross-checked pair drew different episodes")  # adapt_env changes the action mapping only
    window = None if pair.select_window_s is None else max(int(round(pair.select_window_s / env_cfg.scenario.dt_s)), 1)
    recs = [cross_checked_records(a, b, pair.tolerance_deg, core.n_samples, window)[0] for a, b in zip(recs_first, recs_second, strict=True)]
    return run_metrics(sc, core, recs)


def run_scenario(suite: SuiteConfig, sc: SuiteScenario, make_policy, label: str, seeds: Sequence[int], base: EnvConfig | None = None) -> list[dict]:
    """One scenario for one policy (``make_policy(env_cfg)``) on ``seeds``: a metrics row per seed.
    ``base``: the env config the scenario modifies (default the suite's); a learned policy runs
    with its own action mapping (``adapt_env``)."""
    env_cfg = scenario_env_config(suite, sc, base)
    policy = make_policy(env_cfg)
    t0 = time.perf_counter()
    if isinstance(policy, CrossCheckedPair):
        rows = _run_pair(sc, policy, env_cfg, seeds)
    else:
        if hasattr(policy, "adapt_env"):
            env_cfg = policy.adapt_env(env_cfg)
        core, recs = run_episodes(env_cfg, policy, seeds, scenario_draw(env_cfg, sc.faults))
        rows = run_metrics(sc, core, recs)
    el = time.perf_counter() - t0
    return [{"scenario": sc.name, "policy": label, "seed": int(s), **r, "job_s": el} for s, r in zip(seeds, rows)]


@dataclass(frozen=True)
class PolicyRun:
    """One policy run of a campaign: the spec a job builds it from, its table label and, for a
    learned policy trained on several seeds, which training seed this run is."""

    spec: str
    label: str
    train_seed: int | None = None


def expand_specs(specs: Sequence[str]) -> list[PolicyRun]:
    """The policy runs of ``specs``: ``model:DIR`` of a multi-seed training (``train --seeds``)
    is one policy with one run per training seed (``model:DIR/<run>[@best]`` each)."""
    labels = policy_labels(specs)
    out = []
    for spec in specs:
        if spec.startswith("model:"):
            path, which, _ = split_model_spec(spec)
            suffix = spec[6 + len(path) :]  # @best and the options, as written
            runs = run_dirs_of(resolve_input(path))
            if len(runs) > 1:
                out += [PolicyRun(f"model:{r}{suffix}", labels[spec], _run_seed(r)) for r in runs]
                continue
        out.append(PolicyRun(spec, labels[spec]))
    return out


def campaign_jobs(suite: SuiteConfig, specs: Sequence[str], seeds: int | None = None, scenarios: Sequence[str] | None = None) -> list:
    """Every (scenario, policy run) job of the suite, in table order; of the named ``scenarios``
    only (default: all), each on the seeds it has in the whole suite."""
    from raukf_gym.campaign import Job

    n = seeds or suite.seeds
    runs = expand_specs(specs)
    return [
        Job(
            f"{sc.name}/{p.label}" + (f"#{p.train_seed}" if p.train_seed is not None else ""),
            "raukf_gym.evaluation:scenario_job",
            {"suite": suite, "scenario": sc.name, "spec": p.spec, "label": p.label, "seeds": suite.scenario_seeds(sc.name, n), "train_seed": p.train_seed},
        )
        for sc in suite.scenarios
        if scenarios is None or sc.name in scenarios
        for p in runs
    ]


def run_campaign(
    suite: SuiteConfig,
    specs: Sequence[str],
    seeds: int | None = None,
    workers: int = 2,
    progress: bool = True,
    backend: str = "local",
    ray_address: str | None = None,
    report: dict | None = None,
    scenarios: Sequence[str] | None = None,
) -> list[dict]:
    """Every (scenario, policy) job on a backend (:mod:`raukf_gym.campaign`); returns the per-run
    rows in job order (the same on either backend). ``report``, if given, receives the
    campaign's summary (jobs, retried, failed). ``scenarios``: the named scenarios only (default:
    all), each on its whole-suite seeds."""
    from raukf_gym.campaign import run_campaign as run_jobs
    from raukf_gym.progress import Progress

    jobs = campaign_jobs(suite, specs, seeds, scenarios)
    bar = Progress(len(jobs), "evaluate", "job", enabled=progress)

    def done(r) -> None:
        if r.ok:
            rmse = np.mean([x["attitude_rmse_deg"] for x in r.value])
            lost = sum(x["lost"] for x in r.value)
            bar.update(1, f"{r.key}: RMSE {rmse:.3g} deg" + (f", {lost} lost" if lost else "") + (" (retried)" if r.attempts > 1 else ""))
        else:
            bar.update(1, f"{r.key}: FAILED after {r.attempts} attempts ({r.error})")

    try:
        rep = run_jobs(jobs, backend, workers, ray_address, on_done=done)
    finally:
        bar.close()
    if report is not None:
        report.update(rep.summary())
    return [row for r in rep.results if r.ok for row in r.value]


# ---------------------------------------------------------------------------------------------
# statistics and output
# ---------------------------------------------------------------------------------------------

METRICS = ["attitude_rmse_deg", "whole_rmse_deg", "fault_window_max_deg", "reconvergence_s", "nees_mean", "detection_delay_s", "false_alarm_rate"]


def mean_ci(x: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Mean over every value and the half-width of its Student-t confidence interval.

    No value is dropped: one NaN (undefined for that run) makes the mean NaN, an infinite value
    ("never") makes it infinite; the CI is then NaN. Lost runs carry large finite errors (see
    :mod:`raukf_gym.metrics`), so they count in every mean.
    """
    from scipy.stats import t as student

    x = np.asarray(x, dtype=float)
    if x.size == 0 or np.isnan(x).any():
        return float("nan"), float("nan")
    if not np.isfinite(x).all() or x.size == 1:
        with np.errstate(invalid="ignore"):  # inf + -inf: undefined
            return float(x.mean()), float("nan")
    h = student.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)
    return float(x.mean()), float(h)


#: relative difference below which a pair ties in :func:`paired_test`
TIE_RTOL = 1e-6


def paired_test(a: np.ndarray, b: np.ndarray) -> dict:
    """Paired comparison of ``a`` against ``b`` (same seeds): mean difference ``a - b``, its CI,
    the two-sided Wilcoxon signed-rank p-value and the ratio of means.

    Pairs where either value is undefined (NaN) cannot be compared and are counted in
    ``n_undefined``; infinite values ("never") stay in: equal infinities tie, an infinite
    difference takes the largest rank. Values within ``TIE_RTOL`` of each other tie too (float32
    rounding of an action: two policies that set the same values differ by about 1e-7), so the
    signed-rank test never reads rounding noise as an effect. ``w_lower``, ``w_higher``: the test's
    rank sums of the pairs where ``a`` is the lower and where it is the higher (which way a small p
    points); ``n_lower``, ``n_higher``: how many such pairs.
    """
    from scipy.stats import rankdata, wilcoxon

    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = ~(np.isnan(a) | np.isnan(b))
    a, b = a[ok], b[ok]
    with np.errstate(invalid="ignore"):
        rounding = np.isfinite(a) & np.isfinite(b) & (np.abs(a - b) <= TIE_RTOL * np.maximum(np.abs(a), np.abs(b)))
        d = np.where((a == b) | rounding, 0.0, a - b)
    mean, h = mean_ci(d)
    p = float(wilcoxon(d).pvalue) if d.size >= 2 and np.any(d != 0) else 1.0
    # which way the signed-rank test points: a two-sided p says that a and b differ, not which is
    # lower, and the mean can point the other way (a few large differences against many small ones)
    moved = d[d != 0]
    ranks = rankdata(np.abs(moved)) if moved.size else moved
    w_lower, w_higher = float(np.sum(ranks[moved < 0])), float(np.sum(ranks[moved > 0]))
    mb = float(np.mean(b)) if b.size else float("nan")
    with np.errstate(invalid="ignore", divide="ignore"):  # inf / inf ("never" for both) is NaN
        ratio = float(np.mean(a) / mb) if b.size and mb != 0 else float("nan")
    return {"diff": mean, "diff_ci": h, "p": p, "ratio": ratio, "n": int(d.size), "n_undefined": int((~ok).sum()), "w_lower": w_lower, "w_higher": w_higher,
            "n_lower": int(np.sum(moved < 0)), "n_higher": int(np.sum(moved > 0))}


def summarize(rows: list[dict], baseline: str = "paper") -> dict:
    """Nested summary: scenario -> policy -> metric -> {mean, ci, vs_paper}."""
    out: dict = {}
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    for sc in scenarios:
        out[sc] = {}
        base = {r["seed"]: r for r in rows if r["scenario"] == sc and r["policy"] == baseline}
        for pol in policies:
            runs = {r["seed"]: r for r in rows if r["scenario"] == sc and r["policy"] == pol}
            seeds = sorted(runs)
            entry = {}
            for m in METRICS:
                vals = np.array([runs[s][m] for s in seeds], float)
                mean, h = mean_ci(vals)
                e = {"mean": mean, "ci95": h}
                if base and pol != baseline:
                    e["vs_" + baseline] = paired_test(vals, np.array([base[s][m] for s in seeds], float))
                entry[m] = e
            entry["diverged"] = int(sum(runs[s]["diverged"] for s in seeds))
            entry["lost"] = int(sum(runs[s].get("lost", False) for s in seeds))
            entry["n"] = len(seeds)
            out[sc][pol] = entry
    return out


def overall(rows: list[dict], policy: str, baseline: str, metric: str = "attitude_rmse_deg") -> dict:
    """Paired comparison over every (scenario, seed) run of the suite."""
    a = {(r["scenario"], r["seed"]): r[metric] for r in rows if r["policy"] == policy}
    b = {(r["scenario"], r["seed"]): r[metric] for r in rows if r["policy"] == baseline}
    keys = sorted(set(a) & set(b))
    return paired_test(np.array([a[k] for k in keys]), np.array([b[k] for k in keys]))


def _median(rows: list[dict], scenario: str, policy: str, metric: str = "attitude_rmse_deg") -> float:
    v = np.array([r[metric] for r in rows if r["scenario"] == scenario and r["policy"] == policy], float)
    return float(np.median(v)) if v.size and not np.isnan(v).any() else float("nan")


def _fmt(v: float, d: int = 4) -> str:
    if v is None or np.isnan(v):
        return "-"
    if np.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.{d}g}"


def summary_markdown(
    rows: list[dict], summary: dict, suite: SuiteConfig, command: str, elapsed_s: float, target_rows: list[dict], campaign: dict | None = None,
    scenarios: Sequence[str] | None = None,
) -> str:  # fmt: skip
    pols = list(dict.fromkeys(r["policy"] for r in rows))
    whole = len(suite.scenarios)
    if scenarios is not None:
        suite = dataclasses.replace(suite, scenarios=tuple(sc for sc in suite.scenarios if sc.name in scenarios))
    n = max(len({r["seed"] for r in rows if r["scenario"] == sc}) for sc in {r["scenario"] for r in rows})  # per scenario
    lines = [
        "# Evaluation: learned vs paper vs best constant vs UKF",
        "",
        f"Made by `{command}` in {elapsed_s:.0f} s ({time.strftime('%Y-%m-%d', time.gmtime())}). {n} paired seeds per scenario "
        + (f"(from {suite.base_seed}, the same draws in every scenario)" if not suite.scenario_seed_stride
           else f"(scenario k: from {suite.base_seed} + {suite.scenario_seed_stride} k, independent draws per scenario)")
        + "; every policy sees the same truth, noise and faults. Cells: mean ± 95 % CI half-width; "
        "in brackets the ratio to the paper policy's mean and the paired Wilcoxon p-value. "
        f"Lost runs (numerically diverged, or final attitude error above {LOST_BOUND_DEG:g} deg) stay in every mean: after a "
        f"divergence every sample counts as {LOST_ERROR_DEG:g} deg.",
        "",
    ]
    if len(suite.scenarios) < whole:
        lines += [
            f"Scenarios: {len(suite.scenarios)} of the suite's {whole} (`--scenarios`), each on the seeds it has in the whole suite; "
            "the suite mean and the targets below are over these only.",
            "",
        ]
    lr = env_config_from(resolve_input(suite.env_config)).lost_reset
    if lr.enabled:
        resets = sum(int(r.get("lost_resets", 0) or 0) for r in rows)
        lines += [
            f"Every policy runs with lost filters re-initialised (`lost_reset` of the suite's env config `{suite.env_config}`: "
            + ", ".join(f"{f.name} {getattr(lr, f.name):g}" for f in dataclasses.fields(lr) if f.name != "enabled")
            + f"; `raukf_gym.envs.lost_reset`): {resets} resets over the campaign's episodes and policy runs (`lost_resets` in runs.csv).",
            "",
        ]
    if campaign:
        failed = campaign.get("failed", [])
        lines += [
            f"Campaign: {campaign.get('jobs')} jobs on the {campaign.get('backend')} backend ({campaign.get('workers')} workers): "
            f"{campaign.get('completed')} completed, {campaign.get('retried')} retried, {len(failed)} failed"
            + (" (" + "; ".join(f"{f['job']}: {f['error']}" for f in failed) + "): their rows are missing from every table" if failed else "")
            + ".",
            "",
        ]
    if target_rows:
        lines += ["## Targets", "", "| learned policy | target | result | measured |", "|---|---|---|---|"]
        for t in target_rows:
            lines.append(f"| {t['policy']} | {t['target']} | {'PASS' if t['passed'] else 'FAIL'} | {t['measured']} |")
        lines.append("")
    lines += [
        "## Over the whole suite (paired over every scenario and seed)",
        "",
        "| policy | mean attitude RMSE [deg] | ratio to paper | Wilcoxon p | lost runs |",
        "|---|---|---|---|---|",
    ]
    for p in pols:
        prow = [r for r in rows if r["policy"] == p]
        m, _ = mean_ci(np.array([r["attitude_rmse_deg"] for r in prow]))
        lost = f"{sum(bool(r.get('lost')) for r in prow)}/{len(prow)}"
        if p == "paper":
            lines.append(f"| {p} | {_fmt(m)} | 1 | - | {lost} |")
        else:
            o = overall(rows, p, "paper")
            lines.append(f"| {p} | {_fmt(m)} | {_fmt(o['ratio'], 3)} | {_fmt(o['p'], 2)} | {lost} |")
    for metric, label in (
        ("attitude_rmse_deg", "Attitude RMSE [deg] over each scenario's RMSE window"),
        ("fault_window_max_deg", "Fault-window maximum error [deg]"),
        ("whole_rmse_deg", "Whole-episode RMSE [deg] (start-up transient included)"),
    ):
        lines += ["", f"## {label}", "", "| scenario | " + " | ".join(pols) + " |", "|---|" + "---|" * len(pols)]
        for sc, e in summary.items():
            if metric == "fault_window_max_deg" and all(not np.isfinite(e[p][metric]["mean"]) for p in pols):
                continue
            cells = []
            for p in pols:
                v = e[p][metric]
                c = f"{_fmt(v['mean'])} ± {_fmt(v['ci95'], 2)}"
                if "vs_paper" in v:
                    c += f" [{_fmt(v['vs_paper']['ratio'], 3)}, p={_fmt(v['vs_paper']['p'], 2)}]"
                if e[p]["lost"]:
                    c += f" ({e[p]['lost']} lost{', ' + str(e[p]['diverged']) + ' diverged' if e[p]['diverged'] else ''})"
                cells.append(c)
            lines.append(f"| {sc} | " + " | ".join(cells) + " |")
    nominal = [s.name for s in suite.scenarios if s.nominal]
    if nominal and "oracle" in pols:
        others = [p for p in pols if p != "oracle"]
        lines += [
            "",
            "## Ratio to the oracle UKF (analytic Q; the bound no flight filter reaches), nominal scenarios",
            "",
            "Ratio of mean RMSEs, and in brackets of median RMSEs. The oracle's tiny Q leaves it no margin in the",
            "large-error start: on some drawn episodes it locks onto a wrong magnetometer bias and never recovers",
            "(results/benchmark/README.md), so its mean is not a bound there; the median ratio is the comparison.",
            "",
            "| scenario | " + " | ".join(others) + " |",
            "|---|" + "---|" * len(others),
        ]
        for sc in nominal:
            o = summary[sc]["oracle"]["attitude_rmse_deg"]["mean"]
            om = _median(rows, sc, "oracle")
            lines.append(
                f"| {sc} | " + " | ".join(f"{_fmt(summary[sc][p]['attitude_rmse_deg']['mean'] / o, 3)} [{_fmt(_median(rows, sc, p) / om, 3)}]" for p in others) + " |"
            )
    lines += ["", "## Scenarios", ""]
    for s in suite.scenarios:
        desc = "fixed paper scenario" if s.randomize is None else "drawn per seed from a distribution"
        drawn = "drawn" if s.randomize is not None and s.randomize.faults.probability > 0 else "none"
        f = ", ".join(f"{x.kind} {x.axis} {x.size:g} at {x.t_start_s:.0f}-{x.t_start_s + x.duration_s:.0f} s" for x in s.faults) or drawn
        lines.append(f"- `{s.name}`: {s.duration_s:.0f} s, {desc}; faults: {f}; RMSE window {s.window()[0]:.0f}-{s.window()[1]:.0f} s.")
    return "\n".join(lines) + "\n"


def suite_table(rows: list[dict], metric: str = "attitude_rmse_deg") -> str:
    """A plain-text table for the terminal: mean ``metric`` per scenario and policy (paper in
    its unit, the others as a ratio to it), lost runs in brackets, and the suite mean."""
    pols = list(dict.fromkeys(r["policy"] for r in rows))
    scs = list(dict.fromkeys(r["scenario"] for r in rows))
    base = "paper" if "paper" in pols else pols[0]

    def cell(sub: list[dict], ref: float | None) -> str:
        m, _ = mean_ci(np.array([r[metric] for r in sub]))
        lost = sum(bool(r.get("lost")) for r in sub)
        txt = f"{m:.4g}" if ref is None else (f"{m / ref:.3g}x" if ref and np.isfinite(m) else _fmt(m))
        return txt + (f" ({lost} lost)" if lost else "")

    head = ["scenario", f"{base} [deg]", *[f"{p} / {base}" for p in pols if p != base]]
    table = [head]
    for sc in [*scs, None]:
        sub = [r for r in rows if sc is None or r["scenario"] == sc]
        ref, _ = mean_ci(np.array([r[metric] for r in sub if r["policy"] == base]))
        table.append(
            [sc or "whole suite", cell([r for r in sub if r["policy"] == base], None), *[cell([r for r in sub if r["policy"] == p], ref) for p in pols if p != base]]
        )
    widths = [max(len(row[j]) for row in table) for j in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in table)


def write_outputs(
    rows: list[dict], suite: SuiteConfig, out_dir: str, command: str, elapsed_s: float, campaign: dict | None = None, scenarios: Sequence[str] | None = None
) -> list[str]:
    """``runs.csv`` (one row per scenario, policy run and seed), ``summary.json``, ``summary.md``
    and the figures. A policy trained on several seeds enters the paired tables as its mean over
    training runs per episode and the across-seeds sections with its runs (:mod:`raukf_gym.across_seeds`).
    ``scenarios``: the suite's scenarios the rows cover, where a campaign ran some of them only."""
    from raukf_gym import across_seeds
    from raukf_gym.plots import scenario_figures

    os.makedirs(out_dir, exist_ok=True)
    flat = across_seeds.collapse_runs(rows)
    summary = summarize(flat)
    learned = [p for p in dict.fromkeys(r["policy"] for r in rows) if p == "learned" or p.startswith("learned:")]
    acr = across_seeds.across_seeds(rows) if learned else {"policies": {}, "probability_of_improvement": []}
    target_rows = [{"policy": label, **t} for label in learned for t in across_seeds.targets(rows, acr, label)]
    paths = []
    cols = ["scenario", "policy", "train_seed", "seed", "fault_kind", *METRICS, "final_error_deg", "diverged", "lost", "lost_resets"]
    p = os.path.join(out_dir, "runs.csv")
    write_csv_atomic(p, [{k: r.get(k, "") for k in cols} for r in rows], cols)
    paths.append(p)
    p = os.path.join(out_dir, "summary.json")
    ran = [sc.name for sc in suite.scenarios if scenarios is None or sc.name in scenarios]
    write_json_atomic(
        p, {"command": command, "elapsed_s": elapsed_s, "campaign": campaign or {}, "scenarios": ran, "targets": target_rows, "across_seeds": acr, "summary": summary}
    )
    paths.append(p)
    p = os.path.join(out_dir, "summary.md")
    text = summary_markdown(flat, summary, suite, command, elapsed_s, target_rows, campaign, scenarios)
    extra = across_seeds.markdown(acr)
    if extra:
        text = text.replace("\n## Over the whole suite", "\n" + extra + "\n## Over the whole suite", 1)
    write_text_atomic(p, text)
    paths.append(p)
    fig = across_seeds.poi_figure(acr, os.path.join(out_dir, "fig_probability_of_improvement.png"))
    if fig:
        paths.append(fig)
    paths += scenario_figures(flat, out_dir)
    return paths
