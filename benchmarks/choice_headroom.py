"""What any choice between the pair's two filters could reach: the cross-checked pair of
``innovation_select.py`` (the re-tuned constant first, the guarded shipped constant second) with
the choice by innovations, and with two choices made in hindsight from the true attitude error
(truth: bounds, not policies), without and with the magnitude gate of ``magnitude_gate.py``, on
development seeds only (the seed sets A-D of ``benchmarks/jump_guard.py``; the thirtieth pass of issue 11).

    python benchmarks/choice_headroom.py    # -> results/choice_headroom.md (about 6 minutes on 2 cores)

Why: eight passes changed the choice where the pair's filters disagree (innovations, margins,
flags, referees, a classifier, the gate), and none met the per-scenario target on every development
set. If even the per-sample hindsight choice, the better filter at every sample, fails a target,
no choice between these two filters can meet it: the filters, not the choice, are what to change.

- *hindsight per sample*: where the two estimates disagree, the filter with the smaller true
  error at that sample (the first on a tie). The pair's error is then the smaller of the two
  wherever they disagree and the first's where they agree, so its RMSE and fault-window maximum
  are at most the first filter's.
- *hindsight per episode*: one filter believed wherever they disagree over the whole episode,
  the one that gives the pair the lower episode RMSE (the first on a tie).

Each seed set gets two tables (against the constants without the gate; in the filter with the
gate, against the constants with it), each with the paired test and its chance on a 10-seed
campaign, and then the share of 10-seed draws on which the suite target, the per-scenario target,
and both hold against both constants at once.
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from benchmarks.campaign_args import dev_command, parse_dev_args  # noqa: E402
from benchmarks.flatline import N_TEST_DRAWS, PAIR_TOLERANCE_DEG, TEST_SEEDS_PER_SCENARIO, paired_episode_text  # noqa: E402
from benchmarks.innovation_select import CHOSEN_WINDOW_S, FILTERS, flatline_env, innovation_choice, pair_label, pair_records, seed_set_section  # noqa: E402
from benchmarks.jump_guard import SEED_SETS, suite_for  # noqa: E402
from benchmarks.magnitude_gate import GATE, GATED, gated_as_reference, gated_env  # noqa: E402

PAIR_LABEL = pair_label(CHOSEN_WINDOW_S)
PER_SAMPLE = "pair, hindsight per sample (a bound)"
PER_EPISODE = "pair, hindsight per episode (a bound)"
PAIRS = (PAIR_LABEL, PER_SAMPLE, PER_EPISODE)
REFERENCES = ("constant", "re-tuned constant")  # the two constants a policy is held to
PER_SCENARIO_LIMIT = 1.05  # issue 11: no scenario worse than the best constant by more than 5 %
SUITE_LIMIT = 0.85  # issue 11: the suite mean at most 0.85 x the best constant's, paired p < 0.01


def hindsight_per_sample(rec_first: np.ndarray, rec_second: np.ndarray, n_samples: int) -> np.ndarray:
    """Per sample, True where the first filter's true error (``REC_ERR``) is at most the second's
    or the second has none (truth: a bound, not a policy)."""
    from raukf_gym.evaluation import nan_padded
    from raukf_gym.filter import kernel as K

    a, b = nan_padded(rec_first, n_samples), nan_padded(rec_second, n_samples)
    return ~(b[:, K.REC_ERR] < a[:, K.REC_ERR])


def per_episode_choice(rmse_all_first: list[float], rmse_all_second: list[float]) -> list[bool]:
    """Per episode, True where believing the first filter wherever they disagree gives the pair an
    RMSE at most that of believing the second (an undefined RMSE counts as the higher)."""
    return [bool(not np.isfinite(b) or (np.isfinite(a) and a <= b)) for a, b in zip(rmse_all_first, rmse_all_second, strict=True)]


def run_cell(scenario: str, n_seeds: int, base_seed: int, extra: bool) -> list[dict]:
    """:data:`FILTERS` and the three pairs on one scenario's first ``n_seeds`` seeds, without and with the gate."""
    from raukf_gym.evaluation import policy_from_spec, run_episodes, run_metrics, scenario_draw

    suite = suite_for(base_seed, extra)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    seeds = suite.scenario_seeds(scenario, n_seeds)
    out = []

    def result(label, rows):
        return {"label": label, "scenario": scenario, "rmse": [r["attitude_rmse_deg"] for r in rows], "fw_max": [r["fault_window_max_deg"] for r in rows]}

    for suffix, cfg in (("", flatline_env(suite, sc)), (GATED, gated_env(suite, sc))):
        dt_s = cfg.scenario.dt_s
        records = {}
        for lab, spec in FILTERS.items():
            core, recs = run_episodes(cfg, policy_from_spec(spec, cfg), seeds, scenario_draw(cfg, sc.faults))
            out.append(result(lab + suffix, run_metrics(sc, core, recs)))
            if lab in ("re-tuned constant", "guarded constant"):
                records[lab] = recs
        first, second = records["re-tuned constant"], records["guarded constant"]
        n = core.n_samples

        def pair_rows(choices, core=core, first=first, second=second, n=n):
            return run_metrics(sc, core, [pair_records(a, b, n, c) for a, b, c in zip(first, second, choices, strict=True)])

        window = int(round(CHOSEN_WINDOW_S / dt_s))
        out.append(result(PAIR_LABEL + suffix, pair_rows([innovation_choice(a, b, n, window) for a, b in zip(first, second, strict=True)])))
        out.append(result(PER_SAMPLE + suffix, pair_rows([hindsight_per_sample(a, b, n) for a, b in zip(first, second, strict=True)])))
        all_first, all_second = pair_rows([np.ones(n, bool)] * len(first)), pair_rows([np.zeros(n, bool)] * len(first))
        pick = per_episode_choice([r["attitude_rmse_deg"] for r in all_first], [r["attitude_rmse_deg"] for r in all_second])
        out.append(result(PER_EPISODE + suffix, [f if p else s for f, s, p in zip(all_first, all_second, pick, strict=True)]))
        del first, second, records, pair_rows
    return out


