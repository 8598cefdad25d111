"""The filter's flat-line check (``filter.flatline_samples``) on the best constant and on the
guarded constant (``best_constant,nis_jump=6.3``), off and on, on development seeds only: the seed
sets A-D of ``benchmarks/jump_guard.py`` (the validation suite's scenarios on 7,000,000 and
7,200,000 + 1000 k + i; a magnetometer fault or a trained gyro fault in every episode on 7,311,000
and 7,300,000 + 1000 k + i); then, all with the check, the shipped and the re-tuned best constant
(``results/tuning_flatline/``) and a cross-checked pair of the two; then its speed.

    python benchmarks/flatline.py    # -> results/flatline.md (about 5 minutes on 2 cores)

With ``flatline_samples`` N > 0 the filter drops a magnetometer sample (as a NaN one) when one of
its axes equals, exactly, that axis of each of the N samples before it: a stuck or zeroed output
(``mag_stuck``, ``mag_zero``). A live axis's noise never repeats a float value, so every other
episode runs bit for bit as without the check. Tables: per policy and setting, the suite mean RMSE
and its ratio to the constant without the check, per scenario the mean RMSE / the constant's and
the mean fault-window maximum / the constant's, then the share of samples the check dropped; the
episodes with a process-fault detection within ``ONSET_S`` of a stuck or zeroed axis's onset (the
detector taking it for a gyro-bias step, ``results/onset_detections.md``); the two constants,
the guarded constant and the pair (the re-tuned constant's filter first, the guarded shipped
constant's second, :class:`raukf_gym.evaluation.CrossCheckedPair`) against each constant; the
fourth holdout's zeroed-axis episode (``HOLDOUT_EPISODE``, the twentieth pass's loss); and filter
speed with the check off and on. No suite's seeds: the twenty-first pass of issue 11 chose N = 5 here and
decided on the validation suite (results/README.md).
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from benchmarks.campaign_args import dev_command, parse_dev_args, ratio_rows  # noqa: E402
from benchmarks.jump_guard import SEED_SETS, suite_for  # noqa: E402

N_REPEAT = 5  # the shipped *_flatline envs' filter.flatline_samples
POLICIES = {"constant": "best_constant", "guarded constant": "best_constant,nis_jump=6.3"}
ONSET_S = 300.0  # [s] a process-fault detection this soon after a stuck or zeroed axis's start counts as taken at its onset
FLAT_KINDS = ("mag_stuck", "mag_zero")
SPEED_REPEATS = 5
RETUNED = os.path.join(REPO, "results", "tuning_flatline", "best_constant.json")  # the constant re-tuned in the filter with the check
#: the two-constants section, all in the filter with the check: label -> spec ("pair": CrossCheckedPair(re-tuned, guarded shipped))
TWO_CONSTANTS = {
    "constant": "best_constant",
    "re-tuned constant": f"best_constant:{RETUNED}",
    "guarded constant": "best_constant,nis_jump=6.3",
    "pair: re-tuned first, guarded constant second": "pair",
}
PAIR_TOLERANCE_DEG = 0.2  # the twentieth pass's crosscheck_deg
#: the episode that lost the twentieth pass's fourth holdout (a zeroed axis the guard let through): suite, scenario, seed
HOLDOUT_EPISODE = (os.path.join(REPO, "configs", "scenarios", "validation_holdout_4.yaml"), "unseen_dropout_and_zero", 1_507_719)


def label(policy: str, n_repeat: int) -> str:
    return policy if n_repeat == 0 else f"{policy}, check on"


def run_cell(policy: str, n_repeat: int, scenario: str, n_seeds: int, base_seed: int, extra: bool) -> dict:
    """One policy with ``flatline_samples = n_repeat`` on one scenario's first ``n_seeds`` seeds."""
    from raukf_gym.evaluation import env_config_from, policy_from_spec, resolve_input, run_episodes, run_metrics, scenario_draw, scenario_env_config
    from raukf_gym.filter import kernel as K

    suite = suite_for(base_seed, extra)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    base = env_config_from(resolve_input(suite.env_config))
    base = dataclasses.replace(base, filter=dataclasses.replace(base.filter, flatline_samples=n_repeat))
    cfg = scenario_env_config(suite, sc, base)
    core, recs = run_episodes(cfg, policy_from_spec(POLICIES[policy], cfg), suite.scenario_seeds(scenario, n_seeds), scenario_draw(cfg, sc.faults))
    rows = run_metrics(sc, core, recs)
    dt = cfg.scenario.dt_s
    onsets = []  # (kind, detected within ONSET_S) per stuck or zeroed axis
    for i, rec in enumerate(recs):
        for f in core.scenarios[i].faults:
            if f.kind in FLAT_KINDS:
                k0 = max(int(round(f.t_start_s / dt)) - 1, 0)  # record row k holds sample k + 1
                onsets.append((f.kind, bool(np.nansum(rec[k0 : k0 + int(ONSET_S / dt), K.REC_PF_FIRED] > 0.5) > 0)))
    return {
        "label": label(policy, n_repeat),
        "scenario": scenario,
        "rmse": [float(r["attitude_rmse_deg"]) for r in rows],
        "fw_max": [float(r["fault_window_max_deg"]) for r in rows],
        "on": float(core.bf.counters[:, K.CNT_FLATLINE].sum() / (core.n_samples * len(recs))),
        "onsets": onsets,
    }


