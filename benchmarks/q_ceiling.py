"""Does a ceiling on the adapted Q rescue the Q-adapting filter from an R that is too small?
The evidence behind RAUKF-v2's ``q_max_ratio`` (issue 11), on the validation suite only.

    python benchmarks/q_ceiling.py        # -> results/q_ceiling.md (about 10 minutes on 2 cores)

The RAUKF-v1 best constant (``results/evaluation_history/v1_tuning/best_constant.json``, tuned
without a ceiling) runs every validation scenario on 10 paired seeds through the env, with the
ceiling at 1, 10 and 100 x Q0 either in force from the first decision (the env's default,
``action.q_max_ratio.hold: false``) or held off during the 4000-s start-up hold like the other
parameters (``hold: true``). The paper settings and the RUKF (no Q adaptation) are the yardsticks.
Lost runs count as every evaluation counts them (``raukf_gym.metrics``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

V1_BEST = os.path.join(REPO, "results", "evaluation_history", "v1_tuning", "best_constant.json")
SUITE = os.path.join(REPO, "configs", "scenarios", "validation.yaml")
#: (label, policy, ceiling x Q0 or None, ceiling held during the start-up)
CASES = [
    ("paper", "paper", None, False),
    ("RUKF (no Q adaptation)", "r_only", None, False),
    ("v1 best constant, no ceiling", "constant", None, False),
    ("+ ceiling 1 x Q0 from the start", "constant", 1.0, False),
    ("+ ceiling 10 x Q0 from the start", "constant", 10.0, False),
    ("+ ceiling 100 x Q0 from the start", "constant", 100.0, False),
    ("+ ceiling 1 x Q0 after the hold", "constant", 1.0, True),
    ("+ ceiling 10 x Q0 after the hold", "constant", 10.0, True),
]


def run_case(case: tuple, scenario: str, seeds: int) -> dict:
    from raukf_gym.evaluation import load_suite, run_scenario
    from raukf_gym.policies import ConstantPolicy, make_policy

    label, policy, ratio, held = case
    suite = load_suite(SUITE)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    values = {k: v for k, v in json.load(open(V1_BEST))["values"].items()}
    if ratio is not None:
        values["q_max_ratio"] = ratio

    def make(env_cfg):
        return ConstantPolicy(env_cfg=env_cfg, **values) if policy == "constant" else make_policy(policy, env_cfg)

    base = None
    if held:
        from raukf_gym.envs.config import env_config_from

        cfg = env_config_from(os.path.join(REPO, suite.env_config))
        base = dataclasses.replace(cfg, action=dataclasses.replace(cfg.action, q_max_ratio=dataclasses.replace(cfg.action.q_max_ratio, hold=True)))
    rows = run_scenario(suite, sc, make, label, [suite.base_seed + i for i in range(seeds)], base=base)
    r = np.array([x["attitude_rmse_deg"] for x in rows])
    return {"case": label, "scenario": scenario, "mean": float(r.mean()), "median": float(np.median(r)), "lost": int(sum(x["lost"] for x in rows))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join(REPO, "results", "q_ceiling.md"))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scenarios", nargs="*", default=None, help="validation scenarios (default: all)")
    ap.add_argument("--quick", action="store_true", help="a smoke run (tests): one seed of one scenario; the numbers are not the benchmark's")
    args = ap.parse_args()
    if args.quick:
        args.seeds, args.scenarios, args.workers = 1, ["train_like_nominal"], 1
    from raukf_gym.atomic import write_text_atomic
    from raukf_gym.evaluation import load_suite

    os.environ.setdefault("RAUKF_GYM_THREADS", "1")  # one process per core
    names = args.scenarios or [s.name for s in load_suite(SUITE).scenarios]
    t0 = time.perf_counter()
    jobs = [(c, s) for s in names for c in CASES]
    with ProcessPoolExecutor(args.workers) as pool:
        res = list(pool.map(run_case, [c for c, _ in jobs], [s for _, s in jobs], [args.seeds] * len(jobs)))
    el = time.perf_counter() - t0
    by = {(r["case"], r["scenario"]): r for r in res}
    lines = [
        "# A ceiling on the adapted Q under an R that is too small (issue 11, RAUKF-v2's `q_max_ratio`)",
        "",
        f"Made by `python benchmarks/q_ceiling.py` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. Validation suite only "
        f"(`configs/scenarios/validation.yaml`, {args.seeds} paired seeds per scenario). The RAUKF-v1 best constant "
        "(`evaluation_history/v1_tuning/best_constant.json`, tuned without a ceiling) with the ceiling in force from the first "
        "decision or only after the 4000-s start-up hold. Mean attitude RMSE [deg] over each scenario's window (lost runs in brackets).",
        "",
        "| case | " + " | ".join(names) + " | suite mean |",
        "|---|" + "---|" * (len(names) + 1),
    ]
    for c in CASES:
        cells = [f"{by[(c[0], s)]['mean']:.3g} ({by[(c[0], s)]['lost']})" for s in names]
        suite_mean = np.mean([by[(c[0], s)]["mean"] for s in names])
        lines.append(f"| {c[0]} | " + " | ".join(cells) + f" | {suite_mean:.3g} |")
    lines += [
        "",
        "The Q adaptation reads innovations larger than predicted as process noise; with the true noise at 2-3x the",
        "filter's R it grows Q until the attitude about the field is unconstrained. A ceiling stops that; it has to be",
        "in force during the start-up hold, which is when the runaway loses the filter.",
        "",
    ]
    write_text_atomic(args.out, "\n".join(lines))
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
