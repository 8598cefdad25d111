"""Reporting across training seeds: a learned policy trained on several seeds is one policy.

An evaluation campaign's rows (:mod:`raukf_gym.evaluation`) carry ``train_seed`` for the runs
of a multi-seed training (``raukf-gym train --seeds``; ``--policies model:DIR`` of its parent
directory). This module turns them into what the field reports (Agarwal et al., NeurIPS 2021,
estimators in :mod:`raukf_gym.aggregate`):

- per policy, the suite mean attitude RMSE of each training run, its interquartile mean (IQM) and
  mean over runs with stratified-bootstrap 95 % CIs (runs resampled; a deterministic baseline has
  one run and a zero-width CI);
- the same on the normalised score matrix (runs x scenarios, each scenario's mean RMSE over the
  paired seeds divided by the paper policy's), as rliable aggregates it;
- the probability of improvement of each learned policy over each baseline (per scenario, the
  share of (learned run, baseline run) pairs where the learned run has the lower scenario RMSE,
  averaged over scenarios) with its bootstrap CI;
- per scenario, the IQM over runs of the scenario's mean RMSE and fault-window maximum with CIs;
- the issue-11 targets; the per-scenario one names its worst scenario with a paired bootstrap CI
  over that scenario's episodes (:func:`bootstrap_ratios`), so a verdict within the episode noise
  reads as one.

The paired tables of :mod:`raukf_gym.evaluation` use :func:`collapse_runs`: a multi-run policy's
value on an episode is its mean over training runs, so pairs stay one per (scenario, seed).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from raukf_gym import aggregate

METRIC_COLUMNS = (
    "attitude_rmse_deg",
    "whole_rmse_deg",
    "fault_window_max_deg",
    "reconvergence_s",
    "nees_mean",
    "detection_delay_s",
    "false_alarm_rate",
    "final_error_deg",
)
#: issue 11: no scenario more than 5 % worse than the best constant (ratio of IQMs, RMSE and fault-window max)
SCENARIO_TOLERANCE = 1.05
BASELINE_ORDER = ("paper", "ukf", "best_constant", "process_fault", "q_only", "r_only", "oracle", "random")


def _run_key(r: dict):
    ts = r.get("train_seed", "")
    return None if ts == "" or ts is None else int(ts)


def collapse_runs(rows: Sequence[dict]) -> list[dict]:
    """One row per (scenario, policy, seed): a policy's several training runs averaged (metrics:
    mean over runs, NaN if any is NaN; ``lost`` / ``diverged``: how many runs; ``lost_resets``: the
    runs' sum; ``n_runs``)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["policy"], r["seed"]), []).append(r)
    out = []
    for g in groups.values():
        row = dict(g[0])
        row["n_runs"] = len(g)
        if len(g) > 1:
            for m in METRIC_COLUMNS:
                row[m] = float(np.mean([x[m] for x in g]))
            row["lost"] = int(sum(bool(x.get("lost")) for x in g))
            row["diverged"] = int(sum(bool(x.get("diverged")) for x in g))
            row["lost_resets"] = int(sum(int(x.get("lost_resets", 0) or 0) for x in g))
            row["train_seed"] = ""
        out.append(row)
    return out


def set_policies(rows: Sequence[dict]) -> dict[str, list[int]]:
    """Policies evaluated as several training runs: label -> training seeds."""
    out: dict[str, list[int]] = {}
    for r in rows:
        k = _run_key(r)
        if k is not None:
            seeds = out.setdefault(r["policy"], [])
            if k not in seeds:
                seeds.append(k)
    return out


def run_matrix(rows: Sequence[dict], policy: str, scenarios: Sequence[str], metric: str = "attitude_rmse_deg") -> np.ndarray:
    """``(n_runs, n_scenarios)``: each run's mean ``metric`` over the paired seeds of each scenario."""
    runs = list(dict.fromkeys(_run_key(r) for r in rows if r["policy"] == policy))
    m = np.full((len(runs), len(scenarios)), np.nan)
    for i, run in enumerate(runs):
        for j, sc in enumerate(scenarios):
            v = [r[metric] for r in rows if r["policy"] == policy and r["scenario"] == sc and _run_key(r) == run]
            if v:
                m[i, j] = float(np.mean(v))
    return m


