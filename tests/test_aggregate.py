"""Across-seed statistics (rliable's estimators) against hand computations and slow reference implementations."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
import scipy.stats

from raukf_gym import aggregate
from raukf_gym.aggregate import (
    aggregate_table,
    bootstrap_distribution,
    iqm,
    mean,
    plot_probability_of_improvement,
    probability_of_improvement,
    probability_of_improvement_ci,
    stratified_bootstrap_ci,
)


def rliable_probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """rliable 1.2's ``metrics.probability_of_improvement`` verbatim (higher is better): the reference."""
    num_tasks = scores_x.shape[1]
    task_improvement_probabilities = []
    num_runs_x, num_runs_y = scores_x.shape[0], scores_y.shape[0]
    for task in range(num_tasks):
        if np.array_equal(scores_x[:, task], scores_y[:, task]):
            task_improvement_prob = 0.5
        else:
            task_improvement_prob, _ = scipy.stats.mannwhitneyu(scores_x[:, task], scores_y[:, task], alternative="greater")
            task_improvement_prob /= num_runs_x * num_runs_y
        task_improvement_probabilities.append(task_improvement_prob)
    return float(np.mean(task_improvement_probabilities))


# ------------------------------------------------------------------------------------------------------ IQM
def test_iqm_of_eight_values_is_the_mean_of_the_middle_four():
    scores = np.array([[10.0, 1.0], [3.0, 100.0], [2.0, 4.0], [7.0, 5.0]])  # sorted: 1 2 3 4 5 7 10 100
    assert iqm(scores) == pytest.approx((3.0 + 4.0 + 5.0 + 7.0) / 4)  # int(0.25 * 8) = 2 cut at each end


def test_iqm_of_ten_values_cuts_two_at_each_end_without_fractional_weights():
    values = np.arange(10.0) ** 2  # int(0.25 * 10) = 2: the middle 6 of 0 1 4 9 16 25 36 49 64 81
    assert iqm(values.reshape(5, 2)) == pytest.approx((4 + 9 + 16 + 25 + 36 + 49) / 6)


def test_iqm_of_three_values_is_their_mean_as_scipy_cuts_nothing():
    scores = np.array([[1.0, 2.0, 30.0]])
    assert scipy.stats.trim_mean(scores.ravel(), 0.25) == pytest.approx(11.0)  # what scipy does: int(0.75) = 0 cut
    assert iqm(scores) == pytest.approx(11.0)


def test_iqm_matches_rliable_definition_on_random_matrix():
    scores = np.random.default_rng(3).gamma(2.0, size=(7, 13))
    assert iqm(scores) == scipy.stats.trim_mean(scores, proportiontocut=0.25, axis=None)


def test_mean_is_mean_of_task_means():
    scores = np.array([[1.0, 10.0], [3.0, 20.0]])
    assert mean(scores) == pytest.approx((2.0 + 15.0) / 2)


@pytest.mark.parametrize("bad", [np.arange(4.0), np.zeros((0, 3)), np.array([[1.0, np.nan]]), np.array([[np.inf]])])
def test_non_matrix_or_non_finite_scores_are_rejected(bad):
    with pytest.raises(ValueError):
        iqm(bad)


# ---------------------------------------------------------------------------------- probability of improvement
def test_probability_of_improvement_hand_case_lower_is_better():
    # pairs (1, 2): X better; (3, 2): Y better -> 1/2
    assert probability_of_improvement(np.array([[1.0], [3.0]]), np.array([[2.0]])) == pytest.approx(0.5)
    # pairs (1, 2), (1, 4): X better twice; (3, 2): Y better; (3, 4): X better -> 3/4
    assert probability_of_improvement(np.array([[1.0], [3.0]]), np.array([[2.0], [4.0]])) == pytest.approx(0.75)


def test_probability_of_improvement_direction_flips_with_lower_is_better():
    x, y = np.array([[1.0], [1.5]]), np.array([[2.0], [4.0]])
    assert probability_of_improvement(x, y, lower_is_better=True) == pytest.approx(1.0)
    assert probability_of_improvement(x, y, lower_is_better=False) == pytest.approx(0.0)


