"""The NIS-jump guard (``best_constant,nis_jump=J``, :class:`raukf_gym.evaluation.JumpGuardPolicy`)
and the variants it was chosen from, on development seeds only: the validation suite's scenarios
on seeds 7,000,000 + 1000 k + i (16 per scenario) and 7,200,000 + 1000 k + i (32), and two
20000-s scenarios of the training distribution with a fault in every episode (every magnetometer
fault kind; the trained gyro-bias steps and ramps), 48 seeds each from 7,311,000 + 1000 k (seen
when the guard was chosen) and from 7,300,000 + 1000 k (run after the decision).

    python benchmarks/jump_guard.py    # -> results/jump_guard.md (about 3 minutes on 2 cores)
    python benchmarks/jump_guard.py --inner model:results/runs/ars_rmse_wide_gyro_8,fallback_nis=10 \
        --out results/jump_guard_ars_rmse_wide_gyro_8.md    # the shipped and the lockout guard on each run

``--inner model:RUN_SET[,option=value]`` (a multi-seed training): the shipped guard and the
lockout guard on top of each training seed's run instead of the constant's variants, and per
guard the interquartile mean over the runs of each scenario's mean (the IQM the targets read),
against the best constant.

Each variant is the best constant with the chi-square threshold at the top of its range (1000)
for 1000 s after the interval mean NIS has been at least J times its own slow mean on C
consecutive intervals with ``|mag_residual_mean|`` below the gate on each, after the start-up
hold; it drops on an interval whose field magnitude is not healthy. The shipped guard is J = 6.3,
C = 2, gate 0.5; the last variant (``,nis_jump_locked=6.3``, the eighteenth pass) also needs the
process-fault detector's measurement-fault lockout on during the trigger interval. Cells: the
mean RMSE / the constant's, then the mean fault-window maximum / the constant's where the
scenario has a fault, then the share of decisions with the guard on. No
suite's seeds: the fourteenth pass of issue 11 decided on the validation suite and on the third
holdout with the shipped guard (results/README.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from benchmarks.campaign_args import constant_values, fail, ratio_rows, run_set_specs  # noqa: E402

SUITE = os.path.join(REPO, "configs", "scenarios", "validation.yaml")
CONSTANT = os.path.join(REPO, "results", "tuning", "best_constant.json")
#: (label, seeds per scenario, base seed, extra scenarios instead of the suite's)
SEED_SETS = [("A: 7,000,000 + 1000 k + i", 16, 7_000_000, False), ("B: 7,200,000 + 1000 k + i", 32, 7_200_000, False),
             ("C: a fault in every episode, 7,311,000 + 1000 k + i", 48, 7_311_000, True),
             ("D: the same two scenarios on 7,300,000 + 1000 k + i, run after the decision", 48, 7_300_000, True)]  # fmt: skip
#: label -> (J, consecutive intervals, |mag_residual_mean| gate, the detector's lockout needed); None: the best constant
VARIANTS: dict[str, tuple[float, int, float, bool] | None] = {
    "constant": None,
    "J 3.16, 1 interval, gate 1.0": (10**0.5, 1, 1.0, False),
    "J 6.3, 1 interval, gate 1.0": (6.3, 1, 1.0, False),
    "J 3.16, 2 intervals, gate 1.0": (10**0.5, 2, 1.0, False),
    "J 6.3, 2 intervals, gate 1.0": (6.3, 2, 1.0, False),
    "J 3.16, 2 intervals, gate 0.5": (10**0.5, 2, 0.5, False),
    "J 6.3, 2 intervals, gate 0.5 (shipped)": (6.3, 2, 0.5, False),
    "J 6.3, 2 intervals, gate 0.5, lockout (nis_jump_locked)": (6.3, 2, 0.5, True),
}
EXTRA_KINDS = {
    "every_mag_fault": ("mag_bias_step", "mag_drift", "mag_noise", "mag_spikes", "mag_stuck", "mag_scale", "mag_zero", "mag_dropout"),
    "trained_gyro_faults": ("gyro_bias_step", "gyro_bias_ramp"),
}


def suite_for(base_seed: int, extra: bool):
    """The validation suite on ``base_seed``, or (``extra``) the two fault scenarios built from its
    ``long_horizon`` (the training distribution) with 20000-s episodes and a fault in each."""
    from raukf_gym.evaluation import load_suite

    suite = dataclasses.replace(load_suite(SUITE), base_seed=base_seed)
    if not extra:
        return suite
    lh = next(s for s in suite.scenarios if s.name == "long_horizon")
    scenarios = []
    for name, kinds in EXTRA_KINDS.items():
        faults = dataclasses.replace(lh.randomize.faults, probability=1.0, kinds=kinds, kind_weights={})
        scenarios.append(dataclasses.replace(lh, name=name, duration_s=20000.0, rmse_window_s=None, randomize=dataclasses.replace(lh.randomize, faults=faults)))
    return dataclasses.replace(suite, scenarios=tuple(scenarios))


#: the guards put on each run of ``--inner``
INNER_VARIANTS = ("J 6.3, 2 intervals, gate 0.5 (shipped)", "J 6.3, 2 intervals, gate 0.5, lockout (nis_jump_locked)")


def inner_runs(inner: str) -> list[tuple[int | None, str]]:
    """(training seed, spec) of every run of ``inner`` (``model:RUN_SET[,option=value]``); a
    ConfigError naming it when it is not a run set or already carries a guard."""
    from raukf_gym.evaluation import JUMP_GUARD_OPTIONS, policy_from_spec, scenario_env_config, split_model_spec
    from raukf_gym.validation import ConfigError

    runs = run_set_specs(inner)
    path, _, options = split_model_spec(inner)
    if any(k in options for k in JUMP_GUARD_OPTIONS):
        raise ConfigError(f"--inner {inner!r}: the guards are this script's variants; give the run set without {', '.join(JUMP_GUARD_OPTIONS)}")
    if len(runs) < 2:
        raise ConfigError(f"--inner {inner!r}: {path} is not a multi-seed training (raukf-gym train --seeds)")
    suite = suite_for(SEED_SETS[0][2], False)
    env_cfg = scenario_env_config(suite, suite.scenarios[0])
    for spec in runs.values():
        policy_from_spec(spec, env_cfg)  # fails here, before any episode runs, on a run this env cannot take
    return list(runs.items())


def run_variant(label: str, scenario: str, n_seeds: int, base_seed: int, extra: bool, inner: str | None = None) -> dict:
    """One variant on one scenario's first ``n_seeds`` seeds, on the best constant or (``inner``)
    on that policy spec."""
    from raukf_gym.evaluation import JumpGuardPolicy, policy_from_spec, run_scenario

    suite = suite_for(base_seed, extra)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    made = []

    def make(env_cfg):
        v = VARIANTS[label]
        base = inner or f"best_constant:{CONSTANT}"
        if v is None:
            p = policy_from_spec(base, env_cfg)
        else:
            j, confirm, gate, locked = v
            p = policy_from_spec(f"{base},{'nis_jump_locked' if locked else 'nis_jump'}={j!r}", env_cfg)
            assert isinstance(p, JumpGuardPolicy)
            p.CONFIRM, p.MEAN_GATE = confirm, gate  # instance values: the class keeps the shipped ones
        made.append(p)
        return p

    rows = run_scenario(suite, sc, make, label, suite.scenario_seeds(scenario, n_seeds))
    p = made[0]
    return {
        "label": label,
        "scenario": scenario,
        "rmse": [float(r["attitude_rmse_deg"]) for r in rows],
        "fw_max": [float(r["fault_window_max_deg"]) for r in rows],
        "on": p.decisions_on / p.decisions if getattr(p, "decisions", 0) else 0.0,
    }


def table(res: list[dict], labels: list[str], scenarios: list[str]) -> list[str]:
    by = {(r["label"], r["scenario"]): r for r in res}
    header = ["| variant | suite mean [deg] (x constant) | " + " | ".join(f"`{sc}`" for sc in scenarios) + " |", "|" + "---|" * (2 + len(scenarios))]
    return header + ratio_rows(by, labels, scenarios, on_digits=3)


def inner_table(res: list[dict], runs: list[tuple[int | None, str]], scenarios: list[str]) -> list[str]:
    """The constant, then per guard the IQM over the runs (of each scenario's mean RMSE and mean
    fault-window maximum) and each run."""
    from raukf_gym.aggregate import iqm

    by = {(r["label"], r["scenario"]): r for r in res}
    labels = ["constant"]
    for v in INNER_VARIANTS:
        per_run = [f"{v}, training seed {seed}" for seed, _ in runs]
        name = f"{v}: IQM over {len(runs)} runs"
        for sc in scenarios:
            cells = [by[(lab, sc)] for lab in per_run]
            means = {m: np.array([np.mean(c[m]) for c in cells]) for m in ("rmse", "fw_max")}  # fw_max: nan without a fault
            by[(name, sc)] = {m: [iqm(v.reshape(-1, 1)) if np.all(np.isfinite(v)) else np.nan] for m, v in means.items()}
            by[(name, sc)]["on"] = float(np.mean([c["on"] for c in cells]))
        labels += [name, *per_run]
    header = ["| policy | suite mean [deg] (x constant) | " + " | ".join(f"`{sc}`" for sc in scenarios) + " |", "|" + "---|" * (2 + len(scenarios))]
    return header + ratio_rows(by, labels, scenarios, on_digits=3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None, help="default results/jump_guard.md, with --inner results/jump_guard_<run set>.md")
    ap.add_argument("--inner", default=None, help="model:RUN_SET[,option=value]: the shipped and the lockout guard on each run of a multi-seed training")
    ap.add_argument("--quick", action="store_true", help="a smoke run (tests): 1 seed, the first seed set, three variants (with --inner: two runs); not the benchmark")
    args = ap.parse_args()
    if args.workers < 1:
        ap.exit(2, f"error: --workers {args.workers}: at least 1\n")
    os.environ.setdefault("RAUKF_GYM_THREADS", "1")
    from raukf_gym.atomic import write_text_atomic
    from raukf_gym.validation import ConfigError

    constant_values(CONSTANT)  # fails here, before any episode runs, if the constant is missing
    runs = []
    if args.inner:
        try:
            runs = inner_runs(args.inner)
        except ConfigError as exc:
            fail(f"error: {exc}")
        if args.quick:
            runs = runs[:2]
    out = args.out or os.path.join(REPO, "results", "jump_guard.md")
    if args.inner and not args.out:
        from raukf_gym.evaluation import split_model_spec

        out = os.path.join(REPO, "results", f"jump_guard_{os.path.basename(os.path.normpath(split_model_spec(args.inner)[0]))}.md")
    if os.path.isdir(out):
        fail(f"error: --out {out}: a folder; give a file")
    labels = list(VARIANTS)
    seed_sets = SEED_SETS
    if args.quick:
        labels, seed_sets = ["constant", labels[-2], labels[-1]], [(SEED_SETS[0][0], 1, SEED_SETS[0][2], False)]
    t0 = time.perf_counter()
    sections = []
    with ProcessPoolExecutor(args.workers) as pool:
        for name, n, base, extra in seed_sets:
            scenarios = [s.name for s in suite_for(base, extra).scenarios]
            if runs:
                jobs = [("constant", "constant", sc, None) for sc in scenarios]
                jobs += [(f"{v}, training seed {seed}", v, sc, spec) for (seed, spec), v, sc in itertools.product(runs, INNER_VARIANTS, scenarios)]
            else:
                jobs = [(lab, lab, sc, None) for lab, sc in itertools.product(labels, scenarios)]
            futs = [(row, pool.submit(run_variant, v, sc, n, base, extra, spec)) for row, v, sc, spec in jobs]
            res = [f.result() | {"label": row} for row, f in futs]
            rows = inner_table(res, runs, scenarios) if runs else table(res, labels, scenarios)
            sections += ["", f"## Seed set {name}, {n} seeds per scenario", "", *rows]
    el = time.perf_counter() - t0
    cmd = "python benchmarks/jump_guard.py" + (f" --inner {args.inner}" if runs else "") + (f" --out {os.path.relpath(out, REPO)}" if args.out else "")
    cmd += " --quick" if args.quick else ""
    if runs:
        write_text_atomic(out, "\n".join([
            "# The shipped and the lockout NIS-jump guard on each run of a multi-seed training (development seeds)",
            "",
            f"Made by `{cmd}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. The best constant (`results/tuning/best_constant.json`), then per "
            f"guard (`,nis_jump=6.3` and `,nis_jump_locked=6.3` on `{args.inner}`) the interquartile mean over the training runs of each "
            "scenario's mean RMSE and mean fault-window maximum, and each run. Cells: the RMSE / the constant's, then the fault-window "
            "maximum / the constant's where the scenario has a fault, then the share of decisions with the guard on. Development seeds "
            "only, in no suite (the seed sets of `results/jump_guard.md`).",
            *sections,
        ]) + "\n")  # fmt: skip
        print(f"wrote {out} ({el:.0f} s)")
        return
    lines = [
        "# The NIS-jump guard on the best constant, and the variants it was chosen from (development seeds)",
        "",
        f"Made by `{cmd}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. "
        "The best constant (`results/tuning/best_constant.json`) and `best_constant,nis_jump=J` with the consecutive intervals "
        "and the field-magnitude gate changed (the script's docstring has the rule). Cells: mean RMSE / the constant's, then the "
        "mean fault-window maximum / the constant's where the scenario has a fault, then the share of decisions with the guard "
        "on. Development seeds only, in no suite. The variants are the order in which the guard was found: one interval let a "
        "magnetometer axis read as zero through (its field component small, the field magnitude almost healthy) on "
        "`unseen_dropout_and_zero`; two intervals with the 1.0 gate let one more through on seed set B; the 0.5 gate is the "
        "shipped guard. Seed set D was run after the validation suite and the third holdout had decided: there one stuck "
        "magnetometer axis (seed 7300002, the constant already 1.61 deg off) passes the gate and ends at 7.61 deg. The last "
        "variant (the eighteenth pass, on all four sets) lets a trigger stand only with the process-fault detector's "
        "measurement-fault lockout on in that interval: the guard acts where the detector has taken the NIS rise for a "
        "measurement fault, and leaves the steps the detector answers itself and the stuck axis it took for a process fault.",
        *sections,
    ]
    write_text_atomic(out, "\n".join(lines) + "\n")
    print(f"wrote {out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
