"""Python shell over the compiled kernel: B filters, their state and their settings.

:class:`BatchFilter` owns the state arrays (leading batch axis ``B``) and the per-filter settings;
:meth:`BatchFilter.run` advances all of them by ``n_steps`` samples in one compiled call. The
settings (variant flags, gamma, fault threshold, mu) can be changed between calls; the
environment changes them every decision interval. A single filter is a batch of one.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from raukf_gym.filter import kernel as K
from raukf_gym.filter import process_fault as PF
from raukf_gym.filter.config import DEG_H, FilterConfig, analytic_q
from raukf_gym.sim.scenario import ScenarioConfig
from raukf_gym.sim.trajectory import Trajectory

#: variant name -> (Q-adaptation, R-adaptation). 'oracle' is the UKF with the analytic Q.
VARIANTS: dict[str, tuple[bool, bool]] = {
    "ukf": (False, False),
    "aukf": (True, False),
    "rukf": (False, True),
    "raukf": (True, True),
    "oracle": (False, False),
    "raukf_pf": (True, True),
}
#: variants with the process-fault response on (the others only run its detector)
PF_VARIANTS = ("raukf_pf",)
VARIANT_LABELS = {
    "ukf": "UKF",
    "aukf": "AUKF (Q only)",
    "rukf": "RUKF (R only)",
    "raukf": "RAUKF",
    "oracle": "UKF, analytic Q (oracle)",
    "raukf_pf": "RAUKF + process-fault response",
}


#: environment variable: threads a :meth:`BatchFilter.run` splits its batch over (campaign workers set 1)
THREADS_ENV = "RAUKF_GYM_THREADS"
#: below this many filter steps in a call (about 3 ms of work) the batch runs on the calling thread
MIN_STEPS_PER_THREAD = 2000
_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_pool_lock = threading.Lock()


def available_cores() -> int:
    """The cores this process may run on (read once: a system call per kernel call would show)."""
    global _cores
    if _cores is None:
        try:
            _cores = len(os.sched_getaffinity(0))
        except AttributeError:  # not Linux
            _cores = os.cpu_count() or 1
    return _cores


_cores: int | None = None


def filter_threads() -> int:
    """Default number of threads of :meth:`BatchFilter.run`: ``$RAUKF_GYM_THREADS``, else every
    core this process may use. Results do not depend on it: the filters of a batch are independent."""
    text = os.environ.get(THREADS_ENV, "").strip()
    if text:
        try:
            n = int(text)
        except ValueError:
            raise ValueError(f"{THREADS_ENV}={text!r} is not an integer; allowed: 1 or more") from None
        if n < 1:
            raise ValueError(f"{THREADS_ENV}={n} is out of range; allowed: 1 or more")
        return n
    return available_cores()


def thread_pool(n: int) -> ThreadPoolExecutor:
    """The process's shared pool of at least ``n`` threads (kernel chunks, truth generation)."""
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < n:
            _pool, _pool_size = ThreadPoolExecutor(max_workers=n, thread_name_prefix="raukf-filter"), n
        return _pool


@dataclass
class RunOutput:
    """What one :meth:`BatchFilter.run` call returns.

    stats: (B, N_STATS) per-call statistics (``kernel.ST_*``); rec: (B, n_steps, N_REC) per-step
    records (``kernel.REC_*``) or None; steps: (B,) samples each filter advanced.
    """

    stats: np.ndarray
    rec: np.ndarray | None
    steps: np.ndarray


