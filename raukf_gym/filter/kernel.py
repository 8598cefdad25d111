"""Compiled batch kernel: USQUE with magnetometer bias, Q-adaptation and R-adaptation.

One call advances ``B`` filters by up to ``n_steps`` samples each, with no Python work per step.
Each filter reads its own trajectory row (``traj_idx``) from its own position (``step``), so
filters that share a trajectory share memory, and filters at different points of their episodes
(vector-env autoreset) can be advanced together.

Error state (n = 9): ``x = [dp (3) rad, beta (3) rad/s, b_m (3) nT]``; ``dp`` is the GRP
(a = 1, f = 4) of the attitude error, reset to zero after each update.

Step k (spec section 1, Crassidis & Markley 2003), using the gyro reading over [t_k, t_k+1] and
the magnetometer reading at t_k+1:

1. ``L = chol((n + lambda)(P + Q))``; sigma points ``chi_0 = x_hat``, ``chi_{i, i+n} = x_hat +- L e_i``.
2. ``q_i = dq(dp_i) (x) q_hat``; 3. ``q_i+ = Omega(w_meas - beta_i) q_i``.
4. ``dp_i+ = grp(q_i+ (x) (q_0+)^-1)``; ``x- = sum W chi+``, ``P- = sum W (.)(.)^T + Q``.
5. ``y_i = A(q_i+) b_ref + b_m,i``; ``P_yy``, ``P_xy`` (without R).
6. Fault test ``beta_k = e^T (P_yy + R)^-1 e`` (eq. 9); if over the threshold and R-adaptation is
   on, ``R_eff = S* R`` (eqs. 5-7); ``K = P_xy (P_yy + R_eff)^-1`` (eq. 8);
   ``x+ = x- + K e``, ``P+ = P- - K (P_yy + R_eff) K^T``.
7. Q-adaptation (eqs. 1-4, Maybeck form, see ``_adapt_q``); reset ``q_hat = dq(dp+) (x) q_0+``.

8. Fault isolation (:mod:`raukf_gym.filter.process_fault`): the perpendicular and magnitude
   statistics, the process-fault detector and, for filters with the response on, the bump of
   the gyro-bias block of P. Filters with the response off are not changed by it.

A dropped magnetometer sample (any NaN) skips 6-7: the state is the prediction. So does a sample
that the flat-line check (``flatline_samples``) or the magnitude gate
(``process_fault.magnitude_gate_sigma``, :func:`~raukf_gym.filter.process_fault.pf_magnitude_gate`,
after 6 and 8a's magnitude residual) drops; both are off by default.

Layout: :func:`run_batch` takes four named bundles (:data:`FilterState`, :data:`FilterSettings`,
:data:`FilterConstants`, :data:`Trajectories`) and runs :func:`_run_filter` per filter, whose step
calls one named stage per line of the list above (``_sigma_spread``, ``_sigma_biases``,
``_sigma_attitudes``, ``_propagate_attitudes``, ``_point_errors``, ``_predicted_state``,
``_predicted_measurement``, ``_fault_test``, ``_isolation_terms``, ``_magnitude_gated``, ``_r_scale_factors``,
``_scaled_innovation_cov``, ``_update``, ``_reset_attitude``/``_commit``, ``_adapt_q``,
``pf_step``, then the statistics and records). The stages are inlined; ``_run_filter`` is
compiled without reference counting (``_nrt=False``: its working arrays come from
:func:`_scratch`, and the views of a filter's rows are made once per call), which is what keeps
the split stages as fast as one long function. The batch axis is outer: each filter runs all its
steps before the next (no SIMD across filters); :class:`raukf_gym.filter.batch.BatchFilter`
splits a batch over threads (``RAUKF_GYM_THREADS``), and results do not depend on how.
Guards: P is symmetrised; a failed Cholesky is retried with a relative diagonal jitter (counted);
a step that still fails, or produces a non-finite state, marks that filter diverged and leaves its
last good state in place. Nothing raises inside the batch.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from raukf_gym.filter.process_fault import (
    CNT_PF_BUMPS,
    CNT_PF_FIRED,
    CNT_PF_LOCKED,
    N_PF_OUT,
    N_TERMS,
    PC_GATE_SIGMA,
    PC_GLR_ON,
    PO_BUMP,
    PO_FIRED,
    PO_GLR,
    PO_LOCKED,
    PO_R,
    PO_Z,
    PO_ZP_MAX,
    pf_glr_inputs,
    pf_magnitude_gate,
    pf_measurement_terms,
    pf_step,
)
from raukf_gym.quaternion import (
    error_rotation_vector,
    grp_to_quat,
    quat_mult,
    quat_mult_conj,
    quat_to_grp,
)

N_STATE = 9
N_MEAS = 3
N_SIGMA = 2 * N_STATE + 1

# counters[b, :] (cumulative over the filter's life)
CNT_JITTER = 0  # Cholesky retries with jitter
CNT_Q_FLOOR = 1  # diagonal entries of Q raised to their floor (entries, not steps)
CNT_Q_CROSS = 2  # cross terms clipped by |Q_qgb| <= sqrt(Q_q Q_gb)
CNT_FAULT = 3  # steps on which the chi-square test fired
CNT_UPDATES = 4  # measurement updates
CNT_SKIPPED = 5  # dropped (NaN) measurements
CNT_Q_STEPS = 6  # Q-adaptation steps
CNT_R_SCALED = 7  # steps with R scaled (R-adaptation active and fault detected)
# CNT_PF_FIRED = 8, CNT_PF_BUMPS = 9, CNT_PF_LOCKED = 10: process_fault's counters
CNT_Q_CEILING = 11  # diagonal entries of Q held at their ceiling q_max_ratio x Q0 (entries, not steps)
CNT_FLATLINE = 12  # samples dropped by the flat-line check (an axis repeating its value exactly; also counted as skipped)
CNT_GATED = 13  # samples dropped by the magnitude gate (process_fault.pf_magnitude_gate; also counted as skipped)
N_COUNTERS = 14
assert (CNT_PF_FIRED, CNT_PF_BUMPS, CNT_PF_LOCKED) == (8, 9, 10)

# stats[b, :] (per call; what the environment observes and rewards)
ST_STEPS = 0
ST_UPDATES = 1
ST_NIS_SUM = 2
ST_NIS_MAX = 3
ST_FLAGGED = 4
ST_NU_SUM = 5  # 3 entries: whitened innovation (P_yy + R)^-1/2 e
ST_NU_SQ = 8  # 3 entries
ST_ERR_SQ_SUM = 11  # attitude error^2 [deg^2] (truth)
ST_ERR_MAX = 12  # [deg]
ST_LOG_ERR_SUM = 13  # log10(error [deg])
ST_NEES_SUM = 14
ST_BMAG_SUM = 15  # |measured field| [nT]
ST_MB_ERR_SQ_SUM = 16  # |magnetometer-bias error|^2 [nT^2] (truth)
ST_GB_ERR_SQ_SUM = 17  # |gyro-bias error|^2 [(rad/s)^2] (truth)
ST_PF_Z_MAX = 18  # 3 entries: largest perpendicular statistic z per horizon (30, 100, 300 s)
ST_PF_ZP_MAX = 21  # largest magnitude-residual window statistic zp
ST_R_SUM = 22  # normalised magnitude residual r
ST_R_SQ = 23  # r^2
ST_PF_FIRED = 24  # process-fault detections
ST_PF_LOCKED = 25  # steps in a measurement-fault lockout
ST_PF_BUMP_MAX = 26  # [rad/s] largest bump sigma applied
N_STATS = 27

# rec[b, k, :] (per step, optional)
REC_ERR = 0  # attitude error angle [deg]
REC_RPY = 1  # roll, pitch, yaw errors [deg] (3)
REC_GB_ERR = 4  # gyro bias error [rad/s] (3)
REC_MB_ERR = 7  # magnetometer bias error [nT] (3)
REC_INNOV = 10  # innovation e [nT] (3)
REC_NIS = 13  # e^T (P_yy + R)^-1 e
REC_NEES = 14  # attitude NEES (3 dof)
REC_FAULT = 15  # 1 if the chi-square test fired
REC_QDIAG = 16  # diag(Q) (9) in force after the step
REC_QCROSS = 25  # Q_qgb (3)
REC_PDIAG = 28  # diag(P+) (9)
REC_RSCALE = 37  # diag(S*) (3), 1 when not scaled
REC_PF_Z = 40  # perpendicular statistic z per horizon (3)
REC_PF_ZP = 43  # largest magnitude-residual window statistic zp
REC_R = 44  # normalised magnitude residual r (NaN without a measurement)
REC_PF_FIRED = 45  # 1 on a process-fault detection
REC_PF_LOCKED = 46  # 1 in a measurement-fault lockout
REC_PF_BUMP = 47  # [rad/s] bump sigma applied (0: none)
REC_PF_GLR = 48  # the bias-step GLR statistic (0 when it is off)
REC_Q_HAT = 49  # the committed attitude estimate q_hat (4; scalar last, as the state): a cross-check between two filters reads it, no truth
REC_GB_HAT = 53  # the committed gyro-bias estimate beta [rad/s] (3): a gyro dead reckoning from the estimate reads it, no truth
REC_MB_HAT = 56  # the committed magnetometer-bias estimate b_m [nT] (3): a dead reckoning's predicted measurement reads it, no truth
N_REC = 59

JITTER_LEVELS = (1e-10, 1e-7, 1e-4)


@njit(cache=True, inline="always")
def _chol(A, L, n):
    """Lower Cholesky factor of the leading n x n block of A into L. False if not PD."""
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > 0.0) or not np.isfinite(s):
            return False
        d = np.sqrt(s)
        L[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s * inv
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True)
def _chol_jitter(M, L, n, counters, b):
    """Cholesky with up to three relative diagonal jitters. Modifies M on retry."""
    if _chol(M, L, n):
        return True
    for lev in range(3):
        eps = JITTER_LEVELS[lev]
        counters[b, CNT_JITTER] += 1
        for i in range(n):
            M[i, i] += eps * abs(M[i, i])
        if _chol(M, L, n):
            return True
    return False


@njit(cache=True, inline="always")
def _solve3(L, v, out):
    """out = (L L^T)^-1 v for a 3x3 lower factor L."""
    y0 = v[0] / L[0, 0]
    y1 = (v[1] - L[1, 0] * y0) / L[1, 1]
    y2 = (v[2] - L[2, 0] * y0 - L[2, 1] * y1) / L[2, 2]
    out[2] = y2 / L[2, 2]
    out[1] = (y1 - L[2, 1] * out[2]) / L[1, 1]
    out[0] = (y0 - L[1, 0] * out[1] - L[2, 0] * out[2]) / L[0, 0]


@njit(cache=True, inline="always")
def _inverse3_from_chol(L, out):
    """out = (L L^T)^-1 for a 3x3 lower factor L (symmetric result)."""
    a = 1.0 / L[0, 0]
    d = 1.0 / L[1, 1]
    f = 1.0 / L[2, 2]
    # M = L^-1 (lower)
    m10 = -L[1, 0] * a * d
    m21 = -L[2, 1] * d * f
    m20 = -(L[2, 0] * a + L[2, 1] * m10) * f
    # out = M^T M
    out[0, 0] = a * a + m10 * m10 + m20 * m20
    out[1, 1] = d * d + m21 * m21
    out[2, 2] = f * f
    out[0, 1] = out[1, 0] = m10 * d + m20 * m21
    out[0, 2] = out[2, 0] = m20 * f
    out[1, 2] = out[2, 1] = m21 * f


@njit(cache=True, inline="always")
def _whiten3(L, v, out):
    """out = L^-1 v (forward substitution)."""
    out[0] = v[0] / L[0, 0]
    out[1] = (v[1] - L[1, 0] * out[0]) / L[1, 1]
    out[2] = (v[2] - L[2, 0] * out[0] - L[2, 1] * out[1]) / L[2, 2]


@njit(cache=True, inline="always")
def _rotation_quat(w, dt, out):
    """Quaternion of the rotation by |w| dt about w: [sin(|w|dt/2) w/|w|, cos(|w|dt/2)].

    Below |w| dt / 2 = 0.01 rad the Taylor series (to x^8, remainder < 1e-26) replaces sin/cos.
    """
    wn2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    h2 = 0.25 * wn2 * dt * dt  # (|w| dt / 2)^2
    if h2 < 1e-4:
        # sin(x)/x and cos(x), x = |w| dt / 2
        sx = 1.0 - h2 / 6.0 * (1.0 - h2 / 20.0 * (1.0 - h2 / 42.0 * (1.0 - h2 / 72.0)))
        c = 1.0 - h2 / 2.0 * (1.0 - h2 / 12.0 * (1.0 - h2 / 30.0 * (1.0 - h2 / 56.0)))
        k = 0.5 * dt * sx
    else:
        wn = np.sqrt(wn2)
        half = 0.5 * wn * dt
        c = np.cos(half)
        k = np.sin(half) / wn
    out[0] = k * w[0]
    out[1] = k * w[1]
    out[2] = k * w[2]
    out[3] = c


@njit(cache=True)
def _adapt_q(Q, Pm, Pp, dx, gamma, q_max_ratio, q_nominal, q_floor, counters, b):
    """Q-adaptation, paper eqs. 1-4, with the projection of spec section 2.

    Q* = dx dx^T + P(k+1|k+1) - P(k+1|k) + Q(k)   (Maybeck; the OCR prints the last three signs
    flipped, which gives E[Q*] != Q), Q(k+1) = gamma Q* + (1 - gamma) Q(k)
    = Q(k) + gamma (dx dx^T + P+ - P-). Only the entries of the eq. 4 structure are kept:
    diagonal attitude, gyro-bias and magnetometer-bias blocks and the diagonal attitude/gyro-bias
    cross block. Diagonals are capped at ``q_max_ratio`` times the nominal Q0's (beyond the paper;
    inf, the paper, caps nothing) and floored; |Q_qgb,i| <= sqrt(Q_q,i Q_gb,i) keeps Q PSD.
    """
    for i in range(N_STATE):
        v = Q[i, i] + gamma * (dx[i] * dx[i] + Pp[i, i] - Pm[i, i])
        ceiling = q_max_ratio * q_nominal[i]
        if v > ceiling:  # an R that is too small reads as process noise: Q would run away
            v = ceiling
            counters[b, CNT_Q_CEILING] += 1
        fl = q_floor[i // 3]
        if not (v >= fl):  # also catches NaN
            v = fl
            counters[b, CNT_Q_FLOOR] += 1
        Q[i, i] = v
    for i in range(3):
        j = i + 3
        c = Q[i, j] + gamma * (dx[i] * dx[j] + Pp[i, j] - Pm[i, j])
        bound = np.sqrt(Q[i, i] * Q[j, j])
        if c > bound:
            c = bound
            counters[b, CNT_Q_CROSS] += 1
        elif c < -bound:
            c = -bound
            counters[b, CNT_Q_CROSS] += 1
        elif not np.isfinite(c):
            c = 0.0
            counters[b, CNT_Q_CROSS] += 1
        Q[i, j] = c
        Q[j, i] = c
    counters[b, CNT_Q_STEPS] += 1


# No fastmath: with reassociation or contraction allowed, the result of a sum depended on how LLVM
# compiled the code around it (a fresh compile and a cached one differed in the last digits, and a
# filter that loses track amplifies that to a different trajectory); IEEE order costs 4 % here.

#: the filters' state, modified in place (B filters; see run_batch)
FilterState = namedtuple("FilterState", "q_hat beta bm P Q innov_buf innov_count step diverged counters pf_state")
#: per-filter settings, may change between calls
FilterSettings = namedtuple("FilterSettings", "traj_idx q_adapt r_adapt gamma q_max_ratio chi2_threshold mu R pf_param")
#: fixed for a call: sigma-point spread lambda, sample time [s], the nominal Q0's diagonal, Q
#: floors, log-error floor [deg], the process-fault constants, the flat-line check's repeat count (0: off)
FilterConstants = namedtuple("FilterConstants", "lam dt q_nominal q_floor err_floor_deg pf_const flatline_samples")
#: the trajectories the filters read, and their truth (first dimension 0: no truth)
Trajectories = namedtuple("Trajectories", "gyro mag b_ref q_true beta_true bm_true")

# work arrays of the R-scaling path (eqs. 5-6; only on fault steps): w3 (N_W3, 3), w33 (N_W33, 3, 3)
W3_COL = 0  # a unit column
W3_TMP = 1  # R^-1 times it
N_W3 = 2
W33_C = 0  # the innovation window's sample covariance
W33_R = 1  # R before its factorisation
W33_LR = 2  # its Cholesky factor
W33_RINV = 3  # R^-1
N_W33 = 4


@njit(cache=True, inline="always")
def _sigma_spread(M, L, c, P_b, Q_b, counters, b):
    """Step 1: ``L = chol((n + lambda)(P + Q))`` with P symmetrised. False if it fails."""
    n = N_STATE
    for i in range(n):
        for j in range(i + 1):
            v = c * (0.5 * (P_b[i, j] + P_b[j, i]) + Q_b[i, j])
            M[i, j] = v
            M[j, i] = v
    return _chol_jitter(M, L, n, counters, b)


@njit(cache=True, inline="always")
def _sigma_biases(L, chi, beta_b, bm_b):
    """Step 1b: the bias rows of the sigma points ``chi_0 = x_hat``, ``chi_{i, i+n} = x_hat +- L e_i``."""
    n = N_STATE
    for i in range(3):
        chi[3 + i, 0] = beta_b[i]
        chi[6 + i, 0] = bm_b[i]
    for ci in range(n):
        for i in range(3):
            chi[3 + i, 1 + ci] = beta_b[i] + L[3 + i, ci]
            chi[6 + i, 1 + ci] = bm_b[i] + L[6 + i, ci]
            chi[3 + i, 1 + n + ci] = beta_b[i] - L[3 + i, ci]
            chi[6 + i, 1 + n + ci] = bm_b[i] - L[6 + i, ci]


@njit(cache=True, inline="always")
def _sigma_attitudes(L, qh, qs, dq, dp, qb):
    """Step 2: ``qs[p] = dq(dp_p) (x) q_hat``. L is lower triangular: columns 3-8 have no attitude
    entries, so those points keep q_hat (skipping that work changes no bit of the result)."""
    n = N_STATE
    for p in range(N_SIGMA):
        ci = (p - 1) % n
        if p > 0 and ci < 3:
            sgn = 1.0 if p <= n else -1.0
            for i in range(3):
                dp[i] = sgn * L[i, ci]
            grp_to_quat(dp, dq)
            quat_mult(dq, qh, qb)
            for i in range(4):
                qs[p, i] = qb[i]
        else:
            for i in range(4):
                qs[p, i] = qh[i]


@njit(cache=True, inline="always")
def _propagate_attitudes(chi, qs, gyro_t, k, dt, qa, qb, qrot0, rate, dq):
    """Step 3: ``q_p+ = Omega(w_meas - beta_p) q_p`` over [t_k, t_k+1]. Columns 6-8 of L have no
    gyro-bias entries: those points share the mean point's rate and rotation ``qrot0``."""
    n = N_STATE
    for p in range(N_SIGMA):
        for i in range(4):
            qa[i] = qs[p, i]
        ci = (p - 1) % n
        if p == 0:
            for i in range(3):
                rate[i] = gyro_t[k, i] - chi[3 + i, p]
            _rotation_quat(rate, dt, qrot0)
            quat_mult(qrot0, qa, dq)
        elif ci < 6:
            for i in range(3):
                rate[i] = gyro_t[k, i] - chi[3 + i, p]
            _rotation_quat(rate, dt, qb)
            quat_mult(qb, qa, dq)
        else:
            quat_mult(qrot0, qa, dq)
        for i in range(4):
            qs[p, i] = dq[i]


