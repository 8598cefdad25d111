"""Compiled per-step post-processing of the env: observation, reward and info for every slot.

One call per env step (not one NumPy call per entry) keeps the single env's overhead beyond the
filter work small. The observation entries and memory columns are tabled in
:mod:`raukf_gym.envs.layout` (the code uses its ``O_*``/``M_*`` indices and scales); the reward
formulas in :class:`raukf_gym.envs.raukf_env.RAUKFEnv`.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from raukf_gym.envs.layout import (
    ANOMALY_DECADES,
    ANOMALY_SCALE_S,
    ELAPSED_CAP_S,
    ELAPSED_SCALE_S,
    FIELD_SCALE_NT,
    LOG_COV_SCALE,
    M_ANOMALY_S,
    M_GB_MOVE_SLOW,
    M_GB_START,
    M_LEARNER_SUM,
    M_MB_START,
    M_NIS_LAST,
    M_NIS_SLOW,
    M_REF_COUNT,
    M_REF_SUM,
    M_RETURN,
    N_OBS,
    NIS_ANOMALY_LOG,
    NIS_HEALTHY,
    NIS_SLOW_TAU_S,
    O_ANOMALY,
    O_ELAPSED,
    O_FIELD,
    O_FLAGGED,
    O_GAMMA,
    O_GB_MOVE,
    O_GB_MOVE_SLOW,
    O_LOG_P,
    O_LOG_Q,
    O_MB_MOVE,
    O_MU,
    O_NIS_MAX,
    O_NIS_MEAN,
    O_NIS_PREV,
    O_NIS_SLOW,
    O_NU_MEAN,
    O_NU_STD,
    O_PF_FIRED,
    O_PF_LOCKED,
    O_PF_SINCE,
    O_PF_THR,
    O_PF_Z,
    O_Q_MAX,
    O_R_MEAN,
    O_R_RMS,
    O_THRESHOLD,
    PF_SINCE_DECADES,
    PF_SINCE_NONE,
    PF_SINCE_SCALE_S,
)
from raukf_gym.filter import kernel as K
from raukf_gym.filter import process_fault as PF
from raukf_gym.quaternion import error_rotation_vector

#: info columns: name -> (first column, width, kind) ; kind 'f' float, 'b' bool
INFO_LAYOUT: dict[str, tuple[int, int, str]] = {}
_c = 0
for _name, _w, _k in [
    ("t_s", 1, "f"),
    ("attitude_error_deg", 1, "f"),
    ("attitude_rmse_deg", 1, "f"),
    ("reference_attitude_rmse_deg", 1, "f"),
    ("mag_bias_error_nT", 3, "f"),
    ("gyro_bias_error_deg_h", 3, "f"),
    ("nis_mean", 1, "f"),
    ("nees_mean", 1, "f"),
    ("fault_active", 1, "b"),
    ("fault_detected", 1, "b"),
    ("q_diag", 9, "f"),
    ("gamma", 1, "f"),
    ("chi2_threshold", 1, "f"),
    ("mu", 1, "f"),
    ("diverged", 1, "b"),
    ("pf_on", 1, "b"),
    ("pf_detected", 1, "b"),
]:
    INFO_LAYOUT[_name] = (_c, _w, _k)
    _c += _w
N_INFO = _c
I_T, I_ERR, I_RMSE, I_REF_RMSE, I_MB, I_GB, I_NIS, I_NEES, I_FA, I_FD, I_Q, I_G, I_THR, I_MU, I_DIV, I_PFON, I_PFD = (v[0] for v in INFO_LAYOUT.values())
LOG10_180 = float(np.log10(180.0))
RAD_S_TO_DEG_H = 180.0 / np.pi * 3600.0
DEG_H_RAD_S = 1.0 / RAD_S_TO_DEG_H


from raukf_gym.envs.config import ACTION_NAMES, REWARD_KINDS  # noqa: E402  (after the tables numba reads)

RK_EPISODE_GAIN, RK_RELATIVE_LOG, RK_RELATIVE_MSE, RK_LOG_ERROR, RK_RMSE_GAIN = (
    REWARD_KINDS.index(k) for k in ("episode_gain", "relative_log", "relative_mse", "log_error", "rmse_gain")
)
# rows of params (N_ACTION_ROWS, n): config.ACTION_NAMES order
A_GAMMA, A_THRESHOLD, A_MU, A_PF_THRESHOLD, A_PF_CAP, A_PF_REFRACTORY, A_Q_MAX = (
    ACTION_NAMES.index(k) for k in ("gamma", "chi2_threshold", "mu", "pf_threshold", "pf_cap_deg_h", "pf_refractory_s", "q_max_ratio")
)
N_ACTION_ROWS = len(ACTION_NAMES)
# columns of the action mapping act (N_ACTION_ROWS, N_ACT_COLS): ActionParam's fields
AC_LO, AC_HI, AC_LOG, AC_CENTER, AC_OFF0, AC_HOLD = range(6)
N_ACT_COLS = 6

#: the filter side of the env's slots: state and detector memory (learners first, references at n + i)
PostFilters = namedtuple("PostFilters", "P Q q_hat beta bm step diverged pf_state")
#: truth of the slots' episodes (rewards and info only): q_true, beta_true, bm_true, fault mask, magnetometer readings
PostTruth = namedtuple("PostTruth", "q_true beta_true bm_true fault_mask mag")
#: the settings in force per slot, the action mapping (N_ACTION_ROWS, N_ACT_COLS) and the log10 of P0's and Q0's block means
PostSettings = namedtuple("PostSettings", "gamma thr mu pf_thr pf_cap pf_ref q_max act log_p0 log_q0")
#: reward settings and the interval: samples per interval, dt [s], interval [s], reward kind (index in
#: config.REWARD_KINDS), clip, harm and NEES / magnetometer-bias weights, divergence penalty, start-up
#: hold [samples], error floor [deg], first scored sample, scored intervals (episode_gain, rmse_gain)
PostReward = namedtuple(
    "PostReward", "interval dt interval_s kind clip harm_w nees_w mb_w div_pen hold_steps err_floor score_from n_scored"
)
#: what post_step writes: per-slot memory (n, N_MEMORY), observation bounds, obs (n, N_OBS), reward (n,), info (n, N_INFO)
PostOut = namedtuple("PostOut", "memory obs_low obs_high obs reward info")

@njit(cache=True, inline="always")
def _to_action(v, lo, hi, log, c, off0=False):
    """Inverse of ``ActionParam.to_value`` (piecewise around the center ``c``; ``off0``: the
    process-fault threshold, 0 when off)."""
    if off0:
        if not np.isfinite(v):
            return 0.0
        return np.log(min(max(v, lo), hi) / hi) / np.log(lo / hi)
    if v >= c:
        if hi <= c:  # one-sided: nothing above the center
            return 1.0 if v > c else 0.0
        return np.log(v / c) / np.log(hi / c) if log else (v - c) / (hi - c)
    if lo >= c:  # one-sided: nothing below the center (e.g. the paper value held at the start)
        return -1.0
    return -np.log(v / c) / np.log(lo / c) if log else (v - c) / (c - lo)


@njit(cache=True)
def map_actions(a, learned, act, params, step, hold_steps, paper, out, limits):
    """Clip ``a (n, k)`` to [-1, 1] and map column ``j`` to parameter row ``learned[j]`` of
    ``params (N_ACTION_ROWS, n)`` (the rows of ``config.ACTION_NAMES``), as ``ActionParam.to_value``:
    ``act (N_ACTION_ROWS, N_ACT_COLS)`` holds (lo, hi, log, center, off_at_zero, hold) per row. Slots
    whose sample index ``step[b] < hold_steps`` get ``paper (N_ACTION_ROWS,)`` instead on the held rows
    (the start-up hold). The filter settings are then written to ``out = (gamma, threshold, mu,
    pf_param, q_max_ratio)``: mu clipped to [1, mu_max],
    ``pf_param (n, N_PF_PARAM)`` (response on where the threshold is finite; cap [rad/s];
    refractory [samples]); ``limits = (mu_max, dt [s], pf_monitor_thr)``: with the response off the
    detector keeps running at ``pf_monitor_thr``, so its detections stay observable. Returns the
    flat index of the first non-finite action entry, or -1 (nothing written before that check)."""
    gamma_out, thr_out, mu_out, pf_param, q_max_out = out
    mu_max, dt, pf_monitor_thr = limits
    for b in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not np.isfinite(a[b, j]):
                return b * a.shape[1] + j
    for b in range(a.shape[0]):
        held = step[b] < hold_steps
        if held:
            for p in range(params.shape[0]):
                if act[p, AC_HOLD] > 0.5:
                    params[p, b] = paper[p]
        for j in range(learned.shape[0]):
            p = learned[j]
            if held and act[p, AC_HOLD] > 0.5:
                continue
            x = min(max(a[b, j], -1.0), 1.0)
            lo, hi, log, c, off0 = act[p, AC_LO], act[p, AC_HI], act[p, AC_LOG] > 0.5, act[p, AC_CENTER], act[p, AC_OFF0] > 0.5
            if off0:
                v = hi * (lo / hi) ** x if x > 0.0 else np.inf
            elif log:
                v = c * (hi / c) ** x if x >= 0 else c * (lo / c) ** (-x)
            else:
                v = c + x * (hi - c) if x >= 0 else c + x * (c - lo)
            if p == A_MU:
                v = float(np.round(v))
            params[p, b] = v
        gamma_out[b] = params[A_GAMMA, b]
        q_max_out[b] = params[A_Q_MAX, b]
        thr_out[b] = params[A_THRESHOLD, b]
        mu_out[b] = int(min(max(params[A_MU, b], 1.0), mu_max))
        on = np.isfinite(params[A_PF_THRESHOLD, b])
        pf_param[b, PF.PP_ON] = 1.0 if on else 0.0
        pf_param[b, PF.PP_THRESHOLD] = params[A_PF_THRESHOLD, b] if on else pf_monitor_thr
        pf_param[b, PF.PP_CAP] = params[A_PF_CAP, b] * DEG_H_RAD_S
        pf_param[b, PF.PP_REFRACTORY] = np.round(params[A_PF_REFRACTORY, b] / dt)
    return -1


@njit(cache=True, inline="always")
def _mean_log_err(st, b):
    if st[b, K.ST_STEPS] > 0:
        return st[b, K.ST_LOG_ERR_SUM] / st[b, K.ST_STEPS]
    return LOG10_180


@njit(cache=True, inline="always")
def _action_entry(v, act, p):
    """Setting ``v`` of parameter row ``p`` on the action scale."""
    return _to_action(v, act[p, AC_LO], act[p, AC_HI], act[p, AC_LOG] > 0.5, act[p, AC_CENTER], act[p, AC_OFF0] > 0.5)


@njit(cache=True)
def _observe_interval(o, b, have_stats, st, fl, mag_b):
    """The entries of the interval's statistics (innovation, tests, field, fault isolation)."""
    if have_stats:
        upd = st[b, K.ST_UPDATES]
        u1 = upd if upd > 1.0 else 1.0
        if upd > 0:
            o[O_NIS_MEAN] = np.log10(max(st[b, K.ST_NIS_SUM] / u1, 1e-12) / NIS_HEALTHY)
            o[O_NIS_MAX] = np.log10(max(st[b, K.ST_NIS_MAX], 1e-12) / NIS_HEALTHY)
            for i in range(3):
                mean = st[b, K.ST_NU_SUM + i] / u1
                var = st[b, K.ST_NU_SQ + i] / u1 - mean * mean
                o[O_NU_MEAN + i] = mean
                o[O_NU_STD + i] = 0.5 * np.log10(max(var, 1e-12))
            rm = st[b, K.ST_R_SUM] / upd
            o[O_R_MEAN] = rm
            o[O_R_RMS] = 0.5 * np.log10(max(st[b, K.ST_R_SQ] / upd, 1e-12))
        o[O_FLAGGED] = st[b, K.ST_FLAGGED] / u1
        o[O_FIELD] = st[b, K.ST_BMAG_SUM] / u1 / FIELD_SCALE_NT
        for i in range(3):
            o[O_PF_Z + i] = np.log10(1.0 + st[b, K.ST_PF_Z_MAX + i])
        o[O_PF_LOCKED] = st[b, K.ST_PF_LOCKED] / (st[b, K.ST_STEPS] if st[b, K.ST_STEPS] > 0 else 1.0)
        o[O_PF_FIRED] = st[b, K.ST_PF_FIRED]
    else:
        k = fl.step[b]
        m0, m1, m2 = mag_b[k, 0], mag_b[k, 1], mag_b[k, 2]
        bm_ = np.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        o[O_FIELD] = bm_ / FIELD_SCALE_NT if np.isfinite(bm_) else 0.0


