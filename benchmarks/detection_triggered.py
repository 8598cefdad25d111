"""The clairvoyant switch's setting, triggered by the filter's own process-fault detector: the best
constant with less R scaling (or faster Q adaptation) for a while after each detection, on the
selection episodes of ``configs/scenarios/validation_dt25.yaml`` (a decision every 25 s).

    python benchmarks/detection_triggered.py    # -> results/detection_triggered.md (about 1 minute on 2 cores)

``suite_headroom.md`` switches the chi-square threshold to 1000 at a gyro-bias step's true onset
(the truth: a bound, not a policy) and takes ``large_gyro_bias_step`` from 5.39 to 1.87 deg. No
learner has found that answer (passes 2-11 of issue 11, results/README.md). This asks whether
the observation can trigger it at all: each rule reads only the observation entry
``pf_since_detection`` and sets the changed values while the last detection is less than its
window ago, the best constant otherwise. Per rule and scenario: the mean RMSE and the mean
fault-window maximum as ratios to the constant's, and the share of decisions on which the rule
was on. A second table asks whether the timing is what the detector misses: the clairvoyant
switch itself (threshold 1000 for 1000 s, reading the true onset: a bound, not a policy), started
0-400 s after the onset, on the two gyro-bias-step scenarios. The constant's RMSE must equal ``evaluate``'s in
``results/validation_one_sided_final/runs.csv`` to 1e-6 (checked). No decision rests on it.
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from benchmarks.campaign_args import check_campaign_episodes, constant_values, parse_campaign_args, ratio_rows, scenario_episodes  # noqa: E402
from benchmarks.suite_headroom import DetectionRule, OnsetSwitch  # noqa: E402

SUITE = os.path.join(REPO, "configs", "scenarios", "validation_dt25.yaml")
RUNS = os.path.join(REPO, "results", "validation_one_sided_final", "runs.csv")
CONSTANT = os.path.join(REPO, "results", "tuning", "best_constant.json")
#: label -> (the values changed while on, the window after a detection [s])
RULES: dict[str, tuple[dict, float]] = {
    "threshold 1000 for 1000 s after a detection": ({"chi2_threshold": 1000.0}, 1000.0),
    "threshold 1000 for 300 s after a detection": ({"chi2_threshold": 1000.0}, 300.0),
    "threshold 30 for 1000 s after a detection": ({"chi2_threshold": 30.0}, 1000.0),
    "gamma 0.3 for 1000 s after a detection": ({"gamma": 0.3}, 1000.0),
}

#: the clairvoyant switch of suite_headroom.md (changes, window [s]) and the delays after the true onset [s]
SWITCH: tuple[dict, float] = ({"chi2_threshold": 1000.0}, 1000.0)
SWITCH_DELAYS_S = (0.0, 50.0, 100.0, 200.0, 400.0)
SWITCH_SCENARIOS = ("gyro_bias_step", "large_gyro_bias_step")


def run_rule(label: str, scenario: str, n_seeds: int) -> dict:
    """One rule (or ``constant``) on one scenario's first ``n_seeds`` selection seeds."""
    from raukf_gym.evaluation import run_scenario
    from raukf_gym.policies import ConstantPolicy

    suite, sc, seeds = scenario_episodes(SUITE, scenario, n_seeds)
    values = constant_values(CONSTANT)
    made = []

    def make(env_cfg):
        if label == "constant":
            p = ConstantPolicy(env_cfg=env_cfg, **values)
        elif label.startswith("switch+"):
            p = OnsetSwitch(env_cfg, values, *SWITCH, seeds, delay_s=float(label[len("switch+") :]))
        else:
            p = DetectionRule(env_cfg, values, *RULES[label])
        made.append(p)
        return p

    rows = run_scenario(suite, sc, make, label, seeds)
    p = made[0]
    return {
        "label": label,
        "scenario": scenario,
        "seeds": [int(s) for s in seeds],
        "rmse": [float(r["attitude_rmse_deg"]) for r in rows],
        "fw_max": [float(r["fault_window_max_deg"]) for r in rows],
        "on": p.decisions_on / p.decisions if isinstance(p, DetectionRule) and p.decisions else 0.0,
    }


