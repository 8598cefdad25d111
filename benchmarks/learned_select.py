"""A learned choice between the two filters of a cross-checked pair, against the choice by
innovations, on development seeds only.

    python benchmarks/learned_select.py    # -> results/learned_select.md, results/learned_select/selector.json (about 5 minutes on 2 cores)

The pair is that of ``benchmarks/innovation_select.py``: the constant re-tuned in the filter with
the flat-line check first, the guarded shipped constant second, a tolerance of 0.2 deg. Where
the two disagree, the twenty-second pass believes the one whose innovations had the smaller mean
square over the last 1000 s; in a magnetometer fault that choice is right on 37-100 % of the
samples, by seed set (``results/innovation_select.md``). Here a classifier makes the choice:

- data: both filters on :data:`N_TRAIN` episodes of the training distribution in that filter
  (``configs/scenarios/train_flatline.yaml``, seeds from :data:`TRAIN_SEED_BASE`, in no suite and in
  no development seed set); every :data:`STRIDE`-th sample where the two disagree;
- features (:data:`FEATURES`): the two filters' records only, samples before the current one for
  the trailing statistics, never truth;
- label: the first filter's true attitude error is the smaller (truth, a training label only),
  weighted by the difference of the two squared errors (what a wrong choice adds to the MSE;
  ``--unweighted``: every example weighs 1);
- classifier: gradient-boosted trees (:func:`raukf_gym.trees.fit_classifier`), saved as JSON; the
  pair believes the first filter where the probability is at least 0.5.

Then the seed sets A-D of ``benchmarks/jump_guard.py`` in the filter with the check: the two
constants, the guarded constant, the pair with the choice by innovations and the pair with the
learned choice, with the tables of ``results/innovation_select.md`` (the ratios, and how often
each choice believed the better filter). Nothing here is shipped: a development measurement.
"""

from __future__ import annotations

import functools
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from benchmarks.campaign_args import dev_command, parse_dev_args  # noqa: E402
from benchmarks.flatline import N_TEST_DRAWS, paired_episode_text  # noqa: E402
from benchmarks.innovation_select import (  # noqa: E402
    CHOICE_CLASSES,
    CHOSEN_WINDOW_S,
    FILTERS,
    accuracy_cells,
    choice_accuracy,
    disagreement,
    flatline_env,
    innovation_choice,
    pair_records,
    seed_set_section,
)
from benchmarks.jump_guard import SEED_SETS, suite_for  # noqa: E402

TRAIN_ENV = os.path.join(REPO, "configs", "scenarios", "train_flatline.yaml")
TRAIN_SEED_BASE = 1_700_000_000
N_TRAIN = 256  # training episodes
CHUNK = 16  # episodes per rollout job (two filters' records of 16 40000-s episodes: about 0.5 GB)
STRIDE = 5  # every 5th disagreeing sample: neighbours are nearly the same example
TREE_KWARGS = {"max_depth": 3, "n_trees": 200, "learning_rate": 0.05, "min_samples_leaf": 50}
#: the classifier's inputs, per sample, from the two filters' records (a: the first, b: the second)
FEATURES = (
    "log10 innovation mean square a / b over 1000 s",
    "the same over 100 s",
    "the same over 30 s",
    "log10 mean NIS a / b over 100 s",
    "a in a measurement-fault lockout",
    "b in a measurement-fault lockout",
    "share of the last 300 s a was locked out",
    "share of the last 300 s b was locked out",
    "log10 magnitude-residual mean square of a over 100 s",
    "the same of b",
    "share of the last 100 s a's chi-square test fired",
    "the same of b",
    "the two estimates' difference [deg]",
    "log10 attitude variance a / b (trace of P's attitude block)",
)
LEARNED = "pair, the learned choice where they disagree"
GATED = "pair, the learned choice in either detector's lockout, the smaller innovations elsewhere"
INNOVATIONS = f"pair, the smaller innovations over {CHOSEN_WINDOW_S:g} s where they disagree"


