"""benchmarks/innovation_select.py on hand-made records: the tried choices (``variant_records``) and
how often the choice by innovations believed the better filter (``choice_accuracy``)."""

from __future__ import annotations

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from benchmarks.innovation_select import (  # noqa: E402
    choice_accuracy,
    common_flags,
    flag_left_out_choice,
    innovation_choice,
    magnitude_flags,
    pair_records,
    variant_records,
)
from raukf_gym.filter import kernel as K  # noqa: E402
from raukf_gym.sim.faults import FaultConfig  # noqa: E402


def _pair(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Two filters 5 deg apart throughout (so the choice decides every sample), REC_ERR 1 and 2."""
    first, second = np.zeros((n, K.N_REC)), np.zeros((n, K.N_REC))
    first[:, K.REC_ERR], second[:, K.REC_ERR] = 1.0, 2.0
    first[:, K.REC_Q_HAT + 3] = 1.0
    second[:, K.REC_Q_HAT + 2], second[:, K.REC_Q_HAT + 3] = np.sin(np.radians(5.0) / 2), np.cos(np.radians(5.0) / 2)
    return first, second


def test_left_out_samples_do_not_count_in_either_window():
    """Window 2: sample k reads samples k-2 and k-1. Innovations (first, second): 1, 2 on samples
    0-1; 5, 1 on samples 2-3, where the first filter's chi-square test fires (or the second's
    detector is locked out); 1, 1 after. Mean squares kept: k=1 (1, 4) and k=2 (1, 4) the first;
    k=3 (13, 2.5), k=4 (25, 1), k=5 (13, 1) the second. Samples 2-3 left out: k=3 reads sample 1
    alone (1, 4: the first), k=4 nothing (the second), k=5 sample 4 alone (1, 1, a tie: the first).
    Sample 0 has no innovations before it: the second."""
    first, second = _pair(6)
    first[:, K.REC_INNOV] = [1.0, 1.0, 5.0, 5.0, 1.0, 1.0]
    second[:, K.REC_INNOV] = [2.0, 2.0, 1.0, 1.0, 1.0, 1.0]
    kept = variant_records(first, second, 6, 2, "innovation", False)[:, K.REC_ERR].tolist()
    assert kept == [2.0, 1.0, 1.0, 2.0, 2.0, 2.0]
    first[2:4, K.REC_FAULT] = 1.0
    assert variant_records(first, second, 6, 2, "innovation", False, "chi2")[:, K.REC_ERR].tolist() == [2.0, 1.0, 1.0, 1.0, 2.0, 1.0]
    assert variant_records(first, second, 6, 2, "innovation", False, "lockout")[:, K.REC_ERR].tolist() == kept  # no lockout: as kept
    first[2:4, K.REC_FAULT], second[2:4, K.REC_PF_LOCKED] = 0.0, 1.0
    assert variant_records(first, second, 6, 2, "innovation", False, "lockout")[:, K.REC_ERR].tolist() == [2.0, 1.0, 1.0, 1.0, 2.0, 1.0]


def test_in_a_lockout_the_magnitude_residual_chooses_and_a_dropout_falls_back_to_the_innovations():
    """Innovations favour the first filter throughout (1 against 2). Samples 2-4: the second's
    detector is locked out. Magnitude window 1: at k=2 and k=3 the residuals of sample k-1 are
    (3, 1) and (3, 1): the second; at k=4 sample 3 has no residual (a dropout): the innovations'
    choice, the first. Outside the lockout the residuals do not count."""
    first, second = _pair(6)
    first[:, K.REC_INNOV], second[:, K.REC_INNOV] = 1.0, 2.0
    first[:, K.REC_R], second[:, K.REC_R] = 3.0, 1.0
    first[3, K.REC_R] = np.nan
    second[2:5, K.REC_PF_LOCKED] = 1.0
    out = variant_records(first, second, 6, 2, "innovation", False, "magnitude", 1)[:, K.REC_ERR].tolist()
    assert out == [2.0, 1.0, 2.0, 2.0, 1.0, 1.0]
    assert variant_records(first, second, 6, 2, "innovation", False)[:, K.REC_ERR].tolist() == [2.0, 1.0, 1.0, 1.0, 1.0, 1.0]


def test_choice_accuracy_counts_where_the_believed_filter_had_the_smaller_error_by_hand():
    """Samples k = 0..7 at t = k + 1 s. A magnetometer bias step at 2 s for 1 s and a gyro-bias
    step at 5 s for 1 s, tails of 1 s: windows t in [2, 4) (k = 1, 2) and [5, 7) (k = 4, 5).
    The filters agree at k = 7 only. Window 1, innovations (first, second) 1 and 2 but 5 at
    k = 3, 4: believed the second at k = 0 (no innovations yet), 4 and 5, else the first. Errors
    (first, second): 1 and 2, but 3 at k = 2 and 0.5 for the second at k = 4. Right at k = 1, 3,
    4, 6; wrong at k = 0, 2, 5."""
    first, second = _pair(8)
    second[7, K.REC_Q_HAT : K.REC_Q_HAT + 4] = first[7, K.REC_Q_HAT : K.REC_Q_HAT + 4]
    first[:, K.REC_INNOV], second[:, K.REC_INNOV] = [1.0, 1.0, 1.0, 5.0, 5.0, 1.0, 1.0, 1.0], 2.0
    first[:, K.REC_ERR], second[:, K.REC_ERR] = [1.0, 1.0, 3.0, 1.0, 1.0, 1.0, 1.0, 1.0], [2.0, 2.0, 2.0, 2.0, 0.5, 2.0, 2.0, 2.0]
    faults = (FaultConfig(kind="mag_bias_step", t_start_s=2.0, duration_s=1.0), FaultConfig(kind="gyro_bias_step", t_start_s=5.0, duration_s=1.0, size=60.0))
    believe_first = innovation_choice(first, second, 8, 1)
    assert believe_first.tolist() == [False, True, True, True, False, False, True, True]
    got = choice_accuracy(first, second, 8, believe_first, faults, 1.0, 1.0)
    assert got == {"magnetometer fault": [2, 1], "gyro fault": [2, 1], "no fault": [3, 2]}
    stopped = choice_accuracy(first[:4], second, 8, innovation_choice(first[:4], second, 8, 1), faults, 1.0, 1.0)
    assert stopped["no fault"] == [2, 1]  # the first stopped after k = 3: k = 4.. left out


def test_pair_records_follow_cross_checked_records_where_a_filter_stopped():
    """The rule of raukf_gym.evaluation.cross_checked_records with a given choice: agreement or a
    believed first with an estimate take the first's row; a first that stopped early gives the
    second's rows, a second that stopped early its NaN rows (lost), as there."""
    from raukf_gym.evaluation import cross_checked_records

    first, second = _pair(6)
    believe_first = np.array([True, False, True, False, True, False])
    assert pair_records(first, second, 6, believe_first)[:, K.REC_ERR].tolist() == [1.0, 2.0, 1.0, 2.0, 1.0, 2.0]
    assert pair_records(first[:3], second, 6, np.ones(6, bool))[:, K.REC_ERR].tolist() == [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]
    out = pair_records(first, second[:3], 6, np.zeros(6, bool))[:, K.REC_ERR]
    assert out[:3].tolist() == [2.0] * 3 and np.isnan(out[3:]).all()
    np.testing.assert_array_equal(out, cross_checked_records(first, second[:3], 0.2, 6)[0][:, K.REC_ERR])


