"""Fault isolation and the process-fault response: statistics, detector and covariance bump.

The paper's reflex (R scaling, eqs. 5-7) answers measurement faults. A gyro-bias step is a
process fault: the magnetometer is healthy and the right answer is more uncertainty on the
gyro-bias states. Two statistics from flight data alone tell the two kinds apart; every filter
computes them every step (they never change its state), and the variants that enable the
response (``raukf_pf``) act on them.

Notation of one update step (docs/algorithm.md, section 10): predicted measurement
``y_hat = A(q_hat-) B_ref + b_m_hat``, predicted body field ``b = y_hat - b_m_hat`` (``|b| =
|B_ref|``), field direction ``u = b / |b|``, innovation ``e = y - y_hat`` and its covariance with
the nominal R, ``S = P_yy + R``.

**Perpendicular statistic** (attitude information). An attitude error ``dtheta`` (``q_true =
dq(dtheta) (x) q_hat``) changes the measurement by ``H dtheta`` with ``H = [b x]``, which is
perpendicular to ``u``. Each step adds the information ``J_k = H^T S^-1 H`` (rank 2) and the
score ``h_k = H^T S^-1 e``. Over an exponential window of horizon ``tau`` (``lam = 1 - dt/tau``)

    g = sum_k lam^(t-k) h_k,      M = sum_k lam^(2(t-k)) J_k,      z = g^T (M + eps tr(M)/3 I)^-1 g / max(s2, 1)

For white healthy innovations ``g ~ N(0, M)`` exactly (for any weights), so ``z`` is chi-square
with 2 to 3 degrees of freedom (3 once the field direction has turned in the window). It is the
generalised likelihood-ratio test for a persistent attitude offset: a gyro-bias error makes the
innovations drift perpendicular to the field, which the quadratic NIS barely sees. Three
horizons (30, 100, 300 s) catch large steps fast and small ones eventually.

**Field-magnitude residual** (measurement information). ``r = (|y - b_m_hat| - |B_ref|) /
sqrt(u^T S u)`` does not depend on the attitude (it is ``u^T e / sqrt(u^T S u)`` to first order):
about N(0, 1) when healthy, moved at once by a magnetometer bias step, scale fault, stuck or zero
output, not at all by a gyro fault. Its slow mean square ``s2`` (time constant ``noise_horizon_s``)
estimates the true-to-nominal noise ratio squared and rescales both tests, so a filter whose R is
built for 300 nT while the sensor gives 900 nT does not see a process fault in every window. Its
windowed means ``zp = (sum lam^(t-k) r_k)^2 / sum lam^(2(t-k))`` (chi-square(1) when healthy) catch
persistent magnitude offsets.

**Isolation.** A measurement fault is indicated by a dropped sample, ``|r| > lock_sigma sqrt(s2)``
or ``zp > lock_sigma^2`` at any horizon; it starts a lockout of ``lockout_s`` (renewed while the
indication lasts) during which the perpendicular sums are cleared and not accumulated and no
process fault is declared. ``s2`` skips the samples that indicate a fault. Two more rules:

- *rise time*: an offset perpendicular to the field that appears at once (``max z`` from
  ``arm_fraction x threshold`` to the threshold in under ``min_rise_s``) is a measurement fault
  the magnitude cannot see yet, not a gyro-bias change, whose attitude error builds up: lockout
  ``suspect_lockout_s``; if no magnitude evidence came meanwhile, the next detection is accepted;
- *bias model*: where ``zp > isolation_zp``, the windows also fit a constant measurement bias
  (``H = I``, statistic ``zb``), and a detection needs ``z - zb > isolation_margin``.
- *single axis* (``single_axis_level`` > 0; off by default): a detection needs, for each
  magnetometer axis ``a``, the window's ``z`` with that axis's innovation left out (the inverse
  covariance of the other two, ``W - w_a w_a^T / W_aa`` with ``W = S^-1``) above
  ``single_axis_level x threshold``. A stuck, zeroed or scaled axis puts its evidence on that axis
  alone, and often moves the field magnitude too little for a lockout; an attitude error's
  innovation ``b x dtheta`` stays on at least two axes as the field turns.

**Detection and response.** A process fault is declared when ``max_j z_j > threshold`` (horizons
from ``detect_from_horizon`` on) after ``start_s`` (the initial acquisition), outside a lockout,
and at least ``refractory_s`` after the last detection. The bump adds ``sigma^2 I`` to the
gyro-bias block of P with ``sigma = min(gain |d_j| / dt, cap)``, ``d_j`` the mean attitude
correction ``dx_att = (K e)_att`` of the detecting horizon (in a quasi-steady state the update
corrects, per step, the attitude the bias error drove off, so ``d / dt`` sizes the bias change),
and ``s_att^2 I`` to the attitude block, ``s_att = att_gain sqrt(|theta_hat|^2 + (|d| tau/dt)^2)``:
the offset the window shows plus what the same rate drove off about the field direction. Then
every perpendicular sum is cleared. Detection runs in every filter (``PF_FIRED`` records it);
only filters with the response on (``pf_on``) bump their P, so the others stay bit-identical to
the filter without it.

**Bias-step GLR** (optional second detector, ``glr``; Willsky and Jones 1976). The windows above
test for a constant attitude offset; a gyro-bias step ``db`` at onset ``theta`` instead drives the
filter's state error along a known path ``Gamma_k db``: with ``Gamma = [0; I; 0]`` at the onset,
each step propagates ``Gamma- = Phi Gamma+`` (``Phi``: attitude rows ``I - dt [w x]`` and ``-dt I``
on the bias, ``w = w_meas - beta_hat``), is seen through ``H = [[b x], 0, I]`` as the innovation
response ``G = H Gamma-``, and is corrected by the filter's own gain, ``Gamma+ = Gamma- - K G``. Per
onset hypothesis

    h = sum_k G_k^T S^-1 e_k,      C = sum_k G_k^T S^-1 G_k,      zg = h^T (C + eps tr(C)/3 I)^-1 h / max(s2, 1)

(chi-square, 3 dof, when healthy; about ``lam + 3`` under a step whose clairvoyant SNR^2 is
``lam``). ``glr_onsets`` hypotheses ``glr_spacing_s`` apart are kept (a new one replaces the oldest);
those at least ``glr_min_age_s`` old declare when ``max zg > glr_threshold``, through the same
lockout, rise-time (on ``zg``'s own arming), bias-model and refractory rules as the windows. Its
response uses the hypothesis's estimate ``db_hat = (C + ...)^-1 h``: the error it predicts now,
``Gamma+ db_hat``, sizes the bumps, ``sigma = min(gain |(Gamma+ db_hat)_beta|, cap)`` and ``s_att =
att_gain |(Gamma+ db_hat)_att|``. Off by default; the windows' detector is unchanged by it.

Numba caches compiled code per source file: after editing this module, clear the cache of
``kernel.py`` too (``find . -name '*.nb[ic]' -delete``), which inlines it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

N_HORIZONS = 3

# pf_state[b, :]: the detector's memory (see the module docstring)
PS_G = 0  # (3 horizons, 3) score sums g
PS_M = 9  # (3 horizons, 6) information sums M with weights lam^2(t-k): xx, yy, zz, xy, xz, yz
PS_M1 = 27  # (3 horizons, 6) information sums with weights lam^(t-k) (the offset estimate)
PS_D = 45  # (3 horizons, 3) mean attitude correction d [rad per step]
PS_GB = 54  # (3 horizons, 3) score sums of the measurement-bias model (H = I)
PS_MB = 63  # (3 horizons, 6) its information sums
PS_GP = 81  # (3,) parallel residual sums
PS_MP = 84  # (3,) their weights
PS_S2 = 87  # noise-scale estimate s2 (mean square of r), 1 when nominal
PS_LOCK_UNTIL = 88  # sample index until which the lockout holds
PS_NEXT_OK = 89  # first sample index at which a detection may fire (refractory)
PS_LAST_STEP = 90  # sample index of the last detection (-1: none)
PS_LAST_SIGMA = 91  # [rad/s] gyro-bias sigma of the last bump applied (0: none)
PS_Z = 92  # (3,) last perpendicular z per horizon
PS_ZP = 95  # (3,) last parallel zp per horizon
PS_LAST_ATT_SIGMA = 98  # [rad] attitude sigma of the last bump
PS_ARMED_SINCE = 99  # sample index since which max_j z has stayed above the arming level (-1: not armed)
PS_SUSPECT = 100  # 1 after a fast rise was taken for a measurement fault that the magnitude residual has not confirmed
PS_ZB = 101  # (3,) last measurement-bias statistic zb per horizon
PS_GLR_SLOT = 104  # slot of the largest GLR statistic of the last step
PS_GLR_ARMED_SINCE = 105  # sample index since which the GLR statistic has stayed above the arming level (-1: not armed)
PS_GLR_WORK = 106  # (18,) scratch of one hypothesis step: G (3x3) and S^-1 G (3x3), row-major
PS_GLR = 124  # N_GLR_SLOTS x N_GL: the onset hypotheses of the bias-step GLR (GL_* columns)
N_GLR_SLOTS = 16  # most onset hypotheses
GL_GAMMA = 0  # (9, 3) row-major: response of the state error (true - estimate) to a unit step of the true gyro bias
GL_H = 27  # (3,) score sum  sum_k G_k^T S_k^-1 e_k
GL_C = 30  # (6,) packed information sum  sum_k G_k^T S_k^-1 G_k
GL_AGE = 36  # samples since the onset (-1: slot unused)
GL_GAMMA_M = 37  # (9, 3): the same for a unit step of the true magnetometer bias (the measurement-fault hypothesis)
GL_H_M = 64  # (3,) its score sum
GL_C_M = 67  # (6,) its information sum
N_GL = 73
PS_SA = PS_GLR + N_GLR_SLOTS * N_GL  # single-axis isolation (PC_SA_LEVEL > 0), after the GLR bank:
PS_SA_G = PS_SA  # (3 horizons, 3 magnetometer axes, 3) what axis a's innovation adds to the score sums g
PS_SA_M = PS_SA + 27  # (3 horizons, 3 axes, 6) what it adds to the information sums M
PS_SA_WORK = PS_SA + 81  # (9,) scratch: M (6) and g (3) of one window without one axis
PS_GATE = PS_SA + 90  # the magnitude gate (PC_GATE_SIGMA > 0), after the single-axis sums:
PS_GATE_G = PS_GATE  # its residual sum  sum_k lam^(t-k) r_k / sig
PS_GATE_M = PS_GATE + 1  # its weight sum  sum_k lam^2(t-k)
PS_GATE_RUN = PS_GATE + 2  # samples gated since the last PC_GATE_LONGEST clean ones in a row
PS_GATE_CLEAN = PS_GATE + 3  # clean (not off) samples in a row
PS_GATE_OPEN = PS_GATE + 4  # 1 when the last sample was gated
PS_GATE_NIS = PS_GATE + 5  # slow mean of NIS / sig^2 over the ungated samples (3 when fresh)
N_PF_STATE = PS_GATE + 6

# counters[b, :] columns the detector counts in (raukf_gym.filter.kernel tables the others)
CNT_PF_FIRED = 8  # process-fault detections
CNT_PF_BUMPS = 9  # gyro-bias covariance bumps applied (response on)
CNT_PF_LOCKED = 10  # steps in a measurement-fault lockout

# pf_param[b, :]: per-filter settings, may change between calls (the env's action)
PP_ON = 0  # 1: bump P on a detection (the process-fault response); 0: detect only
PP_THRESHOLD = 1  # detection threshold on max_j z_j
PP_CAP = 2  # [rad/s] largest bump sigma
PP_REFRACTORY = 3  # [samples] no detection this long after the last
N_PF_PARAM = 4

# pf_const[:]: fixed for a run
PC_LAMBDA = 0  # (3,) EMA factors 1 - dt / horizon
PC_S2_RATE = 3  # dt / noise_horizon_s
PC_LOCK_SIGMA = 4
PC_LOCKOUT = 5  # [samples]
PC_START = 6  # first sample index at which a detection may fire
PC_GAIN = 7  # bump sigma = gain |d| / dt
PC_EPS = 8  # regularisation of M (relative to tr(M)/3)
PC_DT = 9  # [s]
PC_ATT_GAIN = 10  # attitude bump sigma = att_gain |theta_hat|
PC_FIRST_DETECT = 11  # the first horizon whose z may declare a process fault (shorter ones are only reported)
PC_MIN_RISE = 12  # [samples] a rise from the arming level to the threshold faster than this is a measurement fault
PC_ARM = 13  # arming level as a fraction of the threshold
PC_SUSPECT_LOCKOUT = 14  # [samples] lockout after a fast rise taken for a measurement fault
PC_ISO_MARGIN = 15  # a detection needs z - zb above this: the attitude model must explain the window better than a constant measurement bias
PC_ISO_ZP = 16  # ... where the magnitude residual's window statistic zp exceeds this (a hint of a measurement fault)
PC_ISO_LONG = 17  # 1: compare the two models on the longest window (the field turns most there)
PC_GLR_ON = 18  # 1: run the bias-step GLR as a second detector
PC_GLR_SLOTS = 19  # onset hypotheses in use (<= N_GLR_SLOTS)
PC_GLR_SPACING = 20  # [samples] between onset hypotheses
PC_GLR_MIN_AGE = 21  # [samples] a hypothesis younger than this does not declare
PC_GLR_THRESHOLD = 22  # detection threshold on the GLR statistic (chi-square, 3 dof, per hypothesis)
PC_GLR_MARGIN = 23  # a GLR detection needs zg - zm above this (zm: the same onset's magnetometer-bias-step statistic)
PC_SA_LEVEL = 24  # a detection needs z without each magnetometer axis above this x the threshold (0: the rule is off)
PC_GATE_SIGMA = 25  # the magnitude gate's level in sigmas of r (0: no gate)
PC_GATE_LAMBDA = 26  # its EMA factor 1 - dt / horizon
PC_GATE_LONGEST = 27  # [samples] the most gated samples between clean stretches of this length
PC_GATE_NIS_LEVEL = 28  # a run opens only where the slow mean of NIS / sig^2 is under this (0: always)
PC_GATE_NIS_RATE = 29  # dt / that slow mean's time constant
N_PF_CONST = 30

# pf_out[:]: what one step of the detector reports (records and stats)
PO_Z = 0  # (3,)
PO_ZP_MAX = 3
PO_R = 4  # normalised magnitude residual (NaN without a measurement; kept on a sample the magnitude gate dropped)
PO_FIRED = 5
PO_LOCKED = 6
PO_BUMP = 7  # [rad/s] gyro-bias bump sigma applied this step (0: none)
PO_ATT_BUMP = 8  # [rad] attitude bump sigma applied this step
PO_THETA = 9  # (3,) [rad] attitude offset estimated from the detecting window (at a bump; else 0)
PO_GLR = 12  # the bias-step GLR statistic (0 when it is off)
N_PF_OUT = 13

# terms[:]: one step's information and score (pf_measurement_terms)
TM_J = 0  # 12: J6 of the attitude model (6), then of the measurement-bias model (6)
TM_H = 12  # 6: h of the attitude model (3), then of the measurement-bias model (3); TM_H + 3 is S^-1 e
TM_B = 18  # 3: predicted body field b = y_hat - b_m_hat [nT] (the GLR's H = [b x])
TM_W = 21  # 3: estimated body rate w_meas - beta_hat [rad/s] (the GLR's propagation)
TM_K = 24  # 27: the update's gain K (9, 3) row-major (the GLR's update; zero on a dropped sample)
N_TERMS = 51


def pf_reset_state(state: np.ndarray) -> None:
    """Fresh detector memory for the rows of ``state (n, N_PF_STATE)``."""
    state[:] = 0.0
    state[:, PS_S2] = 1.0
    state[:, PS_LAST_STEP] = -1.0
    state[:, PS_ARMED_SINCE] = -1.0
    state[:, PS_GATE_NIS] = 3.0


@njit(cache=True, inline="always")
def pf_measurement_terms(b0, b1, b2, Sinv, e, terms):
    """The information and score of one step for two models of a persistent innovation offset.

    ``terms (N_TERMS,)``: the information ``J6 = terms[TM_J:TM_J + 12]`` and the score
    ``h = terms[TM_H:TM_H + 6]``. Attitude model ``H = [b x]``: ``J6[0:6] = H^T S^-1 H`` (packed xx,
    yy, zz, xy, xz, yz) and ``h[0:3] = H^T S^-1 e``; ``H^T = -[b x]``, so ``h = (S^-1 e) x b`` and
    column j of ``J`` is ``(S^-1 (b x e_j)) x b``. Measurement-bias model ``H = I``:
    ``J6[6:12] = S^-1``, ``h[3:6] = S^-1 e``.
    """
    se0 = Sinv[0, 0] * e[0] + Sinv[0, 1] * e[1] + Sinv[0, 2] * e[2]
    se1 = Sinv[1, 0] * e[0] + Sinv[1, 1] * e[1] + Sinv[1, 2] * e[2]
    se2 = Sinv[2, 0] * e[0] + Sinv[2, 1] * e[1] + Sinv[2, 2] * e[2]
    terms[TM_B] = b0
    terms[TM_B + 1] = b1
    terms[TM_B + 2] = b2
    terms[TM_H + 3] = se0
    terms[TM_H + 4] = se1
    terms[TM_H + 5] = se2
    terms[TM_J + 6] = Sinv[0, 0]
    terms[TM_J + 7] = Sinv[1, 1]
    terms[TM_J + 8] = Sinv[2, 2]
    terms[TM_J + 9] = Sinv[0, 1]
    terms[TM_J + 10] = Sinv[0, 2]
    terms[TM_J + 11] = Sinv[1, 2]
    terms[TM_H + 0] = se1 * b2 - se2 * b1
    terms[TM_H + 1] = se2 * b0 - se0 * b2
    terms[TM_H + 2] = se0 * b1 - se1 * b0
    # A = S^-1 [b x]: column j = S^-1 (b x e_j); b x e_x = (0, b2, -b1), b x e_y = (-b2, 0, b0), b x e_z = (b1, -b0, 0)
    # A[0, 0] is not needed: J is symmetric and only its upper triangle is kept
    a10 = Sinv[1, 1] * b2 - Sinv[1, 2] * b1
    a20 = Sinv[2, 1] * b2 - Sinv[2, 2] * b1
    a01 = -Sinv[0, 0] * b2 + Sinv[0, 2] * b0
    a11 = -Sinv[1, 0] * b2 + Sinv[1, 2] * b0
    a21 = -Sinv[2, 0] * b2 + Sinv[2, 2] * b0
    a02 = Sinv[0, 0] * b1 - Sinv[0, 1] * b0
    a12 = Sinv[1, 0] * b1 - Sinv[1, 1] * b0
    a22 = Sinv[2, 0] * b1 - Sinv[2, 1] * b0
    # J column j = A[:, j] x b; keep the upper triangle
    terms[TM_J + 0] = a10 * b2 - a20 * b1  # (0, 0)
    terms[TM_J + 1] = a21 * b0 - a01 * b2  # (1, 1)
    terms[TM_J + 2] = a02 * b1 - a12 * b0  # (2, 2)
    terms[TM_J + 3] = a11 * b2 - a21 * b1  # (0, 1)
    terms[TM_J + 4] = a12 * b2 - a22 * b1  # (0, 2)
    terms[TM_J + 5] = a22 * b0 - a02 * b2  # (1, 2)


@njit(cache=True, inline="always")
def _quad_form_inv(a, im, ig, eps):
    """``g^T (M + eps tr(M)/3 I)^-1 g`` with the packed symmetric 3x3 ``M = a[im:im+6]`` and
    ``g = a[ig:ig+3]`` (0 when it is not PD). Scalar Cholesky, no views or temporaries: it runs
    three times per filter step."""
    reg = eps * (a[im] + a[im + 1] + a[im + 2]) / 3.0
    a00 = a[im] + reg
    if not (a00 > 0.0):
        return 0.0
    l00 = np.sqrt(a00)
    l10 = a[im + 3] / l00
    l20 = a[im + 4] / l00
    d1 = a[im + 1] + reg - l10 * l10
    if not (d1 > 0.0):
        return 0.0
    l11 = np.sqrt(d1)
    l21 = (a[im + 5] - l20 * l10) / l11
    d2 = a[im + 2] + reg - l20 * l20 - l21 * l21
    if not (d2 > 0.0):
        return 0.0
    y0 = a[ig] / l00
    y1 = (a[ig + 1] - l10 * y0) / l11
    y2 = a[ig + 2] - l20 * y0 - l21 * y1
    return y0 * y0 + y1 * y1 + y2 * y2 / d2


@njit(cache=True)
def _solve_packed(M6, g, eps, out):
    """``out = (M + eps tr(M)/3 I)^-1 g`` (0 when it is not PD); only at a detection."""
    out[0] = out[1] = out[2] = 0.0
    reg = eps * (M6[0] + M6[1] + M6[2]) / 3.0
    a00 = M6[0] + reg
    if not (a00 > 0.0):
        return
    l00 = np.sqrt(a00)
    l10 = M6[3] / l00
    l20 = M6[4] / l00
    d1 = M6[1] + reg - l10 * l10
    if not (d1 > 0.0):
        return
    l11 = np.sqrt(d1)
    l21 = (M6[5] - l20 * l10) / l11
    d2 = M6[2] + reg - l20 * l20 - l21 * l21
    if not (d2 > 0.0):
        return
    l22 = np.sqrt(d2)
    y0 = g[0] / l00
    y1 = (g[1] - l10 * y0) / l11
    y2 = (g[2] - l20 * y0 - l21 * y1) / l22
    out[2] = y2 / l22
    out[1] = (y1 - l21 * out[2]) / l11
    out[0] = (y0 - l10 * out[1] - l20 * out[2]) / l00


@njit(cache=True)
def _clear_perpendicular(ps):
    for j in range(PS_G, PS_GP):
        ps[j] = 0.0
    for j in range(PS_SA_G, PS_SA_WORK):
        ps[j] = 0.0
    ps[PS_ARMED_SINCE] = -1.0
    _glr_clear(ps)


@njit(cache=True, inline="always")
def pf_glr_inputs(terms, gain, gyro_k, beta):
    """What the bias-step GLR needs of one update beyond :func:`pf_measurement_terms`: the body rate
    ``w_meas - beta_hat`` [rad/s] and the gain ``K (9, 3)``."""
    for i in range(3):
        terms[TM_W + i] = gyro_k[i] - beta[i]
    for i in range(9):
        for j in range(3):
            terms[TM_K + 3 * i + j] = gain[i, j]


@njit(cache=True)
def _glr_clear(ps):
    for s in range(N_GLR_SLOTS):
        ps[PS_GLR + s * N_GL + GL_AGE] = -1.0
    ps[PS_GLR_ARMED_SINCE] = -1.0


@njit(cache=True, inline="always")
def _glr_start(g):
    """A new onset hypothesis: the true gyro bias (or, second response, the true magnetometer bias) has
    just stepped by a unit vector, the estimate not."""
    for j in range(N_GL):
        g[j] = 0.0
    for c in range(3):
        g[GL_GAMMA + 3 * (3 + c) + c] = 1.0
        g[GL_GAMMA_M + 3 * (6 + c) + c] = 1.0


@njit(cache=True, inline="always")
def _glr_signature(g, og, oh, oc, W, terms, dt):
    """One step of one fault signature of an onset hypothesis (module docstring, *bias-step GLR*):
    propagate its state-error response ``g[og:og+27]``, add its score ``g[oh:oh+3]`` and information
    ``g[oc:oc+6]``, apply the update's gain."""
    w0, w1, w2 = terms[TM_W], terms[TM_W + 1], terms[TM_W + 2]
    b0, b1, b2 = terms[TM_B], terms[TM_B + 1], terms[TM_B + 2]
    s00, s11, s22, s01, s02, s12 = terms[TM_J + 6], terms[TM_J + 7], terms[TM_J + 8], terms[TM_J + 9], terms[TM_J + 10], terms[TM_J + 11]
    for c in range(3):
        # attitude rows: dtheta' = -w x dtheta - dbeta
        a0, a1, a2 = g[og + c], g[og + 3 + c], g[og + 6 + c]
        n0 = a0 - dt * (w1 * a2 - w2 * a1) - dt * g[og + 9 + c]
        n1 = a1 - dt * (w2 * a0 - w0 * a2) - dt * g[og + 12 + c]
        n2 = a2 - dt * (w0 * a1 - w1 * a0) - dt * g[og + 15 + c]
        g[og + c], g[og + 3 + c], g[og + 6 + c] = n0, n1, n2
    # G = W[0:9] (row-major): G[:, c] = [b x] Gamma_att[:, c] + Gamma_mb[:, c], the innovation's
    # response; A = W[9:18] = S^-1 G
    for c in range(3):
        a0, a1, a2 = g[og + c], g[og + 3 + c], g[og + 6 + c]
        G0 = b1 * a2 - b2 * a1 + g[og + 18 + c]
        G1 = b2 * a0 - b0 * a2 + g[og + 21 + c]
        G2 = b0 * a1 - b1 * a0 + g[og + 24 + c]
        W[c], W[3 + c], W[6 + c] = G0, G1, G2
        W[9 + c] = s00 * G0 + s01 * G1 + s02 * G2
        W[12 + c] = s01 * G0 + s11 * G1 + s12 * G2
        W[15 + c] = s02 * G0 + s12 * G1 + s22 * G2
    for c in range(3):
        g[oh + c] += W[0 + c] * terms[TM_H + 3] + W[3 + c] * terms[TM_H + 4] + W[6 + c] * terms[TM_H + 5]
    g[oc + 0] += W[0] * W[9] + W[3] * W[12] + W[6] * W[15]
    g[oc + 1] += W[1] * W[10] + W[4] * W[13] + W[7] * W[16]
    g[oc + 2] += W[2] * W[11] + W[5] * W[14] + W[8] * W[17]
    g[oc + 3] += W[0] * W[10] + W[3] * W[13] + W[6] * W[16]
    g[oc + 4] += W[0] * W[11] + W[3] * W[14] + W[6] * W[17]
    g[oc + 5] += W[1] * W[11] + W[4] * W[14] + W[7] * W[17]
    for i in range(9):  # the update: Gamma+ = Gamma- - K G
        k0, k1, k2 = terms[TM_K + 3 * i], terms[TM_K + 3 * i + 1], terms[TM_K + 3 * i + 2]
        for c in range(3):
            g[og + 3 * i + c] -= k0 * W[0 + c] + k1 * W[3 + c] + k2 * W[6 + c]