@njit(cache=True)
def _observe_filter(o, b, fl, se, dt):
    """The entries of the filter's state and settings (covariances, settings in force, time, detector)."""
    P, Q = fl.P, fl.Q
    for blk in range(3):
        sp = 0.0
        sq = 0.0
        for i in range(3):
            sp += np.log10(max(abs(P[b, 3 * blk + i, 3 * blk + i]), 1e-300))
            sq += np.log10(max(Q[b, 3 * blk + i, 3 * blk + i], 1e-300))
        o[O_LOG_P + blk] = (sp / 3.0 - se.log_p0[blk]) / LOG_COV_SCALE
        o[O_LOG_Q + blk] = (sq / 3.0 - se.log_q0[blk]) / LOG_COV_SCALE
    act = se.act
    o[O_GAMMA] = _action_entry(se.gamma[b], act, A_GAMMA)
    o[O_THRESHOLD] = _action_entry(se.thr[b], act, A_THRESHOLD)
    o[O_MU] = _action_entry(se.mu[b], act, A_MU)
    k = fl.step[b]
    o[O_ELAPSED] = np.log10(1.0 + min(k * dt, ELAPSED_CAP_S) / ELAPSED_SCALE_S) / np.log10(1.0 + ELAPSED_CAP_S / ELAPSED_SCALE_S)
    last = fl.pf_state[b, PF.PS_LAST_STEP]
    o[O_PF_SINCE] = np.log10(1.0 + (k - last) * dt / PF_SINCE_SCALE_S) / PF_SINCE_DECADES if last >= 0 else PF_SINCE_NONE
    o[O_PF_THR] = _action_entry(se.pf_thr[b], act, A_PF_THRESHOLD)
    o[O_PF_THR + 1] = _action_entry(se.pf_cap[b], act, A_PF_CAP)
    o[O_PF_THR + 2] = _action_entry(se.pf_ref[b], act, A_PF_REFRACTORY)
    o[O_Q_MAX] = _action_entry(se.q_max[b], act, A_Q_MAX)


