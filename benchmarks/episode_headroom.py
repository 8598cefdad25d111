"""Per-episode headroom under the re-tuned constant: one-parameter changes of it, episode by
episode, on development seeds only.

    python benchmarks/episode_headroom.py    # -> results/episode_headroom.md (about 5 minutes on 2 cores)

Issue 11's suite target reads a paired Wilcoxon test over the suite's episodes, so a policy has
to be the lower on most of them, not only on average. Against the constant re-tuned in the filter
with the flat-line check (``results/tuning_flatline/best_constant.json``), the pairs of
``benchmarks/innovation_select.py`` equal that constant wherever their two filters agree, and
tie there. This script asks how much a policy could win on the other episodes: each of
:data:`CHANGES` (one of the constant's six values scaled) runs on every episode of development
seed sets A and B of ``benchmarks/jump_guard.py`` (the validation suite's 11 scenarios), in the
filter with the check, beside the shipped and the re-tuned constant. Per change and scenario: the
episodes on which it has the lower and the higher RMSE than the re-tuned constant, and the median
per-episode ratio; then, over the set, the paired test of
:func:`benchmarks.flatline.paired_episode_rows` against both constants, for every change and for
the best of them and the re-tuned constant chosen per episode in hindsight (truth: a bound on
what a choice among these settings, made once per episode, can win; not a policy).
"""

from __future__ import annotations

import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from benchmarks.campaign_args import dev_command, parse_dev_args  # noqa: E402
from benchmarks.flatline import N_TEST_DRAWS, RETUNED, TEST_SEEDS_PER_SCENARIO, paired_episode_rows  # noqa: E402
from benchmarks.innovation_select import flatline_env  # noqa: E402
from benchmarks.jump_guard import SEED_SETS, suite_for  # noqa: E402

#: label -> (the re-tuned constant's value scaled, factor)
CHANGES = {
    "gamma x 0.25": ("gamma", 0.25),
    "gamma x 0.5": ("gamma", 0.5),
    "gamma x 2": ("gamma", 2.0),
    "chi2_threshold x 0.75": ("chi2_threshold", 0.75),
    "chi2_threshold x 1.5": ("chi2_threshold", 1.5),
    "q_max_ratio x 0.5": ("q_max_ratio", 0.5),
    "q_max_ratio x 2": ("q_max_ratio", 2.0),
}
HINDSIGHT = "per episode, the best of the changes and the re-tuned constant (hindsight)"
QUICK_CHANGES = ("gamma x 0.5", "q_max_ratio x 0.5")


def filter_specs(changes) -> dict[str, str]:
    """label -> policy spec: the shipped and the re-tuned constant, then each change of the re-tuned one."""
    with open(RETUNED) as fh:
        values = json.load(fh)["values"]

    def spec(name: str | None = None, factor: float = 1.0) -> str:
        return "constant:" + ",".join(f"{k}={v * factor if k == name else v!r}" for k, v in values.items())

    return {"constant": "best_constant", "re-tuned constant": spec(), **{lab: spec(*CHANGES[lab]) for lab in changes}}


def cell(scenario: str, n_seeds: int, base_seed: int, changes: tuple[str, ...]) -> list[dict]:
    """Every filter of :func:`filter_specs` on one scenario's first ``n_seeds`` development seeds."""
    from raukf_gym.evaluation import policy_from_spec, run_episodes, run_metrics, scenario_draw

    suite = suite_for(base_seed, False)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    cfg = flatline_env(suite, sc)
    seeds = suite.scenario_seeds(scenario, n_seeds)
    out = []
    for lab, spec in filter_specs(changes).items():
        rows = run_metrics(sc, *run_episodes(cfg, policy_from_spec(spec, cfg), seeds, scenario_draw(cfg, sc.faults)))
        out.append({"label": lab, "scenario": scenario, "rmse": [r["attitude_rmse_deg"] for r in rows], "fw_max": [r["fault_window_max_deg"] for r in rows]})
    return out


