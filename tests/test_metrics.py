"""Metric definitions on synthetic series (spec section 7)."""

from __future__ import annotations

import numpy as np

from raukf_gym.metrics import detection_delay_s, nees_band_fraction, reconvergence_time_s, rmse


def test_reconvergence_needs_the_hold_time():
    t = np.arange(1, 2001, dtype=float)
    err = np.full((3, t.size), 0.5)
    err[0, t >= 1300] = 0.05  # under from 1300 s on: 300 s after the fault end at 1000 s
    err[1, (t >= 1100) & (t < 1150)] = 0.05  # dips under for only 50 s, never for 100 s
    err[1, t >= 1800] = 0.05
    # filter 2 never gets under
    rc = reconvergence_time_s(err, t, 1000.0, 0.1, 100.0)
    assert rc[0] == 300.0
    assert rc[1] == 800.0
    assert np.isinf(rc[2])


def test_reconvergence_is_zero_when_never_disturbed_and_nan_counts_as_over():
    t = np.arange(1, 501, dtype=float)
    err = np.full((2, t.size), 0.01)
    err[1, 100:] = np.nan  # diverged filter
    rc = reconvergence_time_s(err, t, 50.0, 0.1, 100.0)
    assert rc[0] == 0.0 and np.isinf(rc[1])


def test_detection_delay():
    t = np.arange(0, 100, dtype=float)
    flags = np.zeros((2, 100))
    flags[0, 53] = 1.0
    flags[0, 10] = 1.0  # a false alarm before the fault does not count
    d = detection_delay_s(flags, t, 50.0, 60.0)
    assert d[0] == 3.0 and np.isnan(d[1])


def test_rmse_and_nees_band():
    x = np.array([[3.0, 4.0, 100.0]])
    assert rmse(x, np.array([True, True, False]))[0] == np.sqrt(12.5)
    rng = np.random.default_rng(0)
    nees = rng.chisquare(3, size=(10, 5000))
    frac, lo, hi = nees_band_fraction(nees, np.ones(5000, bool))
    assert 0.93 < frac < 0.97 and lo < 3.0 < hi
    frac_bad, _, _ = nees_band_fraction(3.0 * nees, np.ones(5000, bool))
    assert frac_bad < 0.05


# ---------------------------------------------------------------------------------------------
# the numbers behind the published tables, against hand computations
# ---------------------------------------------------------------------------------------------

import pytest  # noqa: E402

from raukf_gym.filter import kernel as K  # noqa: E402
from raukf_gym.metrics import LOST_ERROR_DEG, MetricWindows, episode_metrics, final_error_deg, lost_filled, lost_runs  # noqa: E402


def _rec(err: np.ndarray, **cols) -> np.ndarray:
    """Records (B, N, N_REC) with the attitude error ``err (B, N)`` and zeros elsewhere."""
    rec = np.zeros((*err.shape, K.N_REC))
    rec[:, :, K.REC_ERR] = err
    for name, v in cols.items():
        rec[:, :, getattr(K, name)] = v
    return rec


def test_rmse_counts_every_sample_and_a_lost_one_as_180_deg():
    x = np.array([[3.0, 4.0, np.nan]])
    assert np.isnan(rmse(x, np.ones(3, bool)))  # no sample quietly dropped
    assert rmse(lost_filled(x), np.ones(3, bool))[0] == pytest.approx(np.sqrt((9 + 16 + 180.0**2) / 3))
    assert LOST_ERROR_DEG == 180.0


def test_final_error_and_lost_runs():
    t = np.arange(1.0, 1001.0)
    err = np.full((4, 1000), 0.05)
    err[1, -50:] = 30.0  # ends 30 deg off for the last 50 s: median of the last 100 s is (0.05 + 30) / 2
    err[2, -80:] = 30.0  # 80 of the last 100 s: lost
    err[3, 500:] = np.nan  # numerically diverged
    fe = final_error_deg(err, t)
    assert fe[0] == pytest.approx(0.05) and fe[1] == pytest.approx((0.05 + 30.0) / 2) and fe[2] == 30.0 and fe[3] == 180.0
    np.testing.assert_array_equal(lost_runs(err, t, np.array([False, False, False, True])), [False, True, True, True])