def _log_ratio(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log10(np.maximum(x, 1e-300) / np.maximum(y, 1e-300))


def _trailing_mean(v: np.ndarray, window: int) -> np.ndarray:
    """The mean of ``v`` over the ``window`` samples before each one (NaN samples skipped)."""
    from raukf_gym.evaluation import trailing_mean_square

    return trailing_mean_square(np.sqrt(np.maximum(v, 0.0))[:, None], window)


def features(rec_first: np.ndarray, rec_second: np.ndarray, n_samples: int, dt_s: float) -> np.ndarray:
    """:data:`FEATURES` ``(n_samples, len(FEATURES))``; NaN (no sample in a window yet) as 0."""
    from raukf_gym.evaluation import attitude_difference_deg, nan_padded, trailing_mean_square
    from raukf_gym.filter import kernel as K

    a, b = nan_padded(rec_first, n_samples), nan_padded(rec_second, n_samples)
    w = {s: max(int(round(s / dt_s)), 1) for s in (30.0, 100.0, 300.0, 1000.0)}
    innov = {s: [trailing_mean_square(r[:, K.REC_INNOV : K.REC_INNOV + 3], w[s]) for r in (a, b)] for s in (1000.0, 100.0, 30.0)}
    nis = [_trailing_mean(r[:, K.REC_NIS], w[100.0]) for r in (a, b)]
    locked = [(r[:, K.REC_PF_LOCKED] > 0.5).astype(float) for r in (a, b)]
    fired = [(r[:, K.REC_FAULT] > 0.5).astype(float) for r in (a, b)]
    magnitude = [trailing_mean_square(r[:, K.REC_R : K.REC_R + 1], w[100.0]) for r in (a, b)]
    att_var = [np.sum(r[:, K.REC_PDIAG : K.REC_PDIAG + 3], axis=1) for r in (a, b)]
    with np.errstate(divide="ignore", invalid="ignore"):
        cols = [
            *(_log_ratio(*innov[s]) for s in (1000.0, 100.0, 30.0)),
            _log_ratio(*nis),
            *locked,
            *(_trailing_mean(v, w[300.0]) for v in locked),
            *(np.log10(np.maximum(m, 1e-300)) for m in magnitude),
            *(_trailing_mean(v, w[100.0]) for v in fired),
            attitude_difference_deg(a[:, K.REC_Q_HAT : K.REC_Q_HAT + 4], b[:, K.REC_Q_HAT : K.REC_Q_HAT + 4]),
            _log_ratio(*att_var),
        ]
    return np.nan_to_num(np.stack(cols, axis=1), nan=0.0, posinf=0.0, neginf=0.0)


def rollout_chunk(chunk: int, train_env: str = TRAIN_ENV) -> dict:
    """One chunk of training episodes of ``train_env``: the examples (features, label, weight) of both filters."""
    from raukf_gym.envs.config import env_config_from
    from raukf_gym.evaluation import nan_padded, policy_from_spec, run_episodes
    from raukf_gym.filter import kernel as K

    cfg = env_config_from(env_config_from(train_env), record=True)
    seeds = [TRAIN_SEED_BASE + CHUNK * chunk + i for i in range(CHUNK)]
    core, first = run_episodes(cfg, policy_from_spec(FILTERS["re-tuned constant"], cfg), seeds)
    _, second = run_episodes(cfg, policy_from_spec(FILTERS["guarded constant"], cfg), seeds)
    xs, ys, ws = [], [], []
    for ra, rb in zip(first, second, strict=True):
        n = core.n_samples
        keep = np.nonzero(disagreement(ra, rb, n))[0][::STRIDE]
        ea, eb = nan_padded(ra, n)[keep, K.REC_ERR], nan_padded(rb, n)[keep, K.REC_ERR]
        ok = np.isfinite(ea) & np.isfinite(eb)
        xs.append(features(ra, rb, n, cfg.scenario.dt_s)[keep[ok]])
        ys.append(ea[ok] <= eb[ok])
        ws.append(np.abs(ea[ok] ** 2 - eb[ok] ** 2))
    return {"x": np.concatenate(xs), "y": np.concatenate(ys), "w": np.concatenate(ws)}


def fit_selector(examples: list[dict], seed: int = 0, weighted: bool = True):
    """The classifier on every chunk's examples, the weights scaled to a mean of 1 (``weighted``
    False: every example weighs 1)."""
    from raukf_gym.trees import fit_classifier

    x = np.concatenate([e["x"] for e in examples])
    y = np.concatenate([e["y"] for e in examples])
    w = np.concatenate([e["w"] for e in examples]) if weighted else np.ones(len(y))
    return fit_classifier(x, y, w / max(float(np.mean(w)), 1e-300), seed, **TREE_KWARGS), x.shape[0], float(np.mean(y))


def learned_choice(selector, rec_first: np.ndarray, rec_second: np.ndarray, n_samples: int, dt_s: float) -> np.ndarray:
    """Per sample, True where the classifier believes the first filter (probability >= 0.5)."""
    return selector.probability(features(rec_first, rec_second, n_samples, dt_s)) >= 0.5


def dev_cell(scenario: str, n_seeds: int, base_seed: int, extra: bool, selector_json: dict) -> list[dict]:
    """The three filters and the two pairs on one scenario's first ``n_seeds`` development seeds."""
    from raukf_gym.evaluation import nan_padded, policy_from_spec, run_episodes, run_metrics, scenario_draw
    from raukf_gym.filter import kernel as K
    from raukf_gym.trees import BoostedTrees

    selector = BoostedTrees.from_json(selector_json)
    suite = suite_for(base_seed, extra)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    cfg = flatline_env(suite, sc)
    dt = cfg.scenario.dt_s
    seeds = suite.scenario_seeds(scenario, n_seeds)
    runs = {lab: run_episodes(cfg, policy_from_spec(spec, cfg), seeds, scenario_draw(cfg, sc.faults)) for lab, spec in FILTERS.items()}
    core, second = runs["guarded constant"]
    first = runs["re-tuned constant"][1]
    n = core.n_samples
    window = int(round(CHOSEN_WINDOW_S / dt))

    def result(lab, recs, choices=None):
        rows = run_metrics(sc, core if lab not in FILTERS else runs[lab][0], recs)
        out = {"label": lab, "scenario": scenario, "rmse": [r["attitude_rmse_deg"] for r in rows], "fw_max": [r["fault_window_max_deg"] for r in rows]}
        if choices is not None:
            counts = [choice_accuracy(a, b, n, c, scen.faults, dt, sc.fault_tail_s) for a, b, c, scen in zip(first, second, choices, core.scenarios, strict=True)]
            out["accuracy"] = {k: np.sum([m[k] for m in counts], axis=0).tolist() for k in CHOICE_CLASSES}
        return out

    def pair(choices):
        return [pair_records(a, b, n, c) for a, b, c in zip(first, second, choices, strict=True)]

    out = [result(lab, runs[lab][1]) for lab in FILTERS]
    by_innovations = [innovation_choice(a, b, n, window) for a, b in zip(first, second, strict=True)]
    by_learner = [learned_choice(selector, a, b, n, dt) for a, b in zip(first, second, strict=True)]
    out.append(result(INNOVATIONS, pair(by_innovations), by_innovations))
    out.append(result(LEARNED, pair(by_learner), by_learner))
    locked = [(nan_padded(a, n)[:, K.REC_PF_LOCKED] > 0.5) | (nan_padded(b, n)[:, K.REC_PF_LOCKED] > 0.5) for a, b in zip(first, second, strict=True)]
    gated = [np.where(lk, c_learned, c_innov) for lk, c_learned, c_innov in zip(locked, by_learner, by_innovations, strict=True)]
    out.append(result(GATED, pair(gated), gated))
    return out


def main() -> None:
    ap, args = parse_dev_args(
        __doc__.split("\n\n")[0],
        os.path.join(REPO, "results", "learned_select.md"),
        "a smoke run (tests): 2 rollout chunks, 2 seeds of one scenario of the first seed set; not the benchmark",
        lambda ap: (
            ap.add_argument("--train-env", default=os.path.relpath(TRAIN_ENV, REPO), help="the env config of the training rollouts (the filter must be the suites' one)"),
            ap.add_argument("--unweighted", action="store_true", help="every example weighs 1 (default: the difference of the two squared errors)"),
        ),
    )
    from raukf_gym.atomic import write_json_atomic, write_text_atomic
    from raukf_gym.envs.config import env_config_from
    from raukf_gym.validation import ConfigError

    train_env = args.train_env if os.path.isabs(args.train_env) else os.path.join(REPO, args.train_env)
    try:
        if env_config_from(train_env).filter != env_config_from(TRAIN_ENV).filter:
            raise ConfigError(f"--train-env {args.train_env}: its filter differs from {os.path.relpath(TRAIN_ENV, REPO)}'s, the suites' filter here")
    except ConfigError as exc:
        ap.exit(2, f"error: {exc}\n")
    selector_path = os.path.join(os.path.splitext(args.out)[0], "selector.json")
    n_chunks = 2 if args.quick else N_TRAIN // CHUNK
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        examples = list(pool.map(functools.partial(rollout_chunk, train_env=train_env), range(n_chunks)))
        selector, n_examples, share_first = fit_selector(examples, weighted=not args.unweighted)
        t_fit = time.perf_counter() - t0
        seed_sets = [(SEED_SETS[0][0], 2, SEED_SETS[0][2], False)] if args.quick else SEED_SETS
        labels = [*FILTERS, INNOVATIONS, LEARNED, GATED]
        sections, accuracy_rows = [], []
        for name, n, base, extra in seed_sets:
            scenarios = ["unseen_dropout_and_zero"] if args.quick else [s.name for s in suite_for(base, extra).scenarios]
            res = [r for f in [pool.submit(dev_cell, sc, n, base, extra, selector.to_json()) for sc in scenarios] for r in f.result()]
            sections += seed_set_section(name, n, res, scenarios, labels, 20 if args.quick else N_TEST_DRAWS)
            by = {(r["label"], r["scenario"]): r for r in res}
            for lab in (INNOVATIONS, LEARNED, GATED):
                for sc in scenarios:
                    accuracy_rows.append(f"| {name.split(':')[0]} | {lab.partition(', ')[2]} | `{sc}` | {accuracy_cells(by[(lab, sc)]['accuracy'])} |")
    el = time.perf_counter() - t0
    options = (f" --train-env {args.train_env}" if args.train_env != ap.get_default("train_env") else "") + (" --unweighted" if args.unweighted else "")
    cmd = dev_command(ap, args, "learned_select.py", options)
    lines = [
        "# A learned choice between the two filters of a cross-checked pair (development seeds)",
        "",
        f"Made by `{cmd}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s ({t_fit:.0f} s of it the rollouts and the fit). The pair of "
        "`results/innovation_select.md` (the re-tuned constant first, the guarded shipped constant second, 0.2 deg), all in the filter with the "
        "flat-line check. Where the two disagree: the filter whose innovations had the smaller mean square over the last "
        f"{CHOSEN_WINDOW_S:g} s (the twenty-second pass), or the one a classifier believes, everywhere or only while either filter's detector "
        "is in its measurement-fault lockout (the script's docstring: gradient-boosted trees "
        f"{TREE_KWARGS}, fitted on {n_examples} disagreeing samples of {n_chunks * CHUNK} episodes of `{os.path.relpath(train_env, REPO)}`, "
        f"the first filter better on {share_first:.3f} of them, "
        + ("every example weighing 1" if args.unweighted else "weighted by the difference of the two squared errors")
        + f"; `{os.path.relpath(selector_path, REPO)}`). Its inputs: "
        + "; ".join(FEATURES)
        + ". Cells as in `results/innovation_select.md`: the mean RMSE / the reference's, then the mean fault-window maximum / the reference's; "
        "against the shipped constant, then against the re-tuned one. " + paired_episode_text(20 if args.quick else N_TEST_DRAWS) + " "
        "Development seeds only, in no suite.",
        *sections,
        "",
        "## How often each choice believed the better filter where they disagree",
        "",
        "The share of the disagreeing samples on which the believed filter had the smaller true attitude error (truth, read here as a metric "
        "only), of that many samples; in a magnetometer fault's or a gyro fault's metric window, or in none.",
        "",
        "| seed set | choice | scenario | " + " | ".join(CHOICE_CLASSES) + " |",
        "|---|---|---|" + "---|" * len(CHOICE_CLASSES),
        *accuracy_rows,
    ]
    os.makedirs(os.path.dirname(selector_path), exist_ok=True)
    write_json_atomic(selector_path, {**selector.to_json(), "features": list(FEATURES), "tree_kwargs": TREE_KWARGS, "train_env": os.path.relpath(train_env, REPO)})
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} and {selector_path} ({el:.0f} s)")


if __name__ == "__main__":
    main()
