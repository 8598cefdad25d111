"""Across-training-seed statistics of Agarwal et al. (NeurIPS 2021), "Deep RL at the edge of the statistical precipice".

numpy/scipy re-implementations of the estimators of Google's ``rliable`` library (rliable 1.2 cannot be
imported here: its dependency ``arch`` fails with pandas 3). What each function mirrors in rliable:

* :func:`iqm`: ``metrics.aggregate_iqm``.
* :func:`mean`: ``metrics.aggregate_mean``.
* :func:`bootstrap_distribution`: the resamples of ``library.StratifiedBootstrap(scores, task_bootstrap=False)``.
* :func:`stratified_bootstrap_ci`: ``library.get_interval_estimates({key: scores}, func, method="percentile")``.
* :func:`probability_of_improvement`: ``metrics.probability_of_improvement``, with a choice of direction.
* :func:`probability_of_improvement_ci`: ``library.get_interval_estimates({key: [x, y]}, func, method="percentile")``,
  i.e. ``library.StratifiedIndependentBootstrap(x, y)``.
* :func:`aggregate_table` and :func:`plot_probability_of_improvement` are this project's reporting helpers.

Conventions
-----------
* A score matrix has shape ``(n_runs, n_tasks)``: ``scores[i, j]`` is the score of training run (seed) ``i``
  on task ``j`` (in this project: attitude RMSE in degrees on one evaluation scenario). Entries must be finite;
  map a diverged run to a finite cap before calling.
* **Direction.** :func:`iqm`, :func:`mean` and their CIs are plain location statistics in the scores' unit
  (degrees), direction-free: in this project a *smaller* IQM is better. :func:`probability_of_improvement`
  takes ``lower_is_better`` (default ``True``, the project's convention); rliable's own function is the
  ``lower_is_better=False`` case (it computes P(X > Y)).
* **What the CIs measure.** The bootstrap resamples *training runs within each task* (rliable's default,
  ``task_bootstrap=False``); the set of tasks is held fixed. So a CI is the uncertainty of the aggregate if the
  experiment were repeated with new training seeds on the same tasks: training-seed variability only, not the
  spread over tasks or the evaluation noise inside a task's score. With one run (``n_runs == 1``) every
  resample equals the data and the CI collapses to the point estimate: that is "no seed information", not
  "no uncertainty".
* CIs are percentile intervals, like arch's ``conf_int(method="percentile")`` which rliable calls:
  ``np.percentile`` (linear interpolation) of the bootstrap distribution at ``100 (1 - level) / 2`` and
  ``100 (1 + level) / 2``.
* Randomness comes from ``numpy.random.default_rng(seed)``, so results are deterministic for a seed (rliable
  draws from the global ``np.random`` state instead, so the draws, not the method, differ from rliable's).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np
import scipy.stats

#: fraction cut from each end for the interquartile mean (rliable: ``proportiontocut=0.25``)
IQM_PROPORTION_TO_CUT = 0.25
#: cap on the elements of the (reps, m, n, n_tasks) pairwise comparison built at once by the PoI bootstrap
_MAX_PAIRWISE_ELEMENTS = 1 << 23


def _score_matrix(scores: np.ndarray, name: str = "scores") -> np.ndarray:
    """``scores`` as a C-contiguous float64 (n_runs, n_tasks) matrix; raises ValueError when it is not one."""
    a = np.ascontiguousarray(scores, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"{name} must be a (n_runs, n_tasks) matrix, got shape {a.shape} (use reshape(-1, 1) for one task)")
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name} needs at least one run and one task, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} has non-finite entries; map diverged runs to a finite value first")
    return a


def _check_bootstrap_args(reps: int, level: float) -> None:
    if int(reps) != reps or reps < 1:
        raise ValueError(f"reps must be a positive integer, got {reps!r}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")


def _percentile_interval(distribution: np.ndarray, level: float) -> tuple[float, float]:
    """Percentile CI of a 1-D bootstrap distribution, as arch's ``conf_int(method="percentile", size=level)``."""
    tail = 100.0 * (1.0 - level) / 2.0
    lo, hi = np.percentile(distribution, [tail, 100.0 - tail])
    return float(lo), float(hi)


