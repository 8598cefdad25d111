"""The process-fault detector's rise-time rule against the large gyro-bias steps: the best constant
with other ``filter.process_fault.min_rise_s`` (and ``suspect_lockout_s``) values, on the selection
episodes of ``configs/scenarios/validation_dt25.yaml`` and on development scenarios that probe what
the rule is for.

    python benchmarks/rise_time.py    # -> results/rise_time.md (about 11 minutes on 2 cores)

The rule (``raukf_gym/filter/process_fault.py``, *rise time*): a crossing of the detection threshold
whose statistic rose from ``arm_fraction`` x the threshold to the threshold in under ``min_rise_s``
(20 s in every shipped env) is taken for a measurement fault perpendicular to the field, and the
detector locks itself out for ``suspect_lockout_s`` (1000 s) with its sums cleared. Issue 9 chose
20 s on paper settings. Under the best constant (chi-square threshold 1.97, so R scaling on most
samples of a fault) the attitude error of a 60-120 deg/h step builds fast enough to cross in 14 s,
and the step is first answered 1000 s later: the clairvoyant switch started 400 s late is already
no better than the constant (``detection_triggered.md``). No action of any learner reaches
``min_rise_s``: it is part of the filter, the same for every policy.

Table 1 (validation, the 20 selection seeds): per setting, the suite mean and per scenario the mean
RMSE and fault-window maximum, as ratios to the shipped setting's. Table 2 (development seeds 20000
+ 100 k + i, never in a suite): what the rule guards against, the magnetometer-bias steps too small
for the magnitude test (300-3000 nT, 1-10 sigma) and perpendicular faults the magnitude cannot see
at once, and false detections on healthy episodes; plus the process-fault detection delay on fixed
20, 60 and 120 deg/h steps. The script applies the twelfth pass's rule (``choice_line``) and names
the setting it picks. Table 3 (validation, the chosen filter): suite_headroom.py's constants and
its clairvoyant switch at the true onset, and per scenario the best of them in hindsight; one line
gives the same hindsight in the shipped filter. The shipped setting's validation RMSE equals
``evaluate``'s in ``results/validation_one_sided_final/runs.csv`` to 1e-6 (checked).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from benchmarks.campaign_args import check_campaign_episodes, constant_values, parse_campaign_args, scenario_episodes  # noqa: E402
from benchmarks.suite_headroom import CONSTANTS, OnsetSwitch  # noqa: E402

SUITE = os.path.join(REPO, "configs", "scenarios", "validation_dt25.yaml")
RUNS = os.path.join(REPO, "results", "validation_one_sided_final", "runs.csv")
CONSTANT = os.path.join(REPO, "results", "tuning", "best_constant.json")
#: label -> changes to filter.process_fault (the first is the shipped setting)
SETTINGS: dict[str, dict] = {
    "min_rise_s 20 (shipped)": {},
    "min_rise_s 15": {"min_rise_s": 15.0},
    "min_rise_s 10": {"min_rise_s": 10.0},
    "min_rise_s 5": {"min_rise_s": 5.0},
    "min_rise_s 0 (rule off)": {"min_rise_s": 0.0},
    "suspect_lockout_s 100": {"suspect_lockout_s": 100.0},
    "suspect_lockout_s 200": {"suspect_lockout_s": 200.0},
    "suspect_lockout_s 300": {"suspect_lockout_s": 300.0},
    "suspect_lockout_s 500": {"suspect_lockout_s": 500.0},
}
DEV_BASE_SEED, DEV_STRIDE, DEV_SEEDS = 20000, 100, 30
#: development scenarios (name -> SuiteScenario fields): what the rule guards against, and fixed step sizes
DEV_SCENARIOS: dict[str, dict] = {
    "healthy": {"randomize": {"faults": {"probability": 0.0}}, "nominal": True},
    "mag_bias_step_300_3000nT": {"randomize": {"faults": {"probability": 1.0, "kinds": ["mag_bias_step"], "bias_step_nT": [300.0, 3000.0]}}},
    "mag_stuck_and_spikes": {"randomize": {"faults": {"probability": 1.0, "kinds": ["mag_stuck", "mag_spikes"]}}},
    "gyro_step_20_deg_h": {"randomize": {"faults": {"probability": 1.0, "kinds": ["gyro_bias_step"], "gyro_bias_step_deg_h": [20.0, 20.0]}}},
    "gyro_step_60_deg_h": {"randomize": {"faults": {"probability": 1.0, "kinds": ["gyro_bias_step"], "gyro_bias_step_deg_h": [60.0, 60.0]}}},
    "gyro_step_120_deg_h": {"randomize": {"faults": {"probability": 1.0, "kinds": ["gyro_bias_step"], "gyro_bias_step_deg_h": [120.0, 120.0]}}},
}
DEV_DURATION_S = 20000.0
#: the setting whose headroom table 3 measures: the twelfth pass's choice (configs/scenarios/train_dt25_suspect_500.yaml)
CHOSEN = "suspect_lockout_s 500"
#: table 3's policies: suite_headroom.py's constants (the best constant with named values changed) and its clairvoyant switch
HEADROOM: dict[str, dict] = {label: changes for label, policy, changes in CONSTANTS if policy is None}
SWITCH_LABEL = "switch at the true onset: threshold 1000 for 1000 s"
SWITCH_SCENARIOS = ("gyro_bias_step", "large_gyro_bias_step")


def run_case(setting: str, scenario: str, n_seeds: int, dev: bool, policy: str = "best constant") -> dict:
    """The best constant (or a :data:`HEADROOM` policy) under one detector setting on one scenario:
    RMSE, fault-window maximum, process-fault detections (their delay after the fault onset, and
    how many in healthy time)."""
    from gymnasium.utils import seeding

    from raukf_gym.envs.config import draw_scenario, env_config_from
    from raukf_gym.evaluation import SuiteScenario, load_suite, resolve_input, run_episodes, run_metrics, scenario_env_config
    from raukf_gym.filter import kernel as K
    from raukf_gym.policies import ConstantPolicy
    from raukf_gym.validation import from_mapping

    if dev:
        suite = load_suite(SUITE)
        sc = from_mapping(SuiteScenario, {"name": scenario, "duration_s": DEV_DURATION_S, **DEV_SCENARIOS[scenario]}, scenario)
        k = list(DEV_SCENARIOS).index(scenario)
        seeds = [DEV_BASE_SEED + k * DEV_STRIDE + i for i in range(n_seeds)]
    else:
        suite, sc, seeds = scenario_episodes(SUITE, scenario, n_seeds)
    base = env_config_from(resolve_input(suite.env_config))
    pf = dataclasses.replace(base.filter.process_fault, **SETTINGS[setting])
    env_cfg = scenario_env_config(suite, sc, dataclasses.replace(base, filter=dataclasses.replace(base.filter, process_fault=pf)))
    values = constant_values(CONSTANT)
    if policy == SWITCH_LABEL:
        pol = OnsetSwitch(env_cfg, values, {"chi2_threshold": 1000.0}, 1000.0, seeds)
    else:
        pol = ConstantPolicy(env_cfg=env_cfg, **{**values, **HEADROOM[policy]})
    core, recs = run_episodes(env_cfg, pol, seeds)
    rows = run_metrics(sc, core, recs)
    delays, healthy_detections, healthy_s = [], 0, 0.0
    dt_s = env_cfg.scenario.dt_s
    for i, rec in enumerate(recs):
        fired_s = np.nonzero(rec[:, K.REC_PF_FIRED] > 0.5)[0] * dt_s
        faults = draw_scenario(env_cfg, seeding.np_random(seeds[i])[0]).faults  # as the env draws them
        onset_s = min((f.t_start_s for f in faults), default=math.inf)
        after = fired_s[fired_s >= onset_s]
        delays.append(float(after[0] - onset_s) if after.size else math.inf)
        healthy_detections += int(np.sum(fired_s < onset_s))
        healthy_s += max(0.0, min(onset_s, len(rec) * dt_s) - pf.start_s)  # the detector is off before start_s
    return {
        "setting": setting,
        "scenario": scenario,
        "dev": dev,
        "policy": policy,
        "seeds": [int(s) for s in seeds],
        "rmse": [float(r["attitude_rmse_deg"]) for r in rows],
        "fw_max": [float(r["fault_window_max_deg"]) for r in rows],
        "delay_s": delays,
        "healthy_detections": healthy_detections,
        "healthy_s": healthy_s,
        "lost": sum(bool(r["lost"]) for r in rows),
    }


def ratio_cell(r: dict, c: dict) -> str:
    """Mean RMSE / the shipped setting's, then the fault-window maximum's ratio where there is a fault; lost runs."""
    cell = f"{np.mean(r['rmse']) / np.mean(c['rmse']):.3f}"
    if np.all(np.isfinite(c["fw_max"])):
        cell += f", {np.mean(r['fw_max']) / np.mean(c['fw_max']):.3f}"
    return cell + (f" ({r['lost']} lost)" if r["lost"] else "")


def delay_cell(r: dict) -> str:
    """Median detection delay after the onset [s] and how many steps were found within 300 s."""
    d = np.array(r["delay_s"])
    return f"{np.median(d):.0f} s; {int(np.sum(d <= 300.0))}/{d.size} in 300 s"


def table_head(title: str, caption: str, columns: list[str]) -> list[str]:
    """A section of the report: blank line, ``## title``, its caption, and a table's header rows."""
    return ["", f"## {title}", "", caption, "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


def choice_line(by: dict, settings: list[str], scenarios: list[str], dev_scenarios: list[str]) -> str:
    """The rule of the twelfth pass, applied: the lowest validation suite mean among the settings that
    cost no development fault scenario more than 5 % (RMSE and fault-window maximum) and add no false detection."""

    def eligible(st: str) -> bool:
        for sc in dev_scenarios:
            r, c = by[(st, sc, True)], by[(settings[0], sc, True)]
            if np.mean(r["rmse"]) > 1.05 * np.mean(c["rmse"]) or (np.all(np.isfinite(c["fw_max"])) and np.mean(r["fw_max"]) > 1.05 * np.mean(c["fw_max"])):
                return False
        return sum(by[(st, sc, True)]["healthy_detections"] for sc in dev_scenarios) <= sum(by[(settings[0], sc, True)]["healthy_detections"] for sc in dev_scenarios)

    ok = [st for st in settings if eligible(st)]
    best = min(ok, key=lambda st: sum(np.mean(by[(st, sc, False)]["rmse"]) for sc in scenarios))
    return (
        f"The twelfth pass's rule, written after the first sweep of these tables had been seen (a reading of them, not a "
        f"blind test): the lowest validation suite mean among the settings that cost no "
        f"development fault scenario more than 5 % (RMSE and fault-window maximum) and add no false detection. Eligible: "
        f"{', '.join(ok)}. Chosen: **{best}**" + ("" if best == CHOSEN else f" (the script's CHOSEN, used below, is {CHOSEN})") + "."
    )


def headroom_table(left: dict, scenarios: list[str], policies: list[str], switch_scenarios: list[str], n_seeds: int) -> list[str]:
    """Table 3: per scenario each policy's mean RMSE / the best constant's under :data:`CHOSEN`, and
    the best of them in hindsight per scenario (the switch only where it ran, the constant elsewhere)."""
    const = {sc: left[("best constant", sc)] for sc in scenarios}
    const_sum = sum(const.values())
    lines = table_head(
        f"What is left for a learner with `{CHOSEN}`: the first {n_seeds} seeds per scenario of `configs/scenarios/validation_dt25_suspect_500.yaml`",
        "The best constant with suite_headroom.py's changes, and its clairvoyant switch (reads the true onset: a bound, not a "
        "policy; run on the gyro-bias-step scenarios, the constant elsewhere), in the filter whose suspect lockout is 500 s. "
        "Cells: mean RMSE / the best constant's there. The last rows take per scenario the best row in hindsight: what a "
        "policy that knew each scenario from the first decision could reach with one of these constants for the whole "
        "episode, and with the switch as well.",
        ["policy", "suite mean [deg] (x best constant)", *(f"`{sc}`" for sc in scenarios)],
    )

    def row(name: str, per_sc: dict) -> str:
        total = sum(per_sc.values())
        return "| " + " | ".join([name, f"{total / len(scenarios):.4g} ({total / const_sum:.3f})", *(f"{per_sc[sc] / const[sc]:.3f}" for sc in scenarios)]) + " |"

    lines.append(row("best constant", const))
    for p in policies:
        lines.append(row(p, {sc: left.get((p, sc), const[sc]) for sc in scenarios}))
    hindsight, both = hindsight_rows(left, scenarios, [p for p in policies if p != SWITCH_LABEL])
    lines.append(row("**per-scenario best constant, in hindsight**", hindsight))
    lines.append(row("**the same, or the switch where it is better**", both))
    return lines


def hindsight_rows(left: dict, scenarios: list[str], constants: list[str]) -> tuple[dict, dict]:
    """Per scenario the lowest mean RMSE of the best constant and ``constants``, and the same with the switch."""
    hindsight = {sc: min([left[("best constant", sc)], *(left[(p, sc)] for p in constants)]) for sc in scenarios}
    return hindsight, {sc: min(hindsight[sc], left.get((SWITCH_LABEL, sc), math.inf)) for sc in scenarios}


def hindsight_sums(left: dict, scenarios: list[str], constants: list[str]) -> tuple[float, float, float]:
    """The best constant's suite sum and the two hindsight rows' sums as ratios to it."""
    const_sum = sum(left[("best constant", sc)] for sc in scenarios)
    hindsight, both = hindsight_rows(left, scenarios, constants)
    return const_sum, sum(hindsight.values()) / const_sum, sum(both.values()) / const_sum


def main() -> None:
    quick = "a smoke run (tests): 1 seed, two settings, one scenario each, two headroom policies; not the benchmark"
    args = parse_campaign_args(__doc__.split("\n\n")[0], os.path.join(REPO, "results", "rise_time.md"), quick)
    from raukf_gym.atomic import write_text_atomic
    from raukf_gym.evaluation import load_suite

    settings = list(SETTINGS)
    scenarios = [s.name for s in load_suite(SUITE).scenarios]
    dev_scenarios, dev_seeds, headroom = list(DEV_SCENARIOS), DEV_SEEDS, [h for h in HEADROOM if h != "best constant"]
    if args.quick:
        settings, scenarios, dev_scenarios, args.seeds, dev_seeds, headroom = [settings[0], CHOSEN], ["large_gyro_bias_step"], ["gyro_step_120_deg_h"], 1, 1, ["gamma 1"]
    switch_scenarios = [sc for sc in scenarios if sc in SWITCH_SCENARIOS]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        jobs = [(st, sc, args.seeds, False) for st in settings for sc in scenarios] + [(st, sc, dev_seeds, True) for st in settings for sc in dev_scenarios]
        for st in (settings[0], CHOSEN):  # table 3 and its line for the shipped filter
            jobs += [(st, sc, args.seeds, False, h) for h in headroom for sc in scenarios] + [(st, sc, args.seeds, False, SWITCH_LABEL) for sc in switch_scenarios]
        res = [f.result() for f in [pool.submit(run_case, *j) for j in jobs]]
    el = time.perf_counter() - t0
    by = {(r["setting"], r["scenario"], r["dev"]): r for r in res if r["policy"] == "best constant"}
    left = {st: {(r["policy"], r["scenario"]): np.mean(r["rmse"]) for r in res if r["setting"] == st and not r["dev"]} for st in (settings[0], CHOSEN)}
    shipped = [by[(settings[0], sc, False)] for sc in scenarios]
    check_campaign_episodes(RUNS, "best_constant", [(r["scenario"], r["seeds"], r["rmse"]) for r in shipped], "the shipped setting")
    shipped_sum = sum(np.mean(by[(settings[0], sc, False)]["rmse"]) for sc in scenarios)
    lines = [
        "# The process-fault detector's rise-time rule and the large gyro-bias steps",
        "",
        f"Made by `python benchmarks/rise_time.py{' --quick' if args.quick else ''}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. "
        "The best constant (`results/tuning/best_constant.json`) in the 25-s env (`train_dt25.yaml`) with the named "
        "`filter.process_fault` values changed; the rule is in the script's docstring. The shipped setting's RMSE equals "
        "`results/validation_one_sided_final/runs.csv` to 1e-6 (checked).",
    ]
    lines += table_head(
        f"Validation: the first {args.seeds} seeds per scenario of `configs/scenarios/validation_dt25.yaml`",
        "Cells: mean RMSE / the shipped setting's, then the mean fault-window maximum's ratio where the scenario has a fault. "
        "Last column: the median process-fault detection delay on `large_gyro_bias_step` and how many of its steps were "
        "found within 300 s.",
        ["setting", "suite mean [deg] (x shipped)", *(f"`{sc}`" for sc in scenarios), "large steps found"],
    )
    for st in settings:
        s = sum(np.mean(by[(st, sc, False)]["rmse"]) for sc in scenarios)
        cells = [f"{s / len(scenarios):.4g} ({s / shipped_sum:.3f})"]
        cells += [ratio_cell(by[(st, sc, False)], by[(settings[0], sc, False)]) for sc in scenarios]
        large = by.get((st, "large_gyro_bias_step", False))
        cells.append(delay_cell(large) if large else "")
        lines.append("| " + " | ".join([st, *cells]) + " |")
    lines += table_head(
        f"Development: {dev_seeds} seeds per scenario from {DEV_BASE_SEED} + {DEV_STRIDE} k, {DEV_DURATION_S:.0f}-s episodes",
        "Cells: mean RMSE / the shipped setting's, then the fault-window maximum's ratio; for the gyro steps also the "
        "median process-fault detection delay and how many were found within 300 s. Last column: process-fault "
        "detections before any fault, per 20000 s of detector time (from its `start_s`, 4000 s, to the onset or the "
        "end), over every development scenario.",
        ["setting", *(f"`{sc}`" for sc in dev_scenarios), "false detections per 20000 s"],
    )
    for st in settings:
        cells = []
        for sc in dev_scenarios:
            r, c = by[(st, sc, True)], by[(settings[0], sc, True)]
            cells.append(ratio_cell(r, c) + (f"; {delay_cell(r)}" if sc.startswith("gyro") else ""))
        n_false = sum(by[(st, sc, True)]["healthy_detections"] for sc in dev_scenarios)
        healthy_s = sum(by[(st, sc, True)]["healthy_s"] for sc in dev_scenarios)
        cells.append(f"{n_false * 20000.0 / healthy_s:.3f} ({n_false} in {healthy_s:.3g} s)")
        lines.append("| " + " | ".join([st, *cells]) + " |")
    lines += ["", choice_line(by, settings, scenarios, dev_scenarios)]
    lines += headroom_table(left[CHOSEN], scenarios, [*headroom, SWITCH_LABEL], switch_scenarios, args.seeds)
    _, shipped_hindsight, shipped_both = hindsight_sums(left[settings[0]], scenarios, headroom)
    _, chosen_hindsight, chosen_both = hindsight_sums(left[CHOSEN], scenarios, headroom)
    lines += [
        "",
        f"The same rows in the shipped filter (`{settings[0]}`), each against its own best constant: the per-scenario best "
        f"constant in hindsight {shipped_hindsight:.3f} x, with the switch {shipped_both:.3f} x; with `{CHOSEN}` "
        f"{chosen_hindsight:.3f} x and {chosen_both:.3f} x.",
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