@njit(cache=True, inline="always")
def _point_errors(chi, qs, q0p, qa, dq, dp):
    """Step 4a: the attitude rows of the propagated points, ``dp_p+ = grp(q_p+ (x) (q_0+)^-1)``."""
    n = N_STATE
    for i in range(4):
        q0p[i] = qs[0, i]
    for p in range(N_SIGMA):
        if p == 0 or (p - 1) % n >= 6:  # same attitude as the mean point: dp = 0 exactly
            chi[0, p] = 0.0
            chi[1, p] = 0.0
            chi[2, p] = 0.0
        else:
            for i in range(4):
                qa[i] = qs[p, i]
            quat_mult_conj(qa, q0p, dq)
            quat_to_grp(dq, dp)
            chi[0, p] = dp[0]
            chi[1, p] = dp[1]
            chi[2, p] = dp[2]


@njit(cache=True, inline="always")
def _predicted_state(chi, Wv, Q_b, xm, D, Dw, Pm):
    """Step 4b: ``x- = sum W chi+``, deviations ``D`` (``Dw = W D``), ``P- = sum W (.)(.)^T + Q``."""
    n = N_STATE
    for i in range(n):
        v = 0.0
        for p in range(N_SIGMA):
            v += Wv[p] * chi[i, p]
        xm[i] = v
    for i in range(n):
        for p in range(N_SIGMA):
            d = chi[i, p] - xm[i]
            D[i, p] = d
            Dw[i, p] = Wv[p] * d
    for i in range(n):
        for j in range(i + 1):
            v = Q_b[i, j]
            for p in range(N_SIGMA):
                v += Dw[i, p] * D[j, p]
            Pm[i, j] = v
            Pm[j, i] = v