def test_probability_of_improvement_ties_count_half_and_tasks_are_averaged():
    x = np.array([[1.0, 5.0], [2.0, 5.0]])
    y = np.array([[2.0, 5.0]])
    # task 0: (1 vs 2) win 1, (2 vs 2) tie 1/2 -> 3/4; task 1: all ties -> 1/2; mean over tasks -> 5/8
    assert probability_of_improvement(x, y) == pytest.approx(0.625)


def test_probability_of_improvement_is_complementary_and_half_for_identical_samples():
    rng = np.random.default_rng(5)
    x, y = rng.integers(0, 4, size=(4, 6)).astype(float), rng.integers(0, 4, size=(3, 6)).astype(float)  # many ties
    assert probability_of_improvement(x, y) + probability_of_improvement(y, x) == pytest.approx(1.0)
    assert probability_of_improvement(x, x) == pytest.approx(0.5)


def test_probability_of_improvement_matches_rliable_mann_whitney_reference():
    rng = np.random.default_rng(11)
    x = rng.integers(0, 5, size=(5, 9)).astype(float)  # integer scores: ties in most tasks
    y = rng.integers(1, 6, size=(4, 9)).astype(float)
    y[:, 0] = x[:4, 0]
    # rliable computes P(X > Y): our lower_is_better=False; lower-is-better is rliable on the negated scores
    assert probability_of_improvement(x, y, lower_is_better=False) == pytest.approx(rliable_probability_of_improvement(x, y), abs=1e-12)
    assert probability_of_improvement(x, y, lower_is_better=True) == pytest.approx(rliable_probability_of_improvement(-x, -y), abs=1e-12)


def test_probability_of_improvement_needs_the_same_tasks():
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement(np.zeros((2, 3)), np.zeros((2, 4)))


# ---------------------------------------------------------------------------------------- bootstrap CI
def test_ci_contains_point_estimate_and_is_deterministic_for_a_seed():
    scores = np.random.default_rng(0).gamma(3.0, size=(5, 20))
    point, lo, hi = stratified_bootstrap_ci(scores, iqm, reps=2000, seed=7)
    assert point == pytest.approx(iqm(scores))
    assert lo < point < hi
    assert stratified_bootstrap_ci(scores, iqm, reps=2000, seed=7) == (point, lo, hi)
    assert stratified_bootstrap_ci(scores, iqm, reps=2000, seed=8) != (point, lo, hi)


def test_ci_collapses_to_point_estimate_with_one_run():
    scores = np.array([[0.3, 1.2, 0.7, 2.5, 0.1]])
    for statistic in (iqm, mean):
        point, lo, hi = stratified_bootstrap_ci(scores, statistic, reps=500)
        assert lo == point == hi


def test_ci_is_degenerate_when_all_runs_agree_within_each_task():
    scores = np.tile(np.array([0.5, 1.5, 3.0, 0.25]), (6, 1))  # identical rows: every resample equals the data
    for statistic in (iqm, mean, np.median):
        point, lo, hi = stratified_bootstrap_ci(scores, statistic, reps=300)
        assert lo == pytest.approx(point, abs=1e-12) and hi == pytest.approx(point, abs=1e-12)


def test_resampling_is_stratified_runs_stay_in_their_task():
    # task j holds only values 100 j + run: a resample mixing tasks would leave that set
    scores = 100.0 * np.arange(4)[None, :] + np.arange(3)[:, None]

    def runs_from_own_task(m: np.ndarray) -> float:
        return float(all(np.isin(m[:, j], scores[:, j]).all() for j in range(m.shape[1])))

    assert bootstrap_distribution(scores, runs_from_own_task, reps=200).min() == 1.0


