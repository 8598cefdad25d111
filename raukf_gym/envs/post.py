"""Compiled per-step post-processing of the env: observation, reward and info for every slot.

One call per env step (not one NumPy call per entry) keeps the single env's overhead beyond the
filter work small. The formulas are tabled in :class:`raukf_gym.envs.raukf_env.RAUKFEnv`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from raukf_gym.filter import kernel as K
from raukf_gym.filter import process_fault as PF
from raukf_gym.quaternion import error_rotation_vector

N_OBS = 37
ELAPSED_CAP_S = 10000.0  # the elapsed-time entry saturates here: an 80000-s episode stays in the range of a 20000-s training episode
# observation entries of the fault-isolation statistics (core.OBS_SPEC tables them)
O_PF_Z = 26  # 3: largest perpendicular statistic per horizon
O_R_MEAN = 29
O_R_RMS = 30
O_PF_LOCKED = 31
O_PF_FIRED = 32
O_PF_SINCE = 33
O_PF_THR = 34  # 3: the process-fault settings in force, on the action scale
NIS_SLOW_TAU_S = 1000.0  # time constant of the slow NIS average [s]
NIS_ANOMALY_LOG = float(np.log10(3.0))  # entry 0 above this (mean NIS > 3 x its healthy 3) counts as anomaly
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
RK_EPISODE_GAIN, RK_RELATIVE_LOG, RK_RELATIVE_MSE, RK_LOG_ERROR = 0, 1, 2, 3  # config.REWARD_KINDS order
RAD_S_TO_DEG_H = 180.0 / np.pi * 3600.0
DEG_H_RAD_S = 1.0 / RAD_S_TO_DEG_H


@njit(cache=True, inline="always")
def _to_action(v, lo, hi, log, c, off0=False):
    """Inverse of ``ActionParam.to_value`` (piecewise around the center ``c``; ``off0``: the
    process-fault threshold, 0 when off)."""
    if off0:
        if not np.isfinite(v):
            return 0.0
        return np.log(min(max(v, lo), hi) / hi) / np.log(lo / hi)
    if log:
        if v >= c:
            return np.log(v / c) / np.log(hi / c)
        return -np.log(v / c) / np.log(lo / c)
    if v >= c:
        return (v - c) / (hi - c)
    return (v - c) / (c - lo)


@njit(cache=True)
def map_actions(a, learned, act, params, step, hold_steps, paper, gamma_out, thr_out, mu_out, pf_param, mu_max, dt, pf_monitor_thr):
    """Clip ``a (n, k)`` to [-1, 1] and map column ``j`` to parameter row ``learned[j]`` of
    ``params (6, n)`` (the rows of ``config.ACTION_NAMES``), as ``ActionParam.to_value``:
    ``act (6, 5)`` holds (lo, hi, log, center, off_at_zero) per row. Slots whose sample index
    ``step[b] < hold_steps`` get ``paper (6,)`` instead (the start-up hold). The learners' filter
    settings are then written: ``gamma_out``, ``thr_out``, ``mu_out`` (clipped to [1, mu_max]) and
    ``pf_param (n, N_PF_PARAM)`` (response on where the threshold is finite; cap [rad/s];
    refractory [samples] with sample time ``dt``; with the response off the detector keeps running
    at ``pf_monitor_thr``, so its detections stay observable). Returns the flat index of the first
    non-finite action entry, or -1 (nothing written)."""
    for b in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not np.isfinite(a[b, j]):
                return b * a.shape[1] + j
    for b in range(a.shape[0]):
        if step[b] < hold_steps:
            for p in range(params.shape[0]):
                params[p, b] = paper[p]
        else:
            for j in range(learned.shape[0]):
                p = learned[j]
                x = min(max(a[b, j], -1.0), 1.0)
                lo, hi, log, c, off0 = act[p, 0], act[p, 1], act[p, 2] > 0.5, act[p, 3], act[p, 4] > 0.5
                if off0:
                    v = hi * (lo / hi) ** x if x > 0.0 else np.inf
                elif log:
                    v = c * (hi / c) ** x if x >= 0 else c * (lo / c) ** (-x)
                else:
                    v = c + x * (hi - c) if x >= 0 else c + x * (c - lo)
                if p == 2:
                    v = float(np.round(v))
                params[p, b] = v
        gamma_out[b] = params[0, b]
        thr_out[b] = params[1, b]
        mu_out[b] = int(min(max(params[2, b], 1.0), mu_max))
        on = np.isfinite(params[3, b])
        pf_param[b, PF.PP_ON] = 1.0 if on else 0.0
        pf_param[b, PF.PP_THRESHOLD] = params[3, b] if on else pf_monitor_thr
        pf_param[b, PF.PP_CAP] = params[4, b] * DEG_H_RAD_S
        pf_param[b, PF.PP_REFRACTORY] = np.round(params[5, b] / dt)
    return -1


@njit(cache=True, inline="always")
def _mean_log_err(st, b):
    if st[b, K.ST_STEPS] > 0:
        return st[b, K.ST_LOG_ERR_SUM] / st[b, K.ST_STEPS]
    return LOG10_180


@njit(cache=True)
def post_step(
    st, n, have_stats, use_ref,
    P, Q, q_hat, beta, bm, step, diverged,
    q_true, beta_true, bm_true, fault_mask, mag,
    gamma, thr, mu, pf_thr, pf_cap, pf_ref, pf_state, act, log_p0, log_q0,
    n_samples, interval, dt,
    clip, harm_w, nees_w, mb_w, div_pen,
    memory, interval_s, reward_kind, hold_steps, err_floor, score_from, n_scored,
    obs_low, obs_high, obs, reward, info,
):
    """Fill ``obs (n, N_OBS)``, ``reward (n,)`` and ``info (n, N_INFO)``.

    ``st (n_filters, N_STATS)``: the interval statistics, learners first, references at
    ``n + i`` when ``use_ref``; ``have_stats=False`` (at reset) gives the healthy defaults.
    ``act (6, 5)``: (lo, hi, log, center, off_at_zero) of each parameter, config.ACTION_NAMES rows.
    ``memory (n, 14)``: per slot the last interval's entry 0, its slow average, the anomaly time
    [s], the slow gyro-bias move, the gyro and magnetometer bias estimates at the start of the
    interval, the sum and count of the reference filter's interval MSEs (``relative_mse``: after
    the hold; ``episode_gain``: in the scored window), and (``episode_gain``) the learner's sum
    and the return so far; updated here when ``have_stats`` (entry 20 is the value before this
    interval, the other memory entries include it).
    ``reward_kind``: the index in ``config.REWARD_KINDS``; ``score_from``: the sample index from
    which intervals are scored, ``n_scored``: how many intervals of the episode are (episode_gain).
    """
    a_slow = 1.0 - np.exp(-interval_s / NIS_SLOW_TAU_S)
    rv = np.empty(3)
    qt = np.empty(4)
    for b in range(n):
        o = obs[b]
        for j in range(N_OBS):
            o[j] = 0.0
        k = step[b]
        if have_stats:
            upd = st[b, K.ST_UPDATES]
            u1 = upd if upd > 1.0 else 1.0
            if upd > 0:
                o[0] = np.log10(max(st[b, K.ST_NIS_SUM] / u1, 1e-12) / 3.0)
                o[1] = np.log10(max(st[b, K.ST_NIS_MAX], 1e-12) / 3.0)
                for i in range(3):
                    mean = st[b, K.ST_NU_SUM + i] / u1
                    var = st[b, K.ST_NU_SQ + i] / u1 - mean * mean
                    o[3 + i] = mean
                    o[6 + i] = 0.5 * np.log10(max(var, 1e-12))
            o[2] = st[b, K.ST_FLAGGED] / u1
            o[19] = st[b, K.ST_BMAG_SUM] / u1 / 50000.0
        else:
            m0, m1, m2 = mag[b, k, 0], mag[b, k, 1], mag[b, k, 2]
            bm_ = np.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
            o[19] = bm_ / 50000.0 if np.isfinite(bm_) else 0.0
        for blk in range(3):
            sp = 0.0
            sq = 0.0
            for i in range(3):
                sp += np.log10(max(abs(P[b, 3 * blk + i, 3 * blk + i]), 1e-300))
                sq += np.log10(max(Q[b, 3 * blk + i, 3 * blk + i], 1e-300))
            o[9 + blk] = (sp / 3.0 - log_p0[blk]) / 10.0
            o[12 + blk] = (sq / 3.0 - log_q0[blk]) / 10.0
        o[15] = _to_action(gamma[b], act[0, 0], act[0, 1], act[0, 2] > 0.5, act[0, 3])
        o[16] = _to_action(thr[b], act[1, 0], act[1, 1], act[1, 2] > 0.5, act[1, 3])
        o[17] = _to_action(mu[b], act[2, 0], act[2, 1], act[2, 2] > 0.5, act[2, 3])
        o[18] = np.log10(1.0 + min(k * dt, ELAPSED_CAP_S) / 100.0) / np.log10(1.0 + ELAPSED_CAP_S / 100.0)
        # fault isolation: the statistics of the interval and the process-fault settings in force
        if have_stats:
            for i in range(3):
                o[O_PF_Z + i] = np.log10(1.0 + st[b, K.ST_PF_Z_MAX + i])
            upd = st[b, K.ST_UPDATES]
            if upd > 0:
                rm = st[b, K.ST_R_SUM] / upd
                o[O_R_MEAN] = rm
                o[O_R_RMS] = 0.5 * np.log10(max(st[b, K.ST_R_SQ] / upd, 1e-12))
            o[O_PF_LOCKED] = st[b, K.ST_PF_LOCKED] / (st[b, K.ST_STEPS] if st[b, K.ST_STEPS] > 0 else 1.0)
            o[O_PF_FIRED] = st[b, K.ST_PF_FIRED]
        last = pf_state[b, PF.PS_LAST_STEP]
        o[O_PF_SINCE] = np.log10(1.0 + (k - last) * dt / 100.0) / 3.0 if last >= 0 else 2.0
        o[O_PF_THR] = _to_action(pf_thr[b], act[3, 0], act[3, 1], act[3, 2] > 0.5, act[3, 3], act[3, 4] > 0.5)
        o[O_PF_THR + 1] = _to_action(pf_cap[b], act[4, 0], act[4, 1], act[4, 2] > 0.5, act[4, 3])
        o[O_PF_THR + 2] = _to_action(pf_ref[b], act[5, 0], act[5, 1], act[5, 2] > 0.5, act[5, 3])
        o[20] = memory[b, 0]
        if have_stats:
            x = o[0]
            memory[b, 0] = x
            memory[b, 1] += a_slow * (x - memory[b, 1])
            memory[b, 2] = memory[b, 2] + interval_s if x > NIS_ANOMALY_LOG else 0.0
        o[21] = memory[b, 1]
        o[22] = np.log10(1.0 + memory[b, 2] / 100.0) / 2.0
        # how far the bias estimates moved over the interval, in units of their own 1-sigma:
        # a gyro-bias step barely raises the NIS (the error grows about the field direction) but
        # moves the gyro-bias estimate
        if have_stats:
            dg = 0.0
            db = 0.0
            sg = 0.0
            sb = 0.0
            for i in range(3):
                dg += (beta[b, i] - memory[b, 4 + i]) ** 2
                db += (bm[b, i] - memory[b, 7 + i]) ** 2
                sg += abs(P[b, 3 + i, 3 + i])
                sb += abs(P[b, 6 + i, 6 + i])
            zg = np.log10(1.0 + np.sqrt(dg / max(sg / 3.0, 1e-300)))
            zb = np.log10(1.0 + np.sqrt(db / max(sb / 3.0, 1e-300)))
            memory[b, 3] += a_slow * (zg - memory[b, 3])
            o[23] = zg
            o[25] = zb
        o[24] = memory[b, 3]
        for i in range(3):
            memory[b, 4 + i] = beta[b, i]
            memory[b, 7 + i] = bm[b, i]
        for j in range(N_OBS):
            v = o[j]
            if not np.isfinite(v):
                v = 0.0 if np.isnan(v) else (obs_high[j] if v > 0 else obs_low[j])
            o[j] = min(max(v, obs_low[j]), obs_high[j])

        # reward
        steps = st[b, K.ST_STEPS] if have_stats else 0.0
        s1 = steps if steps > 1.0 else 1.0
        if have_stats:
            a_log = _mean_log_err(st, b)
            if use_ref and reward_kind == RK_EPISODE_GAIN:
                # the return so far is c (1 - A_c / R_c) over the c scored intervals (A, R: the
                # learner's and the reference's summed interval MSEs); each reward is its
                # increment, so the episode's return is N (1 - MSE / MSE_ref) over the window
                if diverged[b]:
                    term = -clip * max(n_scored - memory[b, 11], 1.0)  # this and every scored interval left, at the bound
                elif step[b] - interval >= score_from:
                    memory[b, 10] += st[n + b, K.ST_ERR_SQ_SUM] / s1 if not diverged[n + b] else 180.0 * 180.0
                    memory[b, 11] += 1.0
                    memory[b, 12] += st[b, K.ST_ERR_SQ_SUM] / s1
                    c = memory[b, 11]
                    fl = c * err_floor * err_floor  # errors below the floor count as the floor
                    ref_sum = max(memory[b, 10], fl)
                    phi = c * (ref_sum - max(memory[b, 12], fl)) / ref_sum  # 0 exactly when the learner is the reference
                    term = min(max(phi - memory[b, 13], -clip), clip)
                    memory[b, 13] = phi
                else:
                    term = 0.0
            elif use_ref and reward_kind == RK_RELATIVE_MSE:
                # squared-error gain over the paper filter in units of the paper filter's mean
                # squared error over this episode's intervals after the hold: intervals weigh in
                # as they weigh in the episode's RMSE, the scenario's own difficulty cancels
                mse_a = st[b, K.ST_ERR_SQ_SUM] / s1
                mse_r = st[n + b, K.ST_ERR_SQ_SUM] / s1 if not diverged[n + b] else 180.0 * 180.0
                if step[b] - interval >= hold_steps:
                    memory[b, 10] += mse_r
                    memory[b, 11] += 1.0
                floor = err_floor * err_floor
                scale = max(memory[b, 10] / memory[b, 11], floor) if memory[b, 11] > 0 else max(mse_r, floor)
                term = (mse_r - mse_a) / scale
            elif use_ref:
                r_log = LOG10_180 if diverged[n + b] else _mean_log_err(st, n + b)
                term = r_log - a_log
            else:
                term = -a_log
            if use_ref and reward_kind != RK_EPISODE_GAIN:
                if term < 0.0:
                    term *= harm_w  # losing to the reference
                term = min(max(term, -clip), clip)
            elif not use_ref:
                term = min(max(term, -clip), clip)
            if nees_w > 0:
                nees = st[b, K.ST_NEES_SUM] / s1
                term -= nees_w * min(abs(np.log10(max(nees, 1e-6) / 3.0)), 6.0)
            if mb_w > 0:
                mbe = np.sqrt(st[b, K.ST_MB_ERR_SQ_SUM] / s1)
                term -= mb_w * min(np.log10(1.0 + mbe / 10.0), 6.0)
            if (diverged[b] and reward_kind != RK_EPISODE_GAIN) or not np.isfinite(term):
                term = div_pen
            reward[b] = term
        else:
            reward[b] = 0.0

        # info (truth is read here only; the agent never sees it)
        f = info[b]
        f[I_T] = k * dt
        for i in range(4):
            qt[i] = q_true[b, k, i]
        f[I_ERR] = np.degrees(error_rotation_vector(q_hat[b], qt, rv))
        f[I_RMSE] = np.sqrt(st[b, K.ST_ERR_SQ_SUM] / s1) if have_stats else np.nan
        f[I_REF_RMSE] = np.sqrt(st[n + b, K.ST_ERR_SQ_SUM] / max(st[n + b, K.ST_STEPS], 1.0)) if (use_ref and have_stats) else np.nan
        for i in range(3):
            f[I_MB + i] = bm[b, i] - bm_true[b, i]
            f[I_GB + i] = (beta[b, i] - beta_true[b, k, i]) * RAD_S_TO_DEG_H
        f[I_NIS] = st[b, K.ST_NIS_SUM] / max(st[b, K.ST_UPDATES], 1.0) if have_stats else np.nan
        f[I_NEES] = st[b, K.ST_NEES_SUM] / s1 if have_stats else np.nan
        lo = k - interval if k >= interval else 0
        fa = 0.0
        if have_stats:
            for j in range(lo + 1, k + 1):
                if fault_mask[b, j]:
                    fa = 1.0
                    break
        f[I_FA] = fa
        f[I_FD] = 1.0 if (have_stats and st[b, K.ST_FLAGGED] > 0) else 0.0
        for i in range(9):
            f[I_Q + i] = Q[b, i, i]
        f[I_G] = gamma[b]
        f[I_THR] = thr[b]
        f[I_MU] = mu[b]
        f[I_DIV] = 1.0 if diverged[b] else 0.0
        f[I_PFON] = 1.0 if np.isfinite(pf_thr[b]) else 0.0
        f[I_PFD] = 1.0 if (have_stats and st[b, K.ST_PF_FIRED] > 0) else 0.0