def across_seeds(rows: Sequence[dict], reps: int = 2000, seed: int = 0) -> dict:
    """The across-training-seed summary of a campaign (see the module docstring); JSON-ready."""
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    sets = set_policies(rows)
    rmse = {p: run_matrix(rows, p, scenarios) for p in policies}
    fmax = {p: run_matrix(rows, p, scenarios, "fault_window_max_deg") for p in policies}
    fault_cols = [j for j in range(len(scenarios)) if all(np.isfinite(fmax[p][:, j]).all() for p in policies)]
    out: dict = {"scenarios": scenarios, "fault_scenarios": [scenarios[j] for j in fault_cols], "reps": reps, "policies": {}, "probability_of_improvement": []}
    norm_ref = rmse.get("paper")
    for p in policies:
        m = rmse[p]
        if not np.isfinite(m).all():
            continue  # a failed job left a hole: the paired tables show what ran
        suite = m.mean(axis=1, keepdims=True)  # every scenario has the same number of paired seeds
        e = {"n_runs": int(m.shape[0]), "train_seeds": sets.get(p, []), "suite_mean_rmse_per_run": [float(x) for x in suite[:, 0]]}
        for name, stat in (("iqm", aggregate.iqm), ("mean", aggregate.mean)):
            point, lo, hi = aggregate.stratified_bootstrap_ci(suite, stat, reps=reps, seed=seed)
            e[f"suite_rmse_{name}"], e[f"suite_rmse_{name}_ci"] = point, [lo, hi]
        if norm_ref is not None and np.isfinite(norm_ref).all():
            t = aggregate.aggregate_table({p: m / norm_ref.mean(axis=0, keepdims=True)}, reps=reps, seed=seed)[p]
            e["normalized"] = {k: t[k] for k in ("iqm", "iqm_ci", "mean", "mean_ci")}
        per = {}
        for j, sc in enumerate(scenarios):
            point, lo, hi = aggregate.stratified_bootstrap_ci(m[:, j : j + 1], aggregate.iqm, reps=reps, seed=seed)
            per[sc] = {"rmse_iqm": point, "rmse_iqm_ci": [lo, hi]}
            if j in fault_cols:
                point, lo, hi = aggregate.stratified_bootstrap_ci(fmax[p][:, j : j + 1], aggregate.iqm, reps=reps, seed=seed)
                per[sc].update(fault_max_iqm=point, fault_max_iqm_ci=[lo, hi])
        e["per_scenario"] = per
        out["policies"][p] = e
    for p in sets:
        if p not in out["policies"]:
            continue
        for b in policies:
            if b == p or b not in out["policies"]:
                continue
            point, lo, hi = aggregate.probability_of_improvement_ci(rmse[p], rmse[b], reps=reps, seed=seed)
            out["probability_of_improvement"].append({"policy": p, "baseline": b, "p": point, "ci": [lo, hi]})
    return out


def bootstrap_ratios(learned: np.ndarray, baseline: np.ndarray, size: int, reps: int, rng: np.random.Generator) -> np.ndarray:
    """Paired bootstrap of a ratio of means: ``reps`` draws of ``size`` episode indices (with
    replacement, the same for both policies), each giving mean(learned) / mean(baseline) over
    the drawn episodes. ``learned``, ``baseline``: shape (episodes,) or (episodes, k) for k
    metrics at once; returns (reps,) or (reps, k)."""
    idx = rng.integers(0, len(baseline), (reps, size))
    return learned[idx].mean(axis=1) / baseline[idx].mean(axis=1)


def _episode_ci(flat: Sequence[dict], learned: str, baseline: str, scenario: str, metric: str, reps: int = 2000) -> tuple[int, float, float]:
    """(episodes, 2.5 %, 97.5 %) of the paired bootstrap of learned / baseline on one scenario."""
    by = {(r["policy"], r["seed"]): float(r[metric]) for r in flat if r["scenario"] == scenario and r["policy"] in (learned, baseline)}
    seeds = sorted(s for p, s in by if p == baseline and (learned, s) in by)
    a = np.array([by[(learned, s)] for s in seeds])
    b = np.array([by[(baseline, s)] for s in seeds])
    lo, hi = np.percentile(bootstrap_ratios(a, b, len(seeds), reps, np.random.default_rng(0)), [2.5, 97.5])
    return len(seeds), float(lo), float(hi)