@njit(cache=True)
def _observe_memory(o, mem, b, have_stats, fl, a_slow, interval_s):
    """The entries that need the slot's memory (previous and slow NIS, anomaly time, bias moves),
    and the memory's update."""
    o[O_NIS_PREV] = mem[M_NIS_LAST]
    if have_stats:
        x = o[O_NIS_MEAN]
        mem[M_NIS_LAST] = x
        mem[M_NIS_SLOW] += a_slow * (x - mem[M_NIS_SLOW])
        mem[M_ANOMALY_S] = mem[M_ANOMALY_S] + interval_s if x > NIS_ANOMALY_LOG else 0.0
    o[O_NIS_SLOW] = mem[M_NIS_SLOW]
    o[O_ANOMALY] = np.log10(1.0 + mem[M_ANOMALY_S] / ANOMALY_SCALE_S) / ANOMALY_DECADES
    # how far the bias estimates moved over the interval, in units of their own 1-sigma: a
    # gyro-bias step barely raises the NIS (the error grows about the field direction) but moves
    # the gyro-bias estimate
    beta, bm, P = fl.beta, fl.bm, fl.P
    if have_stats:
        dg = 0.0
        db = 0.0
        sg = 0.0
        sb = 0.0
        for i in range(3):
            dg += (beta[b, i] - mem[M_GB_START + i]) ** 2
            db += (bm[b, i] - mem[M_MB_START + i]) ** 2
            sg += abs(P[b, 3 + i, 3 + i])
            sb += abs(P[b, 6 + i, 6 + i])
        zg = np.log10(1.0 + np.sqrt(dg / max(sg / 3.0, 1e-300)))
        zb = np.log10(1.0 + np.sqrt(db / max(sb / 3.0, 1e-300)))
        mem[M_GB_MOVE_SLOW] += a_slow * (zg - mem[M_GB_MOVE_SLOW])
        o[O_GB_MOVE] = zg
        o[O_MB_MOVE] = zb
    o[O_GB_MOVE_SLOW] = mem[M_GB_MOVE_SLOW]
    for i in range(3):
        mem[M_GB_START + i] = beta[b, i]
        mem[M_MB_START + i] = bm[b, i]


