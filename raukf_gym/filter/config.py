"""Filter configuration: initial covariance, initial Q, adaptation settings, guards."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from raukf_gym.validation import ConfigError, param

DEG = np.pi / 180.0
DEG_H = DEG / 3600.0
N_MEAS = 3


@functools.lru_cache(maxsize=256)
def chi2_threshold_from_alpha(alpha: float, dof: int = N_MEAS) -> float:
    """Fault-test threshold ``chi2.ppf(1 - alpha, dof)`` (paper eq. 10)."""
    from scipy.stats import chi2

    return float(chi2.ppf(1.0 - alpha, dof))


@dataclass(frozen=True)
class InitialCovarianceConfig:
    """Initial P = diag(sigma^2) per block (paper silent; sized to the initial errors)."""

    attitude_deg: float = param(30.0, lo=0.0, lo_open=True, hi=180.0, doc="[deg] 1-sigma per axis")
    gyro_bias_deg_h: float = param(1.0, lo=0.0, lo_open=True, hi=1e5, doc="[deg/h] 1-sigma per axis")
    mag_bias_nT: float = param(5000.0, lo=0.0, lo_open=True, hi=1e6, doc="[nT] 1-sigma per axis")


@dataclass(frozen=True)
class ProcessNoiseConfig:
    """Initial Q (the UKF's fixed Q and the adaptive filters' start), structure of paper eq. 4.

    The paper prints Q_q = 1e-3, Q_qgb = -1.5e-?, Q_gb = 1e-10, Q_mb = 1e-? without units. Spec
    section 5: read in degree units, Q_q = 1e-3 deg^2, Q_qgb = -1.5e-7 deg^2/s,
    Q_gb = 1e-10 (deg/s)^2, Q_mb = 1 nT^2 (taken literally in rad^2 the UKF diverges).
    """

    q_q_rad2: float = param(1e-3 * DEG**2, lo=0.0, lo_open=True, hi=10.0, doc="[rad^2] attitude")
    q_qgb_rad2_s: float = param(-1.5e-7 * DEG**2, lo=-1.0, hi=1.0, doc="[rad^2/s] attitude/gyro-bias cross")
    q_gb_rad2_s2: float = param(1e-10 * DEG**2, lo=0.0, lo_open=True, hi=1.0, doc="[(rad/s)^2] gyro bias")
    q_mb_nT2: float = param(1.0, lo=0.0, lo_open=True, hi=1e10, doc="[nT^2] magnetometer bias")

    def check(self, where: str) -> None:
        bound = np.sqrt(self.q_q_rad2 * self.q_gb_rad2_s2)
        if abs(self.q_qgb_rad2_s) > bound:
            raise ConfigError(
                f"{where}.q_qgb_rad2_s = {self.q_qgb_rad2_s:g} is out of range: allowed "
                f"|q_qgb_rad2_s| <= sqrt(q_q_rad2 q_gb_rad2_s2) = {bound:g} (Q must be PSD)"
            )

    def matrix(self) -> np.ndarray:
        Q = np.zeros((9, 9))
        for i in range(3):
            Q[i, i] = self.q_q_rad2
            Q[3 + i, 3 + i] = self.q_gb_rad2_s2
            Q[6 + i, 6 + i] = self.q_mb_nT2
            Q[i, 3 + i] = Q[3 + i, i] = self.q_qgb_rad2_s
        return Q


@dataclass(frozen=True)
class QFloorConfig:
    """Floors of the adapted diagonal Q entries (spec section 2: keep Q PSD).

    Chosen three decades under the analytic (oracle) values of the paper's gyro, and 1e-6 nT^2
    for the constant magnetometer bias (whose true process noise is zero).
    """

    q_q_rad2: float = param(1e-16, lo=0.0, lo_open=True, hi=1.0, doc="[rad^2]")
    q_gb_rad2_s2: float = param(1e-22, lo=0.0, lo_open=True, hi=1.0, doc="[(rad/s)^2]")
    q_mb_nT2: float = param(1e-6, lo=0.0, lo_open=True, hi=1e6, doc="[nT^2]")

    def array(self) -> np.ndarray:
        return np.array([self.q_q_rad2, self.q_gb_rad2_s2, self.q_mb_nT2])


@dataclass(frozen=True)
class ProcessFaultConfig:
    """Fault isolation and the process-fault response (``raukf_pf``; spec section 9,
    :mod:`raukf_gym.filter.process_fault`). Every filter runs the statistics and the detector;
    only the ``raukf_pf`` variant (or an env action that turns it on) bumps P."""

    threshold: float = param(25.0, lo=0.0, lo_open=True, hi=1e9, doc="detection threshold on the largest windowed perpendicular statistic z (chi-square, 2-3 dof)")
    bump_gain: float = param(2.0, lo=0.0, lo_open=True, hi=1e3, doc="bump sigma = gain x |mean attitude correction| / dt")
    attitude_bump_gain: float = param(3.0, lo=0.0, hi=1e3, doc="attitude bump sigma = gain x |attitude offset estimated from the window|")
    bump_cap_deg_h: float = param(60.0, lo=0.0, lo_open=True, hi=1e5, doc="[deg/h] largest bump sigma")
    refractory_s: float = param(1000.0, lo=0.0, hi=1e7, doc="[s] no detection this long after the last")
    horizons_s: tuple[float, ...] = param((30.0, 100.0, 300.0), lo=1.0, length=3, doc="[s] the three exponential windows of z and zp")
    detect_from_horizon: int = param(
        1,
        lo=0,
        hi=2,
        doc="the first of the three horizons whose z may declare a process fault: a measurement step shows at once on the shortest, a gyro-bias step builds up on all",
    )
    min_rise_s: float = param(
        20.0, lo=0.0, hi=1e5, doc="[s] a rise of z from the arming level to the threshold faster than this indicates a measurement fault, not a gyro-bias change"
    )
    suspect_lockout_s: float = param(
        1000.0, lo=0.0, hi=1e7, doc="[s] lockout after a fast rise; a process fault is declared on the next detection if no magnitude evidence came meanwhile"
    )
    isolation_margin: float = param(
        0.0,
        lo=-1e9,
        hi=1e9,
        doc="a detection needs z - zb above this, zb the same window's statistic for a constant magnetometer bias: "
        "the attitude model must explain the innovations better",
    )
    isolation_zp: float = param(4.0, lo=0.0, hi=1e9, doc="the isolation margin applies where the magnitude residual's window statistic zp exceeds this (2 sigma)")
    isolation_long: bool = param(False, doc="compare the attitude and measurement-bias models on the longest window rather than the detecting one")
    single_axis_level: float = param(
        0.0,
        lo=0.0,
        hi=100.0,
        doc="a detection needs the window's z without each magnetometer axis (its innovation left out) above this x the threshold: "
        "evidence that one axis alone carries is a stuck, zeroed or scaled axis, not an attitude error (0: off)",
    )
    arm_fraction: float = param(0.25, lo=0.0, hi=1.0, doc="arming level of the rise-time test, as a fraction of the threshold")
    lockout_s: float = param(300.0, lo=0.0, hi=1e7, doc="[s] no detection this long after a measurement-fault indication")
    lock_sigma: float = param(4.0, lo=0.0, lo_open=True, hi=1e3, doc="magnitude-residual level (in its own sigma) that indicates a measurement fault")
    noise_horizon_s: float = param(1000.0, lo=1.0, hi=1e7, doc="[s] time constant of the noise-scale estimate s2")
    start_s: float = param(4000.0, lo=0.0, hi=1e7, doc="[s] no detection before this (the acquisition of the initial error)")
    eps: float = param(0.1, lo=0.0, hi=10.0, doc="regularisation of the information sum, relative to its mean eigenvalue")
    glr: bool = param(False, doc="also run the bias-step GLR (Willsky and Jones): a bank of onset hypotheses, each with the filter's own response to a gyro-bias step")
    glr_threshold: float = param(30.0, lo=0.0, lo_open=True, hi=1e9, doc="detection threshold on the GLR statistic (chi-square, 3 dof, per onset hypothesis)")
    glr_onsets: int = param(12, lo=1, hi=16, doc="onset hypotheses kept (the GLR looks back glr_onsets x glr_spacing_s)")
    glr_spacing_s: float = param(20.0, lo=1.0, hi=1e5, doc="[s] between onset hypotheses")
    glr_min_age_s: float = param(20.0, lo=0.0, hi=1e5, doc="[s] a hypothesis younger than this does not declare")
    glr_margin: float = param(
        -1e9, lo=-1e9, hi=1e9, doc="a GLR detection needs zg - zm above this, zm the same onset's statistic for a magnetometer-bias step (-1e9: no such test)"
    )

    magnitude_gate_sigma: float = param(
        0.0,
        lo=0.0,
        hi=1e3,
        doc="beyond the paper: drop a magnetometer sample from the update (as a NaN one: no update, and the detector locks out as for a dropped sample) "
        "where the normalised field-magnitude residual, or its window over magnitude_gate_horizon_s, is beyond this many sigmas: a measurement fault "
        "no attitude explains (0: no gate)",
    )
    magnitude_gate_horizon_s: float = param(10.0, lo=1.0, hi=1e5, doc="[s] the magnitude gate's exponential window")
    magnitude_gate_longest_s: float = param(
        600.0, lo=1.0, hi=1e7, doc="[s] the most samples gated between clean stretches of this length (the longest magnetometer fault the gate answers)"
    )
    magnitude_gate_nis_level: float = param(
        6.0,
        lo=0.0,
        hi=1e9,
        doc="a gated run opens only where the slow mean NIS, over the noise-scale estimate s2, is under this (a lost filter needs the samples; 0: always)",
    )
    magnitude_gate_nis_horizon_s: float = param(300.0, lo=1.0, hi=1e7, doc="[s] time constant of that slow mean")

    def constants(self, dt_s: float) -> np.ndarray:
        """The kernel's ``pf_const`` array for sample time ``dt_s``."""
        from raukf_gym.filter import process_fault as pf

        c = np.zeros(pf.N_PF_CONST)
        for j, h in enumerate(self.horizons_s):
            c[pf.PC_LAMBDA + j] = 1.0 - min(dt_s / h, 1.0)
        c[pf.PC_S2_RATE] = min(dt_s / self.noise_horizon_s, 1.0)
        c[pf.PC_LOCK_SIGMA] = self.lock_sigma
        c[pf.PC_LOCKOUT] = round(self.lockout_s / dt_s)
        c[pf.PC_START] = round(self.start_s / dt_s)
        c[pf.PC_GAIN] = self.bump_gain
        c[pf.PC_EPS] = self.eps
        c[pf.PC_DT] = dt_s
        c[pf.PC_ATT_GAIN] = self.attitude_bump_gain
        c[pf.PC_FIRST_DETECT] = self.detect_from_horizon
        c[pf.PC_MIN_RISE] = round(self.min_rise_s / dt_s)
        c[pf.PC_ARM] = self.arm_fraction
        c[pf.PC_SUSPECT_LOCKOUT] = round(self.suspect_lockout_s / dt_s)
        c[pf.PC_ISO_MARGIN] = self.isolation_margin
        c[pf.PC_ISO_ZP] = self.isolation_zp
        c[pf.PC_ISO_LONG] = float(self.isolation_long)
        c[pf.PC_GLR_ON] = float(self.glr)
        c[pf.PC_GLR_SLOTS] = self.glr_onsets
        c[pf.PC_GLR_SPACING] = max(round(self.glr_spacing_s / dt_s), 1)
        c[pf.PC_GLR_MIN_AGE] = round(self.glr_min_age_s / dt_s)
        c[pf.PC_GLR_THRESHOLD] = self.glr_threshold
        c[pf.PC_GLR_MARGIN] = self.glr_margin
        c[pf.PC_SA_LEVEL] = self.single_axis_level
        c[pf.PC_GATE_SIGMA] = self.magnitude_gate_sigma
        c[pf.PC_GATE_LAMBDA] = 1.0 - min(dt_s / self.magnitude_gate_horizon_s, 1.0)
        c[pf.PC_GATE_LONGEST] = max(round(self.magnitude_gate_longest_s / dt_s), 1)
        c[pf.PC_GATE_NIS_LEVEL] = self.magnitude_gate_nis_level
        c[pf.PC_GATE_NIS_RATE] = min(dt_s / self.magnitude_gate_nis_horizon_s, 1.0)
        return c