def test_bootstrap_matches_slow_loop_reference_with_the_same_draws():
    scores = np.random.default_rng(1).normal(size=(4, 3))
    reps, seed = 300, 4
    # the documented draw: one rng.integers(0, n_runs, size=(reps, n_runs, n_tasks)) call
    run_index = np.random.default_rng(seed).integers(0, 4, size=(reps, 4, 3))
    reference = np.empty(reps)
    for r in range(reps):
        resample = np.empty_like(scores)
        for j in range(3):
            for i in range(4):
                resample[i, j] = scores[run_index[r, i, j], j]
        reference[r] = scipy.stats.trim_mean(resample.ravel(), 0.25)
    np.testing.assert_allclose(bootstrap_distribution(scores, iqm, reps=reps, seed=seed), reference, rtol=0, atol=1e-12)
    # a plain callable (loop path) and the vectorised path agree
    np.testing.assert_allclose(bootstrap_distribution(scores, lambda m: iqm(m), reps=reps, seed=seed), reference, atol=1e-12)
    point, lo, hi = stratified_bootstrap_ci(scores, iqm, reps=reps, level=0.9, seed=seed)
    assert (lo, hi) == pytest.approx(tuple(np.percentile(reference, [5.0, 95.0])))


def test_bootstrap_of_one_task_mean_has_normal_theory_centre_and_width():
    n = 40
    draws = np.random.default_rng(2).normal(size=(n, 1))
    distribution = bootstrap_distribution(draws, mean, reps=4000, seed=0)
    sd = draws.std()  # the bootstrap's population is the sample itself: ddof=0
    assert distribution.mean() == pytest.approx(draws.mean(), abs=0.1 * sd / np.sqrt(n))
    point, lo, hi = stratified_bootstrap_ci(draws, mean, reps=4000, seed=0)
    assert (hi - lo) == pytest.approx(2 * 1.96 * sd / np.sqrt(n), rel=0.25)


def test_ci_of_mean_of_ten_standard_normal_runs_contains_zero():
    draws = np.random.default_rng(12345).normal(size=(10, 1))
    _, lo, hi = stratified_bootstrap_ci(draws, mean, reps=2000, seed=0)
    assert lo < 0.0 < hi


def test_coverage_of_95_percent_ci_on_synthetic_normal_data_is_reasonable():
    rng = np.random.default_rng(99)
    trials = 200
    covered = sum(lo < 0.0 < hi for _, lo, hi in (stratified_bootstrap_ci(rng.normal(size=(10, 3)), mean, reps=1000, seed=t) for t in range(trials)))
    # the percentile bootstrap under-covers a little at 10 runs (about 0.91-0.93); far off means a wrong resampling
    assert 0.85 <= covered / trials <= 0.99


def test_2000_reps_on_5_by_80_is_fast():
    scores = np.random.default_rng(0).gamma(2.0, size=(5, 80))
    start = time.perf_counter()
    stratified_bootstrap_ci(scores, iqm, reps=2000)
    stratified_bootstrap_ci(scores, mean, reps=2000)
    assert time.perf_counter() - start < 1.0


@pytest.mark.parametrize("kwargs", [dict(reps=0), dict(reps=2.5), dict(level=1.0), dict(level=0.0)])
def test_bad_bootstrap_arguments_are_rejected(kwargs):
    with pytest.raises(ValueError):
        stratified_bootstrap_ci(np.ones((3, 2)), mean, **kwargs)


# ---------------------------------------------------------------------------- probability of improvement CI
def test_probability_of_improvement_ci_brackets_point_and_is_deterministic():
    rng = np.random.default_rng(8)
    x, y = rng.normal(0.0, 1.0, size=(5, 10)), rng.normal(0.5, 1.0, size=(6, 10))  # X lower: better
    point, lo, hi = probability_of_improvement_ci(x, y, reps=1000, seed=3)
    assert point == pytest.approx(probability_of_improvement(x, y))
    assert point > 0.5 and lo <= point <= hi
    assert probability_of_improvement_ci(x, y, reps=1000, seed=3) == (point, lo, hi)
    flipped = probability_of_improvement_ci(x, y, reps=1000, seed=3, lower_is_better=False)
    assert flipped[0] == pytest.approx(1.0 - point)