@njit(cache=True, inline="always")
def _predicted_measurement(qs, chi, Wv, Dw, bref, ys, ym, DY, Pyy, Pxy):
    """Step 5: ``y_p = A(q_p+) b_ref + b_m,p``, their mean ``ym``, ``P_yy`` and ``P_xy`` (without R)."""
    bx, by, bz = bref[0], bref[1], bref[2]
    for p in range(N_SIGMA):
        q1, q2, q3, q4 = qs[p, 0], qs[p, 1], qs[p, 2], qs[p, 3]
        d = q4 * q4 - (q1 * q1 + q2 * q2 + q3 * q3)
        rvv = q1 * bx + q2 * by + q3 * bz
        cx = q2 * bz - q3 * by
        cy = q3 * bx - q1 * bz
        cz = q1 * by - q2 * bx
        ys[0, p] = d * bx + 2.0 * rvv * q1 - 2.0 * q4 * cx + chi[6, p]
        ys[1, p] = d * by + 2.0 * rvv * q2 - 2.0 * q4 * cy + chi[7, p]
        ys[2, p] = d * bz + 2.0 * rvv * q3 - 2.0 * q4 * cz + chi[8, p]
    for i in range(3):
        v = 0.0
        for p in range(N_SIGMA):
            v += Wv[p] * ys[i, p]
        ym[i] = v
    for i in range(3):
        for p in range(N_SIGMA):
            DY[i, p] = ys[i, p] - ym[i]
    for i in range(3):
        for j in range(i + 1):
            v = 0.0
            for p in range(N_SIGMA):
                v += Wv[p] * DY[i, p] * DY[j, p]
            Pyy[i, j] = v
            Pyy[j, i] = v
    for i in range(N_STATE):
        for j in range(3):
            v = 0.0
            for p in range(N_SIGMA):
                v += Dw[i, p] * DY[j, p]
            Pxy[i, j] = v