class BatchFilter:
    """``B`` USQUE/RAUKF filters advanced together.

    State (read-only from outside, shapes with batch axis B): ``q_hat (B, 4)``, ``beta (B, 3)``
    [rad/s], ``bm (B, 3)`` [nT], ``P (B, 9, 9)``, ``Q (B, 9, 9)``, ``step (B,)`` next sample,
    ``diverged (B,)``, ``counters (B, kernel.N_COUNTERS)``.
    Settings (per filter): ``q_adapt``, ``r_adapt``, ``gamma``, ``chi2_threshold``, ``mu``,
    ``traj_idx`` (row of the trajectory the filter reads), ``pf_param (B, process_fault.N_PF_PARAM)``
    (process-fault response on/off, threshold, bump cap [rad/s], refractory [samples]).
    Fault-isolation memory: ``pf_state (B, process_fault.N_PF_STATE)``.
    ``threads``: the batch is split over this many threads per :meth:`run` (None: :func:`filter_threads`).
    """

    def __init__(self, n_filters: int, cfg: FilterConfig, dt_s: float, threads: int | None = None):
        if n_filters < 1:
            raise ValueError(f"n_filters = {n_filters} must be >= 1")
        if threads is not None and int(threads) < 1:
            raise ValueError(f"threads = {threads} must be >= 1")
        #: threads :meth:`run` splits the batch over (None: :func:`filter_threads` at each call)
        self.threads = None if threads is None else int(threads)
        self.cfg = cfg
        self.dt_s = float(dt_s)
        B = int(n_filters)
        self.n = B
        self.q_hat = np.zeros((B, 4))
        self.q_hat[:, 3] = 1.0
        self.beta = np.zeros((B, 3))
        self.bm = np.zeros((B, 3))
        self.P = np.tile(cfg.initial_P(), (B, 1, 1))
        self.Q = np.tile(cfg.initial_q.matrix(), (B, 1, 1))
        self.R = np.tile(cfg.R(), (B, 1, 1))
        self.innov_buf = np.zeros((B, cfg.mu_max, 3))
        self.innov_count = np.zeros(B, dtype=np.int64)
        self.step = np.zeros(B, dtype=np.int64)
        self.diverged = np.zeros(B, dtype=np.bool_)
        self.counters = np.zeros((B, K.N_COUNTERS), dtype=np.int64)
        self.traj_idx = np.arange(B, dtype=np.int64)
        self.q_adapt = np.zeros(B, dtype=np.bool_)
        self.r_adapt = np.zeros(B, dtype=np.bool_)
        self.gamma = np.full(B, cfg.gamma)
        self.q_max_ratio = np.full(B, cfg.q_ceiling_ratio)
        self.q_nominal = np.diag(cfg.initial_q.matrix()).copy()
        self.chi2_threshold = np.full(B, cfg.chi2_threshold)
        self.mu = np.full(B, cfg.mu, dtype=np.int64)
        self.q_floor = cfg.q_floor.array()
        pfc = cfg.process_fault
        self.pf_state = np.zeros((B, PF.N_PF_STATE))
        PF.pf_reset_state(self.pf_state)
        self._pf_default = np.array([0.0, pfc.threshold, pfc.bump_cap_deg_h * DEG_H, round(pfc.refractory_s / self.dt_s)])
        self.pf_param = np.tile(self._pf_default, (B, 1))
        self.pf_const = pfc.constants(self.dt_s)
        #: [deg] errors below this count as this in the log-error statistic (stats only)
        self.err_floor_deg = 1e-6
        self._empty4 = np.zeros((0, 1, 4))
        self._empty3 = np.zeros((0, 1, 3))
        self._empty_bm = np.zeros((0, 3))
        self._no_rec = np.zeros((n_filters, 0, K.N_REC))
        #: (lo, hi) -> the kernel's state and settings bundles of that chunk: views of the arrays
        #: above, which are only ever written in place
        self._bundles: dict[tuple[int, int], tuple] = {}

    # ------------------------------------------------------------------ set-up
    def reset(
        self,
        idx: Sequence[int] | np.ndarray | slice,
        q_est0: np.ndarray,
        variants: Sequence[str] | str = "raukf",
        traj_idx: Sequence[int] | np.ndarray | None = None,
        scenario: ScenarioConfig | None = None,
    ) -> None:
        """(Re)start filters ``idx`` from ``q_est0 (len(idx), 4)`` and the configured P0, Q0.

        ``variants``: one name or one per filter (:data:`VARIANTS`). The oracle needs ``scenario``
        (it is given the true gyro noise). Settings go back to the config's gamma, alpha, mu.
        """
        ids = np.arange(self.n)[idx]
        m = len(ids)
        if isinstance(variants, str):
            variants = [variants] * m
        if len(variants) != m:
            raise ValueError(f"{len(variants)} variants for {m} filters")
        cfg = self.cfg
        self.q_hat[ids] = np.asarray(q_est0, dtype=float).reshape(m, 4)
        self.beta[ids] = 0.0
        self.bm[ids] = 0.0
        self.P[ids] = cfg.initial_P()
        self.innov_buf[ids] = 0.0
        self.innov_count[ids] = 0
        self.step[ids] = 0
        self.diverged[ids] = False
        self.counters[ids] = 0
        self.gamma[ids] = cfg.gamma
        self.q_max_ratio[ids] = cfg.q_ceiling_ratio
        self.chi2_threshold[ids] = cfg.chi2_threshold
        self.mu[ids] = cfg.mu
        fresh = np.zeros((m, PF.N_PF_STATE))
        PF.pf_reset_state(fresh)
        self.pf_state[ids] = fresh
        self.pf_param[ids] = self._pf_default
        if traj_idx is not None:
            self.traj_idx[ids] = np.asarray(traj_idx, dtype=np.int64)
        q0 = cfg.initial_q.matrix()
        for j, v in zip(ids, variants):
            if v not in VARIANTS:
                raise ValueError(f"unknown variant {v!r}; allowed: {sorted(VARIANTS)}")
            self.q_adapt[j], self.r_adapt[j] = VARIANTS[v]
            self.pf_param[j, PF.PP_ON] = 1.0 if v in PF_VARIANTS else 0.0
            if v == "oracle":
                if scenario is None:
                    raise ValueError("the oracle variant needs the scenario (true gyro noise)")
                g = scenario.gyro
                self.Q[j] = analytic_q(g.sigma_v_rad_s05, g.sigma_u_rad_s15, self.dt_s, cfg.oracle_q_mb_nT2)
            else:
                self.Q[j] = q0

    def set_params(
        self,
        idx: Sequence[int] | np.ndarray | slice = slice(None),
        *,
        gamma: np.ndarray | float | None = None,
        q_max_ratio: np.ndarray | float | None = None,
        chi2_threshold: np.ndarray | float | None = None,
        mu: np.ndarray | int | None = None,
        pf_on: np.ndarray | bool | None = None,
        pf_threshold: np.ndarray | float | None = None,
        pf_cap_deg_h: np.ndarray | float | None = None,
        pf_refractory_s: np.ndarray | float | None = None,
    ) -> None:
        """Change the adaptation settings of filters ``idx`` (takes effect on the next step).

        ``q_max_ratio``: ceiling of the adapted Q's diagonal as a multiple of Q0's (inf: none, the
        paper). ``pf_*``: the process-fault response (on/off), its detection threshold, its bump cap
        [deg/h] and its refractory time [s]."""
        if gamma is not None:
            g = np.broadcast_to(np.asarray(gamma, dtype=float), self.gamma[idx].shape)
            if not np.all((g > 0) & (g <= 1)):
                raise ValueError(f"gamma must lie in (0, 1], got {g}")
            self.gamma[idx] = g
        if q_max_ratio is not None:
            r = np.broadcast_to(np.asarray(q_max_ratio, dtype=float), self.q_max_ratio[idx].shape)
            if not np.all(r > 0):  # inf allowed: no ceiling
                raise ValueError(f"q_max_ratio must be > 0 (inf: no ceiling), got {r}")
            self.q_max_ratio[idx] = r
        if chi2_threshold is not None:
            c = np.broadcast_to(np.asarray(chi2_threshold, dtype=float), self.chi2_threshold[idx].shape)
            if not np.all(c > 0):
                raise ValueError(f"chi2_threshold must be > 0, got {c}")
            self.chi2_threshold[idx] = c
        if mu is not None:
            u = np.broadcast_to(np.asarray(mu, dtype=np.int64), self.mu[idx].shape)
            if not np.all((u >= 1) & (u <= self.cfg.mu_max)):
                raise ValueError(f"mu must lie in [1, mu_max = {self.cfg.mu_max}], got {u}")
            self.mu[idx] = u
        for col, value, lo, scale in (
            (PF.PP_ON, pf_on, None, 1.0),
            (PF.PP_THRESHOLD, pf_threshold, 0.0, 1.0),
            (PF.PP_CAP, pf_cap_deg_h, 0.0, DEG_H),
            (PF.PP_REFRACTORY, pf_refractory_s, -1.0, 1.0 / self.dt_s),
        ):
            if value is None:
                continue
            v = np.broadcast_to(np.asarray(value, dtype=float), self.pf_param[idx, col].shape)
            if lo is not None and not np.all(v > lo):
                raise ValueError(f"process-fault setting {col} must be > {lo}, got {v}")
            self.pf_param[idx, col] = np.round(v * scale) if col == PF.PP_REFRACTORY else v * scale
    # ------------------------------------------------------------------ run
    def run(self, traj: Trajectory, n_steps: int, record: bool = False, truth: bool = True) -> RunOutput:
        """Advance every filter by up to ``n_steps`` samples of its trajectory row: one compiled call
        per thread, each over a contiguous chunk of the batch (:attr:`threads`).

        ``truth=False`` hides the truth from the kernel (flight-like; error stats stay zero/NaN).
        """
        n_steps = int(n_steps)
        stats = np.empty((self.n, K.N_STATS))
        rec = np.empty((self.n, n_steps, K.N_REC)) if record else self._no_rec
        before = self.step.copy()
        if truth:
            qt, bt, bmt = traj.q_BI_true, traj.gyro_bias_true_rad_s, traj.mag_bias_true_nT
        else:
            qt, bt, bmt = self._empty4, self._empty3, self._empty_bm
        data = K.Trajectories(traj.gyro_rad_s, traj.mag_nT, traj.b_ref_filter_I_nT, qt, bt, bmt)
        threads = min(self.threads or filter_threads(), self.n, max(1, self.n * n_steps // MIN_STEPS_PER_THREAD))
        if threads == 1:
            codes = [self._run_chunk(0, self.n, data, n_steps, stats, rec)]
        else:  # the kernel releases the GIL; each chunk has its own working arrays
            if np.any((self.traj_idx < 0) | (self.traj_idx >= traj.n_traj)):  # no chunk may run if one cannot
                raise ValueError(f"traj_idx out of range for {traj.n_traj} trajectories: {self.traj_idx}")
            bounds = [self.n * i // threads for i in range(threads + 1)]
            pool = thread_pool(threads)
            codes = list(pool.map(lambda i: self._run_chunk(bounds[i], bounds[i + 1], data, n_steps, stats, rec), range(threads)))
        if min(codes) != 0:  # the kernel ran nothing: a row out of range
            raise ValueError(f"traj_idx out of range for {traj.n_traj} trajectories: {self.traj_idx}")
        return RunOutput(stats=stats, rec=rec if record else None, steps=self.step - before)

    def _run_chunk(self, lo: int, hi: int, data, n_steps: int, stats: np.ndarray, rec: np.ndarray) -> int:
        """Filters ``lo:hi`` through the kernel (views, no copies; the bundles are built once per chunk)."""
        bundles = self._bundles.get((lo, hi))
        if bundles is None:
            c = slice(lo, hi)
            state = K.FilterState(
                self.q_hat[c], self.beta[c], self.bm[c], self.P[c], self.Q[c], self.innov_buf[c], self.innov_count[c],
                self.step[c], self.diverged[c], self.counters[c], self.pf_state[c],
            )
            settings = K.FilterSettings(
                self.traj_idx[c], self.q_adapt[c], self.r_adapt[c], self.gamma[c], self.q_max_ratio[c], self.chi2_threshold[c], self.mu[c], self.R[c], self.pf_param[c]
            )
            bundles = self._bundles[(lo, hi)] = (state, settings)
        consts = K.FilterConstants(
            float(self.cfg.sigma_point_lambda), self.dt_s, self.q_nominal, self.q_floor, float(self.err_floor_deg), self.pf_const, int(self.cfg.flatline_samples)
        )
        return K.run_batch(bundles[0], bundles[1], consts, data, n_steps, stats[lo:hi], rec[lo:hi])
