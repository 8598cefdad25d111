"""Process-fault detections at the onset of a magnetometer fault, and how much of the learned
policies' fault-window losses they make, on development seeds only.

    python benchmarks/onset_detections.py    # -> results/onset_detections.md (about 9 minutes on 2 cores)

Why: the learned policies that change many episodes (the ``ars_rmse_wide_gyro`` final models
with the fallback and the NIS-jump guard) lose 1.27-1.53 x on the magnetometer faults'
fault-window maximum on development seeds (``results/rollout_veto_ars_rmse_wide_gyro.md``),
which fails issue 11's per-scenario target. This counts, per policy and episode, a process-fault
detection (``REC_PF_FIRED``) within ``ONSET_S`` of the fault's start: the detector taking the
onset of a magnetometer fault for a gyro-bias step, whose bump throws the attitude off by
degrees. It then gives each policy's mean RMSE and mean fault-window maximum against the
constant's over every episode and over the episodes in which no policy of the table had such a
detection.

Policies: the best constant, the guard on it (``best_constant,nis_jump=6.3``), and per training
seed the ``ars_rmse_wide_gyro`` final model with ``,fallback_nis=10`` and the guard
(``learned``), and the same with its three detector entries (``pf_threshold``, ``pf_cap_deg_h``,
``pf_refractory_s``) held at action 0, the constant's values (``learned, detector held``: is it
the learned detector settings?). Seeds: the magnetometer-fault scenarios of the guard's seed sets
(``benchmarks/jump_guard.py``): ``mag_scale_fault``, ``unseen_dropout_and_zero`` and
``large_bias_step`` on 7,000,000 + 1000 k + i (16 each) and 7,200,000 + 1000 k + i (32), and
``every_mag_fault`` (every magnetometer fault kind, 20000-s episodes of the training distribution)
on 7,311,000 + 1000 k + i and 7,300,000 + 1000 k + i (48 each).

Then, on those two 48-seed sets, the best constant in the filter with other isolation settings
(``ISOLATION``: the bias-model test at every detection, ``isolation_zp`` 0, with and without an
``isolation_margin``; the single-axis rule, ``single_axis_level`` 0.1, 0.25, 0.5) against the
shipped filter: the onset detections, and what each costs on the trained gyro-bias steps and
ramps (``trained_gyro_faults``: RMSE, fault-window maximum, detection delay). Last, on every seed
set and scenario, the constant, the guard, the learned runs and (level 0.25) the constant re-tuned
in that filter (``results/tuning_single_axis/``), all in the filter with the single-axis rule at
``SINGLE_AXIS_LEVELS``; the learned runs keep the action mapping of their training in the shipped
filter. Information only: no suite's seeds, and it decides nothing; the shipped filter keeps the
rule off.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from benchmarks.campaign_args import constant_values, fail  # noqa: E402
from benchmarks.jump_guard import CONSTANT, SEED_SETS, suite_for  # noqa: E402

RUN_SET = os.path.join(REPO, "results", "runs", "ars_rmse_wide_gyro")
TRAIN_SEEDS = (0, 1, 2)
GUARD = 6.3
ONSET_S = 300.0  # [s] a detection this soon after a magnetometer fault's start counts as taken at its onset
LOCK_LOOK_S = 600.0  # [s] how long after the start the table looks for the detector's measurement-fault lockout
DETECTOR_ENTRIES = ("pf_threshold", "pf_cap_deg_h", "pf_refractory_s")
MAG_SCENARIOS = {False: ("mag_scale_fault", "unseen_dropout_and_zero", "large_bias_step"), True: ("every_mag_fault",)}
#: the best constant in the filter with other isolation settings (``filter.process_fault``), on seed sets C and D
ISOLATION = {
    "shipped (isolation_zp 4)": {},
    "isolation_zp 0 (the bias-model test at every detection)": {"isolation_zp": 0.0},
    "isolation_zp 0, isolation_margin 5": {"isolation_zp": 0.0, "isolation_margin": 5.0},
    "single_axis_level 0.1": {"single_axis_level": 0.1},
    "single_axis_level 0.25": {"single_axis_level": 0.25},
    "single_axis_level 0.5": {"single_axis_level": 0.5},
}
#: the single-axis levels under which the constant and the learned runs run on every seed set
SINGLE_AXIS_LEVELS = (0.25, 0.5)
RETUNED = os.path.join(REPO, "results", "tuning_single_axis", "best_constant.json")  # tuned with single_axis_level 0.25
GYRO_LOOK_S = 2000.0  # [s] a gyro fault's detection is looked for this long after its start
#: label, model (None: the constant), detector entries held at action 0
POLICIES = [("constant", None, False), ("guard", None, False)] + [
    (f"learned s{s}", s, False) for s in TRAIN_SEEDS
] + [(f"learned s{s}, detector held", s, True) for s in TRAIN_SEEDS]  # fmt: skip


class HeldEntries:
    """A policy whose entries ``cols`` are 0 (action 0) on every row; the rest is the inner policy's."""

    def __init__(self, inner, cols: list[int]):
        self.inner, self.cols = inner, cols
        self.variant = inner.variant
        self.name = inner.name + ",detector_held"

    def adapt_env(self, env_cfg):
        return self.inner.adapt_env(env_cfg)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = self.inner.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)
        rows = np.array(np.atleast_2d(action), dtype=np.float32)
        rows[:, self.cols] = 0.0
        return rows.reshape(np.shape(action)), state