def test_episode_metrics_by_hand():
    """Two filters over 10 s: the second diverges at t = 8 s. Each value computed by hand."""
    t = np.arange(1.0, 11.0)
    err = np.array([[1.0, 2, 2, 1, 1, 3, 1, 1, 1, 1], [1.0, 1, 1, 1, 1, 1, 1, np.nan, np.nan, np.nan]])
    fault = np.array([[0.0, 0, 0, 0, 1, 1, 0, 0, 0, 1], [0.0, 1, 0, 0, 0, 0, 0, np.nan, np.nan, np.nan]])
    q = np.arange(10.0)[None, :] * np.ones((2, 1))
    rec = _rec(err, REC_FAULT=fault, REC_QDIAG=q)
    w = MetricWindows(
        steady_state_s=(2.0, 6.0), fault_window_s=(5.0, 9.0), q_median_last_s=3.0, false_alarm_window_s=(1.0, 5.0), reconvergence_deg=1.5, reconvergence_hold_s=1.0
    )
    counters = np.zeros((2, K.N_COUNTERS))
    m = episode_metrics(rec, t, w, [(5.0, 7.0)], counters, np.array([False, True]))
    # steady state t in [2, 6): samples 2, 3, 4, 5
    assert m["ss_rmse_deg"][0] == pytest.approx(np.sqrt((4 + 4 + 1 + 1) / 4))
    assert m["ss_rmse_deg"][1] == pytest.approx(1.0)
    # fault window t in [5, 9): filter 0 max 3 (t = 6); filter 1 lost from t = 8: 180
    assert m["fault_window_max_deg"].tolist() == [3.0, 180.0]
    # false alarms t in [1, 5): flags 0, 0, 0, 0 and 0, 1, 0, 0; the diverged filter's rate is undefined
    assert m["false_alarm_rate"][0] == 0.0 and np.isnan(m["false_alarm_rate"][1])
    # fault samples t in [5, 7): flags 1, 1 -> rate 1, first flag at t = 5 -> delay 0
    assert m["detection_rate"][0] == 1.0 and m["detection_delay_s"][0] == 0.0
    # reconvergence after t = 7 under 1.5 deg for 1 s (2 samples): t = 7, 8 -> 0 s; the lost filter never
    assert m["reconvergence_s"][0] == 0.0 and np.isinf(m["reconvergence_s"][1])
    # converged Q: median of the entries at t >= 10 - 3: t = 7, 8, 9, 10 -> Q = 6, 7, 8, 9
    assert m["converged_q_q_x"][0] == pytest.approx(7.5)
    assert m["lost"].tolist() == [0.0, 1.0] and m["diverged"].tolist() == [0.0, 1.0]


def test_mean_ci_by_hand():
    from raukf_gym.evaluation import mean_ci

    m, h = mean_ci(np.array([1.0, 2.0, 3.0, 4.0]))
    # sd = sqrt(5/3) = 1.29099, t(0.975, 3) = 3.18245: h = 3.18245 * 1.29099 / 2
    assert m == 2.5 and h == pytest.approx(3.182446305 * np.sqrt(5.0 / 3.0) / 2.0, rel=1e-9)
    assert np.isnan(mean_ci(np.array([1.0, np.nan]))[0])  # an undefined run is not dropped
    assert mean_ci(np.array([1.0, np.inf]))[0] == np.inf
    assert mean_ci(np.array([2.0])) == (2.0, pytest.approx(np.nan, nan_ok=True))


