"""Sensitivity of the paper benchmark to its assumed values (spec section 5: report it).

    python benchmarks/sensitivity.py            # -> results/benchmark/sensitivity.md

Each row reruns the whole benchmark (20 paired seeds, nominal and fault) with one assumed value
changed; the paper settings themselves stay as they are in the default row.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from raukf_gym.atomic import write_text_atomic  # noqa: E402
from raukf_gym.benchmark import _mean, run_benchmark  # noqa: E402
from raukf_gym.config import load_config  # noqa: E402

CASES = [
    ("default (configs/paper.yaml)", []),
    ("gamma = 0.1", ["filter.gamma=0.1"]),
    ("gamma = 0.001", ["filter.gamma=0.001"]),
    ("slow tumble, initial rate (0.001, -0.0011, 0.002) rad/s", ["scenario.spacecraft.initial_rate_rad_s=[0.001,-0.0011,0.002]"]),
    ("faster tumble, initial rate (0.01, 0.01, 0.01) rad/s", ["scenario.spacecraft.initial_rate_rad_s=[0.01,0.01,0.01]"]),
    ("Q floors 100x lower", ["filter.q_floor.q_q_rad2=1e-18", "filter.q_floor.q_gb_rad2_s2=1e-24", "filter.q_floor.q_mb_nT2=1e-8"]),
    ("alpha = 0.001 (threshold 16.27)", ["filter.alpha=0.001"]),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--out", default=os.path.join(REPO, "results", "benchmark", "sensitivity.md"))
    ap.add_argument("--quick", action="store_true", help="a smoke run (tests): 1 seed, the first case; the numbers are not the benchmark's")
    args = ap.parse_args()
    cases = CASES[:1] if args.quick else CASES
    if args.quick:
        args.seeds = 1
    head = (
        "| case | UKF RMSE | RAUKF RMSE | oracle RMSE | UKF fault max | RAUKF fault max | oracle fault max "
        "| RAUKF Q_q (x, median last 10000 s) | claims passed |\n|---|---|---|---|---|---|---|---|---|"
    )
    rows = []
    t0 = time.perf_counter()
    for label, overrides in cases:
        cfg = load_config(None, overrides + [f"benchmark.seeds={args.seeds}"])
        res = run_benchmark(cfg, progress=False)
        passed = sum(bool(c["passed"]) for c in res.claims)
        failed = [c["id"] for c in res.claims if c["passed"] is False]
        m = lambda s, v, k, res=res: _mean(res, s, v, k)  # noqa: E731
        rows.append(
            f"| {label} | {m('nominal', 'ukf', 'ss_rmse_deg'):.4f} | {m('nominal', 'raukf', 'ss_rmse_deg'):.4f} "
            f"| {m('nominal', 'oracle', 'ss_rmse_deg'):.4f} | {m('fault', 'ukf', 'fault_window_max_deg'):.3f} "
            f"| {m('fault', 'raukf', 'fault_window_max_deg'):.4f} | {m('fault', 'oracle', 'fault_window_max_deg'):.3f} "
            f"| {m('nominal', 'raukf', 'converged_q_q_x'):.3g} | {passed}/{len(res.claims)}"
            + (f" (failed: {', '.join(failed)})" if failed else "")
            + " |"
        )
        print(rows[-1], flush=True)
    text = "\n".join(
        [
            "# Sensitivity of the paper benchmark to the assumed values",
            "",
            f"Made by `python benchmarks/sensitivity.py {'--quick' if args.quick else f'--seeds {args.seeds}'}` "
            f"({time.strftime('%Y-%m-%d', time.gmtime())}, {time.perf_counter() - t0:.0f} s). "
            f"Means over {args.seeds} paired seeds; RMSE = steady-state attitude RMSE (10000-30000 s) [deg], "
            "fault max = maximum attitude error in 30000-31500 s [deg] of the fault scenario.",
            "",
            head,
            *rows,
            "",
        ]
    )
    write_text_atomic(args.out, text)


if __name__ == "__main__":
    main()