@njit(cache=True, inline="always")
def _glr_bank(ps, pc, k1, terms, scale):
    """Advance every onset hypothesis by one measurement (a new one every ``PC_GLR_SPACING`` samples,
    replacing the oldest) and return the largest gyro-bias-step statistic ``zg = h^T C^-1 h`` over
    those at least ``PC_GLR_MIN_AGE`` old whose ``zg`` exceeds their magnetometer-bias-step ``zm`` by
    ``PC_GLR_MARGIN``, scaled like z."""
    n_slots = int(pc[PC_GLR_SLOTS])
    spacing = int(pc[PC_GLR_SPACING])
    if k1 % spacing == 0:
        _glr_start(ps[PS_GLR + ((k1 // spacing) % n_slots) * N_GL : PS_GLR + ((k1 // spacing) % n_slots + 1) * N_GL])
    zg = 0.0
    for s in range(n_slots):
        g = ps[PS_GLR + s * N_GL : PS_GLR + (s + 1) * N_GL]
        if g[GL_AGE] < 0.0:
            continue
        W = ps[PS_GLR_WORK : PS_GLR_WORK + 18]
        _glr_signature(g, GL_GAMMA, GL_H, GL_C, W, terms, pc[PC_DT])
        _glr_signature(g, GL_GAMMA_M, GL_H_M, GL_C_M, W, terms, pc[PC_DT])
        g[GL_AGE] += 1.0
        if g[GL_AGE] >= pc[PC_GLR_MIN_AGE]:
            z = _quad_form_inv(g, GL_C, GL_H, pc[PC_EPS]) * scale
            if z > zg and z - _quad_form_inv(g, GL_C_M, GL_H_M, pc[PC_EPS]) * scale > pc[PC_GLR_MARGIN]:
                zg = z
                ps[PS_GLR_SLOT] = s
    return zg


@njit(cache=True, inline="always")
def _magnitude_indication(ps, pc, have_meas, r, out):
    """The magnitude residual's windows ``zp`` and the noise scale ``s2``; True where a measurement
    fault is indicated (a dropped sample, ``|r| > lock_sigma sqrt(s2)`` or ``zp > lock_sigma^2``),
    and ``sqrt(max(s2, 1))`` before this step's update of s2 (the scale of this step's tests)."""
    s2 = ps[PS_S2]
    sig = np.sqrt(s2 if s2 > 1.0 else 1.0)
    lock_sigma = pc[PC_LOCK_SIGMA]
    indicated = not have_meas
    if have_meas:
        if not (abs(r) <= lock_sigma * sig):  # also NaN
            indicated = True
        zp_max = 0.0
        for j in range(N_HORIZONS):
            lam = pc[PC_LAMBDA + j]
            ps[PS_GP + j] = lam * ps[PS_GP + j] + r / sig
            ps[PS_MP + j] = lam * lam * ps[PS_MP + j] + 1.0
            zp = ps[PS_GP + j] * ps[PS_GP + j] / ps[PS_MP + j]
            ps[PS_ZP + j] = zp
            if zp > zp_max:
                zp_max = zp
        out[PO_ZP_MAX] = zp_max
        if zp_max > lock_sigma * lock_sigma:
            indicated = True
        if not indicated:
            ps[PS_S2] = s2 + pc[PC_S2_RATE] * (r * r - s2)
    return indicated, sig


@njit(cache=True, inline="always")
def _perpendicular_windows(ps, pc, terms, dx, scale, out):
    """Add one step to the three windows (scores, information, mean correction, bias model) and
    compute ``z`` per horizon. Returns (max z over the detecting horizons, its horizon)."""
    zmax = 0.0
    jmax = 0
    for j in range(N_HORIZONS):
        lam = pc[PC_LAMBDA + j]
        lam2 = lam * lam
        ig, id_, igb = PS_G + 3 * j, PS_D + 3 * j, PS_GB + 3 * j
        im, im1, imb = PS_M + 6 * j, PS_M1 + 6 * j, PS_MB + 6 * j
        for i in range(3):
            ps[ig + i] = lam * ps[ig + i] + terms[TM_H + i]
            ps[id_ + i] = lam * ps[id_ + i] + (1.0 - lam) * dx[i]
            ps[igb + i] = lam * ps[igb + i] + terms[TM_H + 3 + i]
        for i in range(6):
            ps[im + i] = lam2 * ps[im + i] + terms[TM_J + i]
            ps[im1 + i] = lam * ps[im1 + i] + terms[TM_J + i]
            ps[imb + i] = lam2 * ps[imb + i] + terms[TM_J + 6 + i]
        z = _quad_form_inv(ps, im, ig, pc[PC_EPS]) * scale
        ps[PS_Z + j] = z
        out[PO_Z + j] = z
        if j >= pc[PC_FIRST_DETECT] and z > zmax:
            zmax = z
            jmax = j
    if pc[PC_SA_LEVEL] > 0.0:
        _single_axis_windows(ps, pc, terms)
    return zmax, jmax


@njit(cache=True, inline="always")
def _single_axis_windows(ps, pc, terms):
    """Add one step to what each magnetometer axis contributes to every window (the rule on only).
    Without axis a the inverse covariance is W - w_a w_a^T / W_aa (W = S^-1, w_a its column a; the
    Schur complement), so the score loses u_a (S^-1 e)_a / W_aa and the information u_a u_a^T / W_aa,
    u_a = H^T w_a = w_a x b. W (packed), S^-1 e and b are the step's terms already."""
    b0, b1, b2 = terms[TM_B], terms[TM_B + 1], terms[TM_B + 2]
    wxx, wyy, wzz, wxy, wxz, wyz = terms[TM_J + 6], terms[TM_J + 7], terms[TM_J + 8], terms[TM_J + 9], terms[TM_J + 10], terms[TM_J + 11]
    for a in range(3):
        if a == 0:
            w0, w1, w2, waa = wxx, wxy, wxz, wxx
        elif a == 1:
            w0, w1, w2, waa = wxy, wyy, wyz, wyy
        else:
            w0, w1, w2, waa = wxz, wyz, wzz, wzz
        u0, u1, u2 = w1 * b2 - w2 * b1, w2 * b0 - w0 * b2, w0 * b1 - w1 * b0
        c = terms[TM_H + 3 + a] / waa
        d = 1.0 / waa
        for j in range(N_HORIZONS):
            lam = pc[PC_LAMBDA + j]
            lam2 = lam * lam
            isg, ism = PS_SA_G + 9 * j + 3 * a, PS_SA_M + 18 * j + 6 * a
            ps[isg] = lam * ps[isg] + u0 * c
            ps[isg + 1] = lam * ps[isg + 1] + u1 * c
            ps[isg + 2] = lam * ps[isg + 2] + u2 * c
            ps[ism] = lam2 * ps[ism] + u0 * u0 * d
            ps[ism + 1] = lam2 * ps[ism + 1] + u1 * u1 * d
            ps[ism + 2] = lam2 * ps[ism + 2] + u2 * u2 * d
            ps[ism + 3] = lam2 * ps[ism + 3] + u0 * u1 * d
            ps[ism + 4] = lam2 * ps[ism + 4] + u0 * u2 * d
            ps[ism + 5] = lam2 * ps[ism + 5] + u1 * u2 * d


@njit(cache=True, inline="always")
def single_axis_z(ps, pc, j, a, scale):
    """``z`` of horizon ``j``'s window without magnetometer axis ``a``'s innovation."""
    im, ig = PS_M + 6 * j, PS_G + 3 * j
    ism, isg = PS_SA_M + 18 * j + 6 * a, PS_SA_G + 9 * j + 3 * a
    for i in range(6):
        ps[PS_SA_WORK + i] = ps[im + i] - ps[ism + i]
    for i in range(3):
        ps[PS_SA_WORK + 6 + i] = ps[ig + i] - ps[isg + i]
    return _quad_form_inv(ps, PS_SA_WORK, PS_SA_WORK + 6, pc[PC_EPS]) * scale


@njit(cache=True, inline="always")
def _isolated_as_process_fault(ps, pc, k1, jmax, scale, armed_since, thr):
    """The isolation rules at a crossing of the threshold ``thr`` (module docstring): False where the
    window is better explained by a measurement fault (bias model, a rise too fast for a gyro-bias
    change, or evidence that one magnetometer axis alone carries)."""
    zp_now = max(ps[PS_ZP], ps[PS_ZP + 1], ps[PS_ZP + 2])
    j_iso = N_HORIZONS - 1 if pc[PC_ISO_LONG] > 0.5 else jmax
    if zp_now > pc[PC_ISO_ZP]:
        # the measurement-bias model's statistic, only where it is needed
        ps[PS_ZB + j_iso] = _quad_form_inv(ps, PS_MB + 6 * j_iso, PS_GB + 3 * j_iso, 0.0) * scale
    if zp_now > pc[PC_ISO_ZP] and not (ps[PS_Z + j_iso] - ps[PS_ZB + j_iso] > pc[PC_ISO_MARGIN]):
        # the magnitude residual hints at a measurement fault and a constant measurement bias
        # explains the window as well: wait until the field has turned enough to tell the two
        # apart (an attitude error stays perpendicular to the field)
        return False
    if k1 - armed_since < pc[PC_MIN_RISE] and ps[PS_SUSPECT] < 0.5:
        # the offset appeared faster than a gyro-bias change builds an attitude error: most
        # likely a measurement fault perpendicular to the field, which the magnitude residual
        # cannot see yet -> lockout, no bump. If the lockout passes without magnitude evidence and
        # the offset is still there, the next detection is taken for a process fault.
        ps[PS_LOCK_UNTIL] = k1 + pc[PC_SUSPECT_LOCKOUT]
        ps[PS_SUSPECT] = 1.0
        _clear_perpendicular(ps)
        return False
    if pc[PC_SA_LEVEL] > 0.0:
        # a stuck, zeroed or scaled axis puts its evidence on that axis alone: without it the window
        # is healthy. An attitude error's innovation b x dtheta stays on at least two axes as the
        # field turns, so it passes once it has grown; a single-axis fault never does.
        for a in range(3):
            if single_axis_z(ps, pc, jmax, a, scale) < pc[PC_SA_LEVEL] * thr:
                return False
    ps[PS_SUSPECT] = 0.0
    return True


@njit(cache=True, inline="always")
def _bump(ps, pc, pp, jmax, P, out):
    """The process-fault response to a detection by the windows: ``sigma^2 I`` on P's gyro-bias block
    and ``s_att^2 I`` on its attitude block (module docstring), where the response is on. True where
    P was bumped."""
    # size the bump from the mean attitude correction of the detecting horizon
    d0 = ps[PS_D + 3 * jmax]
    d1 = ps[PS_D + 3 * jmax + 1]
    d2 = ps[PS_D + 3 * jmax + 2]
    rate = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) / pc[PC_DT]
    sigma = pc[PC_GAIN] * rate
    if sigma > pp[PP_CAP]:
        sigma = pp[PP_CAP]
    if not (pp[PP_ON] > 0.5 and sigma > 0.0):
        return False
    # the attitude error the bias change has built up: the weighted least-squares offset
    # theta_hat = (sum lam^(t-k) J_k)^-1 g of the detecting horizon, opened up in P as well
    th = out[PO_THETA : PO_THETA + 3]
    _solve_packed(ps[PS_M1 + 6 * jmax : PS_M1 + 6 * jmax + 6], ps[PS_G + 3 * jmax : PS_G + 3 * jmax + 3], pc[PC_EPS], th)
    # plus what the same rate drove off about the field direction over the detecting horizon,
    # which the innovations cannot show until the field turns
    drift = rate * pc[PC_DT] / (1.0 - pc[PC_LAMBDA + jmax])
    s_att = pc[PC_ATT_GAIN] * np.sqrt(th[0] * th[0] + th[1] * th[1] + th[2] * th[2] + drift * drift)
    _apply_bump(ps, sigma, s_att, P, out)
    return True


@njit(cache=True, inline="always")
def _apply_bump(ps, sigma, s_att, P, out):
    """``s_att^2 I`` on P's attitude block, ``sigma^2 I`` on its gyro-bias block; remembered and reported."""
    for i in range(3):
        P[i, i] += s_att * s_att
        P[3 + i, 3 + i] += sigma * sigma
    ps[PS_LAST_SIGMA] = sigma
    ps[PS_LAST_ATT_SIGMA] = s_att
    out[PO_BUMP] = sigma
    out[PO_ATT_BUMP] = s_att


@njit(cache=True, inline="always")
def _bump_glr(ps, pc, pp, P, out):
    """The response to a GLR detection: the hypothesis's estimate ``beta_hat = C^-1 h`` of the bias
    step and the state error it predicts now, ``Gamma beta_hat``; ``sigma = min(gain |(Gamma
    beta_hat)_beta|, cap)`` on the gyro-bias block, ``att_gain |(Gamma beta_hat)_att|`` on the attitude's,
    where the response is on. True where P was bumped."""
    g = ps[PS_GLR + int(ps[PS_GLR_SLOT]) * N_GL : PS_GLR + (int(ps[PS_GLR_SLOT]) + 1) * N_GL]
    th = out[PO_THETA : PO_THETA + 3]
    _solve_packed(g[GL_C : GL_C + 6], g[GL_H : GL_H + 3], pc[PC_EPS], th)  # beta_hat [rad/s], reported in PO_THETA
    e_att = 0.0
    e_b = 0.0
    for i in range(3):
        va = g[GL_GAMMA + 3 * i] * th[0] + g[GL_GAMMA + 3 * i + 1] * th[1] + g[GL_GAMMA + 3 * i + 2] * th[2]
        vb = g[GL_GAMMA + 9 + 3 * i] * th[0] + g[GL_GAMMA + 9 + 3 * i + 1] * th[1] + g[GL_GAMMA + 9 + 3 * i + 2] * th[2]
        e_att += va * va
        e_b += vb * vb
    sigma = min(pc[PC_GAIN] * np.sqrt(e_b), pp[PP_CAP])
    s_att = pc[PC_ATT_GAIN] * np.sqrt(e_att)
    if not (pp[PP_ON] > 0.5 and sigma > 0.0):
        return False
    _apply_bump(ps, sigma, s_att, P, out)
    return True


@njit(cache=True, inline="always")
def _arm(ps, i_since, z, level, k1):
    """Keep ``ps[i_since]``, the sample index since which ``z`` has stayed above ``level`` (-1: not)."""
    if z > level:
        if ps[i_since] < 0.0:
            ps[i_since] = k1
    else:
        ps[i_since] = -1.0


@njit(cache=True)
def _glr_detector(ps, pc, k1, terms, scale, out):
    """The bias-step GLR as a second detector (``PC_GLR_ON``): its statistic and arming; True where
    it crosses its threshold. Not inlined: filters without it do not carry its code."""
    zg = _glr_bank(ps, pc, k1, terms, scale)
    out[PO_GLR] = zg
    _arm(ps, PS_GLR_ARMED_SINCE, zg, pc[PC_ARM] * pc[PC_GLR_THRESHOLD], k1)
    return zg > pc[PC_GLR_THRESHOLD]


@njit(cache=True, inline="always")
def pf_magnitude_gate(ps, pc, k1, r, nis):
    """Whether to drop this sample from the update: the field-magnitude residual ``r`` (normalised,
    attitude-free) says the magnetometer is off, so no attitude can explain the sample.

    The sample is off where ``|r| / sig`` or the short window's ``z = g^2 / M`` (``g = sum lam^(t-k)
    r_k / sig``, about chi-square(1) on healthy data) exceeds ``PC_GATE_SIGMA`` (squared for z). An off
    sample is gated from ``PC_START`` on (the magnetometer-bias estimate still converges before) while
    fewer than ``PC_GATE_LONGEST`` samples have been gated since the last ``PC_GATE_LONGEST`` clean ones
    in a row (a lasting offset is the filter's to follow, or its own bias estimate's error), and, to
    open a run, only where the slow mean of ``NIS / sig^2`` ``PS_GATE_NIS`` (time constant
    ``PC_GATE_NIS_RATE``, on ungated samples) is under ``PC_GATE_NIS_LEVEL``: a filter whose innovations
    were already large for the sensor's noise is lost, its residual is off through its own bias
    estimate, and it needs the samples. ``sig`` is the noise scale of :func:`_magnitude_indication`
    (``sqrt(max(s2, 1))``, s2 about (true / nominal noise)^2), before this step's update. Called before
    the update, on samples with a measurement only.
    """
    s2 = ps[PS_S2]
    sig = np.sqrt(s2 if s2 > 1.0 else 1.0)
    lam = pc[PC_GATE_LAMBDA]
    level = pc[PC_GATE_SIGMA]
    ps[PS_GATE_G] = lam * ps[PS_GATE_G] + r / sig
    ps[PS_GATE_M] = lam * lam * ps[PS_GATE_M] + 1.0
    z = ps[PS_GATE_G] * ps[PS_GATE_G] / ps[PS_GATE_M]
    off = not (abs(r) <= level * sig and z <= level * level)  # also NaN
    if off:
        ps[PS_GATE_CLEAN] = 0.0
    else:
        ps[PS_GATE_CLEAN] += 1.0
        if ps[PS_GATE_CLEAN] >= pc[PC_GATE_LONGEST]:
            ps[PS_GATE_RUN] = 0.0
    in_run = ps[PS_GATE_CLEAN] == 0.0 and ps[PS_GATE_OPEN] > 0.5
    may_open = pc[PC_GATE_NIS_LEVEL] <= 0.0 or ps[PS_GATE_NIS] < pc[PC_GATE_NIS_LEVEL]
    gated = off and k1 >= pc[PC_START] and ps[PS_GATE_RUN] < pc[PC_GATE_LONGEST] and (in_run or may_open)
    ps[PS_GATE_OPEN] = 1.0 if gated else 0.0
    if gated:
        ps[PS_GATE_RUN] += 1.0
    elif np.isfinite(nis):
        ps[PS_GATE_NIS] += pc[PC_GATE_NIS_RATE] * (nis / (sig * sig) - ps[PS_GATE_NIS])
    return gated


@njit(cache=True, inline="always")
def pf_step(ps, pp, pc, k1, have_meas, r, terms, dx, P, counters, out):
    """One step of the detector for one filter, after its update has been committed.

    ``ps (N_PF_STATE,)`` memory, ``pp (N_PF_PARAM,)`` settings, ``pc (N_PF_CONST,)`` constants,
    ``k1`` the sample index just processed, ``r`` the normalised magnitude residual, ``terms`` the
    step's information and score (:func:`pf_measurement_terms`), ``dx (9,)`` the update's state
    correction, ``P (9, 9)`` the committed covariance (bumped in place when the response is on),
    ``counters`` the filter's counter row. Writes ``out (N_PF_OUT,)``.
    """
    for j in range(N_PF_OUT):
        out[j] = 0.0
    out[PO_R] = r  # NaN without a measurement; a sample the magnitude gate dropped keeps its residual
    indicated, sig = _magnitude_indication(ps, pc, have_meas, r, out)
    if indicated:
        ps[PS_LOCK_UNTIL] = k1 + pc[PC_LOCKOUT]
        ps[PS_SUSPECT] = 0.0  # the measurement fault is confirmed
    if k1 < ps[PS_LOCK_UNTIL]:
        _clear_perpendicular(ps)
        counters[CNT_PF_LOCKED] += 1
        out[PO_LOCKED] = 1.0
        for j in range(N_HORIZONS):
            ps[PS_Z + j] = 0.0
        return
    if not have_meas:
        return
    scale = 1.0 / (sig * sig)
    zmax, jmax = _perpendicular_windows(ps, pc, terms, dx, scale, out)
    by_glr = pc[PC_GLR_ON] > 0.5 and _glr_detector(ps, pc, k1, terms, scale, out)
    thr = pp[PP_THRESHOLD]
    _arm(ps, PS_ARMED_SINCE, zmax, pc[PC_ARM] * thr, k1)
    by_window = zmax > thr
    if k1 < pc[PC_START] or k1 < ps[PS_NEXT_OK] or not (by_window or by_glr):
        return
    if not _isolated_as_process_fault(ps, pc, k1, jmax, scale, ps[PS_ARMED_SINCE] if by_window else ps[PS_GLR_ARMED_SINCE], thr):
        return
    counters[CNT_PF_FIRED] += 1
    out[PO_FIRED] = 1.0
    ps[PS_LAST_STEP] = k1
    ps[PS_NEXT_OK] = k1 + pp[PP_REFRACTORY]
    if _bump(ps, pc, pp, jmax, P, out) if by_window else _bump_glr(ps, pc, pp, P, out):
        counters[CNT_PF_BUMPS] += 1
    _clear_perpendicular(ps)