def test_a_margin_believes_the_first_only_on_a_clear_lead():
    """Window 1: sample k reads sample k-1's innovations. First filter: 1.0, 0.99, 0.5, 1.0, 1.0;
    second: 1.0 throughout, so k = 1..4 read mean squares 1.0, 0.9801, 0.25, 1.0 against 1.0.
    Without a margin the first is believed from k=1 on (at most the second's, ties included). With
    a margin of 0.1 (below 0.9 x the second's) only at k=3; the ties (k=1, k=4) and the 2 % lead
    (k=2) go to the second. Sample 0 has no innovations before it: the second."""
    first, second = _pair(5)
    first[:, K.REC_INNOV] = [1.0, 0.99, 0.5, 1.0, 1.0]
    second[:, K.REC_INNOV] = 1.0
    assert variant_records(first, second, 5, 1, "innovation", False)[:, K.REC_ERR].tolist() == [2.0, 1.0, 1.0, 1.0, 1.0]
    assert variant_records(first, second, 5, 1, "innovation", False, margin=0.1)[:, K.REC_ERR].tolist() == [2.0, 2.0, 2.0, 1.0, 2.0]


def test_a_magnitude_flag_starts_a_window_back_and_ends_when_the_mean_is_back():
    """4-sample means, on at 8 / 2 = 4, off at 4 / 2 = 2. r = 10 on samples 50-59, else 0 (sample
    70 missing). Means: k=50 2.5, k=51 5 (detected; start 51 - 4 = 47), 10 on 53-59, then 7.5, 5,
    2.5 (still on) and 0 at k=63 (the end). At most 10 samples: it ends at 57, and a second flag is
    detected at 58 (mean 10; start 54) and ends at 63. From sample 60 on only: detected at 60
    (mean 7.5), start 56."""
    r = np.zeros(100)
    r[50:60] = 10.0
    r[70] = np.nan
    assert magnitude_flags(r, 4, 8.0, 4.0, 0, 1000) == [(47, 51, 63)]
    assert magnitude_flags(r, 4, 8.0, 4.0, 0, 10) == [(47, 51, 57), (54, 58, 63)]
    assert magnitude_flags(r, 4, 8.0, 4.0, 60, 1000) == [(56, 60, 63)]
    assert magnitude_flags(np.zeros(100), 4, 8.0, 4.0, 0, 1000) == []


