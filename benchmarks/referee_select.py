"""Which filter of a cross-checked pair to believe where the two disagree, by a third filter: the one
of the two whose attitude estimate is nearer a referee filter's (the medoid of three), against the
choice by innovations (``,select_window_s=1000``, the twenty-second pass), on development seeds only:
the seed sets A-D of ``benchmarks/jump_guard.py``, all in the filter with the flat-line check, as
``benchmarks/innovation_select.py`` (the twenty-eighth pass of issue 11).

    python benchmarks/referee_select.py    # -> results/referee_select.md (about 9 minutes on 2 cores)

Why a referee: where the pair's filters disagree in a magnetometer fault, the one that followed the
faulty measurement has the smaller innovations, so the choice by innovations believes it
(``innovation_select.md``: right on 37-68 % of those samples in sets C and D). A third estimate that
goes wrong in other ways than the two can side with one of them, whatever made them disagree. The
pair is ``innovation_select.py``'s (the constant re-tuned in the filter with the check first, the
guarded shipped constant second, 0.2 deg); the referees are the reference policies that need no
truth (``paper``, ``ukf``, ``q_only``, ``r_only``) and the shipped constant without the guard. Each
referee's choice is taken sample by sample (the first where its estimate is no farther from the
referee's than the second's is) and on the mean of that distance difference over the last
:data:`SMOOTH_S` s; where the referee has no estimate (it stopped early) or is farther from the nearer
of the two than they are apart (lost: it sides with neither), the choice by innovations.
Each episode runs each filter once; the pairs are the same runs with the output chosen sample by
sample. Tables as in ``innovation_select.md``: against the shipped and the re-tuned constant, the
paired test with its chance on a 10-seed campaign, and how often each choice believed the filter
with the smaller true error where the two disagree (truth as a metric only).
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from benchmarks.campaign_args import dev_command, parse_dev_args  # noqa: E402
from benchmarks.flatline import N_TEST_DRAWS, PAIR_TOLERANCE_DEG, paired_episode_text  # noqa: E402
from benchmarks.innovation_select import (  # noqa: E402
    CHOSEN_WINDOW_S,
    FILTERS,
    accuracy_cells,
    accuracy_table,
    choice_accuracy,
    flatline_env,
    innovation_choice,
    pair_label,
    pair_records,
    seed_set_section,
    summed_accuracy,
)
from benchmarks.jump_guard import SEED_SETS, suite_for  # noqa: E402

#: referee label -> policy spec: the truth-free reference policies, and the shipped constant without the guard
REFEREES = {"paper": "paper", "UKF": "ukf", "Q only": "q_only", "R only": "r_only", "shipped constant": "best_constant"}
SMOOTH_S = 100.0  # [s] the smoothed choice's window on the distance difference
INNOVATIONS_LABEL = pair_label(CHOSEN_WINDOW_S)


def referee_label(referee: str, smooth_s: float | None) -> str:
    how = "sample by sample" if smooth_s is None else f"over the last {smooth_s:g} s"
    return f"pair, the one nearer the {referee} filter ({how}) where they disagree"


def referee_choice(
    rec_first: np.ndarray, rec_second: np.ndarray, q_referee: np.ndarray, n_samples: int, fallback: np.ndarray, smooth: int | None, sides_within: float = 1.0
) -> np.ndarray:
    """Per sample, True where the first filter's estimate is no farther from the referee's
    (``q_referee (m, 4)``, NaN-padded to ``n_samples``) than the second's is (``smooth`` None),
    or where the mean of that distance difference over the samples ``k - smooth + 1 .. k`` that
    have one is <= 0 (each estimate is known at its own sample, so the window ends there). A
    sample has one where the referee has an estimate no farther from the nearer of the two than
    ``sides_within`` x their distance apart; where none in that span has, ``fallback (n_samples,)``
    (the pair's choice by innovations, :func:`innovation_choice`, computed once per episode for
    every referee)."""
    from raukf_gym.evaluation import attitude_difference_deg, nan_padded
    from raukf_gym.filter import kernel as K

    a, b = (nan_padded(x, n_samples)[:, K.REC_Q_HAT : K.REC_Q_HAT + 4] for x in (rec_first, rec_second))
    r = np.concatenate([q_referee, np.full((n_samples - len(q_referee), 4), np.nan)]) if len(q_referee) < n_samples else q_referee
    d_a, d_b, d_ab = (attitude_difference_deg(x, y) for x, y in ((a, r), (b, r), (a, b)))
    diff = d_a - d_b
    ok = np.isfinite(diff) & (np.minimum(d_a, d_b) <= sides_within * d_ab)  # a referee farther from both than they are apart (lost) sides with neither
    if smooth is not None:
        total = np.concatenate([[0.0], np.cumsum(np.where(ok, diff, 0.0))])
        count = np.concatenate([[0], np.cumsum(ok)])
        k = np.arange(n_samples)
        lo = np.maximum(k + 1 - int(smooth), 0)
        m = count[k + 1] - count[lo]
        diff, ok = np.where(m > 0, (total[k + 1] - total[lo]) / np.maximum(m, 1), np.nan), m > 0
    return np.where(ok, diff <= 0.0, fallback)


def run_cell(scenario: str, n_seeds: int, base_seed: int, extra: bool) -> list[dict]:
    """:data:`FILTERS`, the referees and the pairs on one scenario's first ``n_seeds`` seeds, in the filter with the check."""
    from raukf_gym.evaluation import policy_from_spec, run_episodes, run_metrics, scenario_draw
    from raukf_gym.filter import kernel as K

    suite = suite_for(base_seed, extra)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    cfg = flatline_env(suite, sc)
    seeds = suite.scenario_seeds(scenario, n_seeds)
    specs = FILTERS | {lab: spec for lab, spec in REFEREES.items() if spec not in FILTERS.values()}
    dt_s = cfg.scenario.dt_s
    window, smooth = int(round(CHOSEN_WINDOW_S / dt_s)), int(round(SMOOTH_S / dt_s))

    def result(lab: str, recs: list[np.ndarray], counts: list | None = None) -> dict:
        rows = run_metrics(sc, core, recs)
        res = {"label": lab, "scenario": scenario, "rmse": [r["attitude_rmse_deg"] for r in rows], "fw_max": [r["fault_window_max_deg"] for r in rows]}
        return res | ({"accuracy": summed_accuracy(counts)} if counts is not None else {})

    # scored as each run ends; the pair's two filters keep their records, a referee its attitude estimates only
    # (7 filters' whole records of the 80,000-s scenario do not fit two workers' memory), one core (the truth) for all
    core, out, records, q_hat = None, [], {}, {}
    referee_of = {spec: lab for lab, spec in REFEREES.items()}
    for lab, spec in specs.items():
        run_core, recs = run_episodes(cfg, policy_from_spec(spec, cfg), seeds, scenario_draw(cfg, sc.faults))
        core = run_core if core is None else core
        del run_core
        out.append(result(lab, recs))
        if lab in ("re-tuned constant", "guarded constant"):
            records[lab] = recs
        if spec in referee_of:
            q_hat[referee_of[spec]] = [r[:, K.REC_Q_HAT : K.REC_Q_HAT + 4].copy() for r in recs]  # referee_choice pads a run that stopped early
        del recs
    first, second = records["re-tuned constant"], records["guarded constant"]

    def pair(lab: str, choose) -> None:
        believe = [choose(i) for i in range(len(seeds))]
        counts = [choice_accuracy(a, b, core.n_samples, c, s.faults, dt_s, sc.fault_tail_s) for a, b, c, s in zip(first, second, believe, core.scenarios, strict=True)]
        out.append(result(lab, [pair_records(a, b, core.n_samples, c) for a, b, c in zip(first, second, believe, strict=True)], counts))

    by_innovations = [innovation_choice(a, b, core.n_samples, window) for a, b in zip(first, second, strict=True)]
    pair(INNOVATIONS_LABEL, lambda i: by_innovations[i])
    for referee in REFEREES:
        for smooth_s, sm in ((None, None), (SMOOTH_S, smooth)):
            pair(referee_label(referee, smooth_s), lambda i, rf=referee, sm=sm: referee_choice(first[i], second[i], q_hat[rf][i], core.n_samples, by_innovations[i], sm))
    return out


