"""Reference policies with stable-baselines3's ``predict`` signature.

Evaluation treats these and learned SB3 models alike:
``action, state = policy.predict(obs, state=None, episode_start=None, deterministic=True)``.
``obs`` is one observation ``(obs_dim,)`` or a batch ``(n, obs_dim)``; the action has the
matching shape. Policies that need another filter variant than the RAUKF say so in ``variant``,
which the evaluation passes to ``env.reset(options={"variant": ...})``.

| name | filter | action |
|---|---|---|
| `paper` | RAUKF | 0: the paper's gamma = 0.01, threshold chi2(3) at alpha = 0.01, mu = 15 |
| `ukf` | UKF (no adaptation) | ignored |
| `q_only` | AUKF (Q-adaptation only) | 0 (paper gamma) |
| `r_only` | RUKF (R-adaptation only) | 0 (paper threshold) |
| `oracle` | UKF with the analytic Q | ignored |
| `constant(gamma, threshold[, mu, pf_threshold, pf_cap_deg_h, pf_refractory_s, q_max_ratio])` | RAUKF | the action that maps to these values |
| `process_fault` | RAUKF + process-fault response | the paper's gamma and threshold, the response on at the filter config's settings (the benchmark's `raukf_pf`) |
| `random` | RAUKF | uniform in [-1, 1], seeded |
"""

from __future__ import annotations

from typing import Any

import numpy as np

from raukf_gym.envs.config import OFF_AT_ZERO_NAMES, EnvConfig


class Policy:
    """Base class: a constant action per observation, and the filter variant it needs."""

    name = "policy"
    variant = "raukf"

    def __init__(self, env_cfg: EnvConfig | None = None):
        self.env_cfg = env_cfg or EnvConfig()
        self.action_dim = len(self.env_cfg.action.learned())

    def action(self, n: int) -> np.ndarray:
        return np.zeros((n, self.action_dim), dtype=np.float32)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation)
        single = obs.ndim == 1
        a = self.action(1 if single else obs.shape[0])
        return (a[0] if single else a), state

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name})"


class PaperPolicy(Policy):
    name = "paper"


class UKFPolicy(Policy):
    name = "ukf"
    variant = "ukf"


class QOnlyPolicy(Policy):
    name = "q_only"
    variant = "aukf"


class ROnlyPolicy(Policy):
    name = "r_only"
    variant = "rukf"


class OraclePolicy(Policy):
    name = "oracle"
    variant = "oracle"


class ConstantPolicy(Policy):
    """Fixed settings throughout (gamma, threshold and any other learnable parameter; the rest at
    action 0): the static baseline (e.g. the tuned constant). ``pf_threshold`` and ``q_max_ratio``
    take inf for "none" (response off, no Q ceiling)."""

    def __init__(
        self,
        gamma: float,
        chi2_threshold: float,
        mu: float | None = None,
        env_cfg: EnvConfig | None = None,
        pf_threshold: float | None = None,
        pf_cap_deg_h: float | None = None,
        pf_refractory_s: float | None = None,
        q_max_ratio: float | None = None,
    ):
        super().__init__(env_cfg)
        cfg = self.env_cfg
        values = {
            "gamma": gamma,
            "chi2_threshold": chi2_threshold,
            "mu": mu,
            "pf_threshold": pf_threshold,
            "pf_cap_deg_h": pf_cap_deg_h,
            "pf_refractory_s": pf_refractory_s,
            "q_max_ratio": q_max_ratio,
        }
        centers = cfg.centers()
        learned = cfg.action.learned()
        for name, v in values.items():
            if v is not None and name not in learned and not (name in OFF_AT_ZERO_NAMES and not np.isfinite(v)):
                raise ValueError(f"constant policy: {name} = {v} is not part of this env's action (action.{name}.learn is false)")
        act = []
        for name in learned:
            p = getattr(cfg.action, name)
            v = values[name] if values[name] is not None else centers[name]
            if not (p.lo <= v <= p.hi or (p.off_at_zero and v == np.inf)):
                raise ValueError(f"constant policy: {name} = {v} outside the action range [{p.lo}, {p.hi}]" + (" (inf: the response off)" if p.off_at_zero else ""))
            act.append(float(p.to_action(v, centers[name])))
        self._a = np.array(act, dtype=np.float32)
        self.values = {k: v for k, v in values.items() if v is not None}
        self.name = "constant(" + ", ".join(f"{k}={v:.4g}" for k, v in self.values.items()) + ")"

    def action(self, n: int) -> np.ndarray:
        return np.tile(self._a, (n, 1))


class RandomPolicy(Policy):
    name = "random"

    def __init__(self, env_cfg: EnvConfig | None = None, seed: int = 0):
        super().__init__(env_cfg)
        self.rng = np.random.default_rng(seed)

    def action(self, n: int) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, (n, self.action_dim)).astype(np.float32)


class ProcessFaultPolicy(ConstantPolicy):
    """The paper's gamma and threshold with the process-fault response on at the filter config's
    settings: through the env, the benchmark's ``raukf_pf``."""

    def __init__(self, env_cfg: EnvConfig | None = None):
        cfg = env_cfg or EnvConfig()
        f = cfg.filter
        pf = f.process_fault
        super().__init__(f.gamma, f.chi2_threshold, env_cfg=cfg, pf_threshold=pf.threshold, pf_cap_deg_h=pf.bump_cap_deg_h, pf_refractory_s=pf.refractory_s)
        self.name = "process_fault"


REFERENCE_POLICIES = {
    "paper": PaperPolicy,
    "ukf": UKFPolicy,
    "q_only": QOnlyPolicy,
    "r_only": ROnlyPolicy,
    "oracle": OraclePolicy,
    "random": RandomPolicy,
    "process_fault": ProcessFaultPolicy,
}


def make_policy(name: str, env_cfg: EnvConfig | None = None, **kwargs: Any) -> Policy:
    """A reference policy by name (``constant`` takes ``gamma``, ``chi2_threshold``, ``mu``)."""
    if name == "constant":
        return ConstantPolicy(env_cfg=env_cfg, **kwargs)
    if name not in REFERENCE_POLICIES:
        raise ValueError(f"unknown policy {name!r}; allowed: {sorted(REFERENCE_POLICIES) + ['constant']}")
    return REFERENCE_POLICIES[name](env_cfg=env_cfg, **kwargs)