@njit(cache=True, inline="always")
def _fault_test(Pyy, R_b, e, S, Ls, nu, counters, b):
    """Step 6: ``S = P_yy + R`` (nominal R), its factor ``Ls``, ``nu = Ls^-1 e`` and the NIS
    ``beta_k = e^T S^-1 e`` (eq. 9). Returns (ok, NIS)."""
    for i in range(3):
        for j in range(3):
            S[i, j] = Pyy[i, j] + R_b[i, j]
    if not _chol_jitter(S, Ls, 3, counters, b):
        return False, np.nan
    _whiten3(Ls, e, nu)
    return True, nu[0] * nu[0] + nu[1] * nu[1] + nu[2] * nu[2]


@njit(cache=True, inline="always")
def _isolation_terms(y, ym, bm_b, bref, e, S, Ls, SinvN, terms):
    """Step 8a: the perpendicular score and information of ``H = [b x]`` with the nominal S
    (``b = y_hat - b_m_hat``) into ``terms``; returns the normalised magnitude residual
    ``r = (|y - b_m_hat| - |B_ref|) / sqrt(u^T S u)``."""
    f0 = ym[0] - bm_b[0]
    f1 = ym[1] - bm_b[1]
    f2 = ym[2] - bm_b[2]
    _inverse3_from_chol(Ls, SinvN)
    pf_measurement_terms(f0, f1, f2, SinvN, e, terms)
    fn = np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    ux, uy, uz = f0 / fn, f1 / fn, f2 / fn
    uSu = (
        ux * (S[0, 0] * ux + S[0, 1] * uy + S[0, 2] * uz)
        + uy * (S[1, 0] * ux + S[1, 1] * uy + S[1, 2] * uz)
        + uz * (S[2, 0] * ux + S[2, 1] * uy + S[2, 2] * uz)
    )
    m0 = y[0] - bm_b[0]
    m1 = y[1] - bm_b[1]
    m2 = y[2] - bm_b[2]
    bx, by, bz = bref[0], bref[1], bref[2]
    return (np.sqrt(m0 * m0 + m1 * m1 + m2 * m2) - np.sqrt(bx * bx + by * by + bz * bz)) / np.sqrt(uSu)