def run_two_constants(name: str, scenario: str, n_seeds: int, base_seed: int, extra: bool) -> dict:
    """One policy of :data:`TWO_CONSTANTS` on one scenario's first ``n_seeds`` seeds, in the filter
    with the check."""
    from raukf_gym.evaluation import CrossCheckedPair, env_config_from, policy_from_spec, resolve_input, run_scenario

    suite = suite_for(base_seed, extra)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    base = env_config_from(resolve_input(suite.env_config))
    base = dataclasses.replace(base, filter=dataclasses.replace(base.filter, flatline_samples=N_REPEAT))
    spec = TWO_CONSTANTS[name]

    def make(cfg):
        if spec != "pair":
            return policy_from_spec(spec, cfg)
        return CrossCheckedPair(policy_from_spec(TWO_CONSTANTS["re-tuned constant"], cfg), policy_from_spec(TWO_CONSTANTS["guarded constant"], cfg), PAIR_TOLERANCE_DEG)

    rows = run_scenario(suite, sc, make, name, suite.scenario_seeds(scenario, n_seeds), base=base)
    return {"label": name, "scenario": scenario, "rmse": [r["attitude_rmse_deg"] for r in rows], "fw_max": [r["fault_window_max_deg"] for r in rows]}


def two_constants_rows(res: list[dict], scenarios: list[str], labels: list[str] | None = None) -> list[str]:
    """The table of ``labels`` (default :data:`TWO_CONSTANTS`; ``res`` holds ``constant``, the
    shipped one, and ``re-tuned constant``) against the shipped constant, then against the
    re-tuned one (``ratio_rows`` reads its reference under the label ``constant``)."""
    labels = list(TWO_CONSTANTS) if labels is None else labels
    by = {(r["label"], r["scenario"]): r for r in res}
    head = ["| policy, against | suite mean [deg] (x reference) | " + " | ".join(f"`{sc}`" for sc in scenarios) + " |", "|" + "---|" * (2 + len(scenarios))]
    out = head + [row.replace("| ", "| against the shipped constant: ", 1) for row in ratio_rows(by, labels, scenarios, on_digits=None)]
    by_retuned = by | {("constant", sc): by[("re-tuned constant", sc)] for sc in scenarios} | {("shipped constant", sc): by[("constant", sc)] for sc in scenarios}
    labels_retuned = ["shipped constant" if k == "constant" else k for k in labels]
    return out + [row.replace("| ", "| against the re-tuned constant: ", 1) for row in ratio_rows(by_retuned, labels_retuned, scenarios, on_digits=None)]


TEST_SEEDS_PER_SCENARIO = 10  # the test suite's paired seeds per scenario (issue 11's "done when")
N_TEST_DRAWS = 400  # draws of that many seeds per scenario from a seed set's, for the chance of the target