def draw_targets(res: list[dict], scenarios: list[str], label: str, draws: list[np.ndarray], n_seeds: int) -> tuple[float, float, float]:
    """The shares of ``draws`` (indices into the seed set's episodes, scenario-major) on which, against
    both constants at once: the suite target holds (ratio of means <= :data:`SUITE_LIMIT`, p < 0.01,
    the mean and the signed ranks lower); the per-scenario target holds (each scenario's mean RMSE and,
    where it has a fault, mean fault-window maximum at most :data:`PER_SCENARIO_LIMIT` x the
    constant's); both hold."""
    from raukf_gym.evaluation import paired_test

    by = {(r["label"], r["scenario"]): r for r in res}

    def flat(lab, key):
        return np.concatenate([np.asarray(by[(lab, sc)][key], float)[:n_seeds] for sc in scenarios])

    rmse, fw_max = flat(label, "rmse"), flat(label, "fw_max")
    refs = {ref: (flat(ref, "rmse"), flat(ref, "fw_max")) for ref in REFERENCES}
    suite_ok, scenario_ok = [], []
    for i in draws:
        s_ok = sc_ok = True
        for ref_rmse, ref_max in refs.values():
            d = paired_test(rmse[i], ref_rmse[i])
            s_ok &= d["p"] < 0.01 and d["diff"] < 0 and d["w_lower"] > d["w_higher"] and d["ratio"] <= SUITE_LIMIT
            for j in np.split(i, len(scenarios)):
                sc_ok &= np.mean(rmse[j]) <= PER_SCENARIO_LIMIT * np.mean(ref_rmse[j])
                if np.all(np.isfinite(ref_max[j])):
                    sc_ok &= np.mean(fw_max[j]) <= PER_SCENARIO_LIMIT * np.mean(ref_max[j])
        suite_ok.append(s_ok)
        scenario_ok.append(sc_ok)
    suite_ok, scenario_ok = np.asarray(suite_ok), np.asarray(scenario_ok)
    return float(suite_ok.mean()), float(scenario_ok.mean()), float((suite_ok & scenario_ok).mean())


def campaign_draws(n_scenarios: int, n_seeds: int, n_draws: int) -> list[np.ndarray]:
    """``n_draws`` draws of :data:`TEST_SEEDS_PER_SCENARIO` seeds per scenario without replacement
    (indices, scenario-major; the draws of ``flatline.paired_episode_rows``, same generator and seed)."""
    rng = np.random.default_rng(0)
    k = min(TEST_SEEDS_PER_SCENARIO, n_seeds)
    return [np.concatenate([i * n_seeds + rng.choice(n_seeds, k, replace=False) for i in range(n_scenarios)]) for _ in range(n_draws)]


