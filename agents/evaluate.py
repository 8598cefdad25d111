"""Paired-seed evaluation of policies over a scenario suite.

    raukf-gym evaluate --suite configs/scenarios/test.yaml \\
        --policies paper ukf q_only r_only oracle best_constant model:results/runs/ppo_main \\
        --seeds 10 --out results/evaluation --workers 2

Policies: ``paper``, ``ukf``, ``q_only``, ``r_only``, ``oracle``, ``random``,
``constant:gamma=G,chi2_threshold=T``, ``best_constant[:PATH]`` (default
results/tuning/best_constant.json) and ``model:RUN_DIR`` (a saved SB3 model with its
VecNormalize statistics). Writes ``runs.csv`` (one row per scenario, policy and seed),
``summary.md`` / ``summary.json`` (mean, 95 % CI, paired difference from the paper policy with a
Wilcoxon test, the targets) and ``fig_<scenario>.png``. The suite format: configs/README.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agents.common import repo_path  # noqa: E402

DEFAULT_POLICIES = ["paper", "ukf", "q_only", "r_only", "oracle", "best_constant", "model:results/runs/ppo_main"]


def evaluate(suite_path: str, policies: list[str], seeds: int | None, out: str, workers: int, command: str, progress: bool = True) -> list[str]:
    from raukf_gym.evaluation import load_suite, policy_from_spec, run_campaign, scenario_env_config, write_outputs

    suite = load_suite(repo_path(suite_path))
    # check every policy spec before any episode runs (a missing model fails here, not mid-run)
    env_cfg = scenario_env_config(suite, suite.scenarios[0])
    for spec in policies:
        policy_from_spec(spec, env_cfg)
    t0 = time.time()
    rows = run_campaign(suite, policies, seeds=seeds, workers=workers, progress=progress)
    paths = write_outputs(rows, suite, out, command, time.time() - t0)
    print(f"evaluated {len(policies)} policies x {len(suite.scenarios)} scenarios x {seeds or suite.seeds} seeds in {time.time() - t0:.0f} s -> {out}")
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="configs/scenarios/test.yaml")
    ap.add_argument("--policies", nargs="+", default=DEFAULT_POLICIES)
    ap.add_argument("--seeds", type=int, default=None, help="paired seeds per scenario (default: the suite's)")
    ap.add_argument("--out", default="results/evaluation")
    ap.add_argument("--workers", type=int, default=2, help="processes (one (scenario, policy) job each)")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    command = "raukf-gym evaluate " + " ".join(argv if argv is not None else sys.argv[1:])
    evaluate(a.suite, a.policies, a.seeds, repo_path(a.out) if not os.path.isabs(a.out) else a.out, a.workers, command, progress=not a.quiet)
    return 0


if __name__ == "__main__":
    sys.exit(main())