def paired_episode_rows(res: list[dict], scenarios: list[str], labels: list[str], n_draws: int = N_TEST_DRAWS) -> list[str]:
    """Issue 11's paired test on development seeds: per label, against the shipped and against the
    re-tuned constant, over every (scenario, seed) episode of ``res``: the two-sided Wilcoxon p of
    :func:`raukf_gym.evaluation.paired_test` (ties within its tolerance left out), the episodes with
    the lower and with the higher RMSE, the median per-episode RMSE ratio, and the share of
    ``n_draws`` draws of :data:`TEST_SEEDS_PER_SCENARIO` seeds per scenario (without
    replacement, the same draws for every label) on which the suite-mean target holds (ratio of
    means <= 0.85, p < 0.01, the mean and the signed ranks lower): how often a campaign of the test suite's size would pass it,
    if the seed set were the population. The ratio of means of :func:`two_constants_rows` can be
    set by a few lost episodes of the reference; this table is what the target's p reads."""
    from raukf_gym.evaluation import paired_test

    by = {(r["label"], r["scenario"]): np.asarray(r["rmse"], float) for r in res}
    n_seeds = min(len(by[("constant", sc)]) for sc in scenarios)
    rng = np.random.default_rng(0)
    k = min(TEST_SEEDS_PER_SCENARIO, n_seeds)
    draws = [np.concatenate([i * n_seeds + rng.choice(n_seeds, k, replace=False) for i in range(len(scenarios))]) for _ in range(n_draws)]
    rows = [
        f"| policy | against the shipped constant: p, lower / higher, median ratio; target met in draws of {k} seeds | against the re-tuned constant: the same |",
        "|---|---|---|",
    ]
    for lab in labels:
        cells = []
        for ref in ("constant", "re-tuned constant"):
            a = np.concatenate([by[(lab, sc)][:n_seeds] for sc in scenarios])
            b = np.concatenate([by[(ref, sc)][:n_seeds] for sc in scenarios])
            t = paired_test(a, b)
            met = [(d := paired_test(a[i], b[i]))["p"] < 0.01 and d["diff"] < 0 and d["w_lower"] > d["w_higher"] and d["ratio"] <= 0.85 for i in draws]
            cells.append(f"{t['p']:.2g}, {t['n_lower']} / {t['n_higher']}, {np.median(a / b):.3f}; {np.mean(met):.2f}")
        rows.append(f"| {lab} | " + " | ".join(cells) + " |")
    return rows


def paired_episode_text(n_draws: int = N_TEST_DRAWS) -> str:
    """What :func:`paired_episode_rows`' table holds, for a report's header."""
    return (
        "Under each table, the paired test that issue 11's target reads, over every episode of the seed set: the two-sided Wilcoxon p, the "
        "episodes with the lower and with the higher RMSE than the reference, the median per-episode RMSE ratio, and the share of "
        f"{n_draws} draws of {TEST_SEEDS_PER_SCENARIO} seeds per scenario (the test suite's size) from the set's on which "
        "the suite-mean target holds (ratio of means <= 0.85, p < 0.01, the mean and the signed ranks lower)."
    )


def holdout_episode_rows() -> list[str]:
    """The constant and the guarded constant, the check off and on, on :data:`HOLDOUT_EPISODE`."""
    from raukf_gym.evaluation import env_config_from, load_suite, policy_from_spec, resolve_input, run_scenario

    path, scenario, seed = HOLDOUT_EPISODE
    suite = load_suite(path)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    plain = env_config_from(resolve_input(suite.env_config))
    rows = ["| policy | RMSE [deg] | fault-window maximum [deg] |", "|---|---|---|"]
    for policy, n_repeat in itertools.product(POLICIES, (0, N_REPEAT)):
        base = dataclasses.replace(plain, filter=dataclasses.replace(plain.filter, flatline_samples=n_repeat))
        (r,) = run_scenario(suite, sc, lambda cfg, spec=POLICIES[policy]: policy_from_spec(spec, cfg), policy, [seed], base=base)
        rows.append(f"| {label(policy, n_repeat)} | {r['attitude_rmse_deg']:.4g} | {r['fault_window_max_deg']:.4g} |")
    return rows


def speed(quick: bool) -> list[str]:
    """M filter-steps/s of ``raukf_pf`` filters on healthy trajectories, the check off and on."""
    from benchmarks.filter_timing import filter_rates
    from raukf_gym.filter.config import FilterConfig

    n_filters, duration_s = (8, 200.0) if quick else (256, 3000.0)
    rate = filter_rates({n: FilterConfig(flatline_samples=n) for n in (0, N_REPEAT)}, n_filters, duration_s, SPEED_REPEATS)
    return [
        f"{n_filters} `raukf_pf` filters on healthy trajectories, a {duration_s:g}-s run in one call, best of {SPEED_REPEATS} after a warm-up, "
        f"the two settings alternating; {platform.processor() or platform.machine()}, {os.cpu_count()} cores.",
        "",
        "| `flatline_samples` | M filter-steps/s | x off |",
        "|---|---|---|",
        *[f"| {n}{' (off, shipped)' if n == 0 else ''} | {rate[n]:.3f} | {rate[n] / rate[0]:.3f} |" for n in rate],
    ]