@njit(cache=True, inline="always")
def _magnitude_gated(ps, pc, k1, r_mag, nis, e, counters, b):
    """Step 8b: whether the magnitude gate (off where ``PC_GATE_SIGMA`` is 0) drops this sample; a
    dropped one is counted and its innovation ``e`` set to NaN (the caller drops the rest)."""
    if pc[PC_GATE_SIGMA] <= 0.0 or not pf_magnitude_gate(ps, pc, k1, r_mag, nis):
        return False
    counters[b, CNT_GATED] += 1
    for i in range(3):
        e[i] = np.nan
    return True


@njit(cache=True, inline="always")
def _push_innovation(innov_buf_b, innov_count, b, e):
    """Append ``e`` to filter b's ring buffer of innovations (the R-scaling window)."""
    slot = innov_count[b] % innov_buf_b.shape[0]
    for i in range(3):
        innov_buf_b[slot, i] = e[i]
    innov_count[b] += 1


@njit(cache=True, inline="always")
def _r_scale_factors(innov_buf_b, count, mu_b, Pyy, R_b, r_scale, w3, w33):
    """Eqs. 5-6: ``S_R = ((1/mu) sum e e^T - P_yy) R^-1`` over the last ``mu`` innovations,
    ``r_scale = diag(S*) = max(1, S_R,ii)``. False if R is not PD."""
    mu_max = innov_buf_b.shape[0]
    m = mu_b if count >= mu_b else count
    C3, Rc, Lr, Rinv = w33[W33_C], w33[W33_R], w33[W33_LR], w33[W33_RINV]
    col, tmp3 = w3[W3_COL], w3[W3_TMP]
    for i in range(3):
        for j in range(3):
            C3[i, j] = 0.0
    for r in range(m):
        sl = (count - 1 - r) % mu_max
        for i in range(3):
            for j in range(3):
                C3[i, j] += innov_buf_b[sl, i] * innov_buf_b[sl, j]
    for i in range(3):
        for j in range(3):
            C3[i, j] = C3[i, j] / m - Pyy[i, j]
    # R^-1 through its Cholesky factor, column by column
    for i in range(3):
        for j in range(3):
            Rc[i, j] = R_b[i, j]
    if not _chol(Rc, Lr, 3):
        return False
    for j in range(3):
        for i in range(3):
            col[i] = 1.0 if i == j else 0.0
        _solve3(Lr, col, tmp3)
        for i in range(3):
            Rinv[i, j] = tmp3[i]
    for i in range(3):
        v = 0.0
        for j in range(3):
            v += C3[i, j] * Rinv[j, i]
        r_scale[i] = v if v > 1.0 else 1.0
    return True


@njit(cache=True, inline="always")
def _scaled_innovation_cov(Pyy, R_b, r_scale, Reff, S, Ls, counters, b):
    """Eq. 7: ``R_eff = S* R`` (as ``S*^1/2 R S*^1/2``: equal for a diagonal R, and symmetric) and
    ``S = P_yy + R_eff`` with its factor ``Ls``. False if that factorisation fails."""
    for i in range(3):
        for j in range(3):
            Reff[i, j] = np.sqrt(r_scale[i] * r_scale[j]) * R_b[i, j]
    for i in range(3):
        for j in range(3):
            S[i, j] = Pyy[i, j] + Reff[i, j]
    if not _chol_jitter(S, Ls, 3, counters, b):
        return False
    counters[b, CNT_R_SCALED] += 1
    return True


@njit(cache=True, inline="always")
def _update(Ls, Pxy, e, Sinv, gain, dx, xm, Pm, Pp):
    """Gain ``K = P_xy S^-1`` (eq. 8), ``dx = K e``, ``x+ = x- + dx``, ``P+ = P- - K S K^T``
    (as ``P- - (P_xy K^T + K P_xy^T) / 2``, symmetric)."""
    n = N_STATE
    _inverse3_from_chol(Ls, Sinv)
    for i in range(n):
        for j in range(3):
            gain[i, j] = Pxy[i, 0] * Sinv[0, j] + Pxy[i, 1] * Sinv[1, j] + Pxy[i, 2] * Sinv[2, j]
    for i in range(n):
        dx[i] = gain[i, 0] * e[0] + gain[i, 1] * e[1] + gain[i, 2] * e[2]
    for i in range(n):
        for j in range(i + 1):
            v = 0.5 * (
                Pxy[i, 0] * gain[j, 0] + Pxy[i, 1] * gain[j, 1] + Pxy[i, 2] * gain[j, 2] + Pxy[j, 0] * gain[i, 0] + Pxy[j, 1] * gain[i, 1] + Pxy[j, 2] * gain[i, 2]
            )
            Pp[i, j] = Pm[i, j] - v
            Pp[j, i] = Pp[i, j]
    for i in range(n):
        xm[i] += dx[i]


@njit(cache=True, inline="always")
def _keep_prediction(Pm, dx, Pp):
    """A dropped sample: no correction, ``P+ = P-``."""
    for i in range(N_STATE):
        dx[i] = 0.0
        for j in range(N_STATE):
            Pp[i, j] = Pm[i, j]


