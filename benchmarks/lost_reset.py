"""Re-initialising lost filters (``EnvConfig.lost_reset``) on development seeds: what it does to the
best constant per scenario, and how far it calms the lost states' sensitivity to a small change of
the settings (the reason the per-scenario target of issue 11 is hard to judge on 10 seeds).

    python benchmarks/lost_reset.py      # -> results/lost_reset.md (5-6 minutes on 2 cores)

Cases: the tuned best constant (``results/tuning/best_constant.json``) and the same with gamma x 1.1
(``verdict_sensitivity.md``'s largest step), each without and with the reset at its defaults
(:class:`raukf_gym.envs.config.LostResetConfig`), plus two variants of the reset that show why
its gate reads the raw field magnitude and its P a larger gyro-bias sigma: no gate at all, and a
gyro-bias sigma of P0's 1 deg/h; and two stricter gates: no reset during the first 4000 s (the
initial acquisition), and none within 2000 s of an interval with a faulty field magnitude.
Development seeds only (9000 + 100 k + i for the validation suite's scenario k, as
``suite_headroom.py``'s and ``lost_rule_gates.py``'s): no suite, training stream or tuning uses
them. Mean attitude RMSE [deg] over each scenario's window, fault-window maximum where the
scenario has a fault; lost runs count as every evaluation counts them.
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

# the same constant, suite, development seeds and scenarios as the lost-state rules
from benchmarks.lost_rule_gates import BEST, DEV_BASE_SEED, DEV_STRIDE, SCENARIOS, SUITE, mean_table  # noqa: E402

#: label -> (gamma factor, LostResetConfig overrides or None for no reset)
CASES: dict[str, tuple[float, dict | None]] = {
    "best constant": (1.0, None),
    "best constant, gamma x 1.1": (1.1, None),
    "reset (defaults)": (1.0, {}),
    "reset, gamma x 1.1": (1.1, {}),
    "reset without the field gate": (1.0, {"field_gate_nT": 1e6}),
    "reset, gyro-bias sigma 1 deg/h (P0's)": (1.0, {"gyro_bias_sigma_deg_h": 1.0}),
    "reset, not before 4000 s": (1.0, {"after_s": 4000.0}),
    "reset, the field healthy for 2000 s before": (1.0, {"field_lookback_s": 2000.0}),
    "reset, both": (1.0, {"after_s": 4000.0, "field_lookback_s": 2000.0}),
}


def run_case(label: str, scenario: str, seeds: int) -> tuple[str, str, list[float], list[float], int, int]:
    from raukf_gym.envs.config import LostResetConfig, env_config_from
    from raukf_gym.evaluation import load_suite, resolve_input, run_scenario
    from raukf_gym.policies import ConstantPolicy

    suite = load_suite(SUITE)
    k = [s.name for s in suite.scenarios].index(scenario)
    sc = suite.scenarios[k]
    gamma_factor, reset = CASES[label]
    base = env_config_from(resolve_input(suite.env_config))
    if reset is not None:
        base = dataclasses.replace(base, lost_reset=LostResetConfig(enabled=True, **reset))
    values = dict(json.load(open(BEST))["values"])
    values["gamma"] *= gamma_factor
    seed_list = [DEV_BASE_SEED + DEV_STRIDE * k + i for i in range(seeds)]
    rows = run_scenario(suite, sc, lambda env_cfg: ConstantPolicy(env_cfg=env_cfg, **values), label, seed_list, base)
    return (label, scenario, [r["attitude_rmse_deg"] for r in rows], [r["fault_window_max_deg"] for r in rows],
            int(sum(r["lost_resets"] for r in rows)), int(sum(r["lost"] for r in rows)))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=100, help="development seeds per scenario (default: %(default)s)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=os.path.join(REPO, "results", "lost_reset.md"))
    ap.add_argument("--quick", action="store_true", help="a smoke run (tests): 1 seed, 2 scenarios, 2 cases; not the benchmark")
    args = ap.parse_args()
    from raukf_gym.atomic import write_text_atomic
    from raukf_gym.envs.config import LostResetConfig

    for flag, value in (("--seeds", args.seeds), ("--workers", args.workers)):
        if value < 1:
            print(f"error: {flag} {value} is out of range: allowed >= 1", file=sys.stderr)
            sys.exit(2)
    os.environ.setdefault("RAUKF_GYM_THREADS", "1")  # one process per core
    cases, scenarios = list(CASES), list(SCENARIOS)
    if args.quick:
        cases, scenarios, args.seeds, args.workers = ["best constant", "reset (defaults)"], ["r_mismatch", "large_bias_step"], 1, 1
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        res = [f.result() for f in [pool.submit(run_case, c, s, args.seeds) for s in scenarios for c in cases]]
    el = time.perf_counter() - t0
    by = {(c, s): (rmse, fw, resets, lost) for c, s, rmse, fw, resets, lost in res}
    d = LostResetConfig()
    lines = [
        "# Re-initialising lost filters: the best constant on development seeds",
        "",
        f"Made by `python benchmarks/lost_reset.py{' --quick' if args.quick else ''}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. "
        f"{args.seeds} development seeds per scenario (scenario k of `configs/scenarios/validation.yaml`: {DEV_BASE_SEED} + {DEV_STRIDE} k + i). "
        f"The reset's defaults (`LostResetConfig`): slow NIS >= {d.nis_ratio:g} x healthy for {d.for_s:g} s, at least {d.cooldown_s:g} s apart, "
        f"not while the raw field magnitude | |y| - |B_ref| | has averaged {d.field_gate_nT:g} nT or more on an interval since the filter was "
        f"last below the trigger; P back to P0 with a gyro-bias sigma of {d.gyro_bias_sigma_deg_h:g} deg/h, Q to Q0, estimates kept.",
        "",
        "Mean attitude RMSE [deg] per scenario; resets over the scenario's episodes in brackets.",
        "",
        *mean_table(cases, scenarios, {k: v[0] for k, v in by.items()}, {k: v[2] for k, v in by.items()}),
    ]
    faulted = [s for s in scenarios if np.isfinite(by[(cases[0], s)][1]).any()]
    if faulted:
        lines += ["", "Mean fault-window maximum [deg]:", "", "| case | " + " | ".join(faulted) + " |", "|---|" + "---|" * len(faulted)]
        for c in cases:
            lines.append(f"| {c} | " + " | ".join(f"{float(np.nanmean(by[(c, s)][1])):.4g}" for s in faulted) + " |")
    pairs = [("best constant", "best constant, gamma x 1.1"), ("reset (defaults)", "reset, gamma x 1.1")]
    pairs = [p for p in pairs if p[0] in cases and p[1] in cases]
    if pairs:
        lines += ["", "Sensitivity: the scenario mean with gamma x 1.1 over the same case's at gamma x 1 (RMSE):", "",
                  "| cases | " + " | ".join(scenarios) + " |", "|---|" + "---|" * len(scenarios)]  # fmt: skip
        for a, b in pairs:
            lines.append(f"| {b} / {a} | " + " | ".join(f"{np.mean(by[(b, s)][0]) / np.mean(by[(a, s)][0]):.3f}" for s in scenarios) + " |")
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