# ----------------------------------------------------------------------------------------------- statistics
def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of all entries of ``scores``, as rliable's ``metrics.aggregate_iqm``.

    ``scipy.stats.trim_mean(scores.ravel(), 0.25)``: the ``int(0.25 * N)`` smallest and largest of the
    ``N = n_runs * n_tasks`` entries are dropped and the rest averaged (no fractional weights: with 8 entries
    it is the mean of the middle 4, with fewer than 4 entries nothing is cut and it is the plain mean).

    Args:
        scores: (n_runs, n_tasks) matrix, in the scores' unit (degrees of attitude RMSE here; lower is better).

    Returns:
        The IQM, in the scores' unit.
    """
    return float(scipy.stats.trim_mean(_score_matrix(scores).ravel(), proportiontocut=IQM_PROPORTION_TO_CUT))


def mean(scores: np.ndarray) -> float:
    """Mean over tasks of the per-task mean over runs, as rliable's ``metrics.aggregate_mean``.

    With a full matrix this is the mean of all entries (up to rounding).

    Args:
        scores: (n_runs, n_tasks) matrix, in the scores' unit.

    Returns:
        The mean, in the scores' unit.
    """
    return float(_score_matrix(scores).mean(axis=0).mean())


def _iqm_batch(resamples: np.ndarray) -> np.ndarray:
    """:func:`iqm` of each (n_runs, n_tasks) slice of a (reps, n_runs, n_tasks) array -> (reps,)."""
    return scipy.stats.trim_mean(resamples.reshape(resamples.shape[0], -1), proportiontocut=IQM_PROPORTION_TO_CUT, axis=1)


def _mean_batch(resamples: np.ndarray) -> np.ndarray:
    """:func:`mean` of each (n_runs, n_tasks) slice of a (reps, n_runs, n_tasks) array -> (reps,)."""
    return resamples.mean(axis=1).mean(axis=1)


#: vectorised forms of this module's statistics, so that their bootstrap needs no Python loop over reps
_BATCHED: dict[Callable[[np.ndarray], float], Callable[[np.ndarray], np.ndarray]] = {iqm: _iqm_batch, mean: _mean_batch}


# ------------------------------------------------------------------------------------ stratified bootstrap
def _stratified_resamples(scores: np.ndarray, reps: int, rng: np.random.Generator) -> np.ndarray:
    """(reps, n_runs, n_tasks) resamples: in each task (column), runs drawn with replacement, tasks kept fixed.

    Same scheme as rliable's ``StratifiedBootstrap.update_indices`` with ``task_bootstrap=False``: every cell
    gets an independent run index ``idx[r, i, j]`` in ``[0, n_runs)`` and resample ``r`` is
    ``scores[idx[r, i, j], j]``. The indices are one ``rng.integers(0, n_runs, size=(reps, n_runs, n_tasks))``
    call.
    """
    n_runs, n_tasks = scores.shape
    run_index = rng.integers(0, n_runs, size=(reps, n_runs, n_tasks))
    return scores[run_index, np.arange(n_tasks)]


def bootstrap_distribution(scores: np.ndarray, statistic: Callable[[np.ndarray], float], reps: int = 2000, seed: int = 0) -> np.ndarray:
    """``statistic`` on ``reps`` stratified bootstrap resamples of ``scores`` (runs resampled within each task).

    Args:
        scores: (n_runs, n_tasks) matrix.
        statistic: maps a (n_runs, n_tasks) matrix to a float, e.g. :func:`iqm` or :func:`mean` (which are
            evaluated vectorised over the resamples; any other callable is called once per resample).
        reps: number of bootstrap resamples.
        seed: seed of ``numpy.random.default_rng``; the same seed gives the same resamples.

    Returns:
        (reps,) array of the statistic on each resample, in the statistic's unit.
    """
    scores = _score_matrix(scores)
    _check_bootstrap_args(reps, 0.5)
    resamples = _stratified_resamples(scores, int(reps), np.random.default_rng(seed))
    batched = _BATCHED.get(statistic)
    if batched is not None:
        return np.asarray(batched(resamples), dtype=np.float64)
    return np.fromiter((statistic(m) for m in resamples), dtype=np.float64, count=len(resamples))


def stratified_bootstrap_ci(
    scores: np.ndarray,
    statistic: Callable[[np.ndarray], float],
    reps: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Point estimate and percentile CI of ``statistic`` over training seeds, as rliable's ``get_interval_estimates``.

    Resampling is rliable's ``StratifiedBootstrap`` default (``task_bootstrap=False``): for each task
    independently the runs are drawn with replacement; the tasks are fixed. The CI therefore measures
    training-seed variability only; with ``n_runs == 1`` it collapses to the point estimate.

    Args:
        scores: (n_runs, n_tasks) matrix, in the scores' unit.
        statistic: maps a (n_runs, n_tasks) matrix to a float (e.g. :func:`iqm`, :func:`mean`).
        reps: number of bootstrap resamples.
        level: coverage of the two-sided interval, in (0, 1).
        seed: seed of ``numpy.random.default_rng``.

    Returns:
        ``(point, lo, hi)``: ``statistic(scores)`` and the CI bounds, in the statistic's unit. A percentile CI
        need not contain the point estimate for a skewed statistic, though it normally does.
    """
    scores = _score_matrix(scores)
    _check_bootstrap_args(reps, level)
    batched = _BATCHED.get(statistic)
    # the batched form on the data itself: the same arithmetic as on the resamples, so a degenerate CI equals it exactly
    point = float(batched(scores[None])[0]) if batched is not None else float(statistic(scores))
    lo, hi = _percentile_interval(bootstrap_distribution(scores, statistic, reps=reps, seed=seed), level)
    return point, lo, hi


