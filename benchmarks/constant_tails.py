"""Which value of a constant decides its worst episodes: the constant tuned on the wide gyro-step
distribution against the shipped best constant, one value swapped at a time, on the second
holdout's episodes where they differ most.

    python benchmarks/constant_tails.py    # -> results/constant_tails.md (about 1 minute on 2 cores)

On ``configs/scenarios/validation_holdout_2.yaml`` the constant tuned on
``configs/scenarios/train_wide_gyro.yaml`` (``results/tuning_wide_gyro/best_constant.json``) wins
most paired episodes against the shipped one (``results/tuning/best_constant.json``) but loses a
few outright, and those set its scenario means (``results/validation_holdout_2/``). For each of
those episodes this runs both constants, then each of the six values set back to the shipped one
alone on the wide constant, and moved to the wide one alone on the shipped constant. The two
plain constants must give ``evaluate``'s episodes exactly (checked against
``results/validation_holdout_2/runs.csv``). No decision is taken here; the episodes were found on
the holdout after its decision.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

SUITE = os.path.join(REPO, "configs", "scenarios", "validation_holdout_2.yaml")
SHIPPED = os.path.join(REPO, "results", "tuning", "best_constant.json")
WIDE = os.path.join(REPO, "results", "tuning_wide_gyro", "best_constant.json")
RUNS = os.path.join(REPO, "results", "validation_holdout_2", "runs.csv")
#: (scenario, seed): the wide constant's three largest losses to the shipped one on the holdout
CASES = (("mag_scale_fault", 1506611), ("large_gyro_bias_step", 1508643), ("unseen_dropout_and_zero", 1507636))


def variants() -> dict[str, dict[str, float]]:
    """Label -> the constant's six values: both constants, then one value swapped each way."""
    shipped, wide = (json.load(open(p))["values"] for p in (SHIPPED, WIDE))
    out = {"shipped": shipped, "wide": wide}
    for k in wide:
        out[f"wide, {k} shipped"] = {**wide, k: shipped[k]}
        out[f"shipped, {k} wide"] = {**shipped, k: wide[k]}
    return out


def run_case(scenario: str, seed: int, labels: list[str]) -> tuple[str, int, dict[str, float]]:
    """(scenario, seed, label -> attitude RMSE [deg] over the scenario's window)."""
    from raukf_gym.evaluation import load_suite, run_scenario
    from raukf_gym.policies import ConstantPolicy

    suite = load_suite(SUITE)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    values = variants()
    rmse = {}
    for lab in labels:
        row = run_scenario(suite, sc, lambda cfg, v=values[lab]: ConstantPolicy(env_cfg=cfg, **v), lab, [seed])[0]
        rmse[lab] = float(row["attitude_rmse_deg"])
    return scenario, seed, rmse


def evaluate_rmse() -> dict[tuple[str, int, str], float]:
    """(scenario, seed, 'shipped' | 'wide') -> RMSE in the holdout campaign's runs.csv."""
    out = {}
    with open(RUNS) as fh:
        for r in csv.DictReader(fh):
            lab = "shipped" if r["policy"] == "best_constant" else "wide" if r["policy"].startswith("constant:") else None
            if lab:
                out[(r["scenario"], int(r["seed"]), lab)] = float(r["attitude_rmse_deg"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=os.path.join(REPO, "results", "constant_tails.md"))
    ap.add_argument("--quick", action="store_true", help="a smoke run (tests): one episode, the two constants and the Q-ceiling swaps; not the benchmark")
    args = ap.parse_args()
    from raukf_gym.atomic import write_text_atomic

    os.environ.setdefault("RAUKF_GYM_THREADS", "1")  # one process per core
    labels, cases = list(variants()), list(CASES)
    if args.quick:
        labels, cases = ["shipped", "wide", "wide, q_max_ratio shipped", "shipped, q_max_ratio wide"], cases[2:]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        res = [f.result() for f in [pool.submit(run_case, sc, seed, labels) for sc, seed in cases]]
    el = time.perf_counter() - t0
    ref = evaluate_rmse()
    for sc, seed, rmse in res:  # the control: the plain constants are evaluate's episodes
        for lab in ("shipped", "wide"):
            if abs(rmse[lab] - ref[(sc, seed, lab)]) > 1e-9 * max(1.0, ref[(sc, seed, lab)]):
                raise SystemExit(f"error: {lab} on {sc} seed {seed} gives {rmse[lab]:.6g} deg, evaluate's runs.csv {ref[(sc, seed, lab)]:.6g}; nothing written")
    head = "| constant | " + " | ".join(f"{sc} seed {seed}" for sc, seed, _ in res) + " |"
    lines = [
        "# Which value decides the wide constant's worst holdout episodes",
        "",
        f"Made by `python benchmarks/constant_tails.py{' --quick' if args.quick else ''}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. "
        "Attitude RMSE [deg] over each scenario's window on the episodes of `configs/scenarios/validation_holdout_2.yaml` where the "
        "constant tuned on the wide gyro-step distribution (`results/tuning_wide_gyro`) loses most to the shipped best constant "
        "(`results/tuning`). `wide, K shipped`: the wide constant with only K set to the shipped value; `shipped, K wide`: the "
        "reverse. The two plain constants reproduce `results/validation_holdout_2/runs.csv` exactly (checked). Found after the "
        "holdout's decision; no decision rests on it.",
        "",
        head,
        "|" + "---|" * (len(res) + 1),
    ]
    lines += ["| " + " | ".join([lab, *(f"{rmse[lab]:.4g}" for _, _, rmse in res)]) + " |" for lab in labels]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