@dataclass(frozen=True)
class FilterConfig:
    """USQUE/RAUKF settings. gamma, alpha and mu are the paper's free parameters."""

    sigma_point_lambda: float = param(1.0, lo=0.0, lo_open=True, hi=100.0, doc="sigma-point spread lambda (n + lambda > 0)")
    measurement_sigma_nT: float = param(300.0, lo=0.0, lo_open=True, hi=1e5, doc="[nT] the filter's R = sigma^2 I")
    initial_covariance: InitialCovarianceConfig = param(default_factory=InitialCovarianceConfig)
    initial_q: ProcessNoiseConfig = param(default_factory=ProcessNoiseConfig)
    q_floor: QFloorConfig = param(default_factory=QFloorConfig)
    # Not readable in the paper; spec section 5 defaults (gamma = 0.1 was tried first: too noisy).
    gamma: float = param(0.01, lo=0.0, lo_open=True, hi=1.0, doc="Q-adaptation low-pass factor (eq. 1)")
    q_max_ratio: float | None = param(
        None, lo=0.0, lo_open=True, hi=1e12,
        doc="beyond the paper: ceiling of each adapted Q diagonal entry as a multiple of Q0's (null, the paper: none)",
    )
    alpha: float = param(0.01, lo=0.0, lo_open=True, hi=1.0, hi_open=True, doc="fault-test significance (eq. 10)")
    mu: int = param(15, lo=1, hi=10000, doc="R-adaptation moving-window length (eq. 5)")
    mu_max: int = param(64, lo=1, hi=10000, doc="innovation buffer size: the largest mu allowed at run time")
    flatline_samples: int = param(
        0,
        lo=0,
        hi=1000,
        doc="beyond the paper: drop a magnetometer sample (as a NaN one) when one of its axes equals that axis of each of the previous this many "
        "samples, exactly: a stuck or zeroed output, which a noisy live axis never gives (0, the paper: no such check)",
    )
    oracle_q_mb_nT2: float = param(1e-6, lo=0.0, lo_open=True, hi=1e6, doc="[nT^2] the oracle's tiny Q_mb")
    process_fault: ProcessFaultConfig = param(default_factory=ProcessFaultConfig)

    @property
    def q_ceiling_ratio(self) -> float:
        """``q_max_ratio`` as the kernel takes it: inf where there is no ceiling."""
        return float("inf") if self.q_max_ratio is None else float(self.q_max_ratio)

    def check(self, where: str) -> None:
        if self.mu > self.mu_max:
            raise ConfigError(f"{where}.mu = {self.mu} is out of range: allowed 1 <= mu <= mu_max = {self.mu_max}")

    @property
    def chi2_threshold(self) -> float:
        return chi2_threshold_from_alpha(self.alpha)

    def initial_P(self) -> np.ndarray:
        c = self.initial_covariance
        d = np.repeat([(c.attitude_deg * DEG) ** 2, (c.gyro_bias_deg_h * DEG_H) ** 2, c.mag_bias_nT**2], 3)
        return np.diag(d)

    def R(self) -> np.ndarray:
        return np.eye(3) * self.measurement_sigma_nT**2


def analytic_q(sigma_v: float, sigma_u: float, dt: float, q_mb_nT2: float) -> np.ndarray:
    """USQUE's analytic process noise (Crassidis & Markley 2003), the oracle's Q.

    Qbar = (dt/2) [[(sigma_v^2 - sigma_u^2 dt^2 / 6) I, 0], [0, sigma_u^2 I]], plus q_mb_nT2 I for
    the magnetometer bias. It is added both to P before the sigma points and to P-, as USQUE does.
    """
    Q = np.zeros((9, 9))
    for i in range(3):
        Q[i, i] = 0.5 * dt * (sigma_v**2 - sigma_u**2 * dt**2 / 6.0)
        Q[3 + i, 3 + i] = 0.5 * dt * sigma_u**2
        Q[6 + i, 6 + i] = q_mb_nT2
    return Q