# ----------------------------------------------------------------------------- probability of improvement
def _check_pair(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = _score_matrix(x, "x"), _score_matrix(y, "y")
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must be scored on the same tasks, got {x.shape[1]} and {y.shape[1]} tasks")
    return x, y


def _improvement_batch(x: np.ndarray, y: np.ndarray, lower_is_better: bool) -> np.ndarray:
    """Average probability of improvement for each of a batch: x (reps, m, T), y (reps, n, T) -> (reps,)."""
    a, b = x[:, :, None, :], y[:, None, :, :]  # all (run of X, run of Y) pairs, per task
    wins = (a < b) if lower_is_better else (a > b)
    # Mann-Whitney U / (m n), ties 1/2: mean over the m*n pairs, then over tasks
    per_task = wins.mean(axis=(1, 2)) + 0.5 * (a == b).mean(axis=(1, 2))
    return per_task.mean(axis=1)


def probability_of_improvement(x: np.ndarray, y: np.ndarray, lower_is_better: bool = True) -> float:
    """Average probability that a run of X is better than a run of Y, as rliable's ``metrics.probability_of_improvement``.

    For each task j, ``P(X_j better than Y_j)`` over all ``m * n`` pairs of a run of X and a run of Y, ties
    counted 1/2 (the Mann-Whitney U statistic divided by ``m * n``), then the mean over tasks. So
    ``P(X, Y) + P(Y, X) == 1`` and identical samples give 0.5.

    Args:
        x: (m, n_tasks) scores of X.
        y: (n, n_tasks) scores of Y on the same tasks, in the same column order.
        lower_is_better: True (this project: RMSE): "better" is a smaller score. False: a larger score, which
            is rliable's own P(X > Y).

    Returns:
        A probability in [0, 1]; above 0.5 means X tends to beat Y.
    """
    x, y = _check_pair(x, y)
    return float(_improvement_batch(x[None], y[None], lower_is_better)[0])


def probability_of_improvement_ci(
    x: np.ndarray,
    y: np.ndarray,
    reps: int = 2000,
    level: float = 0.95,
    seed: int = 0,
    lower_is_better: bool = True,
) -> tuple[float, float, float]:
    """Point estimate and percentile CI of :func:`probability_of_improvement` over training seeds.

    As rliable's ``get_interval_estimates`` on the pair ``[x, y]`` (``StratifiedIndependentBootstrap``): x
    and y are resampled independently, each by runs within each task. Draws: all x indices, then all y
    indices, from one ``default_rng(seed)``.

    Args:
        x: (m, n_tasks) scores of X.
        y: (n, n_tasks) scores of Y on the same tasks.
        reps: number of bootstrap resamples.
        level: coverage of the two-sided interval, in (0, 1).
        seed: seed of ``numpy.random.default_rng``.
        lower_is_better: see :func:`probability_of_improvement`.

    Returns:
        ``(point, lo, hi)``, probabilities. Training-seed variability only; with one run of each it collapses.
    """
    x, y = _check_pair(x, y)
    _check_bootstrap_args(reps, level)
    reps = int(reps)
    point = probability_of_improvement(x, y, lower_is_better)
    rng = np.random.default_rng(seed)
    x_resamples = _stratified_resamples(x, reps, rng)
    y_resamples = _stratified_resamples(y, reps, rng)
    # chunks bound the memory of the (chunk, m, n, n_tasks) comparisons
    chunk = max(1, _MAX_PAIRWISE_ELEMENTS // (x.shape[0] * y.shape[0] * x.shape[1]))
    distribution = np.concatenate(
        [_improvement_batch(x_resamples[s : s + chunk], y_resamples[s : s + chunk], lower_is_better) for s in range(0, reps, chunk)]
    )
    lo, hi = _percentile_interval(distribution, level)
    return point, lo, hi


# ------------------------------------------------------------------------------------------------ reporting
def aggregate_table(score_by_policy: Mapping[str, np.ndarray], reps: int = 2000, seed: int = 0) -> dict[str, dict]:
    """IQM and mean with 95 % stratified bootstrap CIs for each policy.

    Every policy is bootstrapped with the same ``seed``, so its row does not depend on which other policies
    are in the table or on their order.

    Args:
        score_by_policy: policy name -> (n_runs, n_tasks) score matrix (degrees here; lower is better).
        reps: bootstrap resamples per CI.
        seed: seed of each CI's ``numpy.random.default_rng``.

    Returns:
        policy name -> ``{"n_runs", "n_tasks", "iqm", "iqm_ci": [lo, hi], "mean", "mean_ci": [lo, hi]}`` with
        plain Python ints/floats (JSON-ready), in the input's order.
    """
    table: dict[str, dict] = {}
    for policy, scores in score_by_policy.items():
        scores = _score_matrix(scores, f"scores of {policy!r}")
        iqm_point, iqm_lo, iqm_hi = stratified_bootstrap_ci(scores, iqm, reps=reps, seed=seed)
        mean_point, mean_lo, mean_hi = stratified_bootstrap_ci(scores, mean, reps=reps, seed=seed)
        table[policy] = {
            "n_runs": int(scores.shape[0]),
            "n_tasks": int(scores.shape[1]),
            "iqm": iqm_point,
            "iqm_ci": [iqm_lo, iqm_hi],
            "mean": mean_point,
            "mean_ci": [mean_lo, mean_hi],
        }
    return table


def plot_probability_of_improvement(
    pairs: Sequence[tuple[str, str, float, float, float]],
    path: str,
    dpi: int = 150,
    xlabel: str = "P(X better than Y), lower RMSE is better",
) -> str:
    """Horizontal bars of P(X better than Y) with CI whiskers, one row per "X vs Y" pair, saved atomically.

    Args:
        pairs: ``(x_name, y_name, point, lo, hi)`` per row, e.g. from :func:`probability_of_improvement_ci`;
            drawn top to bottom in this order.
        path: output file; its extension picks the format. Written to a temporary file in the same directory
            and renamed, so it is whole or absent.
        dpi: resolution of raster formats.
        xlabel: axis label; say the direction and the CI level used.

    Returns:
        ``path``.
    """
    from matplotlib.figure import Figure  # object API: never switches the caller's pyplot backend

    from raukf_gym.atomic import save_figure_atomic

    if not pairs:
        raise ValueError("pairs is empty: nothing to plot")
    labels = [f"{x_name} vs {y_name}" for x_name, y_name, *_ in pairs]
    point = np.array([p[2] for p in pairs], dtype=float)
    lo = np.array([p[3] for p in pairs], dtype=float)
    hi = np.array([p[4] for p in pairs], dtype=float)
    # a percentile CI can miss the point estimate; matplotlib rejects negative whisker lengths
    whiskers = np.vstack([np.clip(point - lo, 0.0, None), np.clip(hi - point, 0.0, None)])
    rows = np.arange(len(pairs))

    # room for the longest "X vs Y" label (about 0.07 in per character at the default font size)
    width_in = 4.5 + 0.07 * max(len(label) for label in labels)
    fig = Figure(figsize=(width_in, 1.0 + 0.45 * len(pairs)), layout="constrained")
    ax = fig.add_subplot()
    ax.barh(rows, point, xerr=whiskers, color="tab:blue", alpha=0.75, capsize=3, error_kw=dict(lw=1.0))
    ax.axvline(0.5, color="0.3", ls="--", lw=1.0)  # no improvement either way
    ax.set_yticks(rows, labels)
    ax.invert_yaxis()  # first pair on top
    ax.set_xlim(0.0, 1.0)
    ax.set_xlabel(xlabel)
    try:
        save_figure_atomic(fig, path, dpi=dpi)
    finally:
        fig.clf()
    return path