@njit(cache=True, inline="always")
def _reset_attitude(xm, q0p, dp, dq, qnew):
    """Step 7a: ``q_new = dq(dp+) (x) q_0+`` (unnormalised); returns its norm."""
    dp[0] = xm[0]
    dp[1] = xm[1]
    dp[2] = xm[2]
    grp_to_quat(dp, dq)
    quat_mult(dq, q0p, qnew)
    return np.sqrt(qnew[0] ** 2 + qnew[1] ** 2 + qnew[2] ** 2 + qnew[3] ** 2)


@njit(cache=True, inline="always")
def _commit(xm, Pp, qnew, qn, qh, q_hat_b, beta_b, bm_b, P_b):
    """Write the new state of one filter after checking it. False (nothing written) if it is not
    finite or P+ lost a positive diagonal."""
    n = N_STATE
    ok = np.isfinite(qn) and qn > 0.0
    for i in range(n):
        if not (np.isfinite(xm[i]) and Pp[i, i] > 0.0 and np.isfinite(Pp[i, i])):
            ok = False
    if not ok:
        return False
    for i in range(4):
        q_hat_b[i] = qnew[i] / qn
        qh[i] = q_hat_b[i]
    for i in range(3):
        beta_b[i] = xm[3 + i]
        bm_b[i] = xm[6 + i]
    for i in range(n):
        for j in range(n):
            P_b[i, j] = Pp[i, j]
    return True


@njit(cache=True, inline="always")
def _flight_stats(stats_b, have_meas, nis, fault, nu, y, r_mag, pfo):
    """Add one step to the per-call statistics that need no truth (what the environment observes)."""
    stats_b[ST_STEPS] += 1.0
    if have_meas:
        stats_b[ST_UPDATES] += 1.0
        stats_b[ST_NIS_SUM] += nis
        if nis > stats_b[ST_NIS_MAX]:
            stats_b[ST_NIS_MAX] = nis
        if fault:
            stats_b[ST_FLAGGED] += 1.0
        for i in range(3):
            stats_b[ST_NU_SUM + i] += nu[i]
            stats_b[ST_NU_SQ + i] += nu[i] * nu[i]
        stats_b[ST_BMAG_SUM] += np.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
        stats_b[ST_R_SUM] += r_mag
        stats_b[ST_R_SQ] += r_mag * r_mag
    for i in range(3):
        if pfo[PO_Z + i] > stats_b[ST_PF_Z_MAX + i]:
            stats_b[ST_PF_Z_MAX + i] = pfo[PO_Z + i]
    if pfo[PO_ZP_MAX] > stats_b[ST_PF_ZP_MAX]:
        stats_b[ST_PF_ZP_MAX] = pfo[PO_ZP_MAX]
    stats_b[ST_PF_FIRED] += pfo[PO_FIRED]
    stats_b[ST_PF_LOCKED] += pfo[PO_LOCKED]
    if pfo[PO_BUMP] > stats_b[ST_PF_BUMP_MAX]:
        stats_b[ST_PF_BUMP_MAX] = pfo[PO_BUMP]


@njit(cache=True, inline="always")
def _nees(qt, qh, P_b, dq, dp, tmp3, C3, Lr):
    """Attitude NEES: the true error state dp (``q_true = dq(dp) (x) q_hat``) against P's attitude block."""
    quat_mult_conj(qt, qh, dq)
    quat_to_grp(dq, dp)
    for i in range(3):
        for j in range(3):
            C3[i, j] = P_b[i, j]
    if _chol(C3, Lr, 3):
        _whiten3(Lr, dp, tmp3)
        return tmp3[0] ** 2 + tmp3[1] ** 2 + tmp3[2] ** 2
    return np.nan


@njit(cache=True, inline="always")
def _truth_stats(stats_b, err_deg, nees, err_floor_deg, beta_b, bm_b, truth_t, k1):
    """Add one step's truth statistics (rewards and metrics only; never fed back). ``truth_t``:
    (q_true, beta_true, bm_true) of the filter's trajectory row, each with a leading axis of 1."""
    beta_true_t, bm_true_t = truth_t[1], truth_t[2]
    stats_b[ST_ERR_SQ_SUM] += err_deg * err_deg
    if err_deg > stats_b[ST_ERR_MAX]:
        stats_b[ST_ERR_MAX] = err_deg
    stats_b[ST_LOG_ERR_SUM] += np.log10(max(err_deg, err_floor_deg))
    eb = 0.0
    eg = 0.0
    for i in range(3):
        eb += (bm_b[i] - bm_true_t[0, i]) ** 2
        eg += (beta_b[i] - beta_true_t[0, k1, i]) ** 2
    stats_b[ST_MB_ERR_SQ_SUM] += eb
    stats_b[ST_GB_ERR_SQ_SUM] += eg
    stats_b[ST_NEES_SUM] += nees


@njit(cache=True, inline="always")
def _record_truth(rb, err_deg, nees, rv, beta_b, bm_b, truth_t, k1):
    """The truth columns of one record row (``REC_ERR`` to ``REC_MB_ERR``, ``REC_NEES``)."""
    beta_true_t, bm_true_t = truth_t[1], truth_t[2]
    rb[REC_ERR] = err_deg
    rb[REC_NEES] = nees
    for i in range(3):
        rb[REC_RPY + i] = np.degrees(rv[i])
        rb[REC_GB_ERR + i] = beta_b[i] - beta_true_t[0, k1, i]
        rb[REC_MB_ERR + i] = bm_b[i] - bm_true_t[0, i]