def make_policy(label: str, train_seed: int | None, held: bool, env_cfg):
    """The policy of one table row and the env it runs in (a learned run's own action mapping)."""
    from raukf_gym.evaluation import JumpGuardPolicy, policy_from_spec
    from raukf_gym.validation import ConfigError

    if train_seed is None:
        spec = f"best_constant:{RETUNED if label == 'constant re-tuned' else CONSTANT}" + (f",nis_jump={GUARD}" if label == "guard" else "")
        return policy_from_spec(spec, env_cfg), env_cfg
    run = os.path.join(RUN_SET, f"{os.path.basename(RUN_SET)}__{train_seed}")
    inner = policy_from_spec(f"model:{run},fallback_nis=10", env_cfg)
    own = inner.adapt_env(env_cfg)
    names = list(own.action.learned())
    if held:
        const = constant_values(CONSTANT)
        centers = own.centers()
        off = [n for n in DETECTOR_ENTRIES if not np.isclose(centers[n], const[n], rtol=1e-9)]
        if off:
            raise ConfigError(f"{run}: action 0 of {', '.join(off)} is not the best constant's value; holding it there would not hold the constant")
        inner = HeldEntries(inner, [names.index(n) for n in DETECTOR_ENTRIES])
    return JumpGuardPolicy(inner, GUARD, names, own.decision_interval_s, own.startup_hold_s), own


def with_process_fault(env_cfg, overrides: dict):
    """``env_cfg`` with ``filter.process_fault`` fields replaced."""
    if not overrides:
        return env_cfg
    pf = dataclasses.replace(env_cfg.filter.process_fault, **overrides)
    return dataclasses.replace(env_cfg, filter=dataclasses.replace(env_cfg.filter, process_fault=pf))


