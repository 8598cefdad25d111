"""Re-initialising a filter that stays lost (``EnvConfig.lost_reset``; off by default).

A filter that has converged to a wrong attitude keeps a small P, so it trusts its wrong state,
and the R scaling reads every innovation as a measurement fault: it can stay lost for thousands
of seconds. Flight software answers a persistent divergence by restarting the filter's
covariances. This supervisor does that between decision intervals, for every filter row of an
:class:`~raukf_gym.envs.core.EnvCore` alike (learners and reward references), from flight data
only:

- trigger: the slow mean NIS (``log10(mean NIS / 3)`` low-passed with the observation's 1000-s
  time constant, the same recursion as ``nis_mean_slow``) at or above ``log10(nis_ratio)`` on
  consecutive intervals for at least ``for_s``, and at least ``cooldown_s`` after the filter's
  last reset;
- gate: the raw field magnitude healthy, i.e. the interval mean of ``| |y| - |B_ref| |`` below
  ``field_gate_nT`` on every interval since the filter was last below the trigger (a missing
  sample counts as faulty). It uses the measurement and the filter's field model, not the
  bias estimate: a lost filter's bias estimate is itself corrupted, which hides a healthy
  magnetometer from the estimate-based residual (``results/README.md``, issue 11). Optional
  stricter gates: no faulty interval within the last ``field_lookback_s`` (a fault that ended
  before the slow NIS rose), no reset before ``after_s`` (the initial acquisition). No
  magnitude check sees a bias step that keeps ``|y|`` (one that reverses the field's
  component along its axis);
- reset: P to the initial P with the gyro-bias block at ``gyro_bias_sigma_deg_h``, Q to the
  filter's initial Q, the R window emptied; the attitude and bias estimates are kept.

One numpy pass per decision interval over the batch; the filter steps stay compiled.
"""

from __future__ import annotations

import math

import numpy as np

from raukf_gym.envs.config import EnvConfig
from raukf_gym.envs.layout import NIS_HEALTHY, NIS_SLOW_TAU_S
from raukf_gym.filter import kernel as K
from raukf_gym.filter.batch import BatchFilter
from raukf_gym.filter.config import DEG_H

MISSING_RESIDUAL_NT = 1e6  # a missing sample's field-magnitude residual: faulty at any gate


def latch_faulty(faulty: np.ndarray | None, healthy: np.ndarray, triggered: np.ndarray, episode_start=None) -> np.ndarray:
    """Per row of a batch: has the magnetometer looked faulty on any interval since the trigger was
    last off (``faulty`` the previous interval's answer, None or a new batch size: none yet)? Rows
    at ``episode_start`` start afresh. The gate of this supervisor and of the recovery rule
    (``raukf_gym.evaluation.RecoverPolicy``, ``,recover_latched_nis=R``)."""
    if faulty is None or faulty.shape[0] != healthy.shape[0]:
        faulty = np.zeros(healthy.shape[0], bool)
    if episode_start is not None:
        faulty = faulty & ~np.asarray(episode_start, bool).reshape(-1)
    return ~healthy | (faulty & triggered)