def main() -> None:
    ap, args = parse_dev_args(
        __doc__.split("\n\n")[0],
        os.path.join(REPO, "results", "choice_headroom.md"),
        "a smoke run (tests): 2 seeds of one scenario of the first seed set; not the benchmark",
    )
    from raukf_gym.atomic import write_text_atomic

    seed_sets = [(SEED_SETS[0][0], 2, SEED_SETS[0][2], False)] if args.quick else SEED_SETS
    plain = [*FILTERS, *PAIRS]
    labels = [*plain, *(lab + GATED for lab in plain)]
    n_draws = 20 if args.quick else N_TEST_DRAWS
    t0 = time.perf_counter()
    sections, chance_rows = [], []
    with ProcessPoolExecutor(args.workers) as pool:
        for name, n, base, extra in seed_sets:
            scenarios = ["large_bias_step"] if args.quick else [s.name for s in suite_for(base, extra).scenarios]
            res = [r for f in [pool.submit(run_cell, sc, n, base, extra) for sc in scenarios] for r in f.result()]
            sections += seed_set_section(f"{name}: against the constants without the gate", n, res, scenarios, labels, n_draws)
            gated = gated_as_reference(res)
            sections += seed_set_section(f"{name}: in the filter with the gate, against the constants with it", n, gated, scenarios, plain, n_draws)
            draws = campaign_draws(len(scenarios), n, n_draws)
            for suffix, runs in (("", res), (GATED, gated)):
                for lab in PAIRS:
                    cells = ", ".join(f"{x:.2f}" for x in draw_targets(runs, scenarios, lab, draws, n))
                    chance_rows.append(f"| {name.split(':')[0]} | {lab}{suffix} | {cells} |")
    el = time.perf_counter() - t0
    gate_text = ", ".join(f"`{k}` {v:g}" for k, v in GATE.items())
    lines = [
        "# What any choice between the pair's filters could reach: hindsight bounds (development seeds)",
        "",
        f"Made by `{dev_command(ap, args, 'choice_headroom.py')}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. In the filter with the flat-line "
        f"check, without and with the magnitude gate (`filter.process_fault`: {gate_text}, as `magnitude_gate.md`): the shipped constant, the "
        f"re-tuned one and the guarded shipped constant, and the cross-checked pair ({PAIR_TOLERANCE_DEG:g} deg; the re-tuned constant first, "
        "the guarded shipped constant second) with three choices where its estimates disagree: the filter whose innovations had the smaller "
        f"mean square over the last {CHOSEN_WINDOW_S:g} s (the twenty-second pass); in hindsight per sample, the filter with the smaller true "
        "error at that sample; in hindsight per episode, one filter for the whole episode, the one that gives the pair the lower RMSE. The "
        "hindsight choices read the truth: bounds on what a choice between these two filters can reach, not policies. Cells: the mean RMSE / "
        "the reference's, then the mean fault-window maximum / the reference's where the scenario has a fault; against the shipped constant, "
        "then against the re-tuned one; in each seed set's second table every row runs with the gate and the references are the constants "
        "with it. " + paired_episode_text(n_draws) + " Development seeds only, in no suite (the seed sets of `results/jump_guard.md`).",
        *sections,
        "",
        f"## The chance of a {TEST_SEEDS_PER_SCENARIO}-seed campaign, against both constants at once",
        "",
        f"Of {n_draws} draws of {TEST_SEEDS_PER_SCENARIO} seeds per scenario from the seed set's (the draws of the paired tables), the share on "
        f"which the suite target holds against both constants (ratio of means <= {SUITE_LIMIT:g}, p < 0.01, the mean and the signed ranks "
        f"lower), the share on which the per-scenario target holds against both (every scenario's mean RMSE and mean fault-window maximum at "
        f"most {PER_SCENARIO_LIMIT:g} x each constant's), and the share on which both hold. Against the constants in the same filter (with the "
        "gate: the constants with it). The paper settings' fault-window target is not read here (no paper row).",
        "",
        "| seed set | pair | suite target, per-scenario target, both |",
        "|---|---|---|",
        *chance_rows,
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