def run_job(base_seed: int, extra: bool, scenario: str, policy: tuple, n_seeds: int, overrides: dict | None = None) -> dict:
    """One policy on one scenario's first ``n_seeds`` seeds: per episode the RMSE, the fault-window
    maximum, the detector's first detection within ``GYRO_LOOK_S`` of the fault's start and whether
    it came within ``ONSET_S`` (an onset detection). ``overrides``:
    ``filter.process_fault`` fields the run's filter changes (a learned run keeps the action
    mapping it was trained with; only its filter's detector differs)."""
    from raukf_gym.evaluation import run_episodes, run_metrics, scenario_draw, scenario_env_config
    from raukf_gym.filter import kernel as K

    label, train_seed, held = policy
    suite = suite_for(base_seed, extra)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    p, env_cfg = make_policy(label, train_seed, held, scenario_env_config(suite, sc))
    env_cfg = with_process_fault(env_cfg, overrides or {})
    seeds = suite.scenario_seeds(scenario, n_seeds)
    core, recs = run_episodes(env_cfg, p, seeds, scenario_draw(env_cfg, sc.faults))
    rows = run_metrics(sc, core, recs)
    dt = core.cfg.scenario.dt_s
    fire_s, lock_s = [], []
    for rec, scen in zip(recs, core.scenarios):
        if not scen.faults:
            fire_s.append(None)
            lock_s.append(None)
            continue
        k0 = int(round(scen.faults[0].t_start_s / dt))
        fired = np.nonzero(rec[k0 : k0 + int(round(GYRO_LOOK_S / dt)), K.REC_PF_FIRED] > 0)[0]
        locked = np.nonzero(rec[k0 : k0 + int(round(LOCK_LOOK_S / dt)), K.REC_PF_LOCKED] > 0)[0]
        fire_s.append(float(fired[0] * dt) if fired.size else None)
        lock_s.append(float(locked[0] * dt) if locked.size else None)
    return {
        "label": label,
        "scenario": scenario,
        "seeds": [int(s) for s in seeds],
        "rmse": [r["attitude_rmse_deg"] for r in rows],
        "fw_max": [r["fault_window_max_deg"] for r in rows],
        "onset": [f is not None and f < ONSET_S for f in fire_s],
        "fire_s": fire_s,
        "lock_s": lock_s,
        "kinds": [r["fault_kind"] for r in rows],
    }


def isolation_job(base_seed: int, scenario: str, setting: str, n_seeds: int) -> dict:
    """The best constant in the filter with ``ISOLATION[setting]`` on one scenario of seed set C
    or D (:func:`run_job`): mean RMSE and fault-window maximum, onset detections (magnetometer
    faults), the detection delay of every gyro fault (``GYRO_LOOK_S`` when none)."""
    r = run_job(base_seed, True, scenario, ("constant", None, False), n_seeds, ISOLATION[setting])
    gyro = [k.startswith("gyro") for k in r["kinds"]]
    return {
        "setting": setting,
        "scenario": scenario,
        "base": base_seed,
        "rmse": float(np.mean(r["rmse"])),
        "fw_max": float(np.mean(r["fw_max"])),
        "onset": sum(o for o, g in zip(r["onset"], gyro) if not g),
        "delay_s": [GYRO_LOOK_S if f is None else f for f, g in zip(r["fire_s"], gyro) if g],
    }