def test_a_flag_is_left_out_of_both_windows_from_its_detection_on():
    """Window 2. Innovations (first, second): (1, 2) on samples 0-2, (5, 1) on 3-5, (1, 1) after.
    Plain choice: the first on k=1-3, then the second (k=4: 13 against 2.5). The flag covers
    samples 3-5 and is detected at 5: k=5 and k=6 have no sample left and take the plain choice;
    k=7 reads sample 6 alone (1, 1: a tie, the first). Before its detection the flag is not known:
    k=4 reads samples 2-3 (the second), not sample 2 alone (which would be the first)."""
    first, second = _pair(8)
    first[:, K.REC_INNOV] = [1.0, 1.0, 1.0, 5.0, 5.0, 5.0, 1.0, 1.0]
    second[:, K.REC_INNOV] = [2.0, 2.0, 2.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    plain = innovation_choice(first, second, 8, 2).tolist()
    assert plain == [False, True, True, True, False, False, False, False]
    assert flag_left_out_choice(first, second, 8, 2, [(3, 5, 6)]).tolist() == [False, True, True, True, False, False, False, True]
    assert flag_left_out_choice(first, second, 8, 2, []).tolist() == plain


def test_both_filters_flags_cover_their_overlaps_known_once_both_were_detected():
    """(10-29, detected 14) and (5-44, detected 40) overlap on 10-29, known at 40, after its end;
    (50-59) and (55-57, detected 56) on 55-57; (70-79) and (5-44) not at all."""
    fa = [(10, 14, 30), (50, 54, 60)]
    fb = [(5, 40, 45), (55, 56, 58), (70, 74, 80)]
    assert common_flags(fa, fb) == [(10, 40, 30), (55, 56, 58)]
    assert common_flags(fa, []) == [] and common_flags(fa, fa) == fa


def test_a_flag_known_only_after_its_end_changes_no_choice_before_it():
    """The records of the test above, a flag on samples 3-4 detected at 7: every choice before 7
    is the plain one (k=4 would read sample 2 alone, the first, were the flag known then), and k=7
    reads samples 5-6, which the flag does not cover."""
    first, second = _pair(8)
    first[:, K.REC_INNOV] = [1.0, 1.0, 1.0, 5.0, 5.0, 5.0, 1.0, 1.0]
    second[:, K.REC_INNOV] = [2.0, 2.0, 2.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    plain = innovation_choice(first, second, 8, 2).tolist()
    assert flag_left_out_choice(first, second, 8, 2, [(3, 7, 5)]).tolist() == plain
