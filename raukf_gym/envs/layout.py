"""The env's observation entries and per-slot memory columns: one table each.

Each observation entry is an :class:`ObsEntry` (name, bounds, normalising scale and its unit, doc);
its index is its place in :data:`OBS_TABLE`. The env docstring, the observation space bounds and
the compiled post-processing (:mod:`raukf_gym.envs.post`) read this table: the code uses the
``O_*`` indices and the ``*_SCALE`` constants below, never a bare number. The memory columns
(:data:`MEMORY_TABLE`, ``M_*``) are what the post-processing keeps per slot between env steps.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

#: one observation entry: bounds (the space's low/high, values are clipped to them), the scale its
#: raw quantity is divided by (1 when none) in ``unit``, and what it means
ObsEntry = namedtuple("ObsEntry", "name low high scale unit doc")

OBS_TABLE: tuple[ObsEntry, ...] = (
    ObsEntry("nis_mean", -5.0, 8.0, 3.0, "-", "log10(mean NIS / 3) over the interval (0 when healthy)"),
    ObsEntry("nis_max", -5.0, 8.0, 3.0, "-", "log10(max NIS / 3) over the interval"),
    ObsEntry("flagged_fraction", 0.0, 1.0, 1.0, "-", "share of the interval's samples the chi-square test flagged"),
    ObsEntry("nu_mean_x", -20.0, 20.0, 1.0, "-", "mean whitened innovation (P_yy + R)^-1/2 e, x"),
    ObsEntry("nu_mean_y", -20.0, 20.0, 1.0, "-", "same, y"),
    ObsEntry("nu_mean_z", -20.0, 20.0, 1.0, "-", "same, z"),
    ObsEntry("nu_std_x", -3.0, 4.0, 1.0, "-", "log10 standard deviation of the whitened innovation, x (0 when healthy)"),
    ObsEntry("nu_std_y", -3.0, 4.0, 1.0, "-", "same, y"),
    ObsEntry("nu_std_z", -3.0, 4.0, 1.0, "-", "same, z"),
    ObsEntry("log_p_attitude", -5.0, 5.0, 10.0, "decades", "(mean log10 diag P, attitude block - its log10 at start) / 10"),
    ObsEntry("log_p_gyro_bias", -5.0, 5.0, 10.0, "decades", "same, gyro-bias block"),
    ObsEntry("log_p_mag_bias", -5.0, 5.0, 10.0, "decades", "same, magnetometer-bias block"),
    ObsEntry("log_q_attitude", -5.0, 5.0, 10.0, "decades", "(mean log10 diag Q, attitude block - log10 of the initial Q) / 10"),
    ObsEntry("log_q_gyro_bias", -5.0, 5.0, 10.0, "decades", "same, gyro-bias block"),
    ObsEntry("log_q_mag_bias", -5.0, 5.0, 10.0, "decades", "same, magnetometer-bias block"),
    ObsEntry("gamma", -2.0, 2.0, 1.0, "-", "gamma in force, on the action scale (0 = paper value, -1 / +1 = range ends)"),
    ObsEntry("chi2_threshold", -2.0, 2.0, 1.0, "-", "fault threshold in force, on the action scale"),
    ObsEntry("mu", -2.0, 2.0, 1.0, "-", "window length in force, on the action scale"),
    ObsEntry(
        "elapsed_time", 0.0, 1.0, 100.0, "s",
        "log10(1 + min(t, 10000 s) / 100 s) / log10(101): saturates at 10000 s, so a longer episode stays in the training range",
    ),
    ObsEntry("field_magnitude", 0.0, 10.0, 50000.0, "nT", "mean measured field magnitude over the interval / 50000 nT"),
    ObsEntry("nis_mean_prev", -5.0, 8.0, 1.0, "-", "entry 0 of the previous interval"),
    ObsEntry("nis_mean_slow", -5.0, 8.0, 1000.0, "s", "entry 0 low-passed over the intervals so far, 1000 s time constant"),
    ObsEntry("anomaly_time", 0.0, 2.0, 100.0, "s", "log10(1 + t_a / 100 s) / 2; t_a [s]: how long the interval mean NIS has stayed above 9 (3 x healthy)"),
    ObsEntry("gyro_bias_move", 0.0, 3.0, 1.0, "sigma", "log10(1 + norm of the gyro-bias estimate's change over the interval / its 1-sigma)"),
    ObsEntry("gyro_bias_move_slow", 0.0, 3.0, 1000.0, "s", "entry 23 low-passed, 1000 s time constant"),
    ObsEntry("mag_bias_move", 0.0, 3.0, 1.0, "sigma", "same for the magnetometer-bias estimate"),
    ObsEntry(
        "pf_z_30", 0.0, 6.0, 1.0, "-",
        "log10(1 + largest perpendicular statistic z over the interval), 30-s window (process-fault evidence; chi-square 2-3 dof when healthy)",
    ),
    ObsEntry("pf_z_100", 0.0, 6.0, 1.0, "-", "same, 100-s window"),
    ObsEntry("pf_z_300", 0.0, 6.0, 1.0, "-", "same, 300-s window"),
    ObsEntry(
        "mag_residual_mean", -20.0, 20.0, 1.0, "-",
        "mean normalised field-magnitude residual r over the interval (measurement-fault evidence, attitude-independent; 0 when healthy)",
    ),
    ObsEntry(
        "mag_residual_rms", -3.0, 4.0, 1.0, "-",
        "log10 RMS of r over the interval (0 when healthy; log10 of the true-to-nominal noise ratio under an R mismatch)",
    ),
    ObsEntry("pf_locked", 0.0, 1.0, 1.0, "-", "share of the interval in a measurement-fault lockout of the process-fault detector"),
    ObsEntry("pf_detections", 0.0, 5.0, 1.0, "-", "process-fault detections in the interval"),
    ObsEntry("pf_since_detection", 0.0, 2.0, 100.0, "s", "log10(1 + time since the last process-fault detection / 100 s) / 3; 2 if none yet"),
    ObsEntry("pf_threshold", -2.0, 2.0, 1.0, "-", "process-fault threshold in force, on the action scale (0: the response off)"),
    ObsEntry("pf_cap", -2.0, 2.0, 1.0, "-", "largest gyro-bias bump in force, on the action scale"),
    ObsEntry("pf_refractory", -2.0, 2.0, 1.0, "-", "refractory time in force, on the action scale"),
    ObsEntry("q_max_ratio", -2.0, 2.0, 1.0, "-", "ceiling of the adapted Q (multiple of Q0) in force, on the action scale (0: none, the paper)"),
)
N_OBS = len(OBS_TABLE)
OBS_INDEX: dict[str, int] = {e.name: i for i, e in enumerate(OBS_TABLE)}
OBS_LOW = np.array([e.low for e in OBS_TABLE], dtype=np.float32)
OBS_HIGH = np.array([e.high for e in OBS_TABLE], dtype=np.float32)

# indices the compiled post-processing writes (module globals: numba freezes them as constants)
O_NIS_MEAN = OBS_INDEX["nis_mean"]
O_NIS_MAX = OBS_INDEX["nis_max"]
O_FLAGGED = OBS_INDEX["flagged_fraction"]
O_NU_MEAN = OBS_INDEX["nu_mean_x"]  # 3 entries
O_NU_STD = OBS_INDEX["nu_std_x"]  # 3 entries
O_LOG_P = OBS_INDEX["log_p_attitude"]  # 3 entries: attitude, gyro-bias, magnetometer-bias block
O_LOG_Q = OBS_INDEX["log_q_attitude"]  # 3 entries
O_GAMMA = OBS_INDEX["gamma"]
O_THRESHOLD = OBS_INDEX["chi2_threshold"]
O_MU = OBS_INDEX["mu"]
O_ELAPSED = OBS_INDEX["elapsed_time"]
O_FIELD = OBS_INDEX["field_magnitude"]
O_NIS_PREV = OBS_INDEX["nis_mean_prev"]
O_NIS_SLOW = OBS_INDEX["nis_mean_slow"]
O_ANOMALY = OBS_INDEX["anomaly_time"]
O_GB_MOVE = OBS_INDEX["gyro_bias_move"]
O_GB_MOVE_SLOW = OBS_INDEX["gyro_bias_move_slow"]
O_MB_MOVE = OBS_INDEX["mag_bias_move"]
O_PF_Z = OBS_INDEX["pf_z_30"]  # 3 entries: 30, 100, 300 s
O_R_MEAN = OBS_INDEX["mag_residual_mean"]
O_R_RMS = OBS_INDEX["mag_residual_rms"]
O_PF_LOCKED = OBS_INDEX["pf_locked"]
O_PF_FIRED = OBS_INDEX["pf_detections"]
O_PF_SINCE = OBS_INDEX["pf_since_detection"]
O_PF_THR = OBS_INDEX["pf_threshold"]  # 3 entries: threshold, cap, refractory time
O_Q_MAX = OBS_INDEX["q_max_ratio"]
for _first, _names in ((O_NU_MEAN, ("nu_mean_x", "nu_mean_y", "nu_mean_z")), (O_NU_STD, ("nu_std_x", "nu_std_y", "nu_std_z")),
                       (O_LOG_P, ("log_p_attitude", "log_p_gyro_bias", "log_p_mag_bias")), (O_LOG_Q, ("log_q_attitude", "log_q_gyro_bias", "log_q_mag_bias")),
                       (O_PF_Z, ("pf_z_30", "pf_z_100", "pf_z_300")), (O_PF_THR, ("pf_threshold", "pf_cap", "pf_refractory"))):
    assert [OBS_INDEX[m] for m in _names] == list(range(_first, _first + 3)), _names  # blocks of 3 stay contiguous

NIS_HEALTHY = OBS_TABLE[O_NIS_MEAN].scale  # mean NIS of a healthy 3-dof innovation
LOG_COV_SCALE = OBS_TABLE[O_LOG_P].scale  # [decades] per unit of the log P and log Q entries
ELAPSED_SCALE_S = OBS_TABLE[O_ELAPSED].scale
ELAPSED_CAP_S = 10000.0  # the elapsed-time entry saturates here: an 80000-s episode stays in the range of a 20000-s training episode
FIELD_SCALE_NT = OBS_TABLE[O_FIELD].scale
NIS_SLOW_TAU_S = OBS_TABLE[O_NIS_SLOW].scale  # time constant of the slow averages [s]
ANOMALY_SCALE_S = OBS_TABLE[O_ANOMALY].scale
ANOMALY_DECADES = 2.0  # the anomaly-time entry is log10(1 + t_a / 100 s) / 2
NIS_ANOMALY_LOG = float(np.log10(3.0))  # entry nis_mean above this (mean NIS > 3 x its healthy 3) counts as anomaly
PF_SINCE_SCALE_S = OBS_TABLE[O_PF_SINCE].scale
PF_SINCE_DECADES = 3.0
PF_SINCE_NONE = 2.0  # the entry before the first detection

#: one memory column of a slot (kept by the post-processing between env steps)
MemoryEntry = namedtuple("MemoryEntry", "name width unit doc")
MEMORY_TABLE: tuple[MemoryEntry, ...] = (
    MemoryEntry("nis_mean_last", 1, "-", "the last interval's nis_mean entry (the next observation's nis_mean_prev)"),
    MemoryEntry("nis_mean_slow", 1, "-", "its slow average (nis_mean_slow)"),
    MemoryEntry("anomaly_time", 1, "s", "how long nis_mean has stayed above NIS_ANOMALY_LOG"),
    MemoryEntry("gyro_bias_move_slow", 1, "-", "slow average of gyro_bias_move"),
    MemoryEntry("gyro_bias_start", 3, "rad/s", "gyro-bias estimate at the start of the interval"),
    MemoryEntry("mag_bias_start", 3, "nT", "magnetometer-bias estimate at the start of the interval"),
    MemoryEntry("ref_mse_sum", 1, "deg^2", "sum of the reference filter's interval MSEs (relative_mse: after the hold; episode_gain, rmse_gain: in the scored window)"),
    MemoryEntry("ref_mse_count", 1, "-", "how many intervals that sum holds"),
    MemoryEntry("learner_mse_sum", 1, "deg^2", "episode_gain, rmse_gain: the learner's sum over the same intervals"),
    MemoryEntry(
        "return_so_far", 1, "-", "episode_gain: the return so far, c (1 - learner sum / reference sum); rmse_gain: sqrt(c) (sqrt(reference sum) - sqrt(learner sum))"
    ),
)
MEMORY_INDEX: dict[str, int] = {}
_c = 0
for _m in MEMORY_TABLE:
    MEMORY_INDEX[_m.name] = _c
    _c += _m.width
N_MEMORY = _c
M_NIS_LAST = MEMORY_INDEX["nis_mean_last"]
M_NIS_SLOW = MEMORY_INDEX["nis_mean_slow"]
M_ANOMALY_S = MEMORY_INDEX["anomaly_time"]
M_GB_MOVE_SLOW = MEMORY_INDEX["gyro_bias_move_slow"]
M_GB_START = MEMORY_INDEX["gyro_bias_start"]  # 3
M_MB_START = MEMORY_INDEX["mag_bias_start"]  # 3
M_REF_SUM = MEMORY_INDEX["ref_mse_sum"]
M_REF_COUNT = MEMORY_INDEX["ref_mse_count"]
M_LEARNER_SUM = MEMORY_INDEX["learner_mse_sum"]
M_RETURN = MEMORY_INDEX["return_so_far"]
