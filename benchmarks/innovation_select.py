"""Which filter of a cross-checked pair to believe where the two disagree: the second always (the
twentieth pass's pair) or the one whose innovations were smaller over the last W s
(``,select_window_s=W``, :func:`raukf_gym.evaluation.cross_checked_records`), on development
seeds only: the seed sets A-D of ``benchmarks/jump_guard.py``, all in the filter with the flat-line
check (``filter.flatline_samples`` 5, as in the ``*_flatline`` suites).

    python benchmarks/innovation_select.py    # -> results/innovation_select.md (about 4 minutes on 2 cores)
    python benchmarks/innovation_select.py --first model:results/runs/ars_rmse_retuned_flatline,fallback_nis=10 \
        --out results/innovation_select_ars_rmse_retuned_flatline.md    # each learned run as the first filter

The pair is the constant re-tuned in that filter (``results/tuning_flatline/best_constant.json``)
first and the guarded shipped constant (``best_constant,nis_jump=6.3``) second, no learner, with a
tolerance of 0.2 deg. Each episode runs each filter once; the pairs are the same two runs with the
output chosen sample by sample. Tables, as in ``results/flatline.md``'s two-constants section:
per policy the suite mean RMSE and its ratio to the reference, per scenario the mean RMSE / the
reference's and the mean fault-window maximum / the reference's, against the shipped constant and
then against the re-tuned one; then the share of samples taken from the first filter. The
twenty-second pass of issue 11 chose W = 1000 s here (results/README.md). The twenty-fourth pass added the other
tolerances (:data:`TOLERANCES_DEG`, W = 1000 s) and under each table the paired test over episodes
(:func:`benchmarks.flatline.paired_episode_rows`); the twenty-fifth the two margins on the first filter's lead
(:data:`MARGINS`); the twenty-sixth the samples of a flag on the second filter's magnitude residual left out of
both windows (:func:`magnitude_flags`, :func:`flag_left_out_choice`), with how often that choice believed the better filter;
the twenty-seventh the same with only the samples that both filters' flags cover (:func:`common_flags`).

``--first model:RUN_SET[,option=value]`` (a multi-seed training): the pairs' first filter is
each run of the set instead of the re-tuned constant (the guarded shipped constant still second),
cross-check only and with W = :data:`CHOSEN_WINDOW_S`, and the mean over the runs (per episode).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from benchmarks.campaign_args import dev_command, fail, parse_dev_args, run_set_specs  # noqa: E402
from benchmarks.flatline import N_REPEAT, N_TEST_DRAWS, PAIR_TOLERANCE_DEG, RETUNED, paired_episode_rows, paired_episode_text, two_constants_rows  # noqa: E402
from benchmarks.jump_guard import SEED_SETS, suite_for  # noqa: E402

#: label -> spec of each filter run once per episode
FILTERS = {"constant": "best_constant", "re-tuned constant": f"best_constant:{RETUNED}", "guarded constant": "best_constant,nis_jump=6.3"}
WINDOWS_S = (300.0, 1000.0, 3000.0)
CHOSEN_WINDOW_S = 1000.0  # the twenty-second pass's select_window_s
#: other tolerances [deg] of the pair with W = CHOSEN_WINDOW_S (the twenty-fourth pass): a wider one leaves
#: the first filter's estimate in place on more of the small disagreements, where the choice is a coin toss
TOLERANCES_DEG = (0.1, 0.5, 1.0)
MAGNITUDE_WINDOW_S = 100.0  # [s] the magnitude residual's window in a lockout (a measurement fault moves it at once)
#: margins of the twenty-fifth pass: the first filter only where its innovations' mean square is below (1 - margin) x the
#: second's, so that a first filter still converging or following a fault is not believed on a near tie
MARGINS = (0.01, 0.1)
#: choices that were tried against the magnetometer faults' losses and not shipped (W = CHOSEN_WINDOW_S):
#: label -> (statistic, held in a lockout, samples left out of the window: None, "lockout" or "chi2"; or
#: "magnitude": in a lockout, the choice by the magnitude residual instead; the margin)
VARIANTS = {
    f"pair, the smaller mean NIS over {CHOSEN_WINDOW_S:g} s where they disagree": ("nis", False, None, 0.0),
    f"pair, the smaller innovations over {CHOSEN_WINDOW_S:g} s, the choice held while either detector is locked out": ("innovation", True, None, 0.0),
    f"pair, the smaller innovations over {CHOSEN_WINDOW_S:g} s, samples in either detector's lockout left out": ("innovation", False, "lockout", 0.0),
    f"pair, the smaller innovations over {CHOSEN_WINDOW_S:g} s, samples where either chi-square test fired left out": ("innovation", False, "chi2", 0.0),
    f"pair, the smaller innovations over {CHOSEN_WINDOW_S:g} s, in either detector's lockout the smaller magnitude residual over {MAGNITUDE_WINDOW_S:g} s": (
        "innovation",
        False,
        "magnitude",
        0.0,
    ),
    **{f"pair, the first where its innovations over {CHOSEN_WINDOW_S:g} s are below {1 - m:g} x the second's": ("innovation", False, None, m) for m in MARGINS},
}


#: the twenty-sixth pass's choice: the samples of a magnetometer fault that the second filter's normalised magnitude
#: residual (``REC_R``: attitude-free, about N(0, 1) on healthy data) shows are left out of both innovation windows,
#: so that the filter which followed the faulty measurement (small innovations while it lasts) is not believed after it.
#: A flag starts where the residual's mean over MAG_FLAG_SAMPLES samples is beyond MAG_FLAG_ON_SIGMA of its own
#: sigmas (1 / sqrt(samples) each), reaching back over those samples, and ends where the mean is back within
#: MAG_FLAG_OFF_SIGMA, or after MAG_FLAG_LONGEST_S; none before MAG_FLAG_FROM_S (the bias estimates still converging).
MAG_FLAG_SAMPLES = 20
MAG_FLAG_ON_SIGMA = 8.0
MAG_FLAG_OFF_SIGMA = 4.0
MAG_FLAG_FROM_S = 3000.0
MAG_FLAG_LONGEST_S = 3000.0
MAG_FLAG_LABEL = (
    f"pair, the smaller innovations over {CHOSEN_WINDOW_S:g} s, the samples of a magnitude-residual flag of the second filter "
    f"({MAG_FLAG_SAMPLES}-sample mean beyond {MAG_FLAG_ON_SIGMA:g} sigma, until within {MAG_FLAG_OFF_SIGMA:g}) left out"
)

#: the twenty-seventh pass: only the samples that a flag of each filter's own residual covers, so that one filter's
#: residual, off because that filter is (not the magnetometer), leaves nothing out
MAG_FLAG_BOTH_LABEL = MAG_FLAG_LABEL.replace("a magnitude-residual flag of the second filter", "magnitude-residual flags of both filters at once")


def magnitude_flags(r: np.ndarray, samples: int, on_sigma: float, off_sigma: float, first: int, longest: int) -> list[tuple[int, int, int]]:
    """Flags on a normalised magnitude residual ``r (n,)`` (NaN without a measurement): segments
    ``(start, detected, end)`` (samples ``start .. end - 1``, known from sample ``detected`` on).
    At sample k >= ``first`` (and >= 2 ``samples``) outside a flag, a flag is detected where the mean
    of ``r`` over samples ``k - samples + 1 .. k`` (those with a value) is beyond ``on_sigma /
    sqrt(samples)``; it starts at ``k - samples`` and ends at the first sample whose mean is back within
    ``off_sigma / sqrt(samples)``, or ``longest`` samples after its start (where the mean is still
    beyond ``on_sigma``, the next sample detects a new flag)."""
    n = len(r)
    ok = np.isfinite(r)
    total = np.concatenate([[0.0], np.cumsum(np.where(ok, r, 0.0))])
    count = np.concatenate([[0], np.cumsum(ok)])
    k_all = np.arange(n)
    lo = np.maximum(k_all + 1 - samples, 0)
    m = count[k_all + 1] - count[lo]
    mean = np.where(m > 0, (total[k_all + 1] - total[lo]) / np.maximum(m, 1), np.nan)
    on, off = on_sigma / np.sqrt(samples), off_sigma / np.sqrt(samples)
    out, k = [], max(int(first), 2 * samples)
    while k < n:
        if np.isfinite(mean[k]) and abs(mean[k]) > on:
            start, j = k - samples, k
            while j < n and j - start < longest and not (np.isfinite(mean[j]) and abs(mean[j]) <= off):
                j += 1
            out.append((start, k, j))
            k = j + 1
        else:
            k += 1
    return out


def common_flags(flags_a: list[tuple[int, int, int]], flags_b: list[tuple[int, int, int]]) -> list[tuple[int, int, int]]:
    """The samples that a flag of each list covers (:func:`magnitude_flags` of the two filters):
    ``(start, detected, end)`` of each overlap, known once both of its flags were detected (which
    may be after its end), in order."""
    out = []
    for sa, da, ea in flags_a:
        for sb, db, eb in flags_b:
            start, end = max(sa, sb), min(ea, eb)
            if start < end:
                out.append((start, max(da, db), end))
    return sorted(out)


def flag_left_out_choice(rec_first: np.ndarray, rec_second: np.ndarray, n_samples: int, window: int, flags: list[tuple[int, int, int]]) -> np.ndarray:
    """Per sample, True where the first filter's innovations had the smaller mean square over the
    ``window`` samples before it, the samples of ``flags`` (:func:`magnitude_flags`) left out of
    both windows from the sample each flag was detected on (so the choice reads nothing it could
    not have known then); where a window holds no sample left, the choice with nothing left out."""
    from raukf_gym.evaluation import nan_padded, trailing_mean_square
    from raukf_gym.filter import kernel as K

    a, b = nan_padded(rec_first, n_samples), nan_padded(rec_second, n_samples)
    ea, eb = a[:, K.REC_INNOV : K.REC_INNOV + 3], b[:, K.REC_INNOV : K.REC_INNOV + 3]
    plain = innovation_choice(a, b, n_samples, window)

    def choice(skip: np.ndarray) -> np.ndarray:
        ms_a, ms_b = (trailing_mean_square(np.where(skip[:, None], np.nan, e), window) for e in (ea, eb))
        return np.where(np.isfinite(ms_a) & np.isfinite(ms_b), ms_a <= ms_b, plain)

    skip = np.zeros(n_samples, bool)
    for start, _, end in flags:
        skip[start:end] = True
    out = choice(skip)
    for start, detected, end in flags:  # before its detection, a flag's samples were not known to be faulty
        if detected > start:
            known = skip.copy()
            known[start:end] = False
            out[start:detected] = choice(known)[start:detected]
    return out


def pair_label(window_s: float | None, first: str = "") -> str:
    head = f"{first} pair" if first else "pair"
    if window_s is None:
        return f"{head}, cross-check only (the second where they disagree)"
    return f"{head}, the smaller innovations over {window_s:g} s where they disagree"


def tolerance_label(tolerance_deg: float) -> str:
    return f"{pair_label(CHOSEN_WINDOW_S)} by more than {tolerance_deg:g} deg"


def run_label(seed: int | None) -> str:
    return f"run {seed}"


def variant_records(
    rec_first: np.ndarray,
    rec_second: np.ndarray,
    n_samples: int,
    window: int,
    statistic: str,
    held: bool,
    left_out: str | None = None,
    magnitude_window: int = 1,
    margin: float = 0.0,
) -> np.ndarray:
    """:func:`raukf_gym.evaluation.cross_checked_records` with ``select_window`` and another
    choice where the two disagree: the smaller trailing mean NIS instead of the innovations'
    mean square (``statistic`` ``"nis"``); and/or (``held``) the choice of the last sample on which
    neither filter's process-fault detector was in its measurement-fault lockout, kept while one is
    (the first filter before any such sample); and/or (``left_out``) the samples on which either
    filter's detector was in that lockout (``"lockout"``) or either filter's chi-square test fired
    (``"chi2"``) left out of both windows, as a dropped sample is; or (``left_out`` ``"magnitude"``)
    on the samples in either detector's lockout, the filter whose normalised magnitude residual
    (``REC_R``) had the smaller mean square over ``magnitude_window`` samples before (the
    innovations' choice where either has none); and/or (``margin`` > 0) the first only where its
    statistic is at most (1 - ``margin``) x the second's."""
    from raukf_gym.evaluation import nan_padded, trailing_mean_square
    from raukf_gym.filter import kernel as K

    a, b = nan_padded(rec_first, n_samples), nan_padded(rec_second, n_samples)
    locked = (a[:, K.REC_PF_LOCKED] > 0.5) | (b[:, K.REC_PF_LOCKED] > 0.5)
    no_skip = np.zeros(n_samples, bool)
    skip = {None: no_skip, "magnitude": no_skip, "lockout": locked, "chi2": (a[:, K.REC_FAULT] > 0.5) | (b[:, K.REC_FAULT] > 0.5)}[left_out]
    if statistic == "nis":  # the mean square of sqrt(NIS) is the mean NIS
        ms_a, ms_b = (trailing_mean_square(np.where(skip, np.nan, np.sqrt(r[:, K.REC_NIS]))[:, None], window) for r in (a, b))
    else:
        ms_a, ms_b = (trailing_mean_square(np.where(skip[:, None], np.nan, r[:, K.REC_INNOV : K.REC_INNOV + 3]), window) for r in (a, b))
    choose_first = ms_a <= (1.0 - margin) * ms_b
    if left_out == "magnitude":  # attitude-free: following a faulty measurement with the attitude leaves it large, taking it into b_m shrinks it
        mr_a, mr_b = (trailing_mean_square(r[:, K.REC_R : K.REC_R + 1], magnitude_window) for r in (a, b))
        choose_first = np.where(locked & np.isfinite(mr_a) & np.isfinite(mr_b), mr_a <= mr_b, choose_first)  # no residual (a dropout): the innovations
    if held:
        last_free = np.maximum.accumulate(np.where(locked, 0, np.arange(n_samples)))
        choose_first = np.where(locked, np.where(locked[last_free], True, choose_first[last_free]), choose_first)
    return pair_records(a, b, n_samples, choose_first)


def disagreement(rec_first: np.ndarray, rec_second: np.ndarray, n_samples: int) -> np.ndarray:
    """Samples where both filters have an estimate and the two are more than the tolerance apart."""
    from raukf_gym.evaluation import attitude_difference_deg, nan_padded
    from raukf_gym.filter import kernel as K

    a, b = nan_padded(rec_first, n_samples), nan_padded(rec_second, n_samples)
    return attitude_difference_deg(a[:, K.REC_Q_HAT : K.REC_Q_HAT + 4], b[:, K.REC_Q_HAT : K.REC_Q_HAT + 4]) > PAIR_TOLERANCE_DEG  # NaN: False


def pair_records(rec_first: np.ndarray, rec_second: np.ndarray, n_samples: int, believe_first: np.ndarray) -> np.ndarray:
    """:func:`raukf_gym.evaluation.cross_checked_records`' rule with a given choice: the first
    filter's row where the two estimates agree, or where ``believe_first`` and it has an estimate;
    else the second's (where the second stopped early, its NaN rows: lost, as there)."""
    from raukf_gym.evaluation import attitude_difference_deg, nan_padded
    from raukf_gym.filter import kernel as K

    a, b = nan_padded(rec_first, n_samples), nan_padded(rec_second, n_samples)
    agree = attitude_difference_deg(a[:, K.REC_Q_HAT : K.REC_Q_HAT + 4], b[:, K.REC_Q_HAT : K.REC_Q_HAT + 4]) <= PAIR_TOLERANCE_DEG  # NaN: False
    return np.where((agree | (np.isfinite(a[:, K.REC_Q_HAT]) & believe_first))[:, None], a, b)


#: the classes of :func:`choice_accuracy`, in table order
CHOICE_CLASSES = ("magnetometer fault", "gyro fault", "no fault")


def innovation_choice(rec_first: np.ndarray, rec_second: np.ndarray, n_samples: int, window: int) -> np.ndarray:
    """Per sample, True where the choice by innovations (``cross_checked_records`` with
    ``select_window``) believes the first filter should the two disagree."""
    from raukf_gym.evaluation import nan_padded, trailing_mean_square
    from raukf_gym.filter import kernel as K

    a, b = nan_padded(rec_first, n_samples), nan_padded(rec_second, n_samples)
    return trailing_mean_square(a[:, K.REC_INNOV : K.REC_INNOV + 3], window) <= trailing_mean_square(b[:, K.REC_INNOV : K.REC_INNOV + 3], window)


def choice_accuracy(rec_first: np.ndarray, rec_second: np.ndarray, n_samples: int, believe_first: np.ndarray, faults, dt_s: float, tail_s: float) -> dict[str, list[int]]:
    """How often a choice (``believe_first`` per sample) believed the filter with the smaller true
    attitude error (``REC_ERR``, truth: a metric only) where the two disagree: class -> [samples
    where they disagree, of those the ones where the believed filter had the smaller error (a tie
    counts as right)]. A sample's class is the kind of the first fault whose metric window (start
    .. end + ``tail_s``, as ``run_metrics``) holds it, else ``"no fault"``; samples where either
    filter has no estimate are left out."""
    from raukf_gym.evaluation import nan_padded
    from raukf_gym.filter import kernel as K
    from raukf_gym.sim.faults import GYRO_FAULT_KINDS

    a, b = nan_padded(rec_first, n_samples), nan_padded(rec_second, n_samples)
    disagree = disagreement(a, b, n_samples)
    err_a, err_b = a[:, K.REC_ERR], b[:, K.REC_ERR]
    right = np.where(believe_first, err_a <= err_b, err_b <= err_a)
    t_s = (np.arange(n_samples) + 1) * dt_s
    cls = np.full(n_samples, CHOICE_CLASSES[2], dtype=object)
    for f in reversed(faults):  # the first fault's class wins where windows overlap
        cls[(t_s >= f.t_start_s) & (t_s < f.t_start_s + f.duration_s + tail_s)] = CHOICE_CLASSES[1 if f.kind in GYRO_FAULT_KINDS else 0]
    counted = disagree & np.isfinite(err_a) & np.isfinite(err_b)
    return {c: [int(np.sum(counted & (cls == c))), int(np.sum(counted & (cls == c) & right))] for c in CHOICE_CLASSES}


def summed_accuracy(counts: list[dict[str, list[int]]]) -> dict[str, list[int]]:
    """:func:`choice_accuracy`'s counts of several episodes, summed per class."""
    return {c: np.sum([n[c] for n in counts], axis=0).tolist() for c in CHOICE_CLASSES}


def accuracy_cells(acc: dict[str, list[int]]) -> str:
    """:func:`choice_accuracy`'s counts as table cells, one per class: the share right, of that many samples."""
    return " | ".join(f"{acc[c][1] / acc[c][0]:.3f} of {acc[c][0]}" if acc[c][0] else "-" for c in CHOICE_CLASSES)


#: what the accuracy tables of this script and of ``referee_select.py`` show
ACCURACY_TEXT = (
    "Where the two estimates are more than the tolerance apart, the share of samples on which the filter the pair believed had the "
    "smaller true attitude error (truth, read here as a metric only), of that many samples; by where the sample lies: in a "
    "magnetometer fault's or a gyro fault's metric window (its start to its end + the scenario's `fault_tail_s`), or in none."
)


def accuracy_table(title: str, rows: list[str]) -> list[str]:
    """The lines of an accuracy table headed ``title`` over ``rows`` (seed set, scenario, choice, :func:`accuracy_cells`)."""
    head = ["| seed set | scenario | choice | " + " | ".join(CHOICE_CLASSES) + " |", "|---|---|---|" + "---|" * len(CHOICE_CLASSES)]
    return ["", title, "", ACCURACY_TEXT, "", *head, *rows]


def seed_set_section(name: str, n: int, res: list[dict], scenarios: list[str], labels: list[str], n_draws: int) -> list[str]:
    """One seed set's section of a development script: the table against both constants, then the paired test under it."""
    paired = [k for k in labels if k not in ("constant", "re-tuned constant")]
    return ["", f"## Seed set {name}, {n} seeds per scenario", "", *two_constants_rows(res, scenarios, labels), "", *paired_episode_rows(res, scenarios, paired, n_draws)]


def flatline_env(suite, sc):
    """The env of scenario ``sc`` of ``suite`` (a seed set's) in the filter with the check."""
    from raukf_gym.evaluation import env_config_from, resolve_input, scenario_env_config

    base = env_config_from(resolve_input(suite.env_config))
    return scenario_env_config(suite, sc, dataclasses.replace(base, filter=dataclasses.replace(base.filter, flatline_samples=N_REPEAT)))


def run_cell(scenario: str, n_seeds: int, base_seed: int, extra: bool, first_runs: dict | None = None) -> list[dict]:
    """The three filters of :data:`FILTERS` and the pairs of the re-tuned and the guarded constant
    on one scenario's first ``n_seeds`` seeds, in the filter with the check; with ``first_runs``
    (training seed -> spec), the pairs of each run and the guarded constant instead."""
    from raukf_gym.evaluation import cross_checked_records, nan_padded, policy_from_spec, run_episodes, run_metrics, scenario_draw
    from raukf_gym.filter import kernel as K

    suite = suite_for(base_seed, extra)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    cfg = flatline_env(suite, sc)
    seeds = suite.scenario_seeds(scenario, n_seeds)
    runs = {lab: run_episodes(cfg, policy_from_spec(spec, cfg), seeds, scenario_draw(cfg, sc.faults)) for lab, spec in FILTERS.items()}

    def result(lab, core, recs, share=float("nan")):
        rows = run_metrics(sc, core, recs)
        return {"label": lab, "scenario": scenario, "rmse": [r["attitude_rmse_deg"] for r in rows], "fw_max": [r["fault_window_max_deg"] for r in rows], "share": share}

    out = [result(lab, *runs[lab]) for lab in FILTERS]
    core, second = runs["guarded constant"]
    if first_runs is None:
        firsts, windows = {"": runs["re-tuned constant"][1]}, (None, *WINDOWS_S)
    else:
        firsts, windows = {}, (None, CHOSEN_WINDOW_S)
        for seed, spec in first_runs.items():
            policy = policy_from_spec(spec, cfg)
            first_cfg = policy.adapt_env(cfg)
            firsts[run_label(seed)] = run_episodes(first_cfg, policy, seeds, scenario_draw(first_cfg, sc.faults))[1]
    for first_label, first in firsts.items():
        for window_s in windows:
            window = None if window_s is None else int(round(window_s / cfg.scenario.dt_s))
            picked = [cross_checked_records(a, b, PAIR_TOLERANCE_DEG, core.n_samples, window) for a, b in zip(first, second, strict=True)]
            out.append(result(pair_label(window_s, first_label), core, [p[0] for p in picked], float(np.mean([p[1] for p in picked]))))
            if first_runs is None and window_s == CHOSEN_WINDOW_S:
                counts = [
                    choice_accuracy(a, b, core.n_samples, innovation_choice(a, b, core.n_samples, window), scen.faults, cfg.scenario.dt_s, sc.fault_tail_s)
                    for a, b, scen in zip(first, second, core.scenarios, strict=True)
                ]
                out[-1]["accuracy"] = summed_accuracy(counts)
    if first_runs is None:
        for tolerance_deg in TOLERANCES_DEG:
            window = int(round(CHOSEN_WINDOW_S / cfg.scenario.dt_s))
            picked = [cross_checked_records(a, b, tolerance_deg, core.n_samples, window) for a, b in zip(firsts[""], second, strict=True)]
            out.append(result(tolerance_label(tolerance_deg), core, [p[0] for p in picked], float(np.mean([p[1] for p in picked]))))
        window, magnitude_window = (int(round(w / cfg.scenario.dt_s)) for w in (CHOSEN_WINDOW_S, MAGNITUDE_WINDOW_S))
        for lab, (statistic, held, left_out, margin) in VARIANTS.items():
            picked = [variant_records(a, b, core.n_samples, window, statistic, held, left_out, magnitude_window, margin) for a, b in zip(firsts[""], second, strict=True)]
            out.append(result(lab, core, picked))
        first_flag, longest = (int(round(s / cfg.scenario.dt_s)) for s in (MAG_FLAG_FROM_S, MAG_FLAG_LONGEST_S))
        flagged = {MAG_FLAG_LABEL: ([], []), MAG_FLAG_BOTH_LABEL: ([], [])}  # label -> (records, accuracy counts) per episode
        for a, b, scen in zip(firsts[""], second, core.scenarios, strict=True):
            residuals = (nan_padded(r, core.n_samples)[:, K.REC_R] for r in (a, b))
            fa, fb = (magnitude_flags(r, MAG_FLAG_SAMPLES, MAG_FLAG_ON_SIGMA, MAG_FLAG_OFF_SIGMA, first_flag, longest) for r in residuals)
            for lab, flags in ((MAG_FLAG_LABEL, fb), (MAG_FLAG_BOTH_LABEL, common_flags(fa, fb))):
                believe_first = flag_left_out_choice(a, b, core.n_samples, window, flags)
                flagged[lab][0].append(pair_records(a, b, core.n_samples, believe_first))
                flagged[lab][1].append(choice_accuracy(a, b, core.n_samples, believe_first, scen.faults, cfg.scenario.dt_s, sc.fault_tail_s))
        for lab, (picked, counts) in flagged.items():
            out.append(result(lab, core, picked))
            out[-1]["accuracy"] = summed_accuracy(counts)
    else:  # the mean over the runs, episode by episode
        for window_s in windows:
            per_run = [r for r in out if r["label"] in {pair_label(window_s, run_label(seed)) for seed in first_runs}]
            mean = {k: np.mean([r[k] for r in per_run], axis=0).tolist() for k in ("rmse", "fw_max")}
            out.append({"label": pair_label(window_s, "mean over the runs:"), "scenario": scenario, **mean, "share": float(np.mean([r["share"] for r in per_run]))})
    return out


def main() -> None:
    ap, args = parse_dev_args(
        __doc__.split("\n\n")[0],
        os.path.join(REPO, "results", "innovation_select.md"),
        "a smoke run (tests): 2 seeds of one scenario of the first seed set; not the benchmark",
        lambda ap: ap.add_argument("--first", metavar="model:RUN_SET[,option=value]", help="each run of a multi-seed training as the pairs' first filter"),
    )
    from raukf_gym.atomic import write_text_atomic

    first_runs = None
    if args.first is not None:
        from raukf_gym.evaluation import policy_from_spec, split_model_spec
        from raukf_gym.validation import ConfigError

        try:
            first_runs = run_set_specs(args.first, "--first")
            if any(k in split_model_spec(args.first)[2] for k in ("crosscheck_deg", "select_window_s", "nis_jump", "nis_jump_locked")):
                why = "the pair and the second filter's guard are this script's; give the run set with fallback_nis or a recover option"
                raise ConfigError(f"--first {args.first!r}: {why}")
            suite = suite_for(SEED_SETS[0][2], False)
            for spec in first_runs.values():
                policy_from_spec(spec, flatline_env(suite, suite.scenarios[0]))  # fails here, before any episode runs
        except ConfigError as exc:
            fail(f"error: {exc}")
    seed_sets = [(SEED_SETS[0][0], 2, SEED_SETS[0][2], False)] if args.quick else SEED_SETS
    if first_runs is None:
        labels = [*FILTERS, *(pair_label(w) for w in (None, *WINDOWS_S)), *(tolerance_label(t) for t in TOLERANCES_DEG), *VARIANTS, MAG_FLAG_LABEL, MAG_FLAG_BOTH_LABEL]
    else:
        labels = [*FILTERS, *(pair_label(w, run_label(seed)) for seed in first_runs for w in (None, CHOSEN_WINDOW_S))]
        labels += [pair_label(w, "mean over the runs:") for w in (None, CHOSEN_WINDOW_S)]
    t0 = time.perf_counter()
    sections, share_rows, accuracy_rows = [], [], []
    with ProcessPoolExecutor(args.workers) as pool:
        for name, n, base, extra in seed_sets:
            scenarios = ["unseen_dropout_and_zero"] if args.quick else [s.name for s in suite_for(base, extra).scenarios]
            res = [r for f in [pool.submit(run_cell, sc, n, base, extra, first_runs) for sc in scenarios] for r in f.result()]
            sections += seed_set_section(name, n, res, scenarios, labels, 20 if args.quick else N_TEST_DRAWS)
            by = {(r["label"], r["scenario"]): r for r in res}
            for lab in [k for k in labels[len(FILTERS) :] if k not in VARIANTS and k not in (MAG_FLAG_LABEL, MAG_FLAG_BOTH_LABEL)]:
                share_rows.append(f"| {name.split(':')[0]} | {lab} | " + " | ".join(f"`{sc}` {by[(lab, sc)]['share']:.3f}" for sc in scenarios) + " |")
            if first_runs is None:
                for sc in scenarios:
                    for choice, lab in (
                        ("innovations", pair_label(CHOSEN_WINDOW_S)),
                        ("magnitude flag left out", MAG_FLAG_LABEL),
                        ("both filters' flags left out", MAG_FLAG_BOTH_LABEL),
                    ):
                        accuracy_rows.append(f"| {name.split(':')[0]} | `{sc}` | {choice} | {accuracy_cells(by[(lab, sc)]['accuracy'])} |")
    el = time.perf_counter() - t0
    cmd = dev_command(ap, args, "innovation_select.py", f" --first {args.first}" if args.first else "")
    tried = (
        ""
        if first_runs is not None
        else (
            "; also nine choices tried and not shipped (the smaller mean NIS; the choice held while either filter's detector is in its measurement-fault "
            "lockout; the samples in such a lockout, or those where either filter's chi-square test fired, left out of both windows; in such a lockout, "
            f"the smaller mean square of the normalised magnitude residual over {MAGNITUDE_WINDOW_S:g} s; the first filter only where its innovations' "
            f"mean square is below {' or '.join(f'{1 - m:g}' for m in MARGINS)} x the second's; the samples of a flag on the second filter's normalised "
            f"magnitude residual left out of both windows: its {MAG_FLAG_SAMPLES}-sample mean beyond {MAG_FLAG_ON_SIGMA:g} of its sigmas starts a flag "
            f"{MAG_FLAG_SAMPLES} samples back, within {MAG_FLAG_OFF_SIGMA:g} ends it, at most {MAG_FLAG_LONGEST_S:g} s, none before {MAG_FLAG_FROM_S:g} s, "
            "each left out from the sample it was detected on; and the same with only the samples that both filters' flags cover)"
            f"; and the pair with W = {CHOSEN_WINDOW_S:g} s and a tolerance of {', '.join(f'{t:g}' for t in TOLERANCES_DEG)} deg instead"
        )
    )
    lines = [
        "# Which filter of a cross-checked pair to believe where they disagree (development seeds)",
        "",
        f"Made by `{cmd}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. All in the filter with the flat-line check "
        f"(`filter.flatline_samples` {N_REPEAT}). The shipped constant (`results/tuning/best_constant.json`), the one re-tuned in that filter "
        "(`results/tuning_flatline/best_constant.json`) and the guarded shipped constant (`,nis_jump=6.3`); then cross-checked pairs "
        f"({PAIR_TOLERANCE_DEG:g} deg) whose first filter is the re-tuned constant and whose second the guarded shipped one (no learner): "
        "where the two estimates disagree, the second's (the twentieth pass's rule) or that of the filter whose innovations had the smaller "
        "mean square over the last W s (`,select_window_s=W`)"
        + tried
        + ". Cells: the mean RMSE / the reference's, then the mean fault-window maximum / the reference's where the scenario has a fault; against the shipped "
        "constant, then against the re-tuned one. " + paired_episode_text(20 if args.quick else N_TEST_DRAWS) + " "
        "Development seeds only, in no suite (the seed sets of `results/jump_guard.md`)."
        + ("" if first_runs is None else f" Here the pairs' first filter is each run of `{args.first}` (W = {CHOSEN_WINDOW_S:g} s); the mean over runs is per episode."),
        *sections,
        "",
        "## The share of samples from the first filter" + (" (the re-tuned constant)" if first_runs is None else ""),
        "",
        "| seed set | pair | per scenario |",
        "|---|---|---|",
        *share_rows,
    ]
    if accuracy_rows:
        title = (
            f"## How often the choice by innovations (W = {CHOSEN_WINDOW_S:g} s), and the same with magnitude flags' samples left out, "
            "believed the better filter where they disagree"
        )
        lines += accuracy_table(title, accuracy_rows)
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