@njit(cache=True, inline="always")
def _record_filter(rb, e, nis, fault, r_scale, Q_b, P_b, pfo, qh, beta_b, bm_b):
    """The filter columns of one record row (innovation, tests, Q, P, R scaling, fault isolation,
    the attitude, gyro-bias and magnetometer-bias estimates)."""
    for i in range(4):
        rb[REC_Q_HAT + i] = qh[i]
    for i in range(3):
        rb[REC_GB_HAT + i] = beta_b[i]
        rb[REC_MB_HAT + i] = bm_b[i]
        rb[REC_INNOV + i] = e[i]
        rb[REC_RSCALE + i] = r_scale[i]
        rb[REC_QCROSS + i] = Q_b[i, i + 3]
    rb[REC_NIS] = nis
    rb[REC_FAULT] = 1.0 if fault else 0.0
    for i in range(N_STATE):
        rb[REC_QDIAG + i] = Q_b[i, i]
        rb[REC_PDIAG + i] = P_b[i, i]
    for i in range(3):
        rb[REC_PF_Z + i] = pfo[PO_Z + i]
    rb[REC_PF_ZP] = pfo[PO_ZP_MAX]
    rb[REC_R] = pfo[PO_R]
    rb[REC_PF_FIRED] = pfo[PO_FIRED]
    rb[REC_PF_LOCKED] = pfo[PO_LOCKED]
    rb[REC_PF_BUMP] = pfo[PO_BUMP]
    rb[REC_PF_GLR] = pfo[PO_GLR]


@njit(cache=True)
def _scratch(lam):
    """The working arrays of one filter step (shared by the filters of a call, run one after another)."""
    n = N_STATE
    M, L, Pm, Pp = np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    chi, D, Dw = np.empty((n, N_SIGMA)), np.empty((n, N_SIGMA)), np.empty((n, N_SIGMA))  # [state, point]: contiguous point sums
    qs, ys, DY = np.empty((N_SIGMA, 4)), np.empty((3, N_SIGMA)), np.empty((3, N_SIGMA))
    xm, dx, Pxy, gain = np.empty(n), np.empty(n), np.empty((n, 3)), np.empty((n, 3))
    Pyy, S, Ls, Sinv, SinvN, Reff = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    ym, e, nu, y, bref, r_scale, rv = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.ones(3), np.empty(3)
    qh, q0p, dq, qa, qb, qrot0, qnew, qt = np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    dp, rate, tmp3, C3, Lr = np.empty(3), np.empty(3), np.empty(3), np.empty((3, 3)), np.empty((3, 3))
    w3, w33, terms, pfo = np.empty((N_W3, 3)), np.empty((N_W33, 3, 3)), np.zeros(N_TERMS), np.zeros(N_PF_OUT)
    Wv = np.full(N_SIGMA, 0.5 / (n + lam))
    Wv[0] = lam / (n + lam)
    return (M, L, Pm, Pp, chi, D, Dw, qs, ys, DY, xm, dx, Pxy, gain, Pyy, S, Ls, Sinv, SinvN, Reff, ym, e, nu, y, bref, r_scale, rv,
            qh, q0p, dq, qa, qb, qrot0, qnew, qt, dp, rate, tmp3, C3, Lr, w3, w33, terms, pfo, Wv)


@njit(cache=True, inline="always")
def _flat_line(mag_t, k1, n_repeat):
    """Whether some axis of sample ``k1`` equals, exactly, that axis of each of the ``n_repeat``
    samples before it. A live magnetometer's noise never repeats a float value; a stuck output
    holds one and a zeroed output holds 0. The measurement alone decides, never truth."""
    if k1 < n_repeat:
        return False
    for i in range(3):
        v = mag_t[k1, i]
        same = True
        for j in range(1, n_repeat + 1):
            if mag_t[k1 - j, i] != v:  # NaN never equals: a dropped sample breaks the run
                same = False
                break
        if same:
            return True
    return False