def scenario_rows(res: list[dict], scenarios: list[str], changes) -> list[str]:
    """Per change and scenario: lower / higher than the re-tuned constant, median ratio."""
    by = {(r["label"], r["scenario"]): np.asarray(r["rmse"], float) for r in res}
    rows = ["| change of the re-tuned constant | " + " | ".join(f"`{sc}`" for sc in scenarios) + " |", "|" + "---|" * (1 + len(scenarios))]
    for lab in [*changes, HINDSIGHT]:
        cells = []
        for sc in scenarios:
            a, b = by[(lab, sc)], by[("re-tuned constant", sc)]
            cells.append(f"{int(np.sum(a < b * (1 - 1e-6)))} / {int(np.sum(a > b * (1 + 1e-6)))}, {np.median(a / b):.3f}")
        rows.append(f"| {lab} | " + " | ".join(cells) + " |")
    return rows


def with_hindsight(res: list[dict], scenarios: list[str], changes) -> list[dict]:
    """``res`` and, per scenario, :data:`HINDSIGHT`: each episode's smallest RMSE of the changes and the re-tuned constant."""
    by = {(r["label"], r["scenario"]): r for r in res}
    extra = []
    for sc in scenarios:
        stack = np.array([by[(lab, sc)]["rmse"] for lab in ("re-tuned constant", *changes)], float)
        extra.append({"label": HINDSIGHT, "scenario": sc, "rmse": np.min(stack, axis=0).tolist(), "fw_max": by[("re-tuned constant", sc)]["fw_max"]})
    return res + extra


def main() -> None:
    ap, args = parse_dev_args(
        __doc__.split("\n\n")[0],
        os.path.join(REPO, "results", "episode_headroom.md"),
        "a smoke run (tests): 2 seeds of two scenarios of the first seed set, two changes; not the benchmark",
    )
    from raukf_gym.atomic import write_text_atomic

    changes = QUICK_CHANGES if args.quick else tuple(CHANGES)
    seed_sets = [(SEED_SETS[0][0], 2, SEED_SETS[0][2])] if args.quick else [(name, n, base) for name, n, base, extra in SEED_SETS if not extra]
    n_draws = 20 if args.quick else N_TEST_DRAWS
    t0 = time.perf_counter()
    sections = []
    with ProcessPoolExecutor(args.workers) as pool:
        for name, n, base in seed_sets:
            scenarios = ["paper_nominal", "gyro_bias_step"] if args.quick else [s.name for s in suite_for(base, False).scenarios]
            res = [r for f in [pool.submit(cell, sc, n, base, changes) for sc in scenarios] for r in f.result()]
            res = with_hindsight(res, scenarios, changes)
            sections += [
                "",
                f"## Seed set {name}, {n} seeds per scenario",
                "",
                "Per scenario: the episodes with the lower / the higher RMSE than the re-tuned constant, and the median per-episode ratio.",
                "",
                *scenario_rows(res, scenarios, changes),
                "",
                "Over the set, the paired test against each constant:",
                "",
                *paired_episode_rows(res, scenarios, ["re-tuned constant", *changes, HINDSIGHT], n_draws),
            ]
    el = time.perf_counter() - t0
    cmd = dev_command(ap, args, "episode_headroom.py")
    lines = [
        "# Per-episode headroom under the re-tuned constant (development seeds)",
        "",
        f"Made by `{cmd}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. All in the filter with the flat-line check. The constant re-tuned in it "
        "(`results/tuning_flatline/best_constant.json`) with one of its six values scaled, on every episode; the shipped constant beside. "
        "The last row of each table is not a policy: each episode's smallest RMSE of the changes and the re-tuned constant (truth, in "
        "hindsight), a bound on what choosing among these settings once per episode can win. The paired test, as in "
        "`results/innovation_select.md`: the two-sided Wilcoxon p over every episode of the set, the episodes with the lower and with the "
        f"higher RMSE, the median per-episode ratio, and the share of {n_draws} draws of {TEST_SEEDS_PER_SCENARIO} seeds per scenario (the test "
        "suite's size) on which the suite-mean target holds (ratio of means <= 0.85, p < 0.01, the mean and the signed ranks lower). "
        "Development seeds only, in no suite (the seed sets of `results/jump_guard.md`).",
        *sections,
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