def isolation_table(res: list[dict], n: int) -> list[str]:
    by = {(r["setting"], r["scenario"], r["base"]): r for r in res}
    bases = sorted({r["base"] for r in res}, reverse=True)
    lines = [
        "| setting | seed set | `every_mag_fault`: RMSE, fault-window max [deg] | onset detections "
        f"| `trained_gyro_faults`: RMSE, fault-window max [deg] | gyro faults detected within {ONSET_S:g} s | median detection delay [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for setting in ISOLATION:
        for base in bases:
            m, g = by[(setting, "every_mag_fault", base)], by[(setting, "trained_gyro_faults", base)]
            d = np.asarray(g["delay_s"])
            lines.append(
                f"| {setting} | {'C' if base == SEED_SETS[2][2] else 'D'} | {m['rmse']:.4f}, {m['fw_max']:.4f} | {m['onset']}/{n} | "
                f"{g['rmse']:.4f}, {g['fw_max']:.4f} | {int((d < ONSET_S).sum())}/{n} | {np.median(d):.0f} |"
            )
    return lines


def single_axis_rows(res: list[dict], level: float, scenarios: list[str], labels: list[str]) -> list[str]:
    """Rows of the single-axis section for one seed set: per policy the suite mean RMSE against the
    constant's (both in the filter with ``level``) and the scenarios more than 5 % worse (RMSE,
    fault-window maximum); then the learned runs' mean over training seeds, worst two scenarios."""
    by = {(r["label"], r["scenario"]): r for r in res}

    def ratio(lab: str, sc: str, key: str) -> float:
        c = np.asarray(by[("constant", sc)][key])
        return float(np.mean(by[(lab, sc)][key]) / np.mean(c)) if np.all(np.isfinite(c)) else float("nan")

    const_sum = sum(np.mean(by[("constant", sc)]["rmse"]) for sc in scenarios)
    rows = []
    for lab in labels:
        tot = sum(np.mean(by[(lab, sc)]["rmse"]) for sc in scenarios) / const_sum
        pairs = [(sc, ratio(lab, sc, "rmse"), ratio(lab, sc, "fw_max")) for sc in scenarios]
        worse = [f"`{sc}` {rm:.3f}, {fm:.3f}" for sc, rm, fm in pairs if rm > 1.05 or fm > 1.05]
        rows.append(f"| {level:g} | {lab} | {tot:.3f} | {'; '.join(worse) or '-'} |")
    runs = [lab for lab in labels if lab.startswith("learned s")]
    if len(runs) > 1:
        cells = []
        for sc in scenarios:
            c = by[("constant", sc)]
            rm = np.mean([np.mean(by[(lab, sc)]["rmse"]) for lab in runs]) / np.mean(c["rmse"])
            fm = np.mean([np.mean(by[(lab, sc)]["fw_max"]) for lab in runs]) / np.mean(c["fw_max"]) if np.all(np.isfinite(c["fw_max"])) else float("nan")
            cells.append((max(rm, fm if np.isfinite(fm) else 0.0), sc, rm, fm))
        tot = np.mean([sum(np.mean(by[(lab, sc)]["rmse"]) for sc in scenarios) for lab in runs]) / const_sum
        worst = sorted(cells)[-2:][::-1]
        worst_cells = "; ".join(f"`{sc}` {rm:.3f}, {fm:.3f}" for _, sc, rm, fm in worst)
        rows.append(f"| {level:g} | learned, mean over training seeds (the IQM of 3) | {tot:.3f} | worst: {worst_cells} |")
    return rows


def ratios(r: dict, c: dict, keep: np.ndarray) -> str:
    a, b = np.asarray(r["rmse"])[keep], np.asarray(c["rmse"])[keep]
    fa, fb = np.asarray(r["fw_max"])[keep], np.asarray(c["fw_max"])[keep]
    return f"{a.mean() / b.mean():.3f}, {fa.mean() / fb.mean():.3f}"


def section(res: list[dict], scenario: str, labels: list[str]) -> tuple[list[str], list[str]]:
    """The table of one scenario, and its row of the summary (episodes, onset detections, the
    learned runs' mean ratios with and without the episodes of an onset detection)."""
    by = {r["label"]: r for r in res if r["scenario"] == scenario}
    c = by["constant"]
    n = len(c["seeds"])
    any_onset = np.any([by[lab]["onset"] for lab in labels], axis=0)
    keep = ~any_onset
    lines = [
        f"### `{scenario}`: {n} episodes, {int(any_onset.sum())} with an onset detection under some policy",
        "",
        "| policy | onset detections | those episodes: seed (fault kind, the detection after the start, the detector's first lockout sample "
        f"within {LOCK_LOOK_S:g} s of the start) fault-window max [deg], the constant's | RMSE, fault-window max (x constant), every episode "
        "| the same without the episodes of any onset detection |",
        "|---|---|---|---|---|",
    ]
    for lab in labels:
        r = by[lab]
        hits = [
            f"{s} ({k}, +{fs:.0f} s, lockout {'none' if ls is None else f'+{ls:.0f} s'}) {f:.2f}, {cf:.2f}"
            for s, k, fs, ls, f, cf, o in zip(r["seeds"], r["kinds"], r["fire_s"], r["lock_s"], r["fw_max"], c["fw_max"], r["onset"])
            if o
        ]
        lines.append(f"| {lab} | {sum(r['onset'])}/{n} | {'; '.join(hits) or '-'} | {ratios(r, c, np.ones(n, bool))} | {ratios(r, c, keep) if keep.any() else '-'} |")
    summary = [str(n), str(int(any_onset.sum())), str(sum(c["onset"]))]
    for tag in ("", ", detector held"):
        runs = [by[f"learned s{s}{tag}"] for s in TRAIN_SEEDS if f"learned s{s}{tag}" in by]
        if len(runs) < 2:
            continue
        cells = []
        for mask in (np.ones(n, bool), keep):
            if not mask.any():
                cells.append("-")
                continue
            rm = np.mean([np.mean(np.asarray(r["rmse"])[mask]) for r in runs]) / np.mean(np.asarray(c["rmse"])[mask])
            fm = np.mean([np.mean(np.asarray(r["fw_max"])[mask]) for r in runs]) / np.mean(np.asarray(c["fw_max"])[mask])
            cells.append(f"{rm:.3f}, {fm:.3f}")
        lines.append(f"| learned{tag}, mean over training seeds (the IQM of 3) | - | - | {cells[0]} | {cells[1]} |")
        summary += cells
    return lines + [""], summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=os.path.join(REPO, "results", "onset_detections.md"))
    ap.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run (tests): 1 seed of seed sets A and C, the constant and one training seed, single-axis level 0.25 only; not the benchmark",
    )
    args = ap.parse_args()
    if args.workers < 1:
        fail(f"error: --workers {args.workers}: at least 1")
    if os.path.isdir(args.out):
        fail(f"error: --out {args.out}: a folder; give a file name")
    os.environ.setdefault("RAUKF_GYM_THREADS", "1")
    from raukf_gym.atomic import write_text_atomic
    from raukf_gym.validation import ConfigError

    policies = POLICIES
    seed_sets = SEED_SETS
    levels = SINGLE_AXIS_LEVELS
    if args.quick:
        policies = [p for p in POLICIES if p[1] in (None, TRAIN_SEEDS[0])]
        seed_sets = [(SEED_SETS[0][0], 1, SEED_SETS[0][2], False), (SEED_SETS[2][0], 1, SEED_SETS[2][2], True)]
        levels = SINGLE_AXIS_LEVELS[:1]
    try:
        if not os.path.isfile(CONSTANT):
            raise ConfigError(f"{CONSTANT}: no best constant there (run raukf-gym tune first)")
        for s in {p[1] for p in policies if p[1] is not None}:
            run = os.path.join(RUN_SET, f"{os.path.basename(RUN_SET)}__{s}")
            if not os.path.isfile(os.path.join(run, "config.yaml")):
                raise ConfigError(f"{run}: no training run there (no config.yaml)")
    except ConfigError as exc:
        fail(f"error: {exc}")
    labels = [p[0] for p in policies]
    t0 = time.perf_counter()
    sections, summary, iso_res, sa_sections = [], [], [], []
    with ProcessPoolExecutor(args.workers) as pool:
        for name, n, base, extra in seed_sets:
            scenarios = MAG_SCENARIOS[extra]
            jobs = list(itertools.product(scenarios, policies))
            try:
                res = [f.result() for f in [pool.submit(run_job, base, extra, sc, p, n) for sc, p in jobs]]
            except ConfigError as exc:
                fail(f"error: {exc}")
            sections += ["", f"## Seed set {name}", ""]
            for sc in scenarios:
                lines, cells = section(res, sc, labels)
                sections += lines
                summary.append(f"| {name.split(':')[0]} | `{sc}` | " + " | ".join(cells) + " |")
        sa_policies = [p for p in policies if not p[2]]  # the constant, the guard, the learned runs (detector entries their own)
        for level in levels:
            pols = sa_policies + ([("constant re-tuned", None, False)] if level == 0.25 else [])
            for name, n, base, extra in seed_sets:
                scenarios = [sc.name for sc in suite_for(base, extra).scenarios]
                jobs = list(itertools.product(scenarios, pols))
                res = [f.result() for f in [pool.submit(run_job, base, extra, sc, p, n, {"single_axis_level": level}) for sc, p in jobs]]
                sa_sections += [(level, name, single_axis_rows(res, level, scenarios, [p[0] for p in pols]))]
        iso_sets = [s for s in seed_sets if s[3]]
        iso = [pool.submit(isolation_job, base, sc, st, n) for st in ISOLATION for _, n, base, _ in iso_sets for sc in ("every_mag_fault", "trained_gyro_faults")]
        iso_res = [f.result() for f in iso]
    if iso_res:
        n_iso = iso_sets[0][1]
        sections += [
            "",
            "## The best constant with other isolation settings (seed sets C and D)",
            "",
            "The detector's bias-model test (`filter.process_fault.isolation_zp`, `isolation_margin`: a detection needs the "
            "attitude model to explain the window better than a constant magnetometer bias) applies only where the "
            "magnitude residual's window statistic exceeds `isolation_zp`; the onset detections above mostly come with no "
            "magnitude evidence. Here it applies at every detection. The gyro-fault columns: `trained_gyro_faults` "
            f"(steps and ramps up to 60 deg/h), a detection looked for up to {GYRO_LOOK_S:g} s after the start ({GYRO_LOOK_S:g} s "
            "when none). Information for the next pass: the shipped filter is unchanged.",
            "",
            *isolation_table(iso_res, n_iso),
        ]
    sections += [
        "",
        "## The constant and the learned runs in the filter with the single-axis isolation",
        "",
        "Every policy in the filter with `filter.process_fault.single_axis_level` set (a detection needs the window's "
        "statistic without each magnetometer axis above that x the threshold; `raukf_gym/filter/process_fault.py`), on every "
        "seed set and scenario; the learned runs keep the action mapping they were trained with in the shipped filter "
        "(a transfer: only their filter's detector differs). Ratios against the best constant in the same filter. "
        "`constant re-tuned`: `results/tuning_single_axis/best_constant.json`, tuned with level 0.25. The mean over training "
        "seeds is what issue 11's per-scenario target reads (worst two scenarios, RMSE and fault-window maximum).",
    ]
    for name in dict.fromkeys(n for _, n, _ in sa_sections):
        sections += ["", f"### Seed set {name}", "", "| level | policy | suite mean (x constant) | scenarios more than 5 % worse (RMSE, fault-window max) |"]
        sections += ["|---|---|---|---|"]
        sections += [row for _, n_, rows in sa_sections if n_ == name for row in rows]
    el = time.perf_counter() - t0
    head = [
        "# Process-fault detections at a magnetometer fault's onset (development seeds)",
        "",
        f"Made by `python benchmarks/onset_detections.py{' --quick' if args.quick else ''}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s "
        "(the script's docstring has the policies and seeds). An onset detection: the process-fault detector fired within "
        f"{ONSET_S:g} s of the magnetometer fault's start, taking it for a gyro-bias step. Ratios: the policy's mean over the "
        "episodes / the constant's, first the RMSE, then the fault-window maximum. The last column leaves out every episode in "
        "which any policy of the table had an onset detection. The learned runs are `results/runs/ars_rmse_wide_gyro`'s final "
        "models with `,fallback_nis=10,nis_jump=6.3`. Development seeds only, in no suite; information, deciding nothing.",
    ]
    n_learned = len({p[1] for p in policies if p[1] is not None})
    cols = ["learned", "learned, detector held"] if n_learned > 1 else []
    summary_head = [
        "",
        "## Summary",
        "",
        "The learned columns: the mean over training seeds (the IQM of 3 runs) of RMSE, fault-window maximum, x the constant, over every "
        "episode and without the episodes in which any policy had an onset detection.",
        "",
        "| " + " | ".join(["seed set", "scenario", "episodes", "with an onset detection (any policy)", "the constant's onset detections"]
                         + [f"{c}: {w}" for c in cols for w in ("every episode", "without those")]) + " |",
        "|" + "---|" * (5 + 2 * len(cols)),
    ]  # fmt: skip
    write_text_atomic(args.out, "\n".join(head + summary_head + summary + sections) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
