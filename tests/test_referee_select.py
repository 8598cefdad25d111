"""benchmarks/referee_select.py on hand-made records: the choice by a referee filter's estimate."""

from __future__ import annotations

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from benchmarks.innovation_select import innovation_choice  # noqa: E402
from benchmarks.referee_select import referee_choice  # noqa: E402
from raukf_gym.filter import kernel as K  # noqa: E402


def _about_z(angles_deg: list[float]) -> np.ndarray:
    """Records whose attitude estimates are rotations about z by ``angles_deg`` (NaN: no estimate)."""
    rec = np.zeros((len(angles_deg), K.N_REC))
    half = np.radians(np.asarray(angles_deg, float)) / 2
    rec[:, K.REC_Q_HAT + 2], rec[:, K.REC_Q_HAT + 3] = np.sin(half), np.cos(half)
    return rec


def test_the_filter_nearer_the_referee_is_believed_and_without_a_referee_the_innovations_choose():
    """First filter at 0 deg, second at 5 deg about z; the referee at 1 deg on samples 0-2 (4 deg
    nearer the first: difference -3), at 4 deg on samples 3-4 (+3), none on sample 5. Innovations
    favour the first (1 against 2) from sample 1 on (sample 0 has none before it: the second).
    Sample by sample: the first, first, first, second, second, then the innovations' first.
    Over 2 samples: -3, -3, -3, then 0 (a tie: the first), +3, and at sample 5 sample 4 alone (+3)."""
    first, second, referee = _about_z([0.0] * 6), _about_z([5.0] * 6), _about_z([1.0, 1.0, 1.0, 4.0, 4.0, np.nan])
    first[:, K.REC_INNOV], second[:, K.REC_INNOV] = 1.0, 2.0
    by_innovations = innovation_choice(first, second, len(first), 2)
    assert referee_choice(first, second, referee[:, K.REC_Q_HAT : K.REC_Q_HAT + 4], 6, by_innovations, None).tolist() == [True, True, True, False, False, True]
    assert referee_choice(first, second, referee[:, K.REC_Q_HAT : K.REC_Q_HAT + 4], 6, by_innovations, 2).tolist() == [True, True, True, True, False, False]
    none = _about_z([np.nan] * 6)
    assert referee_choice(first, second, none[:, K.REC_Q_HAT : K.REC_Q_HAT + 4], 6, by_innovations, 2).tolist() == [False, True, True, True, True, True]


def test_a_referee_that_stopped_early_counts_as_no_estimate():
    """A referee run of 3 samples in a 5-sample episode: NaN-padded, so samples 3-4 fall back to the innovations (the second here)."""
    first, second, referee = _about_z([0.0] * 5), _about_z([5.0] * 5), _about_z([1.0] * 3)
    first[:, K.REC_INNOV], second[:, K.REC_INNOV] = 2.0, 1.0
    by_innovations = innovation_choice(first, second, len(first), 2)
    assert referee_choice(first, second, referee[:, K.REC_Q_HAT : K.REC_Q_HAT + 4], 5, by_innovations, None).tolist() == [True, True, True, False, False]


def test_a_referee_farther_from_both_than_they_are_apart_sides_with_neither():
    """First at 0 deg, second at 5 deg; a referee at 30 deg (25 deg from the nearer, the pair 5 deg
    apart) on samples 0-2 and at 4 deg on 3-4: the innovations (the first from sample 1 on) on
    0-2, the second on 3-4; over 3 samples, sample 3 reads sample 3 alone (+3: the second)."""
    first, second, referee = _about_z([0.0] * 5), _about_z([5.0] * 5), _about_z([30.0, 30.0, 30.0, 4.0, 4.0])
    first[:, K.REC_INNOV], second[:, K.REC_INNOV] = 1.0, 2.0
    by_innovations = innovation_choice(first, second, len(first), 2)
    assert referee_choice(first, second, referee[:, K.REC_Q_HAT : K.REC_Q_HAT + 4], 5, by_innovations, None).tolist() == [False, True, True, False, False]
    assert referee_choice(first, second, referee[:, K.REC_Q_HAT : K.REC_Q_HAT + 4], 5, by_innovations, 3).tolist() == [False, True, True, False, False]