def switch_row(by: dict, label: str, name: str) -> str:
    """A row of the late-switch table: per step scenario, mean RMSE and fault-window maximum, each x the constant's."""

    def cell(sc: str) -> str:
        r, c = by[(label, sc)], by[("constant", sc)]
        m, f = np.mean(r["rmse"]), np.mean(r["fw_max"])
        return f"{m:.4g} ({m / np.mean(c['rmse']):.3f}); {f:.4g} ({f / np.mean(c['fw_max']):.3f})"

    return "| " + " | ".join([name, *(cell(sc) for sc in SWITCH_SCENARIOS)]) + " |"


def main() -> None:
    quick = "a smoke run (tests): 1 seed, the first rule; not the benchmark"
    args = parse_campaign_args(__doc__.split("\n\n")[0], os.path.join(REPO, "results", "detection_triggered.md"), quick)
    from raukf_gym.atomic import write_text_atomic
    from raukf_gym.evaluation import load_suite

    labels, delays = ["constant", *RULES], SWITCH_DELAYS_S
    if args.quick:
        labels, delays, args.seeds = labels[:2], delays[:1], 1
    scenarios = [s.name for s in load_suite(SUITE).scenarios]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        jobs = [(lab, sc) for lab in labels for sc in scenarios] + [(f"switch+{d:g}", sc) for d in delays for sc in SWITCH_SCENARIOS]
        res = [f.result() for f in [pool.submit(run_rule, lab, sc, args.seeds) for lab, sc in jobs]]
    el = time.perf_counter() - t0
    check_campaign_episodes(RUNS, "best_constant", [(r["scenario"], r["seeds"], r["rmse"]) for r in res if r["label"] == "constant"], "the constant")
    by = {(r["label"], r["scenario"]): r for r in res}
    lines = [
        "# The clairvoyant switch's setting, triggered by the process-fault detector",
        "",
        f"Made by `python benchmarks/detection_triggered.py{' --quick' if args.quick else ''}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. "
        f"The best constant and rules that change it for a while after each process-fault detection (observation only), on the first "
        f"{args.seeds} seeds per scenario of `configs/scenarios/validation_dt25.yaml` (a decision every 25 s; the episodes on which "
        "`select` scored `runs/ppo_one_sided`). The constant's RMSE equals `results/validation_one_sided_final/runs.csv` to 1e-6 "
        "(checked). Cells: the rule's mean RMSE / the constant's, then the mean fault-window maximum / the constant's where the "
        "scenario has a fault, then the share of decisions on which the rule was on. Found after the eleventh pass's decision; no "
        "decision rests on it.",
        "",
        "| rule | suite mean [deg] (x constant) | " + " | ".join(f"`{sc}`" for sc in scenarios) + " |",
        "|" + "---|" * (2 + len(scenarios)),
    ]
    lines += ratio_rows(by, labels, scenarios)
    lines += [
        "",
        "## The clairvoyant switch, late",
        "",
        "Threshold 1000 for 1000 s from the true onset plus the delay (reads the truth: a bound on reacting to the step, not a "
        "policy). Cells: mean RMSE [deg] (x constant); mean fault-window maximum [deg] (x constant).",
        "",
        "| start after the onset [s] | " + " | ".join(f"`{sc}`" for sc in SWITCH_SCENARIOS) + " |",
        "|" + "---|" * (1 + len(SWITCH_SCENARIOS)),
    ]
    lines += [switch_row(by, lab, name) for lab, name in [("constant", "never")] + [(f"switch+{d:g}", f"{d:g}") for d in delays]]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