class LostReset:
    """The supervisor of the filter rows of one env core (see the module docstring)."""

    def __init__(self, cfg: EnvConfig, bf: BatchFilter, n_traj: int, n_samples: int):
        lr = cfg.lost_reset
        self.cfg = lr
        self.bf = bf
        self.interval_s = float(cfg.decision_interval_s)
        self.level = math.log10(lr.nis_ratio)
        self.a_slow = 1.0 - math.exp(-self.interval_s / NIS_SLOW_TAU_S)
        P = cfg.filter.initial_P()
        for i in range(3, 6):
            P[i, i] = (lr.gyro_bias_sigma_deg_h * DEG_H) ** 2
        self.P_reset = P
        n_f = bf.n
        self.nis_slow = np.zeros(n_f)  # as the observation's memory: 0 (healthy) at the start
        self.lost_s = np.zeros(n_f)
        self.since_reset_s = np.full(n_f, np.inf)
        self.faulty = np.zeros(n_f, bool)
        self.since_faulty_s = np.full(n_f, np.inf)  # time since the last interval with a faulty field
        self.after_steps = lr.after_s / cfg.scenario.dt_s
        self.q_start = bf.Q.copy()  # each row's initial Q (the oracle's differs)
        #: resets per filter row in the current episode
        self.count = np.zeros(n_f, dtype=np.int64)
        # per trajectory row: cumulative | |y| - |B_ref| | [nT] over samples 0..k-1 at index k
        self.residual_cum = np.zeros((n_traj, n_samples + 2))

    def install(self, rows: list[int], traj_row: int, mag_nT: np.ndarray, b_ref_nT: np.ndarray) -> None:
        """A new episode on filter ``rows`` (reading trajectory ``traj_row``): fresh memory, and the
        episode's field-magnitude residuals (flight data: the measurements and the field model)."""
        r = np.abs(np.linalg.norm(mag_nT, axis=1) - np.linalg.norm(b_ref_nT, axis=1))
        r[~np.isfinite(r)] = MISSING_RESIDUAL_NT
        self.residual_cum[traj_row, 0] = 0.0
        self.residual_cum[traj_row, 1 : r.shape[0] + 1] = np.cumsum(r)
        self.nis_slow[rows] = 0.0
        self.lost_s[rows] = 0.0
        self.since_reset_s[rows] = np.inf
        self.faulty[rows] = False
        self.since_faulty_s[rows] = np.inf
        self.q_start[rows] = self.bf.Q[rows]
        self.count[rows] = 0

    def after_interval(self, stats: np.ndarray, steps_before: np.ndarray) -> np.ndarray:
        """Update every row's trigger and gate from the interval's statistics and reset the rows
        that fire; returns their indices."""
        bf = self.bf
        ran = bf.step - steps_before
        upd = stats[:, K.ST_UPDATES]
        nis_log = np.log10(np.maximum(stats[:, K.ST_NIS_SUM] / np.maximum(upd, 1.0), 1e-12) / NIS_HEALTHY)
        have = upd > 0
        self.nis_slow = np.where(have, self.nis_slow + self.a_slow * (nis_log - self.nis_slow), self.nis_slow)
        high = self.nis_slow >= self.level
        self.lost_s = np.where(high, self.lost_s + self.interval_s, 0.0)
        self.since_reset_s += self.interval_s
        # the interval's samples are those the filter read: measurement indices before+1 .. step
        cum, last = self.residual_cum, self.residual_cum.shape[1] - 1
        lo = np.minimum(steps_before + 1, last)
        hi = np.minimum(bf.step + 1, last)
        mean_residual = (cum[bf.traj_idx, hi] - cum[bf.traj_idx, lo]) / np.maximum(hi - lo, 1)
        healthy = (ran <= 0) | (mean_residual < self.cfg.field_gate_nT)
        self.faulty = latch_faulty(self.faulty, healthy, high)
        self.since_faulty_s = np.where(healthy, self.since_faulty_s + self.interval_s, 0.0)
        c = self.cfg
        fire = high & (self.lost_s >= c.for_s) & (self.since_reset_s >= c.cooldown_s) & ~self.faulty & ~bf.diverged & (ran > 0)
        fire &= (self.since_faulty_s >= c.field_lookback_s) & (bf.step >= self.after_steps)
        ids = np.nonzero(fire)[0]
        if ids.size:
            bf.P[ids] = self.P_reset
            bf.Q[ids] = self.q_start[ids]
            bf.innov_buf[ids] = 0.0
            bf.innov_count[ids] = 0
            self.since_reset_s[ids] = 0.0
            self.lost_s[ids] = 0.0
            self.count[ids] += 1
        return ids