def test_probability_of_improvement_ci_matches_loop_reference_with_the_same_draws():
    rng = np.random.default_rng(21)
    x, y = rng.integers(0, 4, size=(3, 2)).astype(float), rng.integers(0, 4, size=(2, 2)).astype(float)
    reps, seed = 200, 6
    draws = np.random.default_rng(seed)
    x_index, y_index = draws.integers(0, 3, size=(reps, 3, 2)), draws.integers(0, 2, size=(reps, 2, 2))  # x first, then y
    reference = np.empty(reps)
    for r in range(reps):
        xr = np.array([[x[x_index[r, i, j], j] for j in range(2)] for i in range(3)])
        yr = np.array([[y[y_index[r, i, j], j] for j in range(2)] for i in range(2)])
        reference[r] = rliable_probability_of_improvement(-xr, -yr)  # lower is better
    _, lo, hi = probability_of_improvement_ci(x, y, reps=reps, seed=seed)
    assert (lo, hi) == pytest.approx(tuple(np.percentile(reference, [2.5, 97.5])))


def test_probability_of_improvement_ci_chunks_give_the_same_result(monkeypatch):
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=(4, 5)), rng.normal(size=(3, 5))
    whole = probability_of_improvement_ci(x, y, reps=100, seed=1)
    monkeypatch.setattr(aggregate, "_MAX_PAIRWISE_ELEMENTS", 4 * 3 * 5 * 7)  # chunks of 7 reps
    assert probability_of_improvement_ci(x, y, reps=100, seed=1) == whole


def test_probability_of_improvement_ci_collapses_with_one_run_each():
    point, lo, hi = probability_of_improvement_ci(np.array([[1.0, 3.0]]), np.array([[2.0, 2.0]]), reps=100)
    assert lo == point == hi == pytest.approx(0.5)


# ------------------------------------------------------------------------------------------------ reporting
def test_aggregate_table_rows_and_independence_of_other_policies():
    rng = np.random.default_rng(0)
    a, b = rng.gamma(2.0, size=(5, 8)), rng.gamma(3.0, size=(1, 8))
    table = aggregate_table({"a": a, "b": b}, reps=500, seed=2)
    assert list(table) == ["a", "b"]
    row = table["a"]
    assert set(row) == {"n_runs", "n_tasks", "iqm", "iqm_ci", "mean", "mean_ci"}
    assert (row["n_runs"], row["n_tasks"]) == (5, 8)
    assert row["iqm"] == pytest.approx(iqm(a)) and row["mean"] == pytest.approx(mean(a))
    assert row["iqm_ci"] == list(stratified_bootstrap_ci(a, iqm, reps=500, seed=2)[1:])
    assert row["mean_ci"][0] <= row["mean"] <= row["mean_ci"][1]
    assert table["b"]["iqm_ci"] == [table["b"]["iqm"]] * 2  # one run: collapsed
    assert aggregate_table({"a": a}, reps=500, seed=2)["a"] == row
    assert all(isinstance(v, float) for v in [row["iqm"], row["mean"], *row["iqm_ci"], *row["mean_ci"]])


def test_plot_probability_of_improvement_writes_file_atomically(tmp_path):
    path = str(tmp_path / "poi.png")
    pairs = [("RAUKF+RL", "RAUKF", 0.7, 0.55, 0.85), ("RAUKF+RL", "UKF", 0.95, 0.9, 1.0), ("A", "B", 0.5, 0.52, 0.6)]
    assert plot_probability_of_improvement(pairs, path) == path
    with open(path, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    assert os.listdir(tmp_path) == ["poi.png"]  # no temporary file left behind


def test_plot_probability_of_improvement_rejects_empty_pairs(tmp_path):
    with pytest.raises(ValueError):
        plot_probability_of_improvement([], str(tmp_path / "poi.png"))


def test_plot_probability_of_improvement_makes_room_for_long_labels(tmp_path):
    """Labels as long as a campaign's ("learned:RUN@best,fallback_nis=R vs learned:...") fit the
    figure: the constrained layout is applied, not dropped with a warning."""
    import warnings

    name = "learned:ppo_q_cost_2@best,fallback_nis=100"
    pairs = [(name, "learned:ppo_q_cost_2@best,fallback_nis=30", 0.5, 0.4, 0.6)] * 16
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plot_probability_of_improvement(pairs, str(tmp_path / "poi.png"))
