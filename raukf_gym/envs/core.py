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
from typing import Callable

import numpy as np

from raukf_gym.envs.config import EnvConfig, draw_scenario
from raukf_gym.filter import kernel as K
from raukf_gym.filter.batch import BatchFilter
from raukf_gym.metrics import RAD_S_TO_DEG_H
from raukf_gym.quaternion import error_angles_batch
from raukf_gym.sim.scenario import ScenarioConfig
from raukf_gym.sim.trajectory import Trajectory, generate_trajectory

#: observation entries: (name, low, high, description) -- the env docstring tables them
OBS_SPEC = [
    ("nis_mean", -5.0, 8.0, "log10(mean NIS / 3) over the interval (0 when healthy)"),
    ("nis_max", -5.0, 8.0, "log10(max NIS / 3) over the interval"),
    ("flagged_fraction", 0.0, 1.0, "share of the interval's samples the chi-square test flagged"),
    ("nu_mean_x", -20.0, 20.0, "mean whitened innovation (P_yy + R)^-1/2 e, x"),
    ("nu_mean_y", -20.0, 20.0, "same, y"),
    ("nu_mean_z", -20.0, 20.0, "same, z"),
    ("nu_std_x", -3.0, 4.0, "log10 standard deviation of the whitened innovation, x (0 when healthy)"),
    ("nu_std_y", -3.0, 4.0, "same, y"),
    ("nu_std_z", -3.0, 4.0, "same, z"),
    ("log_p_attitude", -5.0, 5.0, "(mean log10 diag P, attitude block - its log10 at start) / 10"),
    ("log_p_gyro_bias", -5.0, 5.0, "same, gyro-bias block"),
    ("log_p_mag_bias", -5.0, 5.0, "same, magnetometer-bias block"),
    ("log_q_attitude", -5.0, 5.0, "(mean log10 diag Q, attitude block - log10 of the initial Q) / 10"),
    ("log_q_gyro_bias", -5.0, 5.0, "same, gyro-bias block"),
    ("log_q_mag_bias", -5.0, 5.0, "same, magnetometer-bias block"),
    ("gamma", -2.0, 2.0, "gamma in force, on the action scale (-1 .. 1 over its range)"),
    ("chi2_threshold", -2.0, 2.0, "fault threshold in force, on the action scale"),
    ("mu", -2.0, 2.0, "window length in force, on the action scale"),
    ("time_fraction", 0.0, 1.0, "elapsed episode time / episode duration"),
    ("field_magnitude", 0.0, 10.0, "mean measured |B| over the interval / 50000 nT"),
]
OBS_LOW = np.array([o[1] for o in OBS_SPEC], dtype=np.float32)
OBS_HIGH = np.array([o[2] for o in OBS_SPEC], dtype=np.float32)
LOG10_180 = float(np.log10(180.0))

ScenarioFn = Callable[[np.random.Generator, dict], ScenarioConfig]


