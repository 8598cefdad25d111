"""Environment configuration: scenario distribution, decision interval, action, reward.

Loaded from YAML (``configs/envs/*.yaml``) or built in code; validated like every config
(:mod:`raukf_gym.validation`). The defaults are the training distribution of ``RAUKF-v2``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from raukf_gym.filter.config import FilterConfig
from raukf_gym.sim.faults import AXES, FAULT_KINDS, GYRO_FAULT_KINDS, FaultConfig
from raukf_gym.sim.orbit import OrbitParams
from raukf_gym.sim.scenario import ScenarioConfig
from raukf_gym.validation import ConfigError, from_mapping, param


@dataclass(frozen=True)
class ActionParam:
    """One adaptation parameter: learned (part of the action) or fixed at the filter config value.

    Action ``a`` in [-1, 1] maps to the value piecewise around ``center`` (default: the filter
    config's value, i.e. the paper's), so that ``a = 0`` is exactly the paper setting:

    - log scale: ``center * (hi / center) ** a`` for ``a >= 0``, ``center * (lo / center) ** -a`` below;
    - linear: ``center + a (hi - center)`` for ``a >= 0``, ``center + a (center - lo)`` below
      (mu is rounded to an integer);
    - ``off_at_zero`` (the process-fault threshold, the Q ceiling): ``a <= 0`` is the paper's
      "none" (the response off, no ceiling: value inf), so action 0 is the paper filter; ``a > 0``
      maps to ``hi * (lo / hi) ** a``, from ``hi`` (hardly ever in effect) at ``a -> 0+`` down to
      ``lo`` at ``a = 1``.

    One-sided: ``center`` may equal ``lo`` (actions below 0 all map to ``center``: the parameter
    never goes below action 0's value) or ``hi`` (it never goes above it).

    ``hold``: during ``startup_hold_s`` the parameter keeps the filter config's value whatever the
    action (settings that can make the acquisition of the initial error converge wrong); else the
    action's value is in force from the first decision. ``hold_value: center`` holds it at the
    value action 0 maps to instead (the Q ceiling, whose paper value, none, loses the filter when
    R is too small, but which a learned tuner should not move during the acquisition either).
    """

    learn: bool = param(True, doc="part of the action (else fixed at the filter config value)")
    lo: float = param(1e-4, lo=0.0, lo_open=True, doc="value at action -1")
    hi: float = param(1.0, lo=0.0, lo_open=True, doc="value at action +1")
    log: bool = param(True, doc="log-scale mapping")
    center: float | None = param(None, lo=0.0, lo_open=True, doc="value at action 0 (null: the filter config value)")
    off_at_zero: bool = param(False, doc="a <= 0 is 'none' (process-fault response off, no Q ceiling: inf); a > 0 maps to hi .. lo (log)")
    hold: bool = param(True, doc="the filter config's value during startup_hold_s, whatever the action")
    hold_value: str = param("paper", choices=("paper", "center"), doc="what hold keeps in force: the filter config's value (paper) or action 0's (center)")

    def check(self, where: str) -> None:
        if not self.lo < self.hi:
            raise ConfigError(f"{where}: lo = {self.lo} must be < hi = {self.hi}")
        if self.center is not None and not self.lo <= self.center <= self.hi:
            raise ConfigError(f"{where}.center = {self.center} is out of range: allowed lo = {self.lo} <= center <= hi = {self.hi}")

    def to_value(self, a: np.ndarray, center: float) -> np.ndarray:
        a = np.asarray(a, dtype=float)
        if self.off_at_zero:
            return np.where(a > 0, self.hi * (self.lo / self.hi) ** np.clip(a, 0.0, 1.0), np.inf)
        c = self.center if self.center is not None else center
        if self.log:
            return np.where(a >= 0, c * (self.hi / c) ** np.abs(a), c * (self.lo / c) ** np.abs(a))
        return np.where(a >= 0, c + a * (self.hi - c), c + a * (c - self.lo))

    def to_action(self, value: np.ndarray | float, center: float) -> np.ndarray:
        v = np.asarray(value, dtype=float)
        if self.off_at_zero:
            with np.errstate(divide="ignore", invalid="ignore"):
                return np.where(np.isfinite(v), np.log(np.clip(v, self.lo, self.hi) / self.hi) / np.log(self.lo / self.hi), 0.0)
        c = self.center if self.center is not None else center
        # a one-sided range (center at lo or hi) has no span on that side: a value past it is -1 or 1
        with np.errstate(divide="ignore", invalid="ignore"):
            if self.log:
                up, down = np.log(v / c) / np.log(self.hi / c), -np.log(v / c) / np.log(self.lo / c)
            else:
                up, down = (v - c) / (self.hi - c), (v - c) / (c - self.lo)
        up = up if self.hi > c else np.where(v > c, 1.0, 0.0)
        down = down if self.lo < c else np.full_like(v, -1.0)
        return np.where(v >= c, up, down)


#: the adaptation parameters an action can set, in action order (the learned ones)
ACTION_NAMES = ("gamma", "chi2_threshold", "mu", "pf_threshold", "pf_cap_deg_h", "pf_refractory_s", "q_max_ratio")
#: the parameters whose ``off_at_zero`` mapping means "none" (inf) at a <= 0
OFF_AT_ZERO_NAMES = ("pf_threshold", "q_max_ratio")


@dataclass(frozen=True)
class ActionConfig:
    """Which adaptation parameters the agent sets, and their ranges.

    gamma (Q low-pass factor), chi2_threshold (fault test), mu (R window) are the paper's;
    pf_threshold (process-fault detection, ``off_at_zero``: action <= 0 is the response off),
    pf_cap_deg_h (largest gyro-bias bump) and pf_refractory_s (time between detections) set the
    process-fault response (:mod:`raukf_gym.filter.process_fault`); q_max_ratio (``off_at_zero``:
    action <= 0 is no ceiling, the paper) caps the adapted Q's diagonal at a multiple of Q0's. It
    is not held during the start-up: an R that is too small makes the paper's Q adaptation run away
    in the first hour, before the hold ends (issue 11)."""

    gamma: ActionParam = param(default_factory=lambda: ActionParam(True, 1e-4, 1.0, True))
    chi2_threshold: ActionParam = param(default_factory=lambda: ActionParam(True, 1.0, 1000.0, True))
    mu: ActionParam = param(default_factory=lambda: ActionParam(False, 2.0, 60.0, False))
    pf_threshold: ActionParam = param(default_factory=lambda: ActionParam(True, 10.0, 1000.0, True, None, True))
    pf_cap_deg_h: ActionParam = param(default_factory=lambda: ActionParam(True, 5.0, 300.0, True))
    pf_refractory_s: ActionParam = param(default_factory=lambda: ActionParam(True, 100.0, 10000.0, True))
    q_max_ratio: ActionParam = param(default_factory=lambda: ActionParam(True, 0.25, 10000.0, True, None, True, False))

    def check(self, where: str) -> None:
        if self.gamma.hi > 1.0:
            raise ConfigError(f"{where}.gamma.hi = {self.gamma.hi} is out of range: allowed 0 < hi <= 1")
        for name in ACTION_NAMES:
            if getattr(self, name).off_at_zero and name not in OFF_AT_ZERO_NAMES:
                raise ConfigError(f"{where}.{name}.off_at_zero: allowed only for {' and '.join(OFF_AT_ZERO_NAMES)}")

    def learned(self) -> list[str]:
        return [n for n in ACTION_NAMES if getattr(self, n).learn]


REWARD_KINDS = ("episode_gain", "relative_log", "relative_mse", "log_error", "rmse_gain")
REWARD_REFERENCES = ("paper", "action_zero")


@dataclass(frozen=True)
class RewardConfig:
    """Reward per decision interval (see the env docstring for the formulas)."""

    kind: str = param(
        "episode_gain",
        choices=REWARD_KINDS,
        doc="episode_gain: the return is N (1 - MSE / MSE_ref) over the scored window, monotone in the episode's RMSE; "
        "rmse_gain: the return is N (RMSE_ref - RMSE) / 1 deg over it, so its expectation is N times the gain in the mean episode RMSE; "
        "relative_log: log10 error vs the reference; relative_mse: squared-error gain over it, running per-episode scale; log_error: -log10 error",
    )
    # episode_gain's reference is the setting an untrained policy starts from, so its gains are
    # gains over that policy; the paper reference keeps the v1 rewards
    reference: str = param(
        "paper",
        choices=REWARD_REFERENCES,
        doc="the reference filter of the relative kinds: paper (the filter config's settings) or action_zero (the settings action 0 maps to: the action centres)",
    )
    score_from_fraction: float = param(
        0.25,
        lo=0.0,
        hi=1.0,
        hi_open=True,
        doc="episode_gain, rmse_gain: intervals that start at or after this fraction of the episode are scored (the evaluation's RMSE window [T/4, T))",
    )
    clip: float | None = param(
        None, lo=0.0, lo_open=True, hi=1e4, doc="|reward| bound of the error term (null: 50 for episode_gain, rmse_gain and relative_mse, 5 for the log kinds)"
    )
    # losing to the paper settings costs more than beating them earns: the log reward alone lets
    # the large gains on healthy data pay for a worse response to a fault
    harm_weight: float = param(4.0, lo=1.0, hi=100.0, doc="relative_log / relative_mse only: factor on a negative term (agent worse than the reference)")
    error_floor_deg: float = param(1e-3, lo=1e-9, hi=1.0, doc="[deg] errors below this count as this (log terms; episode_gain's reference MSE floor)")
    divergence_penalty: float = param(
        -20.0,
        lo=-1e4,
        hi=0.0,
        doc="reward of a step on which the filter diverges (episode_gain, rmse_gain: -clip for that interval and every scored interval left instead)",
    )
    nees_weight: float = param(0.0, lo=0.0, hi=100.0, doc="weight of -|log10(NEES / 3)|")
    # a pull towards action 0 (the settings the policy is centred on): a deviation has to pay for
    # itself on the training distribution, which limits what it costs on scenarios outside it
    action_cost: float = param(0.0, lo=0.0, hi=100.0, doc="weight of -mean(a^2) per decision, a the action in [-1, 1] after clipping (0: off)")
    mag_bias_weight: float = param(0.0, lo=0.0, hi=100.0, doc="weight of -log10(1 + RMS magnetometer-bias error / 10 nT)")

    @property
    def clip_value(self) -> float:
        if self.clip is not None:
            return float(self.clip)
        return 50.0 if self.kind in ("episode_gain", "rmse_gain", "relative_mse") else 5.0

    @property
    def uses_reference(self) -> bool:
        return self.kind in ("episode_gain", "rmse_gain", "relative_log", "relative_mse")


@dataclass(frozen=True)
class FaultDistribution:
    """How faults are drawn for an episode (one fault at most)."""

    probability: float = param(0.6, lo=0.0, hi=1.0, doc="chance that an episode has a fault")
    kinds: tuple[str, ...] = param(
        ("mag_bias_step", "mag_drift", "mag_noise", "mag_spikes", "mag_stuck", "mag_scale", "gyro_bias_step", "gyro_bias_ramp"), choices=FAULT_KINDS
    )
    # gyro faults as likely as all magnetometer faults together: the low threshold and small
    # gamma that are best on healthy data are the worst response to them (the filter stops
    # trusting the magnetometer, or adapts Q too slowly, while the gyro is off)
    kind_weights: dict[str, float] = param(default_factory=lambda: {"gyro_bias_step": 3.0, "gyro_bias_ramp": 3.0}, doc="relative chance of a kind (unlisted kinds: 1)")
    axes: tuple[str, ...] = param(("x", "y", "z"), choices=AXES)
    start_fraction: tuple[float, ...] = param((0.3, 0.8), lo=0.0, hi=1.0, length=2, doc="fault start as a fraction of the episode")
    duration_s: tuple[float, ...] = param((50.0, 500.0), lo=1.0, length=2, doc="[s] log-uniform (magnetometer faults)")
    gyro_duration_s: tuple[float, ...] = param((500.0, 8000.0), lo=1.0, length=2, doc="[s] log-uniform (gyro-bias steps and ramps)")
    bias_step_nT: tuple[float, ...] = param((2000.0, 30000.0), lo=0.0, length=2, doc="[nT] log-uniform, random sign")
    drift_nT_s: tuple[float, ...] = param((10.0, 200.0), lo=0.0, length=2, doc="[nT/s] log-uniform, random sign")
    noise_nT: tuple[float, ...] = param((1000.0, 10000.0), lo=0.0, length=2, doc="[nT] log-uniform")
    spike_nT: tuple[float, ...] = param((3000.0, 30000.0), lo=0.0, length=2, doc="[nT] log-uniform")
    scale: tuple[float, ...] = param((0.05, 0.5), lo=0.0, length=2, doc="[-] log-uniform, random sign")
    gyro_bias_step_deg_h: tuple[float, ...] = param((1.0, 60.0), lo=0.0, length=2, doc="[deg/h] log-uniform, random sign")
    gyro_bias_ramp_deg_h_h: tuple[float, ...] = param((1.0, 60.0), lo=0.0, length=2, doc="[deg/h per hour] log-uniform, random sign")

    def check(self, where: str) -> None:
        for k, w in self.kind_weights.items():
            if k not in FAULT_KINDS:
                raise ConfigError(f"{where}.kind_weights.{k}: unknown fault kind; allowed {list(FAULT_KINDS)}")
            if not (w >= 0 and np.isfinite(w)):
                raise ConfigError(f"{where}.kind_weights.{k} = {w} is out of range: allowed 0 <= weight")
        if sum(self.kind_weights.get(k, 1.0) for k in self.kinds) <= 0:
            raise ConfigError(f"{where}.kind_weights: the kinds in use all have weight 0")
        for name in (
            "start_fraction",
            "duration_s",
            "gyro_duration_s",
            "bias_step_nT",
            "drift_nT_s",
            "noise_nT",
            "spike_nT",
            "scale",
            "gyro_bias_step_deg_h",
            "gyro_bias_ramp_deg_h_h",
        ):
            a, b = getattr(self, name)
            if a > b:
                raise ConfigError(f"{where}.{name} = [{a}, {b}] must have lo <= hi")
        if not self.kinds:
            raise ConfigError(f"{where}.kinds must name at least one of {list(FAULT_KINDS)}")


@dataclass(frozen=True)
class ScenarioDistribution:
    """Per-episode randomisation around the base scenario (ranges are [lo, hi], uniform unless noted)."""

    orbits: tuple[OrbitParams, ...] = param(
        default_factory=lambda: (
            OrbitParams(),
            OrbitParams(altitude_km=450.0, inclination_deg=51.6, raan_deg=120.0),
            OrbitParams(altitude_km=700.0, inclination_deg=98.2, raan_deg=240.0),
            OrbitParams(altitude_km=600.0, inclination_deg=75.0, raan_deg=60.0, epoch="2024-06-01T00:00:00"),
        ),
        doc="orbits drawn uniformly; a short list keeps the field cache warm",
    )
    initial_error_deg: tuple[float, ...] = param((0.0, 40.0), lo=0.0, hi=180.0, length=2, doc="[deg] per axis, random sign")
    mag_bias_nT: tuple[float, ...] = param((0.0, 5000.0), lo=0.0, length=2, doc="[nT] per axis, random sign")
    # the filter's R stays filter.measurement_sigma_nT (300 nT): the true noise is 0.5-3x what the
    # filter assumes, as for a flight filter whose sensor noise is known only roughly
    mag_sigma_nT: tuple[float, ...] = param(
        (150.0, 900.0), lo=0.0, lo_open=True, length=2, doc="[nT] true magnetometer noise, log-uniform (the filter's R is built for filter.measurement_sigma_nT)"
    )
    gyro_noise_scale: tuple[float, ...] = param((0.3, 3.0), lo=0.0, lo_open=True, length=2, doc="factor on sigma_v and sigma_u, log-uniform")
    gyro_bias_deg_h: tuple[float, ...] = param((0.0, 1.0), lo=0.0, length=2, doc="[deg/h] per axis, random sign")
    tumble_rad_s: tuple[float, ...] = param((0.0, 0.003), lo=0.0, hi=1.0, length=2, doc="[rad/s] per axis on top of the base rate, random sign")
    faults: FaultDistribution = param(default_factory=FaultDistribution)

    def check(self, where: str) -> None:
        if not self.orbits:
            raise ConfigError(f"{where}.orbits must hold at least one orbit")
        for name in ("initial_error_deg", "mag_bias_nT", "mag_sigma_nT", "gyro_noise_scale", "gyro_bias_deg_h", "tumble_rad_s"):
            a, b = getattr(self, name)
            if a > b:
                raise ConfigError(f"{where}.{name} = [{a}, {b}] must have lo <= hi")


@dataclass(frozen=True)
class LostResetConfig:
    """Re-initialising a lost filter (beyond the paper; off by default, :mod:`raukf_gym.envs.lost_reset`).

    After a decision interval, a filter whose slow mean NIS (1000-s time constant, as
    ``nis_mean_slow``) has stayed at or above ``nis_ratio`` x healthy for ``for_s`` restarts its
    covariances: P to the initial P with the gyro-bias block at ``gyro_bias_sigma_deg_h``, Q to its
    initial Q, the R window emptied; the estimates are kept. It does not fire while the raw field
    magnitude looks faulty: the interval mean of ``| |y| - |B_ref| |`` (the measurement against the
    filter's field model, no bias estimate involved) must have stayed below ``field_gate_nT`` on
    every interval since the filter was last below the trigger (and, optionally, for the last
    ``field_lookback_s``), and not before ``after_s``. Flight data only, never truth.
    """

    enabled: bool = param(False, doc="re-initialise lost filters (off: the filter as before, bit for bit)")
    nis_ratio: float = param(30.0, lo=1.0, hi=1e6, doc="trigger: the slow mean NIS at or above this x its healthy 3")
    for_s: float = param(300.0, lo=0.0, hi=1e6, doc="[s] ... for at least this long (whole decision intervals)")
    cooldown_s: float = param(3000.0, lo=0.0, hi=1e6, doc="[s] at least this long between two resets of one filter")
    gyro_bias_sigma_deg_h: float = param(
        30.0, lo=1e-3, hi=1e4, doc="[deg/h] 1-sigma of the gyro-bias block after a reset (attitude and magnetometer-bias blocks: the initial P's)"
    )
    field_gate_nT: float = param(
        8000.0, lo=1.0, hi=1e6, doc="[nT] no reset while the interval mean of | |y| - |B_ref| | has reached this since the filter was last below the trigger"
    )
    field_lookback_s: float = param(
        0.0, lo=0.0, hi=1e6, doc="[s] ... nor on any interval of the last field_lookback_s (a fault shortly before the slow NIS rose)"
    )
    after_s: float = param(0.0, lo=0.0, hi=1e6, doc="[s] no reset before this time of the episode (e.g. the initial acquisition)")


@dataclass(frozen=True)
class EnvConfig:
    """Everything one environment needs."""

    scenario: ScenarioConfig = param(default_factory=ScenarioConfig, doc="base scenario (duration set by episode_duration_s)")
    filter: FilterConfig = param(default_factory=FilterConfig)
    randomize: ScenarioDistribution | None = param(default_factory=ScenarioDistribution, doc="null: the base scenario every episode")
    episode_duration_s: float = param(20000.0, lo=1.0, hi=1e6, doc="[s] simulated time per episode")
    decision_interval_s: float = param(100.0, lo=1.0, hi=1e5, doc="[s] filter time per env step")
    # a learned tuner that lowers the threshold while the filter is still acquiring a large
    # initial error can make it converge to a wrong attitude; it engages after the acquisition
    startup_hold_s: float = param(
        4000.0, lo=0.0, hi=1e6, doc="[s] decisions that start before this run the filter config's (paper) value of every held parameter (action.*.hold)"
    )
    filter_knows_mag_sigma: bool = param(
        False,
        doc="TRUTH INPUT: the filter's R uses the episode's true magnetometer noise "
        "(no flight filter knows it; off by default, the filter's R is filter.measurement_sigma_nT)",
    )
    action: ActionConfig = param(default_factory=ActionConfig)
    reward: RewardConfig = param(default_factory=RewardConfig)
    obs_stack: int = param(
        1, lo=1, hi=16,
        doc="frame stacking: the observation is the last obs_stack observations, newest first (obs_stack frames of the table's entries); "
        "a new episode fills every frame with its first observation",
    )  # fmt: skip
    lost_reset: LostResetConfig = param(default_factory=LostResetConfig, doc="re-initialise a filter that stays lost (off by default)")
    record: bool = param(False, doc="keep per-step filter records of the episode (evaluation)")

    def check(self, where: str) -> None:
        dt = self.scenario.dt_s
        for name in ("episode_duration_s", "decision_interval_s"):
            v = getattr(self, name) / dt
            if abs(v - round(v)) > 1e-9 * max(1.0, v):
                raise ConfigError(f"{where}.{name} = {getattr(self, name)} must be a whole number of scenario.dt_s = {dt}")
        if self.decision_interval_s > self.episode_duration_s:
            raise ConfigError(
                f"{where}.decision_interval_s = {self.decision_interval_s} is out of range: allowed decision_interval_s <= episode_duration_s = {self.episode_duration_s}"
            )
        k = self.episode_duration_s / self.decision_interval_s
        if abs(k - round(k)) > 1e-9 * max(1.0, k):
            raise ConfigError(
                f"{where}.decision_interval_s = {self.decision_interval_s:g} must divide episode_duration_s = {self.episode_duration_s:g} "
                f"into whole decisions ({k:.4g} is not whole)"
            )
        for name, value in self.centers().items():
            p = getattr(self.action, name)
            if p.learn and not p.off_at_zero and not p.lo <= value <= p.hi:
                raise ConfigError(f"{where}.action.{name}: the filter config value {value:g} (action 0) is out of range: allowed lo = {p.lo:g} <= value <= hi = {p.hi:g}")
        if self.action.mu.learn and self.action.mu.hi > self.filter.mu_max:
            raise ConfigError(f"{where}.action.mu.hi = {self.action.mu.hi} is out of range: allowed <= filter.mu_max = {self.filter.mu_max}")

    def centers(self) -> dict[str, float]:
        """The value of each parameter at action 0: its ``center`` or the filter config value
        (the process-fault threshold and the Q ceiling: inf, none, as in the paper filter)."""
        return {k: (getattr(self.action, k).center or v) for k, v in self.paper_values().items()}

    def paper_values(self) -> dict[str, float]:
        """The filter config's settings: the paper's gamma, threshold and mu, the process-fault
        response off (threshold inf) with the config's cap and refractory time, the config's Q
        ceiling (inf: none, the paper)."""
        f = self.filter
        pf = f.process_fault
        return {
            "gamma": f.gamma,
            "chi2_threshold": f.chi2_threshold,
            "mu": float(f.mu),
            "pf_threshold": np.inf,
            "pf_cap_deg_h": pf.bump_cap_deg_h,
            "pf_refractory_s": pf.refractory_s,
            "q_max_ratio": f.q_ceiling_ratio,
        }

    @property
    def interval_steps(self) -> int:
        return int(round(self.decision_interval_s / self.scenario.dt_s))

    @property
    def startup_hold_steps(self) -> int:
        """Sample index of the first decision that starts at or after ``startup_hold_s``: decisions
        starting before it run the paper settings."""
        return int(math.ceil(self.startup_hold_s / self.decision_interval_s - 1e-9)) * self.interval_steps

    @property
    def max_episode_steps(self) -> int:
        """Env steps per episode: episode duration / decision interval (a whole number, checked)."""
        return int(round(self.episode_duration_s / self.decision_interval_s))

    @property
    def n_samples(self) -> int:
        return int(round(self.episode_duration_s / self.scenario.dt_s))


def env_config_from(config: EnvConfig | dict | str | None, **overrides) -> EnvConfig:
    """An :class:`EnvConfig` from an instance, a mapping, a YAML path or None (defaults).

    ``overrides`` replace top-level fields (e.g. ``decision_interval_s=20``), validated.
    """
    from raukf_gym.config import read_yaml
    from raukf_gym.validation import to_mapping

    if config is None:
        data: dict = {}
    elif isinstance(config, EnvConfig):
        data = to_mapping(config)
    elif isinstance(config, str):
        data = dict(read_yaml(config))
    elif isinstance(config, dict):
        data = dict(config)
    else:
        raise ConfigError(f"env config must be an EnvConfig, a mapping or a YAML path, got {type(config).__name__}")
    data.update({k: (to_mapping(v) if dataclasses.is_dataclass(v) else v) for k, v in overrides.items()})
    return from_mapping(EnvConfig, data, "env")


def paper_env_config(fault: bool = False, **overrides) -> EnvConfig:
    """The paper scenario (no randomisation, 40000 s), nominal or with the paper's fault."""
    from raukf_gym.config import load_config
    from raukf_gym.validation import to_mapping

    exp = load_config()
    faults = exp.benchmark.scenarios["fault"].faults if fault else ()
    sc = dataclasses.replace(exp.scenario, faults=faults)
    base = {
        "scenario": to_mapping(sc),
        "filter": to_mapping(exp.filter),
        "randomize": None,
        "episode_duration_s": exp.scenario.duration_s,
        "decision_interval_s": 100.0,
        "filter_knows_mag_sigma": False,  # the paper scenario's noise is the nominal 300 nT anyway
    }
    base.update({k: (to_mapping(v) if dataclasses.is_dataclass(v) else v) for k, v in overrides.items()})
    return from_mapping(EnvConfig, base, "env")


def draw_scenario(cfg: EnvConfig, rng: np.random.Generator) -> ScenarioConfig:
    """One episode's scenario: the base scenario randomised by ``cfg.randomize`` with ``rng``."""
    base = dataclasses.replace(cfg.scenario, duration_s=cfg.episode_duration_s)
    d = cfg.randomize
    if d is None:
        return base

    def uni(r):
        return float(rng.uniform(r[0], r[1]))

    def logu(r):
        return float(np.exp(rng.uniform(np.log(r[0]), np.log(r[1])))) if r[0] > 0 else uni(r)

    def signed(r, n=3):
        return tuple(float(v) for v in rng.choice([-1.0, 1.0], n) * rng.uniform(r[0], r[1], n))

    orbit = d.orbits[int(rng.integers(len(d.orbits)))]
    err = signed(d.initial_error_deg)
    scale = logu(d.gyro_noise_scale)
    w0 = tuple(float(a + b) for a, b in zip(base.spacecraft.initial_rate_rad_s, signed(d.tumble_rad_s)))
    sc = dataclasses.replace(
        base,
        orbit=orbit,
        spacecraft=dataclasses.replace(base.spacecraft, initial_rate_rad_s=w0),
        gyro=dataclasses.replace(
            base.gyro,
            sigma_v_rad_s05=base.gyro.sigma_v_rad_s05 * scale,
            sigma_u_rad_s15=base.gyro.sigma_u_rad_s15 * scale,
            initial_bias_deg_h=signed(d.gyro_bias_deg_h),
        ),
        magnetometer=dataclasses.replace(base.magnetometer, sigma_nT=logu(d.mag_sigma_nT), bias_nT=signed(d.mag_bias_nT)),
        initial_error=dataclasses.replace(base.initial_error, roll_deg=err[0], pitch_deg=err[1], yaw_deg=err[2]),
        faults=(),
    )
    f = d.faults
    if rng.random() < f.probability:
        w = np.array([f.kind_weights.get(k, 1.0) for k in f.kinds])
        kind = f.kinds[int(np.searchsorted(np.cumsum(w / w.sum()), rng.random(), side="right").clip(0, len(w) - 1))]
        axis = f.axes[int(rng.integers(len(f.axes)))]
        t0 = uni(f.start_fraction) * cfg.episode_duration_s
        dur = logu(f.gyro_duration_s if kind in GYRO_FAULT_KINDS else f.duration_s)
        sign = float(rng.choice([-1.0, 1.0]))
        size = {
            "mag_bias_step": sign * logu(f.bias_step_nT),
            "mag_drift": sign * logu(f.drift_nT_s),
            "mag_noise": logu(f.noise_nT),
            "mag_spikes": logu(f.spike_nT),
            "mag_scale": sign * logu(f.scale),
            "gyro_bias_step": sign * logu(f.gyro_bias_step_deg_h),
            "gyro_bias_ramp": sign * logu(f.gyro_bias_ramp_deg_h_h),
        }.get(kind, 0.0)
        t0 = min(round(t0 / base.dt_s) * base.dt_s, cfg.episode_duration_s - base.dt_s)
        sc = dataclasses.replace(sc, faults=(FaultConfig(kind=kind, axis=axis, t_start_s=t0, duration_s=dur, size=size),))
    return sc


class PaperScenarios:
    """Scenario source of the paper envs: the paper scenario, with the paper's fault when
    ``fault`` (the make kwarg) or ``reset(options={"fault": ...})`` asks for it."""

    def __init__(self, cfg: EnvConfig, fault: bool):
        from raukf_gym.config import load_config

        self.cfg = cfg
        self.fault = bool(fault)
        self.faults = load_config().benchmark.scenarios["fault"].faults

    def __call__(self, rng: np.random.Generator, options: dict) -> ScenarioConfig:
        sc = draw_scenario(self.cfg, rng)
        return dataclasses.replace(sc, faults=self.faults if options.get("fault", self.fault) else ())