def static_baselines(labels) -> list[str]:
    """The static settings of a campaign that issue 11's targets compare a learned policy with:
    ``best_constant`` and every ``constant:...`` (a second best constant, e.g. one re-tuned in the
    suite's filter), in campaign order."""
    return [p for p in labels if p == "best_constant" or p.startswith("constant:")]


def targets(rows: Sequence[dict], acr: dict, learned: str) -> list[dict]:
    """Issue 11's targets for ``learned`` (IQM over its training runs; paired tests on the
    run-averaged episodes of :func:`collapse_runs`): against the paper settings, and against each
    static setting of :func:`static_baselines`, so that a campaign with two best constants holds
    the learned policy to both."""
    from raukf_gym.evaluation import overall

    pol = acr["policies"]
    if learned not in pol:
        return []
    flat = collapse_runs(rows)
    L = pol[learned]
    out = []
    statics = static_baselines(pol)
    for base, bound in (("paper", 0.6), *((b, 0.85) for b in statics)):
        if base not in pol:
            continue
        ratio = L["suite_rmse_iqm"] / pol[base]["suite_rmse_iqm"]
        o = overall(flat, learned, base)
        out.append(
            {
                "target": f"suite mean RMSE, IQM over training runs, <= {bound} x {base} (paired p < 0.01)",
                # the signed ranks must point the same way as the mean: a two-sided p under a lower mean
                # can come from a policy that is worse on most episodes and better on a few
                "passed": bool(ratio <= bound and o["p"] < 0.01 and o["diff"] < 0 and o["w_lower"] > o["w_higher"]),
                "measured": f"{L['suite_rmse_iqm']:.4g} vs {pol[base]['suite_rmse_iqm']:.4g} deg: ratio {ratio:.3f} "
                f"(CI of the IQM {L['suite_rmse_iqm_ci'][0]:.4g}-{L['suite_rmse_iqm_ci'][1]:.4g}), Wilcoxon p = {o['p']:.2g} over {o['n']} paired episodes "
                f"(signed ranks {'for' if o['w_lower'] > o['w_higher'] else 'against'} it: {o['w_lower']:.0f} lower, {o['w_higher']:.0f} higher), "
                f"{L['n_runs']} training runs",
            }
        )
    for base in statics:
        worst = []
        for sc, e in L["per_scenario"].items():
            b = pol[base]["per_scenario"][sc]
            worst.append((e["rmse_iqm"] / b["rmse_iqm"], sc, "RMSE"))
            if "fault_max_iqm" in e:
                worst.append((e["fault_max_iqm"] / b["fault_max_iqm"], sc, "fault-window max"))
        r, sc, m = max(worst)
        n, lo, hi = _episode_ci(flat, learned, base, sc, "attitude_rmse_deg" if m == "RMSE" else "fault_window_max_deg")
        over = sorted({s for x, s, _ in worst if x > SCENARIO_TOLERANCE})
        out.append(
            {
                "target": f"no scenario more than 5 % worse than {base} (IQM; RMSE and fault-window max)",
                "passed": bool(r <= SCENARIO_TOLERANCE),
                "measured": f"worst: {sc} {m} ratio {r:.3f} (ratio of its episode means, paired bootstrap 95 % CI over {n} episodes: {lo:.3f}-{hi:.3f}); "
                f"{len(over)} of {len(L['per_scenario'])} scenarios above {SCENARIO_TOLERANCE}",
            }
        )
    if "paper" in pol:
        worst = [(e["fault_max_iqm"] / pol["paper"]["per_scenario"][sc]["fault_max_iqm"], sc) for sc, e in L["per_scenario"].items() if "fault_max_iqm" in e]
        if worst:
            r, sc = max(worst)
            out.append(
                {"target": "never worse than paper on the fault-window maximum (IQM per scenario)", "passed": bool(r <= 1.0), "measured": f"worst: {sc} ratio {r:.3f}"}
            )
    return out