def main() -> None:
    ap, args = parse_dev_args(
        __doc__.split("\n\n")[0],
        os.path.join(REPO, "results", "referee_select.md"),
        "a smoke run (tests): 2 seeds of one scenario of the first seed set; not the benchmark",
    )
    from raukf_gym.atomic import write_text_atomic

    seed_sets = [(SEED_SETS[0][0], 2, SEED_SETS[0][2], False)] if args.quick else SEED_SETS
    referee_runs = [lab for lab, spec in REFEREES.items() if spec not in FILTERS.values()]
    choices = [INNOVATIONS_LABEL, *(referee_label(r, s) for r in REFEREES for s in (None, SMOOTH_S))]
    labels = [*FILTERS, *referee_runs, *choices]
    n_draws = 20 if args.quick else N_TEST_DRAWS
    t0 = time.perf_counter()
    sections, accuracy_rows = [], []
    with ProcessPoolExecutor(args.workers) as pool:
        for name, n, base, extra in seed_sets:
            scenarios = ["unseen_dropout_and_zero"] if args.quick else [s.name for s in suite_for(base, extra).scenarios]
            res = [r for f in [pool.submit(run_cell, sc, n, base, extra) for sc in scenarios] for r in f.result()]
            sections += seed_set_section(name, n, res, scenarios, labels, n_draws)
            by = {(r["label"], r["scenario"]): r for r in res}
            for sc in scenarios:
                for lab in choices:
                    accuracy_rows.append(f"| {name.split(':')[0]} | `{sc}` | {lab.removeprefix('pair, ')} | {accuracy_cells(by[(lab, sc)]['accuracy'])} |")
    el = time.perf_counter() - t0
    lines = [
        "# Which filter of a cross-checked pair to believe where they disagree, by a referee filter (development seeds)",
        "",
        f"Made by `{dev_command(ap, args, 'referee_select.py')}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. In the filter with the flat-line check, "
        "as `innovation_select.md`: the shipped constant, the re-tuned one and the guarded shipped constant; the referees run alone "
        f"({', '.join(f'`{REFEREES[r]}`' for r in referee_runs)}); then the cross-checked pair ({PAIR_TOLERANCE_DEG:g} deg; the re-tuned constant "
        "first, the guarded shipped constant second) that believes, where the two estimates disagree, the filter whose innovations had the smaller "
        f"mean square over the last {CHOSEN_WINDOW_S:g} s (the twenty-second pass), or the one whose attitude estimate is nearer a referee's, sample by "
        f"sample or on the mean distance difference over the last {SMOOTH_S:g} s (the choice by innovations where the referee has no estimate "
        "or is farther from the nearer of the two than they are apart). "
        "Cells: the mean RMSE / the reference's, then the mean fault-window maximum / the reference's where the scenario has a fault; against the "
        "shipped constant, then against the re-tuned one. " + paired_episode_text(n_draws) + " Development seeds only, in no suite (the seed sets of "
        "`results/jump_guard.md`).",
        *sections,
        *accuracy_table("## How often each choice believed the better filter where they disagree", accuracy_rows),
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