@njit(cache=True, inline="always")
def _clip_obs(o, low, high):
    """Non-finite entries: 0 for NaN, the bound for +-inf; then clip to the bounds."""
    for j in range(N_OBS):
        v = o[j]
        if not np.isfinite(v):
            v = 0.0 if np.isnan(v) else (high[j] if v > 0 else low[j])
        o[j] = min(max(v, low[j]), high[j])


@njit(cache=True)
def _episode_gain_term(b, n, st, s1, fl, mem, rc):
    """episode_gain: the return so far is c (1 - A_c / R_c) over the c scored intervals (A, R: the
    learner's and the reference's summed interval MSEs); each reward is its increment, so the
    episode's return is N (1 - MSE / MSE_ref) over the scored window. rmse_gain: the return so far
    is c (sqrt(R_c / c) - sqrt(A_c / c)) [deg], so the episode's is N (RMSE_ref - RMSE).
    ``s1``: the interval's steps (at least 1)."""
    diverged = fl.diverged
    if diverged[b]:
        return -rc.clip * max(rc.n_scored - mem[M_REF_COUNT], 1.0)  # this and every scored interval left, at the bound
    if fl.step[b] - rc.interval < rc.score_from:
        return 0.0
    mem[M_REF_SUM] += st[n + b, K.ST_ERR_SQ_SUM] / s1 if not diverged[n + b] else 180.0 * 180.0
    mem[M_REF_COUNT] += 1.0
    mem[M_LEARNER_SUM] += st[b, K.ST_ERR_SQ_SUM] / s1
    c = mem[M_REF_COUNT]
    if rc.kind == RK_RMSE_GAIN:
        # in degrees, not relative: an episode weighs in as it weighs in a suite's mean RMSE
        phi = np.sqrt(c) * (np.sqrt(mem[M_REF_SUM]) - np.sqrt(mem[M_LEARNER_SUM]))
    else:
        fl_sq = c * rc.err_floor * rc.err_floor  # errors below the floor count as the floor
        ref_sum = max(mem[M_REF_SUM], fl_sq)
        phi = c * (ref_sum - max(mem[M_LEARNER_SUM], fl_sq)) / ref_sum  # 0 exactly when the learner is the reference
    term = min(max(phi - mem[M_RETURN], -rc.clip), rc.clip)
    mem[M_RETURN] = phi
    return term


