"""benchmarks/dead_reckoning_select.py on hand-made rates and records: the dead reckoning, its spans and the choice it makes."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from benchmarks.dead_reckoning_select import (  # noqa: E402
    dead_reckoned,
    dead_reckoning_referee,
    disagreement_spans,
    drift_latched,
    flag_spans,
    magnetometer_jumps,
    predicted_residual_nT,
    spans_after_jumps,
    spans_before_detections,
)
from benchmarks.innovation_select import innovation_choice  # noqa: E402
from benchmarks.referee_select import referee_choice  # noqa: E402
from raukf_gym.evaluation import attitude_difference_deg  # noqa: E402
from raukf_gym.filter import kernel as K  # noqa: E402
from raukf_gym.quaternion import rotate  # noqa: E402


def _about_z(angles_deg) -> np.ndarray:
    """Unit quaternions (scalar last) of rotations about z by ``angles_deg``."""
    half = np.radians(np.asarray(angles_deg, float)) / 2
    q = np.zeros((len(half), 4))
    q[:, 2], q[:, 3] = np.sin(half), np.cos(half)
    return q


def _records(angles_deg, beta_z_rad_s: float = 0.0) -> np.ndarray:
    rec = np.zeros((len(angles_deg), K.N_REC))
    rec[:, K.REC_Q_HAT : K.REC_Q_HAT + 4] = _about_z(angles_deg)
    rec[:, K.REC_GB_HAT + 2] = beta_z_rad_s
    return rec


def test_the_dead_reckoning_turns_by_the_rate_less_the_bias_from_the_anchor_on():
    """Rows 2..9 from an anchor at row 2 (10 deg about z): a measured rate of 0.011 rad/s about z
    with a bias estimate of 0.001 rad/s turns 0.01 rad (0.573 deg) per 1-s sample, so row j is at
    10 + 0.573 (j - 2) deg; rows outside the span are left as they were."""
    gyro = np.zeros((10, 3))
    gyro[:, 2] = 0.011
    out = np.full((10, 4), -7.0)
    dead_reckoned(_about_z([10.0])[0], np.array([0.0, 0.0, 0.001]), gyro, 2, 10, 1.0, out)
    expected = 10.0 + np.degrees(0.01) * np.arange(8)
    assert attitude_difference_deg(out[2:], _about_z(expected)) == pytest.approx(np.zeros(8), abs=1e-9)
    assert np.all(out[:2] == -7.0)


def test_disagreement_spans_start_on_an_agreeing_sample_and_end_at_the_run_or_the_longest():
    """Runs 0 (at the start: no anchor), 2-3 and 5-8; with longest 3 the last is cut at 4 + 3 = 7."""
    disagree = np.array([True, False, True, True, False, True, True, True, True, False])
    assert disagreement_spans(disagree, 3) == [(1, 2, 4), (4, 5, 7)]
    assert disagreement_spans(disagree, 100) == [(1, 2, 4), (4, 5, 9)]
    assert disagreement_spans(np.zeros(5, bool), 3) == []


def test_flag_spans_run_from_detection_anchored_before_the_start():
    assert flag_spans([(0, 3, 4), (5, 8, 12)]) == [(4, 8, 12)]


def test_a_detection_cuts_a_span_from_its_sample_on_and_one_shortly_before_drops_it():
    """Spans (10, 11, 30) and (50, 51, 90), detections at 20 and 45, 10 samples before counted:
    the first is cut at 20; the second's anchor is 50, and 45 >= 50 - 10 comes before its first
    sample, so it is dropped; with 2 samples before, 45 is too early and the second stays whole."""
    spans, detected = [(10, 11, 30), (50, 51, 90)], np.array([20, 45])
    assert spans_before_detections(spans, detected, 10) == [(10, 11, 20)]
    assert spans_before_detections(spans, detected, 2) == [(10, 11, 20), (50, 51, 90)]
    assert spans_before_detections(spans, np.array([], int), 10) == spans


def test_a_magnetometer_jump_is_a_step_far_beyond_the_recent_steps_and_a_ramp_is_none():
    """Innovations alternating +-1 nT on x (steps of 2 nT, mean square 4); a step of 20 nT at sample
    10 (10 x the RMS) is a jump at 6 sigma, not at 12; a ramp of 3 nT per sample from sample 30 is a
    step of 3-5 nT (below 6 x 2 = 12): no jump; a NaN sample makes no step on either side."""
    e = np.zeros((40, 3))
    e[:, 0] = np.where(np.arange(40) % 2 == 0, 1.0, -1.0)
    e[10:30, 0] += 20.0
    e[30:, 0] = e[30:, 0] + 20.0 + 3.0 * np.arange(10)
    assert magnetometer_jumps(e, 8, 6.0).tolist() == [10]
    assert magnetometer_jumps(e, 8, 12.0).tolist() == []
    e[10] = np.nan
    assert magnetometer_jumps(e, 8, 6.0).tolist() == []


def test_a_span_opens_from_its_first_jump_and_without_one_is_dropped():
    """Spans (10, 11, 30) and (50, 51, 90), 5 samples before counted: a jump at 7 opens the first
    from its first sample (7 >= 10 - 5), one at 60 the second from 60; a jump at 3 is too early."""
    spans = [(10, 11, 30), (50, 51, 90)]
    assert spans_after_jumps(spans, np.array([7, 60]), 5) == [(10, 11, 30), (50, 60, 90)]
    assert spans_after_jumps(spans, np.array([3]), 5) == []
    assert spans_after_jumps(spans, np.array([], int), 5) == []


def test_the_referee_is_the_dead_reckoning_inside_its_spans_and_nan_elsewhere_or_without_an_anchor():
    """An anchor at row 1 (2 deg, bias estimate 0.001 rad/s) and a measured rate of 0.001 rad/s: the
    referee stays at 2 deg on rows 2-3; row 5's span has an anchor without an estimate (NaN) and
    gives none."""
    rec = _records([0.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0], beta_z_rad_s=0.001)
    rec[5, K.REC_Q_HAT :] = np.nan
    gyro = np.zeros((8, 3))
    gyro[:, 2] = 0.001
    referee = dead_reckoning_referee(rec, gyro, [(1, 2, 4), (5, 6, 8)], 8, 1.0)
    assert attitude_difference_deg(referee[2:4], _about_z([2.0, 2.0])) == pytest.approx([0.0, 0.0], abs=1e-9)
    assert np.isnan(referee[[0, 1, 4, 5, 6, 7]]).all()


def test_a_filter_that_follows_a_faulty_magnetometer_loses_to_the_one_the_gyro_agrees_with():
    """Both filters at 0 deg until row 3; then the second drifts 1 deg per sample (a faulty
    magnetometer pulls it), the first stays, the gyro reads no rotation. The second has the smaller
    innovations (it fits the faulty samples), so the innovations believe it; the dead reckoning
    from row 3 stays at 0 deg and believes the first on every disagreeing sample."""
    first = _records([0.0] * 8)
    second = _records([0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0])
    first[:, K.REC_INNOV], second[:, K.REC_INNOV] = 2.0, 1.0
    by_innovations = innovation_choice(first, second, 8, 2)
    spans = disagreement_spans(attitude_difference_deg(first[:, K.REC_Q_HAT : K.REC_Q_HAT + 4], second[:, K.REC_Q_HAT : K.REC_Q_HAT + 4]) > 0.2, 100)
    assert spans == [(3, 4, 8)]
    referee = dead_reckoning_referee(first, np.zeros((8, 3)), spans, 8, 1.0)
    choice = referee_choice(first, second, referee, 8, by_innovations, None)
    assert not by_innovations[4:].any()
    assert choice[4:].all()


def test_a_referee_must_be_within_sides_within_x_their_distance_of_one():
    """First at 0 deg, second at 4 deg; the referee at 1.5 deg (1.5 from the nearer, 0.375 x their
    4 deg apart): it sides with the first at 1 and 0.5, not at 0.25 (then the innovations: the second)."""
    first, second, referee = _records([0.0] * 3), _records([4.0] * 3), _about_z([1.5] * 3)
    first[:, K.REC_INNOV], second[:, K.REC_INNOV] = 2.0, 1.0
    by_innovations = innovation_choice(first, second, 3, 2)
    assert not by_innovations.any()
    assert referee_choice(first, second, referee, 3, by_innovations, None, 1.0).all()
    assert referee_choice(first, second, referee, 3, by_innovations, None, 0.5).all()
    assert not referee_choice(first, second, referee, 3, by_innovations, None, 0.25).any()


def test_the_predicted_measurement_is_the_kernels_model():
    """``A(q) b_ref + b_m`` against ``raukf_gym.quaternion.rotate`` on random attitudes: a measurement
    made from it has no residual, one 30 nT off along z has 30."""
    rng = np.random.default_rng(3)
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    b_ref, bm = rng.normal(size=(5, 3)) * 30000.0, np.array([100.0, -50.0, 20.0])
    y = np.empty((5, 3))
    for i in range(5):
        rotate(q[i], b_ref[i], y[i])
    y += bm
    assert predicted_residual_nT(q, b_ref, bm, y) == pytest.approx(np.zeros(5), abs=1e-6)
    assert predicted_residual_nT(q, b_ref, bm, y + [0.0, 0.0, 30.0]) == pytest.approx(np.full(5, 30.0))


def test_the_drift_latch_drops_the_referee_once_its_residual_grows_beyond_the_level():
    """A span (0, 1, 10), the referee at identity, the field 40000 nT along x; the measurement leaves the
    prediction by 10 nT per row from row 1 on (a gyro fault's drift): over the first 2 rows its mean is
    5 nT, the floor 10 nT, so the level is 3 x 10 = 30 nT and row 5 (40 nT) is the first beyond: NaN from
    there. A measurement 500 nT off from the span's start (a magnetometer fault) sets the level at 1500 nT
    and keeps the referee; a row without a measurement decides nothing."""
    n = 10
    referee = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    rec = _records([0.0] * n)
    b_ref = np.tile([40000.0, 0.0, 0.0], (n, 1))
    growing = b_ref + np.outer(10.0 * (np.arange(n) - 1).clip(0), [0.0, 1.0, 0.0])
    floor = np.full(n, 10.0)
    out = drift_latched(referee, rec, [(0, 1, 10)], growing, b_ref, floor, 2, 3.0)
    assert np.isfinite(out[:5]).all() and np.isnan(out[5:]).all()
    faulty = b_ref + [0.0, 500.0, 0.0]
    faulty[3] = np.nan
    assert np.array_equal(drift_latched(referee, rec, [(0, 1, 10)], faulty, b_ref, floor, 2, 3.0), referee)


def test_a_fresh_base_seed_out_of_range_is_one_line_exit_2_and_nothing_written(tmp_path):
    import subprocess

    out = tmp_path / "fresh.md"
    script = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "dead_reckoning_select.py")
    r = subprocess.run([sys.executable, script, "--fresh-base-seed", "-5", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"error: --fresh-base-seed -5: 0 to {2**31 - 1 - 1000 * 20 - 32}"]
    assert not out.exists()
