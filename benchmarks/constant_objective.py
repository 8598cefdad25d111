"""Which of the two best-constant searches found the better static setting, on the search's own
objective: the shipped constant (``results/tuning/best_constant.json``, searched in the shipped
filter) and the one re-tuned in the filter with the flat-line check
(``results/tuning_flatline/best_constant.json``), each scored in both filters.

    python benchmarks/constant_objective.py    # -> results/constant_objective.md (about 2 minutes)

The objective is ``raukf-gym tune``'s (:class:`agents.tune.EpisodeSet`): the mean over episodes
of the attitude RMSE over [T/4, T) of the training distribution (``configs/scenarios/train.yaml``,
or ``train_flatline.yaml`` for the filter with the check), with the start-up hold as in the env. It
is scored on the 48 episodes both searches were scored on (seeds 800,000 + i) and on 512 other
training-distribution episodes that no search or campaign has scored (seeds 810,000 + i), with
the paired test over those episodes (``raukf_gym.evaluation.paired_test``). Truth enters the
RMSE only, as in the search.
"""

from __future__ import annotations

import json
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from benchmarks.campaign_args import dev_command, parse_dev_args  # noqa: E402

CONSTANTS = {"shipped constant": "results/tuning/best_constant.json", "re-tuned constant": "results/tuning_flatline/best_constant.json"}
FILTERS = {"shipped filter": "configs/scenarios/train.yaml", "filter with the flat-line check": "configs/scenarios/train_flatline.yaml"}
SEARCH_BASE_SEED, SEARCH_EPISODES = 800_000, 48  # agents.tune.Args' defaults, as both searches ran (their tune.json)
OTHER_BASE_SEED, OTHER_EPISODES = 810_000, 512
BATCH = 128  # episodes whose truth is held at once


def episode_rmse(env_config: str, values: dict[str, dict[str, float]], base_seed: int, n: int) -> dict[str, np.ndarray]:
    """Per-episode RMSE [deg] of each constant of ``values`` (label -> settings) on episodes
    ``base_seed + i`` (i < n), every constant on the same truth."""
    from agents.tune import EpisodeSet
    from raukf_gym.envs.config import env_config_from
    from raukf_gym.paths import resolve_input

    cfg = env_config_from(resolve_input(env_config))
    out: dict[str, list[np.ndarray]] = {lab: [] for lab in values}
    for i in range(0, n, BATCH):
        episodes = EpisodeSet(cfg, range(base_seed + i, base_seed + min(i + BATCH, n)))
        for lab, v in values.items():
            out[lab].append(episodes.rmse(v))
    return {lab: np.concatenate(r) for lab, r in out.items()}


def main() -> None:
    ap, args = parse_dev_args(
        __doc__.split("\n\n")[0], os.path.join(REPO, "results", "constant_objective.md"), "a smoke run (tests): 2 episodes of each set; not the benchmark"
    )
    from raukf_gym.atomic import write_text_atomic
    from raukf_gym.evaluation import paired_test

    values = {lab: json.load(open(os.path.join(REPO, path)))["values"] for lab, path in CONSTANTS.items()}
    sets = [("the searches' episodes", SEARCH_BASE_SEED, 2 if args.quick else SEARCH_EPISODES), ("other episodes", OTHER_BASE_SEED, 2 if args.quick else OTHER_EPISODES)]
    t0 = time.perf_counter()
    rows = []
    for filt, env in FILTERS.items():
        for set_label, base, n in sets:
            rmse = episode_rmse(env, values, base, n)
            test = paired_test(rmse["re-tuned constant"], rmse["shipped constant"])
            cells = " | ".join(f"{np.mean(r):.6f}" for r in rmse.values())
            seeds = f"{base:,} + i, i < {n}"
            rows.append(
                f"| {filt} | {set_label} ({seeds}) | {cells} | {test['ratio']:.4f} | {test['diff']:+.5f} ± {test['diff_ci']:.5f} "
                f"| {test['p']:.2g}, {test['n_lower']} / {test['n_higher']} |"
            )
    el = time.perf_counter() - t0
    lines = [
        "# The two best-constant searches on their own objective",
        "",
        f"Made by `{dev_command(ap, args, 'constant_objective.py')}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. "
        "The objective of `raukf-gym tune`: the mean over training-distribution episodes of the attitude RMSE over [T/4, T) [deg] "
        "(`agents.tune.EpisodeSet`; `configs/scenarios/train.yaml` for the shipped filter, `train_flatline.yaml` for the one with the "
        "flat-line check). The shipped constant is `results/tuning/best_constant.json` (searched in the shipped filter), the re-tuned one "
        "`results/tuning_flatline/best_constant.json` (searched in the filter with the check); both searches scored their trials on "
        f"seeds {SEARCH_BASE_SEED:,} + i (i < {SEARCH_EPISODES}). Last columns: the re-tuned constant's mean / the shipped one's, the mean "
        "per-episode difference (re-tuned - shipped) with its 95 % CI half-width, and the paired test over the episodes (two-sided Wilcoxon p; "
        "episodes on which the re-tuned constant is lower / higher).",
        "",
        "| filter | episodes | shipped constant [deg] | re-tuned constant [deg] | re-tuned / shipped | difference [deg] | paired: p, lower / higher |",
        "|---|---|---|---|---|---|---|",
        *rows,
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
