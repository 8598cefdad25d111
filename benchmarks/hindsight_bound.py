"""How far below the best constant a constant tuned per scenario, in hindsight, goes in the filter
whose suspect lockout is 500 s: an Optuna search per scenario of ``configs/scenarios/
validation_dt25_suspect_500.yaml`` on the very seeds that score it.

    python benchmarks/hindsight_bound.py    # -> results/hindsight_bound.md (about 15 minutes on 2 cores)

``rise_time.md`` (third table) takes per scenario the best of 15 constants: 0.854 x the best
constant over the suite, at issue 11's 0.85 x target. A finer search can only go lower, so this
asks how much lower. Per scenario a study (TPE, sampler seed 0) over every learned parameter of
``train_dt25_suspect_500.yaml`` (actions in [-1, 1], the env's own ranges) starts with the best
constant and the 14 other constants of that table, then runs TPE trials; each trial is scored by
``run_scenario`` (the suite's own metric: mean attitude RMSE over the scenario's window, lost
runs counted) on the scenario's first ``--seeds`` seeds. The constant is fitted to the seeds that
score it, so the result is optimistic: a bound on what a policy that knew the scenario (and its
episodes) from the first decision could reach with one setting for the whole episode, not a
policy. The best constant's RMSE must equal ``results/validation_suspect_500/runs.csv`` to 1e-6
(checked).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from benchmarks.campaign_args import check_campaign_episodes, constant_values, parse_campaign_args, scenario_episodes  # noqa: E402
from benchmarks.suite_headroom import CONSTANTS  # noqa: E402

SUITE = os.path.join(REPO, "configs", "scenarios", "validation_dt25_suspect_500.yaml")
CONSTANT = os.path.join(REPO, "results", "tuning_suspect_500", "best_constant.json")
RUNS = os.path.join(REPO, "results", "validation_suspect_500", "runs.csv")
#: the trials every study starts with: rise_time.md's constants (the best constant with these values changed)
START: dict[str, dict] = {label: changes for label, policy, changes in CONSTANTS if policy is None}


def tune_scenario(scenario: str, n_seeds: int, n_trials: int) -> dict:
    """One scenario's study: the best constant's mean RMSE, the best trial's, its values and which trial found it."""
    import optuna

    from raukf_gym.evaluation import run_scenario
    from raukf_gym.policies import ConstantPolicy

    suite, sc, seeds = scenario_episodes(SUITE, scenario, n_seeds)
    values0 = constant_values(CONSTANT)
    holder: dict = {}

    def score(values: dict) -> tuple[float, list[float]]:
        def make(cfg):
            holder["cfg"] = cfg  # the scenario's env config: its action ranges and centres
            return ConstantPolicy(env_cfg=cfg, **values)

        rows = run_scenario(suite, sc, make, "trial", seeds)
        rmse = [float(r["attitude_rmse_deg"]) for r in rows]
        return float(np.mean(rmse)), rmse

    const_mean, const_rmse = score(values0)
    cfg = holder["cfg"]
    action, centers = cfg.action, cfg.centers()
    learned = action.learned()

    def values_of(params: dict) -> dict:
        """Trial actions -> settings; a range end reached by rounding is the end itself (inf, the response off, stays)."""
        out = {}
        for k in learned:
            p, v = getattr(action, k), float(getattr(action, k).to_value(params[f"a_{k}"], centers[k]))
            out[k] = v if not np.isfinite(v) else min(max(v, p.lo), p.hi)
        return out

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=0))
    for changes in START.values():
        target = {**values0, **changes}
        study.enqueue_trial({f"a_{k}": float(np.clip(getattr(action, k).to_action(target[k], centers[k]), -1.0, 1.0)) for k in learned})
    study.optimize(lambda tr: score(values_of({f"a_{k}": tr.suggest_float(f"a_{k}", -1.0, 1.0) for k in learned}))[0], n_trials=n_trials)
    best = study.best_trial
    return {
        "scenario": scenario,
        "seeds": [int(s) for s in seeds],
        "constant": const_mean,
        "constant_rmse": const_rmse,
        "start_best": min(t.value for t in study.trials[: len(START)]),
        "best": float(best.value),
        "best_trial": best.number,
        "values": values_of(best.params),
    }


def main() -> None:
    quick = "a smoke run (tests): 1 seed, one scenario, the start trials and one more; not the benchmark"

    def add_trials(ap: argparse.ArgumentParser) -> None:
        ap.add_argument("--trials", type=int, default=50, help=f"trials per scenario (the first {len(START)} are the start constants)")

    args = parse_campaign_args(__doc__.split("\n\n")[0], os.path.join(REPO, "results", "hindsight_bound.md"), quick, add_arguments=add_trials)
    if args.trials < len(START):
        print(f"error: --trials {args.trials}: at least {len(START)} (the start constants)", file=sys.stderr)
        raise SystemExit(2)
    from raukf_gym.atomic import write_text_atomic
    from raukf_gym.evaluation import load_suite

    scenarios = [s.name for s in load_suite(SUITE).scenarios]
    if args.quick:
        scenarios, args.seeds, args.trials = ["large_gyro_bias_step"], 1, len(START) + 1
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        res = {r["scenario"]: r for r in pool.map(tune_scenario, scenarios, [args.seeds] * len(scenarios), [args.trials] * len(scenarios))}
    el = time.perf_counter() - t0
    check_campaign_episodes(RUNS, "best_constant", [(sc, r["seeds"], r["constant_rmse"]) for sc, r in res.items()], "the best constant")
    const_sum = sum(r["constant"] for r in res.values())
    lines = [
        "# A constant tuned per scenario in hindsight, in the filter whose suspect lockout is 500 s",
        "",
        f"Made by `python benchmarks/hindsight_bound.py{' --quick' if args.quick else ''}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s: "
        f"per scenario of `configs/scenarios/validation_dt25_suspect_500.yaml`, {args.trials} Optuna trials (the first {len(START)} "
        f"rise_time.md's constants) on its first {args.seeds} seeds, the seeds that score it (optimistic: a bound, not a policy). "
        "The best constant's RMSE equals `results/validation_suspect_500/runs.csv` to 1e-6 (checked).",
        "",
        "| scenario | best constant [deg] | best of the start constants (x) | tuned in hindsight (x) | found at trial | its values |",
        "|---|---|---|---|---|---|",
    ]
    for sc in scenarios:
        r = res[sc]
        vals = ", ".join(f"{k} {v:.3g}" for k, v in r["values"].items())
        lines.append(f"| `{sc}` | {r['constant']:.4g} | {r['start_best'] / r['constant']:.3f} | {r['best'] / r['constant']:.3f} | {r['best_trial']} | {vals} |")
    start_sum, best_sum = sum(r["start_best"] for r in res.values()), sum(r["best"] for r in res.values())
    lines += [
        f"| **suite mean** | {const_sum / len(res):.4g} | {start_sum / const_sum:.3f} | {best_sum / const_sum:.3f} | | |",
        "",
        f"Over the suite a constant chosen per scenario in hindsight reaches {best_sum / const_sum:.3f} x the best constant "
        f"({start_sum / const_sum:.3f} x from the start constants alone; issue 11's target is 0.85 x).",
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