class EnvCore:
    """``n`` episode slots advanced together (see the module docstring)."""

    def __init__(self, cfg: EnvConfig, n: int, scenario_fn: ScenarioFn | None = None):
        self.cfg = cfg
        self.n = int(n)
        self.scenario_fn = scenario_fn or (lambda rng, options: draw_scenario(cfg, rng))
        self.use_reference = cfg.reward.kind == "relative_log"
        self.learned = cfg.action.learned()
        self.n_samples = cfg.n_samples
        self.interval = cfg.interval_steps
        self.max_steps = cfg.max_episode_steps
        N = self.n_samples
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
        f = cfg.filter
        self.fixed = {"gamma": f.gamma, "chi2_threshold": f.chi2_threshold, "mu": float(f.mu)}
        self.params = {k: np.full(self.n, v) for k, v in self.fixed.items()}
        P0, Q0 = f.initial_P(), f.initial_q.matrix()
        self.log_p0 = np.log10(np.diag(P0)).reshape(3, 3).mean(axis=1)
        self.log_q0 = np.log10(np.diag(Q0)).reshape(3, 3).mean(axis=1)
        self.env_step = np.zeros(self.n, dtype=np.int64)
        self.scenarios: list[ScenarioConfig | None] = [None] * self.n
        self.records: list[list[np.ndarray]] = [[] for _ in range(self.n)]
        self.history: list[list[tuple]] = [[] for _ in range(self.n)]

    # ------------------------------------------------------------------ reset
    def reset_slot(self, i: int, rng: np.random.Generator, seed: int | None, options: dict | None) -> None:
        """Start a new episode in slot ``i``: draw its scenario with ``rng``, generate its truth."""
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
        tr = generate_trajectory(sc, int(traj_seed))
        for f in dataclasses.fields(Trajectory):
            getattr(self.traj, f.name)[i] = getattr(tr, f.name)[0]
        self.scenarios[i] = sc
        idx = [i, self.n + i] if self.use_reference else [i]
        self.bf.reset(idx, np.repeat(tr.q_BI_est0, len(idx), axis=0), "raukf", traj_idx=[i] * len(idx), scenario=sc)
        if self.cfg.filter_knows_mag_sigma:
            self.bf.R[idx] = np.eye(3) * sc.magnetometer.sigma_nT**2
        for k, v in self.fixed.items():
            self.params[k][i] = v
        self.env_step[i] = 0
        self.records[i] = []
        self.history[i] = []

    # ------------------------------------------------------------------ actions
    @property
    def action_dim(self) -> int:
        return len(self.learned)

    def apply_action(self, actions: np.ndarray) -> None:
        """Map actions ``(n, k)`` in [-1, 1] to the learners' parameters (clipped; NaN/inf raise)."""
        a = np.asarray(actions, dtype=np.float64).reshape(self.n, self.action_dim)
        bad = ~np.isfinite(a)
        if bad.any():
            env, j = (int(v) for v in np.argwhere(bad)[0])
            where = f"env {env}, " if self.n > 1 else ""
            raise ValueError(f"action[{where}{j}] ({self.learned[j]}) = {a[env, j]} is not finite")
        a = np.clip(a, -1.0, 1.0)
        for j, name in enumerate(self.learned):
            v = getattr(self.cfg.action, name).to_value(a[:, j])
            self.params[name][:] = np.round(v) if name == "mu" else v
        self.bf.set_params(
            self.learner,
            gamma=self.params["gamma"],
            chi2_threshold=self.params["chi2_threshold"],
            mu=self.params["mu"].astype(np.int64),
        )

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray):
        """One decision interval for every slot. Returns obs, reward, terminated, truncated, info."""
        self.apply_action(actions)
        out = self.bf.run(self.traj, self.interval, record=self.cfg.record)
        st = out.stats
        self.env_step += 1
        if self.cfg.record:
            for i in range(self.n):
                k = int(out.steps[i])
                self.records[i].append(out.rec[i, :k].copy())
        obs = self.observe(st[: self.n])
        reward, info = self._reward_info(st)
        terminated = self.bf.diverged[: self.n].copy()
        truncated = ~terminated & ((self.env_step >= self.max_steps) | (self.bf.step[: self.n] >= self.n_samples))
        for i in range(self.n):
            self.history[i].append(
                (info["t_s"][i], info["attitude_rmse_deg"][i], info.get("reference_attitude_rmse_deg", info["attitude_rmse_deg"])[i],
                 self.params["gamma"][i], self.params["chi2_threshold"][i])
            )
        return obs, reward, terminated, truncated, info

    def observe(self, st: np.ndarray | None) -> np.ndarray:
        """Observation ``(n, len(OBS_SPEC))`` float32 from the interval statistics and the state.

        ``st=None`` (at reset, before any interval) gives the healthy defaults for the innovation
        entries and the field magnitude of the first reading.
        """
        n = self.n
        o = np.zeros((n, len(OBS_SPEC)))
        if st is not None:
            upd = np.maximum(st[:, K.ST_UPDATES], 1.0)
            has = st[:, K.ST_UPDATES] > 0
            nis_mean = st[:, K.ST_NIS_SUM] / upd
            o[:, 0] = np.where(has, np.log10(np.maximum(nis_mean, 1e-12) / 3.0), 0.0)
            o[:, 1] = np.where(has, np.log10(np.maximum(st[:, K.ST_NIS_MAX], 1e-12) / 3.0), 0.0)
            o[:, 2] = st[:, K.ST_FLAGGED] / upd
            mean = st[:, K.ST_NU_SUM : K.ST_NU_SUM + 3] / upd[:, None]
            var = st[:, K.ST_NU_SQ : K.ST_NU_SQ + 3] / upd[:, None] - mean**2
            o[:, 3:6] = mean
            o[:, 6:9] = np.where(has[:, None], 0.5 * np.log10(np.maximum(var, 1e-12)), 0.0)
            o[:, 19] = st[:, K.ST_BMAG_SUM] / upd / 50000.0
        else:
            k = self.bf.step[: n]
            m = self.traj.mag_nT[np.arange(n), k]
            o[:, 19] = np.nan_to_num(np.linalg.norm(m, axis=1)) / 50000.0
        dP = np.diagonal(self.bf.P[:n], axis1=1, axis2=2)
        dQ = np.diagonal(self.bf.Q[:n], axis1=1, axis2=2)
        o[:, 9:12] = (np.log10(np.maximum(np.abs(dP), 1e-300)).reshape(n, 3, 3).mean(axis=2) - self.log_p0) / 10.0
        o[:, 12:15] = (np.log10(np.maximum(dQ, 1e-300)).reshape(n, 3, 3).mean(axis=2) - self.log_q0) / 10.0
        a = self.cfg.action
        o[:, 15] = a.gamma.to_action(self.params["gamma"])
        o[:, 16] = a.chi2_threshold.to_action(self.params["chi2_threshold"])
        o[:, 17] = a.mu.to_action(self.params["mu"])
        o[:, 18] = self.bf.step[:n] / self.n_samples
        o = np.nan_to_num(o, nan=0.0, posinf=OBS_HIGH.max(), neginf=OBS_LOW.min())
        return np.clip(o, OBS_LOW, OBS_HIGH).astype(np.float32)

    def _mean_log_err(self, st: np.ndarray) -> np.ndarray:
        steps = np.maximum(st[:, K.ST_STEPS], 1.0)
        return np.where(st[:, K.ST_STEPS] > 0, st[:, K.ST_LOG_ERR_SUM] / steps, LOG10_180)

    def _reward_info(self, st_all: np.ndarray):
        n = self.n
        rw = self.cfg.reward
        st = st_all[:n]
        steps = np.maximum(st[:, K.ST_STEPS], 1.0)
        diverged = self.bf.diverged[:n]
        agent_log = self._mean_log_err(st)
        info: dict[str, np.ndarray] = {}
        if self.use_reference:
            ref = st_all[n:]
            ref_log = np.where(self.bf.diverged[n:], LOG10_180, self._mean_log_err(ref))
            err_term = np.clip(ref_log - agent_log, -rw.clip, rw.clip)
            info["reference_attitude_rmse_deg"] = np.sqrt(ref[:, K.ST_ERR_SQ_SUM] / np.maximum(ref[:, K.ST_STEPS], 1.0))
        else:
            err_term = np.clip(-agent_log, -rw.clip, rw.clip)
        reward = err_term.copy()
        if rw.nees_weight > 0:
            nees = st[:, K.ST_NEES_SUM] / steps
            reward -= rw.nees_weight * np.minimum(np.abs(np.log10(np.maximum(nees, 1e-6) / 3.0)), 6.0)
        if rw.mag_bias_weight > 0:
            mb = np.sqrt(st[:, K.ST_MB_ERR_SQ_SUM] / steps)
            reward -= rw.mag_bias_weight * np.minimum(np.log10(1.0 + mb / 10.0), 6.0)
        reward = np.where(diverged, rw.divergence_penalty, reward)
        reward = np.nan_to_num(reward, nan=rw.divergence_penalty)

        # end-of-interval errors against the truth (what a user inspects; the agent never sees it)
        rows = np.arange(n)
        k = self.bf.step[:n]
        ang = np.empty(n)
        rv = np.empty((n, 3))
        error_angles_batch(self.bf.q_hat[:n], self.traj.q_BI_true[rows, k], ang, rv)
        lo = np.maximum(k - self.interval, 0)
        fault_active = np.array([self.traj.fault_mask[i, lo[i] + 1 : k[i] + 1].any() for i in range(n)])
        info.update(
            t_s=k * self.cfg.scenario.dt_s,
            attitude_error_deg=np.degrees(ang),
            attitude_rmse_deg=np.sqrt(st[:, K.ST_ERR_SQ_SUM] / steps),
            mag_bias_error_nT=self.bf.bm[:n] - self.traj.mag_bias_true_nT,
            gyro_bias_error_deg_h=(self.bf.beta[:n] - self.traj.gyro_bias_true_rad_s[rows, k]) * RAD_S_TO_DEG_H,
            nis_mean=st[:, K.ST_NIS_SUM] / np.maximum(st[:, K.ST_UPDATES], 1.0),
            nees_mean=st[:, K.ST_NEES_SUM] / steps,
            fault_active=fault_active,
            fault_detected=st[:, K.ST_FLAGGED] > 0,
            q_diag=np.diagonal(self.bf.Q[:n], axis1=1, axis2=2).copy(),
            gamma=self.params["gamma"].copy(),
            chi2_threshold=self.params["chi2_threshold"].copy(),
            mu=self.params["mu"].copy(),
            diverged=diverged.copy(),
        )
        return reward.astype(np.float64), info

    # ------------------------------------------------------------------ evaluation helpers
    def episode_records(self, i: int = 0) -> np.ndarray:
        """Per-step records ``(steps, kernel.N_REC)`` of slot ``i``'s episode so far (needs ``record``)."""
        if not self.cfg.record:
            raise RuntimeError("per-step records need the env config 'record: true'")
        if not self.records[i]:
            return np.zeros((0, K.N_REC))
        return np.concatenate(self.records[i])
