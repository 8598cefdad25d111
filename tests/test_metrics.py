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
