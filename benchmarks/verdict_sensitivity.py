"""How sensitive is a per-scenario verdict to a small change of the policy: the best constant
against itself with gamma multiplied by (1 + eps), on the validation holdout's paired seeds.

    python benchmarks/verdict_sensitivity.py    # -> results/verdict_sensitivity.md (about 6 minutes on 2 cores)

Issue 11's per-scenario target (no scenario more than 5 % worse than the best constant) is judged
on 10 seeds per scenario, and a few lost episodes decide the heavy-tailed scenarios. This script
asks how far a change that no one would call a different policy moves that verdict: each
perturbed constant is the tuned best constant (``results/tuning/best_constant.json``) with gamma
multiplied by (1 + eps), every other setting unchanged, on the same episodes as the constant.
eps = 1e-6 is a change in the last digits a learned policy's output carries anyway; 1e-2 and 1e-1
are 0.003 and 0.030 of an action unit (gamma's action +1 is 1.37 decades above the constant's
value), well inside the learned picks' typical departures from action 0. Per scenario: the ratio of mean
RMSE to the constant's with its paired bootstrap 95 % CI, the share of episodes whose RMSE moved
by more than 1 %, and, as ``target_resolution.py`` does for the learned picks, how often a test
campaign of 10 of these episodes would find the scenario within 5 % (RMSE and fault-window
maximum). eps = 0 is the control: it must give ``evaluate``'s ``best_constant`` episodes exactly.

Seeds: ``configs/scenarios/validation_holdout.yaml``'s (50 per scenario), the population the
learned picks were measured on; no decision is taken here.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from benchmarks.target_resolution import resolution, resolution_cells  # noqa: E402

BEST = os.path.join(REPO, "results", "tuning", "best_constant.json")
SUITE = os.path.join(REPO, "configs", "scenarios", "validation_holdout.yaml")
EPS = (0.0, 1e-6, 1e-3, 1e-2, 1e-1)  # relative change of gamma; 0: the control
MOVED = 0.01  # an episode "moved" when its RMSE changed by more than this fraction
TEST_SEEDS = 10  # issue 11's test campaign: 10 paired seeds per scenario


def run_case(eps: float | None, scenario: str, seeds: int) -> tuple[float | None, str, np.ndarray]:
    """(eps, scenario, (seeds, 2) RMSE and fault-window maximum [deg]; NaN where no fault window).
    eps None: ``evaluate``'s own ``best_constant`` policy, the reference."""
    from raukf_gym.evaluation import load_suite, policy_from_spec, run_scenario
    from raukf_gym.policies import ConstantPolicy

    suite = load_suite(SUITE)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    values = json.load(open(BEST))["values"]
    if eps is None:
        make = lambda env_cfg: policy_from_spec("best_constant:" + BEST, env_cfg)  # noqa: E731
    else:
        values = {**values, "gamma": values["gamma"] * (1.0 + eps)}
        make = lambda env_cfg: ConstantPolicy(env_cfg=env_cfg, **values)  # noqa: E731
    rows = run_scenario(suite, sc, make, f"eps={eps}", suite.scenario_seeds(sc.name)[:seeds])
    return eps, scenario, np.array([[r["attitude_rmse_deg"], r["fault_window_max_deg"]] for r in rows], dtype=float)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=50, help="holdout seeds per scenario (default: %(default)s)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--reps", type=int, default=4000, help="bootstrap resamples (default: %(default)s)")
    ap.add_argument("--out", default=os.path.join(REPO, "results", "verdict_sensitivity.md"))
    ap.add_argument("--quick", action="store_true", help="a smoke run (tests): 4 seeds, 2 scenarios, eps 0 and 1e-6; not the benchmark")
    args = ap.parse_args()
    from raukf_gym.atomic import write_text_atomic
    from raukf_gym.evaluation import load_suite

    os.environ.setdefault("RAUKF_GYM_THREADS", "1")  # one process per core
    scenarios, eps_list = [s.name for s in load_suite(SUITE).scenarios], list(EPS)
    if args.quick:
        scenarios, eps_list, args.seeds, args.reps = ["paper_nominal", "large_gyro_bias_step"], [0.0, 1e-6], 4, 200
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        res = [f.result() for f in [pool.submit(run_case, e, s, args.seeds) for s in scenarios for e in [None, *eps_list]]]
    el = time.perf_counter() - t0
    by = {(e, s): m for e, s, m in res}
    for s in scenarios:  # the control: eps = 0 gives evaluate's best_constant episodes exactly
        if not np.array_equal(by[(0.0, s)], by[(None, s)], equal_nan=True):
            raise SystemExit(f"error: eps = 0 differs from the best_constant policy on {s}; nothing written")
    rng = np.random.default_rng(0)
    lines = [
        "# How far a small change of the policy moves the per-scenario verdict: the best constant against itself, gamma x (1 + eps)",
        "",
        f"Made by `python benchmarks/verdict_sensitivity.py{' --quick' if args.quick else ''}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. "
        f"{args.seeds} paired seeds per scenario of `configs/scenarios/validation_holdout.yaml`; the tuned best constant with gamma "
        "multiplied by 1 + eps, every other setting unchanged. Ratio: mean RMSE / the constant's, paired bootstrap 95 % CI over "
        f"episodes ({args.reps} resamples); fault-window max ratio: the same for the mean fault-window maximum; "
        f"moved: episodes whose RMSE changed by more than {MOVED:.0%}; P(pass): how often "
        f"{TEST_SEEDS} of these episodes would find the scenario within 5 % (RMSE and fault-window maximum), issue 11's "
        "per-scenario target; range: the 2.5-97.5 % range of the RMSE ratio on 10 episodes. eps = 0 reproduces the episodes of "
        "`evaluate`'s `best_constant` exactly (checked).",
        "",
    ]
    for eps in [e for e in eps_list if e > 0]:
        head = (f"| scenario | constant RMSE [deg] | ratio [95 % CI] | fault-window max ratio | moved | P(pass) on {TEST_SEEDS} seeds "
                f"| ratio range on {TEST_SEEDS} seeds |")  # fmt: skip
        lines += [f"## eps = {eps:g}", "", head, "|---|---|---|---|---|---|---|"]
        p_all = 1.0
        for s in scenarios:
            base, pert = by[(0.0, s)], by[(eps, s)]
            r = resolution(pert, base, TEST_SEEDS, args.reps, rng)
            moved = float(np.mean(np.abs(pert[:, 0] / base[:, 0] - 1.0) > MOVED))
            p_all *= r["p_pass"]
            ratio, fw, p_pass, small_range = resolution_cells(r)
            lines.append("| " + " | ".join([s, f"{float(np.mean(base[:, 0])):.4g}", ratio, fw, f"{moved:.2f}", p_pass, small_range]) + " |")
        lines += [f"| every scenario | | | | | {p_all:.3f} | |", ""]
    write_text_atomic(args.out, "\n".join(lines))
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