@njit(cache=True, nogil=True, _nrt=False)
def _run_filter(b, st, se, cn, tr, n_steps, stats_b, rec_b, scr):
    """Filter b of the batch over up to ``n_steps`` samples: propagate (1-4), fault test (5-6),
    R scaling, update, Q adaptation (7), process-fault response (8), statistics and records.
    Views of the filter's rows are made once here, not per step (each costs reference counting)."""
    n = N_STATE
    t = se.traj_idx[b]
    q_hat_b, beta_b, bm_b, P_b, Q_b = st.q_hat[b], st.beta[b], st.bm[b], st.P[b], st.Q[b]
    innov_buf_b, pf_state_b, counters_b, R_b, pf_param_b = st.innov_buf[b], st.pf_state[b], st.counters[b], se.R[b], se.pf_param[b]
    gyro_t, mag_t, bref_t = tr.gyro[t], tr.mag[t], tr.b_ref[t]
    truth_t = (tr.q_true[t : t + 1], tr.beta_true[t : t + 1], tr.bm_true[t : t + 1])  # leading axis 0: no truth
    has_truth = truth_t[0].shape[0] > 0
    counters, innov_count, step = st.counters, st.innov_count, st.step
    (M, L, Pm, Pp, chi, D, Dw, qs, ys, DY, xm, dx, Pxy, gain, Pyy, S, Ls, Sinv, SinvN, Reff, ym, e, nu, y, bref, r_scale, rv,
     qh, q0p, dq, qa, qb, qrot0, qnew, qt, dp, rate, tmp3, C3, Lr, w3, w33, terms, pfo, Wv) = scr
    mu_b = min(max(se.mu[b], 1), innov_buf_b.shape[0])
    for i in range(4):
        qh[i] = q_hat_b[i]
    for it in range(n_steps):
        k = step[b]
        if k >= gyro_t.shape[0]:
            break
        ok = _sigma_spread(M, L, n + cn.lam, P_b, Q_b, counters, b)
        if ok:
            _sigma_biases(L, chi, beta_b, bm_b)
            _sigma_attitudes(L, qh, qs, dq, dp, qb)
            _propagate_attitudes(chi, qs, gyro_t, k, cn.dt, qa, qb, qrot0, rate, dq)
            _point_errors(chi, qs, q0p, qa, dq, dp)
            _predicted_state(chi, Wv, Q_b, xm, D, Dw, Pm)
        k1 = k + 1
        for i in range(3):
            y[i] = mag_t[k1, i]
            bref[i] = bref_t[k1, i]
            r_scale[i] = 1.0
            e[i] = np.nan
        have_meas = np.isfinite(y[0]) and np.isfinite(y[1]) and np.isfinite(y[2])
        if have_meas and cn.flatline_samples > 0 and _flat_line(mag_t, k1, cn.flatline_samples):
            have_meas = False  # a stuck or zeroed axis: the sample is dropped, as a NaN one
            counters[b, CNT_FLATLINE] += 1
        nis, fault, r_mag = np.nan, False, np.nan
        if ok and have_meas:  # a dropped sample keeps the prediction
            _predicted_measurement(qs, chi, Wv, Dw, bref, ys, ym, DY, Pyy, Pxy)
            for i in range(3):
                e[i] = y[i] - ym[i]
            ok, nis = _fault_test(Pyy, R_b, e, S, Ls, nu, counters, b)
            fault = nis > se.chi2_threshold[b]
            if ok:
                r_mag = _isolation_terms(y, ym, bm_b, bref, e, S, Ls, SinvN, terms)
                if _magnitude_gated(pf_state_b, cn.pf_const, k1, r_mag, nis, e, counters, b):
                    have_meas, nis, fault = False, np.nan, False  # no attitude explains it: dropped, as a NaN sample
                else:
                    _push_innovation(innov_buf_b, innov_count, b, e)
            if ok and have_meas and se.r_adapt[b] and fault:
                ok = _r_scale_factors(innov_buf_b, innov_count[b], mu_b, Pyy, R_b, r_scale, w3, w33)
                ok = ok and _scaled_innovation_cov(Pyy, R_b, r_scale, Reff, S, Ls, counters, b)
            if ok and have_meas:
                _update(Ls, Pxy, e, Sinv, gain, dx, xm, Pm, Pp)
                if cn.pf_const[PC_GLR_ON] > 0.5:
                    pf_glr_inputs(terms, gain, gyro_t[k], beta_b)
        if ok and not have_meas:  # a dropped or gated sample keeps the prediction
            _keep_prediction(Pm, dx, Pp)
        if not (ok and _commit(xm, Pp, qnew, _reset_attitude(xm, q0p, dp, dq, qnew), qh, q_hat_b, beta_b, bm_b, P_b)):
            st.diverged[b] = True  # the last good state stays
            break
        if have_meas:
            counters[b, CNT_UPDATES] += 1
            counters[b, CNT_FAULT] += 1 if fault else 0
            if se.q_adapt[b]:
                _adapt_q(Q_b, Pm, Pp, dx, se.gamma[b], se.q_max_ratio[b], cn.q_nominal, cn.q_floor, counters, b)
        else:
            counters[b, CNT_SKIPPED] += 1
        pf_step(pf_state_b, pf_param_b, cn.pf_const, k1, have_meas, r_mag, terms, dx, P_b, counters_b, pfo)
        step[b] = k1
        _flight_stats(stats_b, have_meas, nis, fault, nu, y, r_mag, pfo)
        err_deg, nees = np.nan, np.nan
        if has_truth:
            for i in range(4):
                qt[i] = truth_t[0][0, k1, i]
            err_deg = np.degrees(error_rotation_vector(qh, qt, rv))
            nees = _nees(qt, qh, P_b, dq, dp, tmp3, C3, Lr)
            _truth_stats(stats_b, err_deg, nees, cn.err_floor_deg, beta_b, bm_b, truth_t, k1)
            if rec_b.shape[0] > 0:
                _record_truth(rec_b[it], err_deg, nees, rv, beta_b, bm_b, truth_t, k1)
        if rec_b.shape[0] > 0:
            _record_filter(rec_b[it], e, nis, fault, r_scale, Q_b, P_b, pfo, qh, beta_b, bm_b)


@njit(cache=True, nogil=True)
def run_batch(st, se, cn, tr, n_steps, stats, rec):
    """Advance every filter by up to ``n_steps`` samples (fewer at the end of its trajectory).

    ``st`` (:data:`FilterState`, modified in place, B filters): q_hat (B, 4), beta (B, 3) [rad/s],
    bm (B, 3) [nT], P (B, 9, 9), Q (B, 9, 9), innov_buf (B, mu_max, 3) [nT] ring buffer of
    innovations, innov_count (B,) innovations seen, step (B,) next sample index, diverged (B,)
    bool, counters (B, N_COUNTERS) int64, pf_state (B, N_PF_STATE) the fault-isolation memory.
    ``se`` (:data:`FilterSettings`, may change between calls): traj_idx (B,) row of the trajectory
    arrays, q_adapt (B,) bool, r_adapt (B,) bool, gamma (B,) in (0, 1], q_max_ratio (B,) > 0 (inf:
    no ceiling), chi2_threshold (B,), mu (B,)
    window length <= mu_max, R (B, 3, 3) [nT^2] nominal measurement noise, pf_param (B, N_PF_PARAM)
    (response on/off, threshold, bump cap, refractory time).
    ``cn`` (:data:`FilterConstants`): lam (sigma-point spread lambda), dt [s], q_nominal (9,) the
    diagonal of the nominal Q0 (the ceilings' unit), q_floor (3,) floors of
    the diagonal Q blocks [rad^2, (rad/s)^2, nT^2], err_floor_deg (errors below it count as it in the
    log-error statistic), pf_const (N_PF_CONST,) (:mod:`raukf_gym.filter.process_fault`),
    flatline_samples (a sample with an axis equal to that axis of the previous this many samples is
    dropped; 0: no such check).
    ``tr`` (:data:`Trajectories`, T trajectories of N intervals): gyro (T, N, 3) [rad/s] over
    [t_k, t_k+1], mag (T, N+1, 3) [nT] at t_k (NaN = dropped), b_ref (T, N+1, 3) [nT] reference field
    in I; truth for stats and records (first dimension 0 to skip): q_true (T, N+1, 4),
    beta_true (T, N+1, 3), bm_true (T, 3).
    Outputs: stats (B, N_STATS) zeroed and filled for this call; rec (B, n_steps, N_REC) filled when
    ``rec.shape[1] > 0`` (NaN where a filter did not step).
    Returns 0, or -1 (and runs nothing) when a ``traj_idx`` is out of range.
    """
    B = st.q_hat.shape[0]
    for b in range(B):
        if se.traj_idx[b] < 0 or se.traj_idx[b] >= tr.gyro.shape[0]:
            return -1  # nothing run: the caller raises
    scr = _scratch(cn.lam)
    for b in range(B):
        stats[b, :] = 0.0
        rec[b] = np.nan
        if not st.diverged[b]:
            _run_filter(b, st, se, cn, tr, n_steps, stats[b], rec[b], scr)
    return 0