def _ci(v: float, ci: Sequence[float], d: int = 4) -> str:
    if ci[0] == ci[1] == v:
        return f"{v:.{d}g}"
    return f"{v:.{d}g} [{ci[0]:.{d}g}, {ci[1]:.{d}g}]"


def markdown(acr: dict) -> str:
    """The across-seeds sections of ``summary.md``."""
    pol = acr["policies"]
    if not pol:
        return ""
    names = list(pol)
    lines = [
        "## Across training seeds",
        "",
        f"Per policy: the suite mean attitude RMSE of each training run (mean over every scenario and paired seed), its interquartile "
        f"mean (IQM) and mean over runs with 95 % stratified-bootstrap CIs ({acr['reps']} resamples of the runs; a baseline is one "
        "deterministic run, so its CI has zero width). Normalised score: each run's scenario mean RMSE / the paper policy's, "
        "aggregated over runs x scenarios as rliable does (1 = paper; lower is better). Its IQM drops the int(N / 4) lowest and "
        "highest of the N = runs x scenarios entries, so it compares policies with the same number of runs only: a one-run "
        "baseline and a three-run policy that copies it run for run get different normalised IQMs.",
        "",
        "| policy | runs | suite RMSE per run [deg] | IQM [deg] | mean [deg] | normalised IQM | normalised mean |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in names:
        e = pol[p]
        nz = e.get("normalized")
        lines.append(
            f"| {p} | {e['n_runs']} | {', '.join(f'{x:.4g}' for x in e['suite_mean_rmse_per_run'])} | {_ci(e['suite_rmse_iqm'], e['suite_rmse_iqm_ci'])} | "
            f"{_ci(e['suite_rmse_mean'], e['suite_rmse_mean_ci'])} | "
            f"{_ci(nz['iqm'], nz['iqm_ci'], 3) if nz else '-'} | {_ci(nz['mean'], nz['mean_ci'], 3) if nz else '-'} |"
        )
    if acr["probability_of_improvement"]:
        lines += [
            "",
            "## Probability of improvement",
            "",
            "P(learned run has the lower scenario mean RMSE than the baseline), averaged over scenarios, with its 95 % bootstrap CI "
            "(`fig_probability_of_improvement.png`). 0.5: no better, no worse.",
            "",
            "| learned | baseline | P(improvement) | 95 % CI |",
            "|---|---|---|---|",
        ]
        for x in acr["probability_of_improvement"]:
            lines.append(f"| {x['policy']} | {x['baseline']} | {x['p']:.3f} | {x['ci'][0]:.3f}-{x['ci'][1]:.3f} |")
    order = [b for b in BASELINE_ORDER if b in pol and b != "oracle"] + [p for p in names if p not in BASELINE_ORDER] + (["oracle"] if "oracle" in pol else [])
    for key, label in (
        ("rmse", "Attitude RMSE [deg] per scenario: IQM over training runs [95 % CI]"),
        ("fault_max", "Fault-window maximum [deg] per scenario: IQM over training runs [95 % CI]"),
    ):
        scs = acr["scenarios"] if key == "rmse" else acr["fault_scenarios"]
        if not scs:
            continue
        lines += ["", f"## {label}", "", "| scenario | " + " | ".join(order) + " |", "|---|" + "---|" * len(order)]
        for sc in scs:
            cells = [_ci(pol[p]["per_scenario"][sc][f"{key}_iqm"], pol[p]["per_scenario"][sc][f"{key}_iqm_ci"]) for p in order]
            lines.append(f"| {sc} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def poi_figure(acr: dict, path: str) -> str | None:
    """``fig_probability_of_improvement.png``: one bar per (learned, baseline) pair, or None."""
    pairs = [(x["policy"], x["baseline"], x["p"], x["ci"][0], x["ci"][1]) for x in acr["probability_of_improvement"]]
    if not pairs:
        return None
    return aggregate.plot_probability_of_improvement(pairs, path)
