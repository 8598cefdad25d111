"""What the learned policies set before a gyro-bias step: the filter parameters in force on the
last decision interval before the step's onset, against the best constant, on the episodes of
``configs/scenarios/validation_lost_reset.yaml`` (the selection episodes of ``runs/ppo_lost_reset``).

    python benchmarks/readiness.py    # -> results/readiness.md (about 2 minutes on 2 cores)

Every learned run since ``ppo_q_cost`` gains on the calm and measurement-fault scenarios and
loses on the large gyro-bias steps (results/README.md). This runs the best constant and the final
models of ``runs/ppo_q_cost_2`` and ``runs/ppo_lost_reset`` (three training seeds each) on three
scenarios: ``train_like_nominal`` (no fault), ``gyro_bias_step`` (trained sizes) and
``large_gyro_bias_step`` (60-120 deg/h). Per policy run it reports each learned parameter's median
over the step episodes at the onset (the last decision before it) and over every decision after
the start-up hold of the fault-free episodes, the share of step episodes whose process-fault
detector has fired by the end of the first decision interval after the onset, and the scenario
mean RMSE. Every RMSE must equal ``evaluate``'s in ``results/validation_lost_reset_final/runs.csv``
to 1e-6 (checked). No decision is taken here; it explains one taken before.
"""

from __future__ import annotations

import csv
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from benchmarks.campaign_args import parse_campaign_args  # noqa: E402

SUITE = os.path.join(REPO, "configs", "scenarios", "validation_lost_reset.yaml")
RUNS = os.path.join(REPO, "results", "validation_lost_reset_final", "runs.csv")
SCENARIOS = ("train_like_nominal", "gyro_bias_step", "large_gyro_bias_step")
#: label -> policy spec (the final models: the ones validation_lost_reset_final evaluated)
POLICIES = {"best_constant": "best_constant"} | {
    f"learned:{name}#{seed}": f"model:{os.path.join(REPO, 'results', 'runs', name, f'{name}__{seed}')}"
    for name in ("ppo_q_cost_2", "ppo_lost_reset")
    for seed in (0, 1, 2)
}
#: the parameters the table shows (mu is not learned)
PARAMS = ("gamma", "chi2_threshold", "pf_threshold", "pf_cap_deg_h", "pf_refractory_s", "q_max_ratio")


def run_policy(label: str, scenario: str, n_seeds: int) -> dict:
    """One policy run on one scenario's first ``n_seeds`` seeds: RMSE per seed, the parameters at
    each step episode's onset, every post-hold decision's parameters, and early detections."""
    from raukf_gym.evaluation import load_suite, policy_from_spec, run_episodes, run_metrics, scenario_env_config

    suite = load_suite(SUITE)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    seeds = suite.scenario_seeds(scenario, n_seeds)
    env_cfg = scenario_env_config(suite, sc)
    policy = policy_from_spec(POLICIES[label], env_cfg)
    if hasattr(policy, "adapt_env"):
        env_cfg = policy.adapt_env(env_cfg)
    params, detected, t_end = [], [], []

    def record(core) -> None:  # the parameters apply_action set for the interval just run
        params.append(np.array([core.params[k][: len(seeds)] for k in PARAMS]))
        info = core.info_dict()
        detected.append(np.asarray(info["pf_detected"], bool))
        t_end.append(np.asarray(info["t_s"], float))

    core, recs = run_episodes(env_cfg, policy, seeds, on_step=record)
    rows = run_metrics(sc, core, recs)
    P, D, T = np.array(params), np.array(detected), np.array(t_end)  # (steps, params, seeds), (steps, seeds)
    at_onset, early = [], []
    hold_s = env_cfg.startup_hold_s
    for i in range(len(seeds)):
        faults = [f for f in core.scenarios[i].faults if f.kind == "gyro_bias_step"]
        if not faults:
            continue
        t0 = faults[0].t_start_s
        k0 = int(np.searchsorted(T[:, i], t0))  # the interval the onset falls in: its parameters were set before the step
        at_onset.append(P[k0, :, i])
        early.append(bool(D[k0 : k0 + 2, i].any()))  # fired by the end of the first whole interval after the onset
    calm = P[T[:, 0] > hold_s].transpose(0, 2, 1).reshape(-1, len(PARAMS))  # (decisions x seeds, params)
    return {
        "label": label,
        "scenario": scenario,
        "seeds": [int(s) for s in seeds],
        "rmse": [float(r["attitude_rmse_deg"]) for r in rows],
        "at_onset": np.array(at_onset) if at_onset else None,
        "calm": calm,
        "early": early,
    }


