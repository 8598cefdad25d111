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

A dropped magnetometer sample (any NaN) skips 6-7: the state is the prediction.
Guards: P is symmetrised; a failed Cholesky is retried with a relative diagonal jitter (counted);
a step that still fails, or produces a non-finite state, marks that filter diverged and leaves its
last good state in place. Nothing raises inside the batch.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from raukf_gym.filter.process_fault import N_PF_OUT, PO_BUMP, PO_FIRED, PO_LOCKED, PO_R, PO_Z, PO_ZP_MAX, pf_measurement_terms, pf_step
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
CNT_PF_FIRED = 8  # process-fault detections
CNT_PF_BUMPS = 9  # gyro-bias covariance bumps applied (response on)
CNT_PF_LOCKED = 10  # steps in a measurement-fault lockout
N_COUNTERS = 11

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
N_REC = 48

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
def _adapt_q(Q, Pm, Pp, dx, gamma, q_floor, counters, b):
    """Q-adaptation, paper eqs. 1-4, with the projection of spec section 2.

    Q* = dx dx^T + P(k+1|k+1) - P(k+1|k) + Q(k)   (Maybeck; the OCR prints the last three signs
    flipped, which gives E[Q*] != Q), Q(k+1) = gamma Q* + (1 - gamma) Q(k)
    = Q(k) + gamma (dx dx^T + P+ - P-). Only the entries of the eq. 4 structure are kept:
    diagonal attitude, gyro-bias and magnetometer-bias blocks and the diagonal attitude/gyro-bias
    cross block. Diagonals are floored; |Q_qgb,i| <= sqrt(Q_q,i Q_gb,i) keeps Q PSD.
    """
    for i in range(N_STATE):
        v = Q[i, i] + gamma * (dx[i] * dx[i] + Pp[i, i] - Pm[i, i])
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


# Reassociation lets LLVM vectorise the sigma-point sums; NaN/inf semantics are kept (no
# 'nnan'/'ninf'), because the guards test for them.
FAST = {"contract", "reassoc", "arcp", "nsz"}


