"""Statistical behaviour of the filter variants and the batch guards."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import short_scenario

from raukf_gym.filter import kernel as K
from raukf_gym.filter.batch import BatchFilter
from raukf_gym.filter.config import FilterConfig, InitialCovarianceConfig, analytic_q
from raukf_gym.metrics import nees_band_fraction
from raukf_gym.sim.faults import FaultConfig
from raukf_gym.sim.scenario import InitialErrorConfig, MagnetometerConfig, ScenarioConfig
from raukf_gym.sim.trajectory import generate_batch

M_RUNS = 10


@pytest.fixture(scope="module")
def consistent_setup():
    """Start near the truth with a P0 that covers the start errors, so that the problem is close
    to linear from the first step (the paper's 30 deg start is not: see the benchmark README)."""
    sc = dataclasses.replace(
        ScenarioConfig(),
        duration_s=6000.0,
        initial_error=InitialErrorConfig(0.5, -0.5, 0.5),
        magnetometer=MagnetometerConfig(bias_nT=(100.0, -50.0, 80.0)),
    )
    cfg = FilterConfig(initial_covariance=InitialCovarianceConfig(1.0, 0.2, 200.0))
    traj = generate_batch(sc, list(range(100, 100 + M_RUNS)))
    return sc, cfg, traj


def _run(sc, cfg, traj, variant):
    bf = BatchFilter(traj.n_traj, cfg, sc.dt_s)
    bf.reset(slice(None), traj.q_BI_est0, variant, scenario=sc)
    return bf, bf.run(traj, sc.n_steps, record=True)


def test_oracle_nees_in_chi2_band_and_mistuned_ukf_not(consistent_setup):
    sc, cfg, traj = consistent_setup
    t = traj.t_s[0, 1:]
    window = t >= 3000.0
    _, out = _run(sc, cfg, traj, "oracle")
    frac, lo, hi = nees_band_fraction(out.rec[:, :, K.REC_NEES], window)
    mean_nees = np.nanmean(out.rec[:, window, K.REC_NEES])
    assert lo < mean_nees < hi, f"oracle ANEES {mean_nees:.2f} outside [{lo:.2f}, {hi:.2f}]"
    assert frac >= 0.85, f"only {frac:.2%} of steps in the 95% band"
    nis = np.nanmean(out.rec[:, window, K.REC_NIS])
    assert abs(nis - 3.0) < 0.15
    # The paper's mistuned Q makes the UKF conservative: its NEES falls under the band.
    _, out_ukf = _run(sc, cfg, traj, "ukf")
    assert np.nanmean(out_ukf.rec[:, window, K.REC_NEES]) < lo


@pytest.mark.parametrize("alpha", [0.01, 0.05])
def test_false_alarm_rate_close_to_alpha(consistent_setup, alpha):
    sc, cfg, traj = consistent_setup
    cfg = dataclasses.replace(cfg, alpha=alpha)
    _, out = _run(sc, cfg, traj, "oracle")
    t = traj.t_s[0, 1:]
    rate = np.mean(out.rec[:, t >= 1000.0, K.REC_FAULT])
    # 50000 samples: the binomial standard error is < 0.001; allow for correlation and for
    # the small remaining inconsistency of the unscented approximation.
    assert abs(rate - alpha) < 0.25 * alpha + 0.002, f"false-alarm rate {rate:.4f} vs alpha {alpha}"


@pytest.fixture(scope="module")
def nominal_20ks():
    sc = dataclasses.replace(ScenarioConfig(), duration_s=20000.0)
    return sc, generate_batch(sc, [5, 6])


@pytest.mark.parametrize("variant, mean_decades", [("aukf", 1.0), ("raukf", 2.0)])
def test_q_adaptation_moves_attitude_block_towards_true_noise(nominal_20ks, variant, mean_decades):
    """From the mistuned Q (6.8 decades above the analytic value) the adapted Q_q comes down.

    It does not reach the analytic value: flooring the negative excursions of the noisy Q*
    leaves it 3-5 decades above (the benchmark reports the converged values).
    """
    sc, traj = nominal_20ks
    cfg = FilterConfig()
    bf, out = _run(sc, cfg, traj, variant)
    q_true = analytic_q(sc.gyro.sigma_v_rad_s05, sc.gyro.sigma_u_rad_s15, sc.dt_s, 0.0)[0, 0]
    start_gap = np.log10(cfg.initial_q.q_q_rad2 / q_true)
    q_end = np.median(out.rec[:, -4000:, K.REC_QDIAG : K.REC_QDIAG + 3], axis=1)  # (B, 3)
    end_gap = np.log10(q_end / q_true)
    assert np.all(end_gap > 0), "the adapted Q stays above the true level (floors)"
    assert np.all(end_gap < start_gap - 0.5), f"decades from the true Q_q: start {start_gap:.1f}, end {end_gap}"
    assert np.mean(start_gap - end_gap) > mean_decades
    assert not bf.diverged.any()


def test_r_scaling_fires_in_the_fault_window_only(fault_traj, filter_cfg):
    sc, traj = fault_traj
    t = traj.t_s[0, 1:]
    _, out = _run(sc, filter_cfg, traj, "raukf")
    scaled = np.any(out.rec[:, :, K.REC_RSCALE : K.REC_RSCALE + 3] > 1.0, axis=2)
    inside = (t >= 5000.0) & (t < 5200.0)
    assert scaled[:, inside].mean() > 0.97
    assert np.all(scaled[:, inside][:, 0])  # no detection delay
    later = (t >= 5200.0 + 2 * filter_cfg.mu) & (t < 8000.0)
    before = (t >= 3000.0) & (t < 5000.0)
    # after the fault, R is scaled only on false alarms, at the healthy rate
    assert scaled[:, later].mean() < 3 * filter_cfg.alpha
    assert scaled[:, before].mean() < 3 * filter_cfg.alpha
    # and it protects the attitude: the UKF's error grows in the fault, the RAUKF's does not
    _, out_ukf = _run(sc, filter_cfg, traj, "ukf")
    fw = (t >= 5000.0) & (t < 6500.0)
    assert np.max(out_ukf.rec[:, fw, K.REC_ERR]) > 10 * np.max(out.rec[:, fw, K.REC_ERR])


def _clean_and_broken(traj, sc, cfg, break_fn):
    """Run 3 RAUKFs on 3 trajectories twice: clean, and with ``break_fn`` applied to filter 1."""
    results = []
    for broken in (False, True):
        t2 = dataclasses.replace(traj, mag_nT=traj.mag_nT.copy(), gyro_rad_s=traj.gyro_rad_s.copy())
        bf = BatchFilter(3, cfg, sc.dt_s)
        bf.reset(slice(None), t2.q_BI_est0, "raukf")
        if broken:
            break_fn(bf, t2)
        out = bf.run(t2, sc.n_steps, record=True)
        results.append((bf, out))
    return results


@pytest.mark.parametrize(
    "what",
    ["nan_magnetometer", "nan_gyro", "nan_covariance", "indefinite_covariance"],
)
def test_failure_of_one_filter_leaves_the_others_identical(short_traj, filter_cfg, what):
    sc, traj = short_traj

    def breaker(bf, t2):
        if what == "nan_magnetometer":
            t2.mag_nT[1, 500:] = np.nan
        elif what == "nan_gyro":
            t2.gyro_rad_s[1, 700] = np.nan
        elif what == "nan_covariance":
            bf.P[1, 2, 2] = np.nan
        else:
            bf.P[1] = -np.eye(9)

    (bf0, out0), (bf1, out1) = _clean_and_broken(traj, sc, filter_cfg, breaker)
    for j in (0, 2):
        np.testing.assert_array_equal(bf1.q_hat[j], bf0.q_hat[j])
        np.testing.assert_array_equal(bf1.P[j], bf0.P[j])
        np.testing.assert_array_equal(out1.rec[j], out0.rec[j])
        assert not bf1.diverged[j]
    if what == "nan_magnetometer":
        # dropped samples are skipped, not a failure: the filter keeps predicting
        assert not bf1.diverged[1]
        assert bf1.counters[1, K.CNT_SKIPPED] == sc.n_steps - 499
        assert np.all(np.isfinite(bf1.q_hat[1]))
    else:
        assert bf1.diverged[1]
        assert np.all(np.isfinite(bf1.q_hat[1])), "a diverged filter keeps its last good state"
        # after the failure its records are NaN, never silently plausible numbers
        k_fail = int(bf1.step[1])
        assert np.all(np.isnan(out1.rec[1, k_fail:, K.REC_ERR]))
        # and further calls leave it alone without raising
        before = bf1.q_hat[1].copy()
        bf1.step[:] = 0
        bf1.run(traj, 10)
        np.testing.assert_array_equal(bf1.q_hat[1], before)


def test_jitter_retry_recovers_a_nearly_singular_covariance(short_traj, filter_cfg):
    sc, traj = short_traj
    bf = BatchFilter(1, filter_cfg, sc.dt_s)
    bf.reset([0], traj.q_BI_est0[:1], "ukf")
    bf.run(traj, 100)
    # make P + Q slightly indefinite (rows 0 and 1 equal, pivot short by 1e-9 relative): the
    # plain Cholesky fails, the first jitter (1e-10) too, the second (1e-7) succeeds
    S = bf.P[0] + bf.Q[0]
    S[0, :] = S[1, :]
    S[:, 0] = S[:, 1]
    S[0, 0] = S[1, 1] * (1 - 1e-9)
    bf.P[0] = S - bf.Q[0]
    bf.run(traj, 10)
    assert bf.counters[0, K.CNT_JITTER] == 2
    assert not bf.diverged[0]


def test_dipole_model_mismatch_changes_only_the_filter_side_and_degrades_it():
    from raukf_gym.sim.scenario import FieldConfig

    sc = dataclasses.replace(ScenarioConfig(), duration_s=6000.0)
    sc_mm = dataclasses.replace(sc, field=FieldConfig(filter_model="dipole"))
    a, b = generate_batch(sc, [3]), generate_batch(sc_mm, [3])
    np.testing.assert_array_equal(a.mag_nT, b.mag_nT)  # the truth and the readings are the same
    np.testing.assert_array_equal(a.b_ref_I_nT, b.b_ref_I_nT)
    diff = np.linalg.norm(a.b_ref_filter_I_nT - b.b_ref_filter_I_nT, axis=2)
    assert np.median(diff) > 1000.0  # nT: the higher IGRF degrees the dipole leaves out
    t = a.t_s[0, 1:]
    errs = []
    for tr in (a, b):
        _, out = _run(sc, FilterConfig(), tr, "raukf")
        errs.append(np.sqrt(np.mean(out.rec[0, t >= 3000.0, K.REC_ERR] ** 2)))
    assert errs[1] > 2.0 * errs[0], errs


def test_records_hold_the_committed_estimate_whose_angle_to_the_truth_is_the_error(consistent_setup):
    """``REC_Q_HAT``: the unit quaternion the step committed (the filter's q_hat after the last
    step), and its rotation angle to the truth is ``REC_ERR`` (what a cross-check between two
    filters compares is their estimates, never truth)."""
    from raukf_gym.evaluation import attitude_difference_deg

    sc, cfg, traj = consistent_setup
    bf, out = _run(sc, cfg, traj, "raukf")
    q = out.rec[:, :, K.REC_Q_HAT : K.REC_Q_HAT + 4]
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(q[:, -1], bf.q_hat)
    q_true = traj.q_BI_true[:, 1 : 1 + out.rec.shape[1]]  # record k: the sample after k steps
    np.testing.assert_allclose(attitude_difference_deg(q, q_true), out.rec[:, :, K.REC_ERR], atol=1e-6)


def test_flat_line_check_drops_exactly_the_repeated_samples(short_traj, filter_cfg):
    """A stuck axis (filter 0) and a zeroed axis (filter 1) with ``flatline_samples = 5``: the
    filter runs exactly as one that was given NaN for every sample that repeats its axis's value
    of the five samples before it (the first five of each fault still get through), and counts them.
    Filter 2 (healthy) and every filter with the check off run as before: live noise never repeats."""
    sc, traj = short_traj
    n_repeat = 5
    mag = traj.mag_nT.copy()
    mag[0, 500:800, 0] = mag[0, 500, 0]  # stuck: holds its value at the onset (sim.faults, mag_stuck)
    mag[1, 1200:1300, 2] = 0.0  # zeroed (mag_zero)
    faulty = dataclasses.replace(traj, mag_nT=mag)
    dropped = mag.copy()
    dropped[0, 500 + n_repeat : 800] = np.nan
    dropped[1, 1200 + n_repeat : 1300] = np.nan
    by_hand = dataclasses.replace(traj, mag_nT=dropped)
    check = dataclasses.replace(filter_cfg, flatline_samples=n_repeat)

    bf, out = _run(sc, check, faulty, "raukf")
    bf_nan, out_nan = _run(sc, filter_cfg, by_hand, "raukf")
    np.testing.assert_array_equal(out.rec, out_nan.rec)
    np.testing.assert_array_equal(bf.q_hat, bf_nan.q_hat)
    assert list(bf.counters[:, K.CNT_FLATLINE]) == [300 - n_repeat, 100 - n_repeat, 0]
    np.testing.assert_array_equal(bf.counters[:, K.CNT_SKIPPED], bf_nan.counters[:, K.CNT_SKIPPED])

    bf_off, out_off = _run(sc, filter_cfg, faulty, "raukf")  # the check off: the faulty samples are used
    assert list(bf_off.counters[:, K.CNT_FLATLINE]) == [0, 0, 0]
    assert not np.array_equal(out_off.rec[0], out.rec[0]) and not np.array_equal(out_off.rec[1], out.rec[1])
    _, out_healthy = _run(sc, check, traj, "raukf")
    _, out_plain = _run(sc, filter_cfg, traj, "raukf")
    np.testing.assert_array_equal(out_healthy.rec, out_plain.rec)
    np.testing.assert_array_equal(out.rec[2], out_plain.rec[2])


def test_flat_line_check_catches_the_simulated_stuck_and_zeroed_faults(filter_cfg):
    """The sim's ``mag_stuck`` and ``mag_zero`` (one axis each, 200 s) give the check exact repeats:
    every sample of the fault after its first ``flatline_samples`` is dropped, and none outside it."""
    n_repeat = 5
    for kind in ("mag_stuck", "mag_zero"):
        fault = FaultConfig(kind=kind, axis="y", t_start_s=1000.0, duration_s=200.0)
        sc = short_scenario(2000.0, [fault])
        traj = generate_batch(sc, [31])
        bf, _ = _run(sc, dataclasses.replace(filter_cfg, flatline_samples=n_repeat), traj, "raukf")
        in_fault = int(fault.window(traj.t_s[0]).sum())
        assert in_fault == 200
        assert bf.counters[0, K.CNT_FLATLINE] == in_fault - n_repeat, kind