def main() -> None:
    ap, args = parse_dev_args(
        __doc__.split("\n\n")[0],
        os.path.join(REPO, "results", "flatline.md"),
        "a smoke run (tests): 2 seeds of one scenario of the first seed set, a short speed run; not the benchmark",
    )
    from raukf_gym.atomic import write_text_atomic

    seed_sets = [(SEED_SETS[0][0], 2, SEED_SETS[0][2], False)] if args.quick else SEED_SETS
    labels = [label(p, n) for p, n in itertools.product(POLICIES, (0, N_REPEAT))]
    t0 = time.perf_counter()
    sections, onset_rows, pair_sections = [], [], []
    with ProcessPoolExecutor(args.workers) as pool:
        for name, n, base, extra in seed_sets:
            scenarios = [s.name for s in suite_for(base, extra).scenarios]
            if args.quick:
                scenarios = ["unseen_dropout_and_zero"]
            futs = [pool.submit(run_cell, p, k, sc, n, base, extra) for p, k, sc in itertools.product(POLICIES, (0, N_REPEAT), scenarios)]
            res = [f.result() for f in futs]
            by = {(r["label"], r["scenario"]): r for r in res}
            head = ["| policy | suite mean [deg] (x constant) | " + " | ".join(f"`{sc}`" for sc in scenarios) + " |", "|" + "---|" * (2 + len(scenarios))]
            sections += ["", f"## Seed set {name}, {n} seeds per scenario", "", *head, *ratio_rows(by, labels, scenarios, on_digits=4)]
            futs = [pool.submit(run_two_constants, p, sc, n, base, extra) for p, sc in itertools.product(TWO_CONSTANTS, scenarios)]
            pair_sections += ["", f"### Seed set {name}, {n} seeds per scenario", "", *two_constants_rows([f.result() for f in futs], scenarios)]
            for lab in labels:
                hits = [hit for r in res if r["label"] == lab for _, hit in r["onsets"]]
                kinds = sorted({k for r in res if r["label"] == lab for k, _ in r["onsets"]})
                onset_rows.append(f"| {name.split(':')[0]} | {lab} | {', '.join(kinds) or '-'} | {sum(hits)} of {len(hits)} |")
    el = time.perf_counter() - t0
    cmd = dev_command(ap, args, "flatline.py")
    lines = [
        "# The flat-line check on the constant and on the guarded constant (development seeds)",
        "",
        f"Made by `{cmd}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. `filter.flatline_samples` {N_REPEAT} (check on) against 0 (off, the "
        "shipped filter), on the best constant (`results/tuning/best_constant.json`) and on it with the NIS-jump guard (`,nis_jump=6.3`). "
        "Cells: the mean RMSE / the constant's without the check, then the mean fault-window maximum / its where the scenario has a fault, "
        "then the share of samples the check dropped. Development seeds only, in no suite (the seed sets of `results/jump_guard.md`).",
        *sections,
        "",
        f"## Process-fault detections within {ONSET_S:g} s of a stuck or zeroed axis's onset",
        "",
        "Episodes with such an axis, and how many of them had a detection that soon (the detector taking the onset for a gyro-bias step).",
        "",
        "| seed set | policy | fault kinds | episodes with an onset detection |",
        "|---|---|---|---|",
        *onset_rows,
        "",
        f"## The fourth holdout's episode {HOLDOUT_EPISODE[2]:,} (`{HOLDOUT_EPISODE[1]}`, a zeroed axis)",
        "",
        "The episode on which the twentieth pass's cross-checked pair lost the fourth holdout (results/README.md): the guard took the "
        "threshold off on the zeroed axis's NIS jump.",
        "",
        *holdout_episode_rows(),
        "",
        "## Two best constants, and a cross-checked pair of them (the check on)",
        "",
        "The shipped constant and the one re-tuned in the filter with the check (`results/tuning_flatline/best_constant.json`), the guarded "
        f"shipped constant, and a cross-checked pair (`evaluation.CrossCheckedPair`, {PAIR_TOLERANCE_DEG:g} deg) whose first filter is the "
        "re-tuned constant and whose second the guarded shipped constant (no learner), every one in the filter with the check; cells as "
        "above (no share), against the shipped constant and then against the re-tuned one (the twenty-first pass, results/README.md).",
        *pair_sections,
        "",
        "## Speed",
        "",
        *speed(args.quick),
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