@njit(cache=True, fastmath=FAST, nogil=True)
def run_batch(
    q_hat,
    beta,
    bm,
    P,
    Q,
    innov_buf,
    innov_count,
    step,
    diverged,
    counters,
    traj_idx,
    q_adapt,
    r_adapt,
    gamma,
    chi2_threshold,
    mu,
    R,
    pf_state,
    pf_param,
    pf_const,
    lam,
    dt,
    q_floor,
    err_floor_deg,
    gyro,
    mag,
    b_ref,
    q_true,
    beta_true,
    bm_true,
    n_steps,
    stats,
    rec,
):
    """Advance every filter by up to ``n_steps`` samples (fewer at the end of its trajectory).

    State, modified in place (B filters):
        q_hat (B, 4), beta (B, 3) [rad/s], bm (B, 3) [nT], P (B, 9, 9), Q (B, 9, 9),
        innov_buf (B, mu_max, 3) [nT] ring buffer of innovations, innov_count (B,) innovations seen,
        step (B,) next sample index, diverged (B,) bool, counters (B, N_COUNTERS) int64.
    Per-filter settings (may change between calls):
        traj_idx (B,) row of the trajectory arrays, q_adapt (B,) bool, r_adapt (B,) bool,
        gamma (B,) in (0, 1], chi2_threshold (B,), mu (B,) window length <= mu_max,
        R (B, 3, 3) [nT^2] nominal measurement noise,
        pf_state (B, N_PF_STATE) the fault-isolation memory, pf_param (B, N_PF_PARAM) its settings
        (response on/off, threshold, bump cap, refractory time), pf_const (N_PF_CONST,) its constants
        (:mod:`raukf_gym.filter.process_fault`).
    Constants: lam (sigma-point spread lambda), dt [s], q_floor (3,) floors of the diagonal Q
        blocks [rad^2, (rad/s)^2, nT^2], err_floor_deg: errors below it count as it in the
        log-error statistic.
    Data (T trajectories of N intervals): gyro (T, N, 3) [rad/s] over [t_k, t_k+1],
        mag (T, N+1, 3) [nT] at t_k (NaN = dropped), b_ref (T, N+1, 3) [nT] reference field in I.
    Truth (for stats and records; pass arrays with first dimension 0 to skip):
        q_true (T, N+1, 4), beta_true (T, N+1, 3), bm_true (T, 3).
    Outputs: stats (B, N_STATS) zeroed and filled for this call; rec (B, n_steps, N_REC) filled
        when ``rec.shape[1] > 0`` (NaN where a filter did not step).
    Returns 0, or -1 (and runs nothing) when a ``traj_idx`` is out of range.
    """
    B = q_hat.shape[0]
    for b in range(B):
        if traj_idx[b] < 0 or traj_idx[b] >= gyro.shape[0]:
            return -1  # nothing run: the caller raises
    n = N_STATE
    c = n + lam
    w0 = lam / c
    wi = 0.5 / c
    has_truth = q_true.shape[0] > 0
    do_rec = rec.shape[1] > 0
    mu_max = innov_buf.shape[1]

    M = np.empty((n, n))
    L = np.empty((n, n))
    chi = np.empty((n, N_SIGMA))  # [state, point]: the point sums run over contiguous memory
    qs = np.empty((N_SIGMA, 4))
    ys = np.empty((3, N_SIGMA))
    D = np.empty((n, N_SIGMA))
    Dw = np.empty((n, N_SIGMA))  # W_s D[i, s]
    Wv = np.full(N_SIGMA, wi)
    Wv[0] = w0
    DY = np.empty((3, N_SIGMA))
    xm = np.empty(n)
    ym = np.empty(3)
    Pm = np.empty((n, n))
    Pp = np.empty((n, n))
    Pyy = np.empty((3, 3))
    Pxy = np.empty((n, 3))
    S = np.empty((3, 3))
    Ls = np.empty((3, 3))
    Reff = np.empty((3, 3))
    Sinv = np.empty((3, 3))
    K = np.empty((n, 3))
    e = np.empty(3)
    nu = np.empty(3)
    tmp3 = np.empty(3)
    sc = np.ones(3)
    dx = np.empty(n)
    dq = np.empty(4)
    qa = np.empty(4)
    qb = np.empty(4)
    qrot0 = np.empty(4)
    qh = np.empty(4)
    q0p = np.empty(4)
    qt = np.empty(4)
    qnew = np.empty(4)
    dpv = np.empty(3)
    wv = np.empty(3)
    rv = np.empty(3)
    C3 = np.empty((3, 3))
    Rinv = np.empty((3, 3))
    Lr = np.empty((3, 3))
    col = np.empty(3)
    SinvN = np.empty((3, 3))  # S^-1 with the nominal R (fault isolation)
    J6 = np.zeros(12)
    hv = np.zeros(6)
    pfo = np.zeros(N_PF_OUT)

    for b in range(B):
        for j in range(N_STATS):
            stats[b, j] = 0.0
        if do_rec:
            for k in range(rec.shape[1]):
                for j in range(N_REC):
                    rec[b, k, j] = np.nan
        if diverged[b]:
            continue
        t = traj_idx[b]
        n_int = gyro.shape[1]
        g_b = gamma[b]
        thr = chi2_threshold[b]
        mu_b = mu[b]
        if mu_b > mu_max:
            mu_b = mu_max
        if mu_b < 1:
            mu_b = 1

        for i in range(4):
            qh[i] = q_hat[b, i]
        for it in range(n_steps):
            k = step[b]
            if k >= n_int:
                break

            # 1. sigma points from chol((n + lambda)(P + Q)), symmetrised
            for i in range(n):
                for j in range(i + 1):
                    v = c * (0.5 * (P[b, i, j] + P[b, j, i]) + Q[b, i, j])
                    M[i, j] = v
                    M[j, i] = v
            if not _chol_jitter(M, L, n, counters, b):
                diverged[b] = True
                break

            # 2.-3. attitude of each sigma point, propagated with its own bias
            for s in range(N_SIGMA):
                if s == 0:
                    sgn = 0.0
                    ci = 0
                elif s <= n:
                    sgn = 1.0
                    ci = s - 1
                else:
                    sgn = -1.0
                    ci = s - 1 - n
                for i in range(3):
                    chi[3 + i, s] = beta[b, i] + sgn * L[3 + i, ci]
                    chi[6 + i, s] = bm[b, i] + sgn * L[6 + i, ci]
                # L is lower triangular: columns 3-8 have no attitude entries (those points keep
                # q_hat) and columns 6-8 no gyro-bias entries (they share the mean point's rate and
                # rotation qrot0). Skipping that work changes no bit of the result.
                if s > 0 and ci < 3:
                    for i in range(3):
                        dpv[i] = sgn * L[i, ci]
                    grp_to_quat(dpv, dq)
                    quat_mult(dq, qh, qa)
                else:
                    for i in range(4):
                        qa[i] = qh[i]
                if s == 0:
                    for i in range(3):
                        wv[i] = gyro[t, k, i] - chi[3 + i, s]
                    _rotation_quat(wv, dt, qrot0)
                    quat_mult(qrot0, qa, dq)
                elif ci < 6:
                    for i in range(3):
                        wv[i] = gyro[t, k, i] - chi[3 + i, s]
                    _rotation_quat(wv, dt, qb)
                    quat_mult(qb, qa, dq)
                else:
                    quat_mult(qrot0, qa, dq)
                for i in range(4):
                    qs[s, i] = dq[i]

            # 4. propagated error states relative to the propagated mean point
            for i in range(4):
                q0p[i] = qs[0, i]
            for s in range(N_SIGMA):
                if s == 0 or (s - 1) % n >= 6:  # same attitude as the mean point: dp = 0 exactly
                    chi[0, s] = 0.0
                    chi[1, s] = 0.0
                    chi[2, s] = 0.0
                else:
                    for i in range(4):
                        qa[i] = qs[s, i]
                    quat_mult_conj(qa, q0p, dq)
                    quat_to_grp(dq, dpv)
                    chi[0, s] = dpv[0]
                    chi[1, s] = dpv[1]
                    chi[2, s] = dpv[2]
            for i in range(n):
                v = 0.0
                for s in range(N_SIGMA):
                    v += Wv[s] * chi[i, s]
                xm[i] = v
            for i in range(n):
                for s in range(N_SIGMA):
                    d = chi[i, s] - xm[i]
                    D[i, s] = d
                    Dw[i, s] = Wv[s] * d
            for i in range(n):
                for j in range(i + 1):
                    v = Q[b, i, j]
                    for s in range(N_SIGMA):
                        v += Dw[i, s] * D[j, s]
                    Pm[i, j] = v
                    Pm[j, i] = v

            # dropped sample: keep the prediction
            k1 = k + 1
            y0 = mag[t, k1, 0]
            y1 = mag[t, k1, 1]
            y2 = mag[t, k1, 2]
            have_meas = np.isfinite(y0) and np.isfinite(y1) and np.isfinite(y2)
            nis = np.nan
            fault = False
            r_mag = np.nan
            for i in range(3):
                sc[i] = 1.0
                e[i] = np.nan
            if have_meas:
                # 5. predicted measurements
                bx = b_ref[t, k1, 0]
                by = b_ref[t, k1, 1]
                bz = b_ref[t, k1, 2]
                for s in range(N_SIGMA):
                    q1, q2, q3, q4 = qs[s, 0], qs[s, 1], qs[s, 2], qs[s, 3]
                    d = q4 * q4 - (q1 * q1 + q2 * q2 + q3 * q3)
                    rvv = q1 * bx + q2 * by + q3 * bz
                    cx = q2 * bz - q3 * by
                    cy = q3 * bx - q1 * bz
                    cz = q1 * by - q2 * bx
                    ys[0, s] = d * bx + 2.0 * rvv * q1 - 2.0 * q4 * cx + chi[6, s]
                    ys[1, s] = d * by + 2.0 * rvv * q2 - 2.0 * q4 * cy + chi[7, s]
                    ys[2, s] = d * bz + 2.0 * rvv * q3 - 2.0 * q4 * cz + chi[8, s]
                for i in range(3):
                    v = 0.0
                    for s in range(N_SIGMA):
                        v += Wv[s] * ys[i, s]
                    ym[i] = v
                for i in range(3):
                    for s in range(N_SIGMA):
                        DY[i, s] = ys[i, s] - ym[i]
                for i in range(3):
                    for j in range(i + 1):
                        v = 0.0
                        for s in range(N_SIGMA):
                            v += Wv[s] * DY[i, s] * DY[j, s]
                        Pyy[i, j] = v
                        Pyy[j, i] = v
                for i in range(n):
                    for j in range(3):
                        v = 0.0
                        for s in range(N_SIGMA):
                            v += Dw[i, s] * DY[j, s]
                        Pxy[i, j] = v
                e[0] = y0 - ym[0]
                e[1] = y1 - ym[1]
                e[2] = y2 - ym[2]

                # 6. fault test with the nominal R (eq. 9)
                for i in range(3):
                    for j in range(3):
                        S[i, j] = Pyy[i, j] + R[b, i, j]
                if not _chol_jitter(S, Ls, 3, counters, b):
                    diverged[b] = True
                    break
                _whiten3(Ls, e, nu)
                nis = nu[0] * nu[0] + nu[1] * nu[1] + nu[2] * nu[2]
                fault = nis > thr

                # 8a. fault-isolation terms with the nominal S: perpendicular score and
                # information of H = [b x], b = y_hat - b_m_hat, and the magnitude residual
                f0 = ym[0] - bm[b, 0]
                f1 = ym[1] - bm[b, 1]
                f2 = ym[2] - bm[b, 2]
                _inverse3_from_chol(Ls, SinvN)
                pf_measurement_terms(f0, f1, f2, SinvN, e, J6, hv)
                fn = np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
                ux, uy, uz = f0 / fn, f1 / fn, f2 / fn
                uSu = (
                    ux * (S[0, 0] * ux + S[0, 1] * uy + S[0, 2] * uz)
                    + uy * (S[1, 0] * ux + S[1, 1] * uy + S[1, 2] * uz)
                    + uz * (S[2, 0] * ux + S[2, 1] * uy + S[2, 2] * uz)
                )
                m0 = y0 - bm[b, 0]
                m1 = y1 - bm[b, 1]
                m2 = y2 - bm[b, 2]
                r_mag = (np.sqrt(m0 * m0 + m1 * m1 + m2 * m2) - np.sqrt(bx * bx + by * by + bz * bz)) / np.sqrt(uSu)

                # innovation window (includes the current innovation)
                slot = innov_count[b] % mu_max
                for i in range(3):
                    innov_buf[b, slot, i] = e[i]
                innov_count[b] += 1

                use_scaled = r_adapt[b] and fault
                if use_scaled:
                    # eqs. 5-7: S_R = ((1/mu) sum e e^T - P_yy) R^-1, S* = diag(max(1, S_R,ii))
                    m = mu_b
                    if innov_count[b] < m:
                        m = innov_count[b]
                    for i in range(3):
                        for j in range(3):
                            C3[i, j] = 0.0
                    for r in range(m):
                        sl = (innov_count[b] - 1 - r) % mu_max
                        for i in range(3):
                            for j in range(3):
                                C3[i, j] += innov_buf[b, sl, i] * innov_buf[b, sl, j]
                    for i in range(3):
                        for j in range(3):
                            C3[i, j] = C3[i, j] / m - Pyy[i, j]
                    # R^-1 through its Cholesky factor, column by column
                    for i in range(3):
                        for j in range(3):
                            Reff[i, j] = R[b, i, j]
                    if not _chol(Reff, Lr, 3):
                        diverged[b] = True
                        break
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
                        sc[i] = v if v > 1.0 else 1.0
                    # R_eff = S* R; written as S*^1/2 R S*^1/2, equal for diagonal R and symmetric
                    for i in range(3):
                        for j in range(3):
                            Reff[i, j] = np.sqrt(sc[i] * sc[j]) * R[b, i, j]
                    for i in range(3):
                        for j in range(3):
                            S[i, j] = Pyy[i, j] + Reff[i, j]
                    if not _chol_jitter(S, Ls, 3, counters, b):
                        diverged[b] = True
                        break
                    counters[b, CNT_R_SCALED] += 1

                # gain K = P_xy S^-1 (eq. 8), state and covariance update
                _inverse3_from_chol(Ls, Sinv)
                for i in range(n):
                    for j in range(3):
                        K[i, j] = Pxy[i, 0] * Sinv[0, j] + Pxy[i, 1] * Sinv[1, j] + Pxy[i, 2] * Sinv[2, j]
                for i in range(n):
                    dx[i] = K[i, 0] * e[0] + K[i, 1] * e[1] + K[i, 2] * e[2]
                for i in range(n):
                    for j in range(i + 1):
                        v = 0.5 * (Pxy[i, 0] * K[j, 0] + Pxy[i, 1] * K[j, 1] + Pxy[i, 2] * K[j, 2] + Pxy[j, 0] * K[i, 0] + Pxy[j, 1] * K[i, 1] + Pxy[j, 2] * K[i, 2])
                        Pp[i, j] = Pm[i, j] - v
                        Pp[j, i] = Pp[i, j]
                for i in range(n):
                    xm[i] += dx[i]
            else:
                for i in range(n):
                    dx[i] = 0.0
                    for j in range(n):
                        Pp[i, j] = Pm[i, j]

            # 7. reset the attitude; check the new state before committing it
            dpv[0] = xm[0]
            dpv[1] = xm[1]
            dpv[2] = xm[2]
            grp_to_quat(dpv, dq)
            quat_mult(dq, q0p, qnew)
            qn = np.sqrt(qnew[0] ** 2 + qnew[1] ** 2 + qnew[2] ** 2 + qnew[3] ** 2)
            ok = np.isfinite(qn) and qn > 0.0
            for i in range(n):
                if not (np.isfinite(xm[i]) and Pp[i, i] > 0.0 and np.isfinite(Pp[i, i])):
                    ok = False
            if not ok:
                diverged[b] = True
                break
            for i in range(4):
                q_hat[b, i] = qnew[i] / qn
                qh[i] = q_hat[b, i]
            for i in range(3):
                beta[b, i] = xm[3 + i]
                bm[b, i] = xm[6 + i]
            for i in range(n):
                for j in range(n):
                    P[b, i, j] = Pp[i, j]
            if have_meas:
                counters[b, CNT_UPDATES] += 1
                if fault:
                    counters[b, CNT_FAULT] += 1
                if q_adapt[b]:
                    _adapt_q(Q[b], Pm, Pp, dx, g_b, q_floor, counters, b)
            else:
                counters[b, CNT_SKIPPED] += 1
            # 8b. process-fault detector, and the bump of P's gyro-bias block where the response is on
            pf_step(pf_state[b], pf_param[b], pf_const, k1, have_meas, r_mag, J6, hv, dx, P[b], counters[b], CNT_PF_FIRED, CNT_PF_BUMPS, CNT_PF_LOCKED, pfo)
            step[b] = k1

            # statistics and records
            stats[b, ST_STEPS] += 1.0
            if have_meas:
                stats[b, ST_UPDATES] += 1.0
                stats[b, ST_NIS_SUM] += nis
                if nis > stats[b, ST_NIS_MAX]:
                    stats[b, ST_NIS_MAX] = nis
                if fault:
                    stats[b, ST_FLAGGED] += 1.0
                for i in range(3):
                    stats[b, ST_NU_SUM + i] += nu[i]
                    stats[b, ST_NU_SQ + i] += nu[i] * nu[i]
                stats[b, ST_BMAG_SUM] += np.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
                stats[b, ST_R_SUM] += r_mag
                stats[b, ST_R_SQ] += r_mag * r_mag
            for i in range(3):
                if pfo[PO_Z + i] > stats[b, ST_PF_Z_MAX + i]:
                    stats[b, ST_PF_Z_MAX + i] = pfo[PO_Z + i]
            if pfo[PO_ZP_MAX] > stats[b, ST_PF_ZP_MAX]:
                stats[b, ST_PF_ZP_MAX] = pfo[PO_ZP_MAX]
            stats[b, ST_PF_FIRED] += pfo[PO_FIRED]
            stats[b, ST_PF_LOCKED] += pfo[PO_LOCKED]
            if pfo[PO_BUMP] > stats[b, ST_PF_BUMP_MAX]:
                stats[b, ST_PF_BUMP_MAX] = pfo[PO_BUMP]
            err_deg = np.nan
            nees = np.nan
            if has_truth:
                for i in range(4):
                    qt[i] = q_true[t, k1, i]
                ang = error_rotation_vector(qh, qt, rv)
                err_deg = np.degrees(ang)
                # NEES: the true error state dp with q_true = dq(dp) (x) q_hat
                quat_mult_conj(qt, qh, dq)
                quat_to_grp(dq, dpv)
                for i in range(3):
                    for j in range(3):
                        C3[i, j] = P[b, i, j]
                if _chol(C3, Lr, 3):
                    _whiten3(Lr, dpv, tmp3)
                    nees = tmp3[0] ** 2 + tmp3[1] ** 2 + tmp3[2] ** 2
                stats[b, ST_ERR_SQ_SUM] += err_deg * err_deg
                if err_deg > stats[b, ST_ERR_MAX]:
                    stats[b, ST_ERR_MAX] = err_deg
                stats[b, ST_LOG_ERR_SUM] += np.log10(max(err_deg, err_floor_deg))
                eb = 0.0
                eg = 0.0
                for i in range(3):
                    eb += (bm[b, i] - bm_true[t, i]) ** 2
                    eg += (beta[b, i] - beta_true[t, k1, i]) ** 2
                stats[b, ST_MB_ERR_SQ_SUM] += eb
                stats[b, ST_GB_ERR_SQ_SUM] += eg
                stats[b, ST_NEES_SUM] += nees
            if do_rec:
                rb = rec[b, it]
                rb[REC_ERR] = err_deg
                if has_truth:
                    for i in range(3):
                        rb[REC_RPY + i] = np.degrees(rv[i])
                        rb[REC_GB_ERR + i] = beta[b, i] - beta_true[t, k1, i]
                        rb[REC_MB_ERR + i] = bm[b, i] - bm_true[t, i]
                for i in range(3):
                    rb[REC_INNOV + i] = e[i]
                    rb[REC_RSCALE + i] = sc[i]
                    rb[REC_QCROSS + i] = Q[b, i, i + 3]
                rb[REC_NIS] = nis
                rb[REC_NEES] = nees
                rb[REC_FAULT] = 1.0 if fault else 0.0
                for i in range(n):
                    rb[REC_QDIAG + i] = Q[b, i, i]
                    rb[REC_PDIAG + i] = P[b, i, i]
                for i in range(3):
                    rb[REC_PF_Z + i] = pfo[PO_Z + i]
                rb[REC_PF_ZP] = pfo[PO_ZP_MAX]
                rb[REC_R] = pfo[PO_R]
                rb[REC_PF_FIRED] = pfo[PO_FIRED]
                rb[REC_PF_LOCKED] = pfo[PO_LOCKED]
                rb[REC_PF_BUMP] = pfo[PO_BUMP]
    return 0