@njit(cache=True)
def _reward(b, n, use_ref, st, fl, mem, rc):
    """The reward of slot b for the interval just run (the env docstring gives the formulas)."""
    diverged = fl.diverged
    steps = st[b, K.ST_STEPS]
    s1 = steps if steps > 1.0 else 1.0
    a_log = _mean_log_err(st, b)
    episode_kind = rc.kind == RK_EPISODE_GAIN or rc.kind == RK_RMSE_GAIN
    if use_ref and episode_kind:
        term = _episode_gain_term(b, n, st, s1, fl, mem, rc)
    elif use_ref and rc.kind == RK_RELATIVE_MSE:
        # squared-error gain over the paper filter in units of the paper filter's mean squared
        # error over this episode's intervals after the hold: intervals weigh in as they weigh in
        # the episode's RMSE, the scenario's own difficulty cancels
        mse_a = st[b, K.ST_ERR_SQ_SUM] / s1
        mse_r = st[n + b, K.ST_ERR_SQ_SUM] / s1 if not diverged[n + b] else 180.0 * 180.0
        if fl.step[b] - rc.interval >= rc.hold_steps:
            mem[M_REF_SUM] += mse_r
            mem[M_REF_COUNT] += 1.0
        floor = rc.err_floor * rc.err_floor
        scale = max(mem[M_REF_SUM] / mem[M_REF_COUNT], floor) if mem[M_REF_COUNT] > 0 else max(mse_r, floor)
        term = (mse_r - mse_a) / scale
    elif use_ref:
        r_log = LOG10_180 if diverged[n + b] else _mean_log_err(st, n + b)
        term = r_log - a_log
    else:
        term = -a_log
    if use_ref and not episode_kind:
        if term < 0.0:
            term *= rc.harm_w  # losing to the reference
        term = min(max(term, -rc.clip), rc.clip)
    elif not use_ref:
        term = min(max(term, -rc.clip), rc.clip)
    if rc.nees_w > 0:
        nees = st[b, K.ST_NEES_SUM] / s1
        term -= rc.nees_w * min(abs(np.log10(max(nees, 1e-6) / 3.0)), 6.0)
    if rc.mb_w > 0:
        mbe = np.sqrt(st[b, K.ST_MB_ERR_SQ_SUM] / s1)
        term -= rc.mb_w * min(np.log10(1.0 + mbe / 10.0), 6.0)
    if (diverged[b] and not episode_kind) or not np.isfinite(term):
        term = rc.div_pen
    return term