def evaluate_rmse() -> dict[tuple[str, int, str], float]:
    """(scenario, seed, label) -> RMSE in validation_lost_reset_final's runs.csv."""
    out = {}
    with open(RUNS) as fh:
        for r in csv.DictReader(fh):
            lab = r["policy"] + (f"#{r['train_seed']}" if r["train_seed"] else "")
            out[(r["scenario"], int(r["seed"]), lab)] = float(r["attitude_rmse_deg"])
    return out


def fmt(v: float) -> str:
    return f"{v:.3g}"


def main() -> None:
    quick = "a smoke run (tests): 2 seeds, the constant and one learned run; not the benchmark"
    args = parse_campaign_args(__doc__.split("\n\n")[0], os.path.join(REPO, "results", "readiness.md"), quick)
    from raukf_gym.atomic import write_text_atomic

    labels = list(POLICIES)
    if args.quick:
        labels, args.seeds = labels[:2], 2
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        res = [f.result() for f in [pool.submit(run_policy, lab, sc, args.seeds) for sc in SCENARIOS for lab in labels]]
    el = time.perf_counter() - t0
    ref = evaluate_rmse()
    for r in res:  # the control: these are evaluate's episodes
        for s, v in zip(r["seeds"], r["rmse"]):
            want = ref[(r["scenario"], s, r["label"])]
            if abs(v - want) > 1e-6 * max(1.0, want):  # --quick's smaller batch rounds torch's products differently (a few 1e-9)
                raise SystemExit(f"error: {r['label']} on {r['scenario']} seed {s} gives {v!r} deg, evaluate's runs.csv {want!r}; nothing written")
    by = {(r["label"], r["scenario"]): r for r in res}
    head = "| policy run | " + " | ".join(PARAMS) + " |"
    lines = [
        "# What the learned policies set before a gyro-bias step",
        "",
        f"Made by `python benchmarks/readiness.py{' --quick' if args.quick else ''}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. "
        f"The best constant and the final models of `runs/ppo_q_cost_2` and `runs/ppo_lost_reset` on the first {args.seeds} seeds "
        "per scenario of `configs/scenarios/validation_lost_reset.yaml` (lost filters re-initialised for every policy; the "
        "episodes on which `select` scored `runs/ppo_lost_reset`). Every RMSE equals `results/validation_lost_reset_final/runs.csv` "
        "to 1e-6 (checked). Found after the eighth pass's decision; no decision rests on it.",
        "",
        "## Parameters in force when the step arrives (median over the step episodes)",
        "",
    ]
    for sc in ("gyro_bias_step", "large_gyro_bias_step"):
        lines += [f"`{sc}`: the decision interval in which the onset falls (set before the step).", "", head, "|" + "---|" * (len(PARAMS) + 1)]
        lines += ["| " + " | ".join([lab, *(fmt(v) for v in np.median(by[(lab, sc)]["at_onset"], axis=0))]) + " |" for lab in labels]
        lines.append("")
    lines += [
        "`train_like_nominal` (no fault): every decision after the start-up hold, every episode (median).",
        "",
        head,
        "|" + "---|" * (len(PARAMS) + 1),
    ]
    lines += ["| " + " | ".join([lab, *(fmt(v) for v in np.median(by[(lab, "train_like_nominal")]["calm"], axis=0))]) + " |" for lab in labels]
    lines += [
        "",
        "## Detection and error",
        "",
        "Detected early: the share of step episodes whose process-fault detector fired in the interval of the onset or the next "
        "(within 100-200 s). RMSE: the scenario mean [deg] over the episodes, and its ratio to the constant's.",
        "",
        "| policy run | detected early, `gyro_bias_step` | detected early, `large_gyro_bias_step` | "
        + " | ".join(f"RMSE `{sc}` (x constant)" for sc in SCENARIOS)
        + " |",
        "|" + "---|" * (3 + len(SCENARIOS)),
    ]
    for lab in labels:
        cells = [f"{np.mean(by[(lab, sc)]['early']):.2f}" for sc in ("gyro_bias_step", "large_gyro_bias_step")]
        for sc in SCENARIOS:
            m, c = np.mean(by[(lab, sc)]["rmse"]), np.mean(by[("best_constant", sc)]["rmse"])
            cells.append(f"{m:.4g} ({m / c:.3f})")
        lines.append("| " + " | ".join([lab, *cells]) + " |")
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