def test_paired_test_by_hand():
    from raukf_gym.evaluation import paired_test

    a = np.array([1.5, 2.5, 3.5, 4.5, 5.5])
    b = np.full(5, 0.5)
    r = paired_test(a, b)
    # differences 1..5, all positive: exact two-sided Wilcoxon p = 2 / 2^5
    assert r["diff"] == 3.0 and r["p"] == pytest.approx(2 / 32) and r["ratio"] == pytest.approx(3.5 / 0.5) and r["n"] == 5
    r = paired_test(np.array([1.0, np.nan, 3.0]), np.array([1.0, 2.0, 2.0]))
    assert r["n"] == 2 and r["n_undefined"] == 1 and r["diff"] == 0.5
    r = paired_test(np.array([np.inf, 1.0, 2.0]), np.array([np.inf, 0.5, 1.0]))  # equal "never"s tie
    assert r["diff"] == pytest.approx(0.5) and r["n"] == 3
    # rounding noise (float32 actions) ties: no effect, p = 1; a real 1e-4 difference does not tie
    b = np.linspace(0.1, 2.0, 12)
    assert paired_test(b * (1 + 2.5e-7), b)["p"] == 1.0 and paired_test(b * (1 + 2.5e-7), b)["diff"] == 0.0
    assert paired_test(b * (1 + 1e-4), b)["p"] == pytest.approx(2 / 2**12)
    assert paired_test(np.array([np.inf, 2.0, 3.0]), np.array([1.0, 1.0, 1.0]))["diff"] == np.inf  # "never" against a time does not tie
    # the rank sums: differences -1, -0.5, -0.1, +9 rank 3, 2, 1 and 4: 6 where a is the lower, 4 where it is the higher
    r = paired_test(np.array([1.0, 2.0, 3.0, 10.0]), np.array([2.0, 2.5, 3.1, 1.0]))
    assert (r["w_lower"], r["w_higher"]) == (6.0, 4.0) and r["diff"] > 0  # the mean higher, the ranks lower
    assert paired_test(b * (1 + 2.5e-7), b)["w_lower"] == paired_test(b * (1 + 2.5e-7), b)["w_higher"] == 0.0  # ties carry no rank


def test_evaluate_claims_by_hand():
    from raukf_gym.benchmark import BenchmarkResult, ScenarioResult, evaluate_claims
    from raukf_gym.config import ExperimentConfig

    cfg = ExperimentConfig()

    def per_seed(ss, fw, rc=300.0, mbx=5.0, mbz=5.0, q=1e-10):
        return {"ss_rmse_deg": np.array(ss), "fault_window_max_deg": np.array(fw), "reconvergence_s": np.array([rc, rc]),
                "mag_bias_fault_window_max_x_nT": np.array([mbx, mbx]), "mag_bias_rms_z_nT": np.array([mbz, mbz]),
                **{f"converged_q_q_{a}": np.array([q, q]) for a in "xyz"}}  # fmt: skip

    t = np.arange(1.0, 40001.0)
    nominal = ScenarioResult("nominal", cfg.scenario, t, per_seed={"ukf": per_seed([0.2, 0.2], [np.nan] * 2, mbz=15.0), "raukf": per_seed([0.09, 0.11], [np.nan] * 2)})
    fault = ScenarioResult("fault", cfg.scenario, t, fault_windows=[(30000.0, 30200.0)],
                           per_seed={"ukf": per_seed([0.2, 0.2], [20.0, 26.0], rc=np.inf, mbx=3000.0), "raukf": per_seed([0.05, 0.05], [0.07, 0.09])})  # fmt: skip
    res = BenchmarkResult(cfg, [1, 2], 0, {"nominal": nominal, "fault": fault}, {}, [], "")
    c = {x["id"]: x for x in evaluate_claims(res)}
    assert c["nominal_rmse"]["passed"] and "ratio 0.500" in c["nominal_rmse"]["measured"]  # 0.1 <= 0.5 x 0.2 exactly
    assert c["q_adapted"]["passed"]  # 3.05e-7 / 1e-10 > 100
    assert c["fault_max"]["passed"] and "ratio 287.5" in c["fault_max"]["measured"]  # 23 / 0.08
    assert c["raukf_fault_max"]["passed"]  # 0.08 < max(0.1, 2 x 0.05)
    assert c["ukf_reconvergence"]["passed"] and "never within 9800 s on 2/2" in c["ukf_reconvergence"]["measured"]
    assert c["fault_mag_bias_x"]["passed"]  # 3000 > 10 x 5
    nominal.per_seed["raukf"]["ss_rmse_deg"] = np.array([0.09, np.nan])  # undefined: no verdict, not a PASS
    nominal.per_seed["raukf"]["converged_q_q_x"] = np.array([1e-10, np.nan])
    c = {x["id"]: x for x in evaluate_claims(res)}
    assert c["nominal_rmse"]["passed"] is None and c["q_adapted"]["passed"] is None
    res.scenarios["fault"] = ScenarioResult("fault", cfg.scenario, t, per_seed=fault.per_seed)  # a 'fault' scenario without faults
    c = {x["id"]: x for x in evaluate_claims(res)}
    assert c["fault_max"]["passed"] is None and "has no faults" in c["fault_max"]["measured"]