@njit(cache=True)
def _info(f, b, n, have_stats, use_ref, st, fl, tru, se, rc):
    """Slot b's info row (truth is read here only; the agent never sees it)."""
    rv = np.empty(3)
    qt = np.empty(4)
    k = fl.step[b]
    s1 = st[b, K.ST_STEPS] if (have_stats and st[b, K.ST_STEPS] > 1.0) else 1.0
    f[I_T] = k * rc.dt
    for i in range(4):
        qt[i] = tru.q_true[b, k, i]
    f[I_ERR] = np.degrees(error_rotation_vector(fl.q_hat[b], qt, rv))
    f[I_RMSE] = np.sqrt(st[b, K.ST_ERR_SQ_SUM] / s1) if have_stats else np.nan
    f[I_REF_RMSE] = np.sqrt(st[n + b, K.ST_ERR_SQ_SUM] / max(st[n + b, K.ST_STEPS], 1.0)) if (use_ref and have_stats) else np.nan
    for i in range(3):
        f[I_MB + i] = fl.bm[b, i] - tru.bm_true[b, i]
        f[I_GB + i] = (fl.beta[b, i] - tru.beta_true[b, k, i]) * RAD_S_TO_DEG_H
    f[I_NIS] = st[b, K.ST_NIS_SUM] / max(st[b, K.ST_UPDATES], 1.0) if have_stats else np.nan
    f[I_NEES] = st[b, K.ST_NEES_SUM] / s1 if have_stats else np.nan
    lo = k - rc.interval if k >= rc.interval else 0
    fa = 0.0
    if have_stats:
        for j in range(lo + 1, k + 1):
            if tru.fault_mask[b, j]:
                fa = 1.0
                break
    f[I_FA] = fa
    f[I_FD] = 1.0 if (have_stats and st[b, K.ST_FLAGGED] > 0) else 0.0
    for i in range(9):
        f[I_Q + i] = fl.Q[b, i, i]
    f[I_G] = se.gamma[b]
    f[I_THR] = se.thr[b]
    f[I_MU] = se.mu[b]
    f[I_DIV] = 1.0 if fl.diverged[b] else 0.0
    f[I_PFON] = 1.0 if np.isfinite(se.pf_thr[b]) else 0.0
    f[I_PFD] = 1.0 if (have_stats and st[b, K.ST_PF_FIRED] > 0) else 0.0


@njit(cache=True)
def post_step(n, have_stats, use_ref, stats, fl, tru, se, rc, out):
    """Fill ``out.obs (n, N_OBS)``, ``out.reward (n,)`` and ``out.info (n, N_INFO)`` for the n slots.

    ``stats (n_filters, N_STATS)``: the interval statistics, learners first, references at ``n + i``
    when ``use_ref``; ``have_stats=False`` (at reset) gives the healthy defaults. ``fl``
    (:data:`PostFilters`) the filters' state. ``tru`` (:data:`PostTruth`), ``se`` (:data:`PostSettings`), ``rc``
    (:data:`PostReward`). ``out.memory (n, N_MEMORY)`` (:data:`raukf_gym.envs.layout.MEMORY_TABLE`)
    is updated when ``have_stats``.
    """
    a_slow = 1.0 - np.exp(-rc.interval_s / NIS_SLOW_TAU_S)
    for b in range(n):
        o = out.obs[b]
        for j in range(N_OBS):
            o[j] = 0.0
        _observe_interval(o, b, have_stats, stats, fl, tru.mag[b])
        _observe_filter(o, b, fl, se, rc.dt)
        _observe_memory(o, out.memory[b], b, have_stats, fl, a_slow, rc.interval_s)
        _clip_obs(o, out.obs_low, out.obs_high)
        out.reward[b] = _reward(b, n, use_ref, stats, fl, out.memory[b], rc) if have_stats else 0.0
        _info(out.info[b], b, n, have_stats, use_ref, stats, fl, tru, se, rc)
