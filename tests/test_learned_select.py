"""benchmarks/learned_select.py's features: the two filters' records only, never truth, past
samples only for the trailing statistics."""

from __future__ import annotations

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from benchmarks.learned_select import FEATURES, features  # noqa: E402
from raukf_gym.evaluation import trailing_mean_square  # noqa: E402
from raukf_gym.filter import kernel as K  # noqa: E402

TRUTH_COLUMNS = [K.REC_ERR, *range(K.REC_RPY, K.REC_RPY + 3), *range(K.REC_GB_ERR, K.REC_GB_ERR + 3), *range(K.REC_MB_ERR, K.REC_MB_ERR + 3), K.REC_NEES]


def _records(rng: np.random.Generator, n: int) -> np.ndarray:
    r = rng.normal(size=(n, K.N_REC))
    q = rng.normal(size=(n, 4))
    r[:, K.REC_Q_HAT : K.REC_Q_HAT + 4] = q / np.linalg.norm(q, axis=1, keepdims=True)
    r[:, K.REC_NIS] = rng.chisquare(3, n)
    r[:, K.REC_PF_LOCKED], r[:, K.REC_FAULT] = rng.random(n) < 0.2, rng.random(n) < 0.3
    r[:, K.REC_PDIAG : K.REC_PDIAG + 9] = rng.random((n, 9)) + 0.1
    return r


def test_features_read_no_truth_and_no_later_sample():
    rng = np.random.default_rng(3)
    a, b = _records(rng, 400), _records(rng, 400)
    x = features(a, b, 400, 1.0)
    assert x.shape == (400, len(FEATURES)) and np.isfinite(x).all()
    scrambled_a, scrambled_b = a.copy(), b.copy()
    scrambled_a[:, TRUTH_COLUMNS], scrambled_b[:, TRUTH_COLUMNS] = rng.normal(size=(400, len(TRUTH_COLUMNS))), 1e6
    np.testing.assert_array_equal(features(scrambled_a, scrambled_b, 400, 1.0), x)
    later_a = a.copy()
    later_a[300:, : K.REC_Q_HAT] = rng.normal(size=(100, K.REC_Q_HAT))  # everything but the estimate from sample 300 on
    np.testing.assert_array_equal(features(later_a, b, 400, 1.0)[:300], x[:300])  # the trailing statistics read only the samples before
    expected = np.log10(trailing_mean_square(a[:, K.REC_INNOV : K.REC_INNOV + 3], 1000) / trailing_mean_square(b[:, K.REC_INNOV : K.REC_INNOV + 3], 1000))
    np.testing.assert_allclose(x[1:, 0], expected[1:])
    assert x[0, 0] == 0.0  # no sample before the first: NaN, read as 0
    np.testing.assert_allclose(x[:, 4], a[:, K.REC_PF_LOCKED])
