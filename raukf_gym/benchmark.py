"""The paper benchmark: every variant on the nominal and fault scenarios, paired seeds.

For each scenario the truth is generated once per seed and every variant reads the same
trajectory rows (same noise, same faults). The Monte-Carlo seeds give the summary statistics;
the display seed gives the figures (paper Figs. 2-5). Results go to ``benchmark.out_dir``:
``summary.md``, ``summary.csv``, ``summary.json``, ``per_seed.csv``, ``claims.json`` and the
figures, each file written atomically.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import time
from dataclasses import dataclass, field

import numpy as np

from raukf_gym.atomic import write_csv_atomic, write_json_atomic, write_text_atomic
from raukf_gym.config import BenchScenario, ExperimentConfig, dump_config
from raukf_gym.filter import kernel as K
from raukf_gym.filter.batch import VARIANT_LABELS, BatchFilter
from raukf_gym.metrics import MetricWindows, episode_metrics, nees_band_fraction
from raukf_gym.progress import Progress
from raukf_gym.sim.scenario import ScenarioConfig
from raukf_gym.sim.trajectory import TRUTH_BYTES_PER_SAMPLE, Trajectory, check_fits_in_memory, generate_batch

#: record columns kept for the figures of the display seed
DISPLAY_COLUMNS = {
    "err_deg": K.REC_ERR,
    "roll_deg": K.REC_RPY,
    "pitch_deg": K.REC_RPY + 1,
    "yaw_deg": K.REC_RPY + 2,
    "mag_bias_err_x_nT": K.REC_MB_ERR,
    "mag_bias_err_y_nT": K.REC_MB_ERR + 1,
    "mag_bias_err_z_nT": K.REC_MB_ERR + 2,
    "q_q_x": K.REC_QDIAG,
    "q_q_y": K.REC_QDIAG + 1,
    "q_q_z": K.REC_QDIAG + 2,
    "nis": K.REC_NIS,
    "fault": K.REC_FAULT,
}


@dataclass
class ScenarioResult:
    name: str
    scenario: ScenarioConfig
    t_s: np.ndarray
    per_seed: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # variant -> metric -> (S,)
    display: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # variant -> column -> (N,)
    nees_band: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    fault_windows: list[tuple[float, float]] = field(default_factory=list)
    bench: BenchScenario | None = None
    windows: MetricWindows | None = None


@dataclass
class BenchmarkResult:
    cfg: ExperimentConfig
    seeds: list[int]
    display_seed: int
    scenarios: dict[str, ScenarioResult]
    timings_s: dict[str, float]
    claims: list[dict]
    command: str


def scenario_for(cfg: ExperimentConfig, name: str, seed: int | None = None) -> ScenarioConfig:
    """The scenario ``name`` of the benchmark (for ``seed``, where its faults' axis depends on it)."""
    bs = cfg.benchmark.scenarios[name]
    sc = cfg.scenario
    if bs.mag_sigma_nT is not None:
        sc = dataclasses.replace(sc, magnetometer=dataclasses.replace(sc.magnetometer, sigma_nT=bs.mag_sigma_nT))
    faults = bs.faults
    if bs.fault_axis_per_seed and seed is not None:
        faults = tuple(dataclasses.replace(f, axis="xyz"[seed % 3]) for f in faults)
    return dataclasses.replace(sc, faults=faults)


def run_filters(cfg: ExperimentConfig, sc: ScenarioConfig, traj: Trajectory, variant: str, record: bool = True):
    """One variant on every trajectory row; returns (BatchFilter, RunOutput)."""
    bf = BatchFilter(traj.n_traj, cfg.filter, sc.dt_s)
    bf.reset(slice(None), traj.q_BI_est0, variant, traj_idx=np.arange(traj.n_traj), scenario=sc)
    out = bf.run(traj, sc.n_steps, record=record)
    return bf, out


def summarize(values: np.ndarray) -> dict[str, float]:
    """Statistics over seeds. ``mean`` is over every seed (NaN when a seed's value is undefined,
    inf when one is "never"); ``mean_finite`` and the rest are over the finite values, with the
    counts that say how many were left out."""
    v = np.asarray(values, dtype=float)
    finite = v[np.isfinite(v)]
    out = {"n": int(v.size), "n_finite": int(finite.size), "n_nan": int(np.sum(np.isnan(v))), "mean": float(np.mean(v)) if v.size else float("nan")}
    if finite.size:
        out.update(
            mean_finite=float(finite.mean()),
            std=float(finite.std(ddof=1)) if finite.size > 1 else 0.0,
            min=float(finite.min()),
            max=float(finite.max()),
            median=float(np.median(finite)),
        )
    else:
        out.update(mean_finite=float("nan"), std=float("nan"), min=float("nan"), max=float("nan"), median=float("nan"))
    out["n_inf"] = int(np.sum(np.isinf(v)))
    return out


def run_benchmark(cfg: ExperimentConfig, progress: bool = True, command: str = "") -> BenchmarkResult:
    """Run the whole campaign of ``cfg.benchmark`` (no files written; see :func:`write_results`)."""
    from raukf_gym.config import check_metric_windows

    check_metric_windows(cfg)
    b = cfg.benchmark
    mc_seeds = [b.base_seed + i for i in range(b.seeds)]
    all_seeds = [b.display_seed] + [s for s in mc_seeds if s != b.display_seed]
    mc_rows = np.array([all_seeds.index(s) for s in mc_seeds])
    timings: dict[str, float] = {}
    results: dict[str, ScenarioResult] = {}
    sc_len = cfg.scenario.n_steps + 1
    check_fits_in_memory(len(all_seeds) * sc_len * (TRUTH_BYTES_PER_SAMPLE + K.N_REC * 8), f"the benchmark's {len(all_seeds)} seeds of {cfg.scenario.duration_s:g} s")
    total = len(b.scenarios) * (1 + len(b.variants))
    bar = Progress(total, "benchmark", "job", enabled=progress)
    for name, bs in b.scenarios.items():
        sc = scenario_for(cfg, name)
        windows = bs.metrics or b.metrics
        t0 = time.perf_counter()
        traj = generate_batch([scenario_for(cfg, name, s) for s in all_seeds], all_seeds)
        timings[f"truth_{name}"] = time.perf_counter() - t0
        bar.update(1, f"{name}: truth of {len(all_seeds)} seeds")
        t_rec = traj.t_s[0, 1:]
        fw = [(f.t_start_s, f.t_start_s + f.duration_s) for f in sc.faults]
        res = ScenarioResult(name=name, scenario=sc, t_s=t_rec, fault_windows=fw, bench=bs, windows=windows)
        ss = (t_rec >= windows.steady_state_s[0]) & (t_rec < windows.steady_state_s[1])
        for v in b.variants:
            t0 = time.perf_counter()
            bf, out = run_filters(cfg, sc, traj, v)
            timings[f"filter_{name}_{v}"] = time.perf_counter() - t0
            rec = out.rec
            m = episode_metrics(rec[mc_rows], t_rec, windows, fw, bf.counters[mc_rows], bf.diverged[mc_rows], pf_start_s=cfg.filter.process_fault.start_s)
            res.per_seed[v] = m
            res.display[v] = {k: rec[0, :, c].copy() for k, c in DISPLAY_COLUMNS.items()}
            res.nees_band[v] = nees_band_fraction(rec[mc_rows][:, :, K.REC_NEES], ss)
            del rec, out
            lost = int(m["lost"].sum())
            bar.update(1, f"{name} / {v}: RMSE {np.mean(m['ss_rmse_deg']):.4g} deg" + (f", {lost} lost" if lost else ""))
        results[name] = res
    bar.close()
    result = BenchmarkResult(
        cfg=cfg, seeds=mc_seeds, display_seed=b.display_seed, scenarios=results, timings_s=timings, claims=[], command=command
    )
    result.claims = evaluate_claims(result)
    return result


def _mean(res: BenchmarkResult, scen: str, variant: str, metric: str) -> float:
    s = res.scenarios.get(scen)
    if s is None or variant not in s.per_seed:
        return float("nan")
    v = np.asarray(s.per_seed[variant][metric], dtype=float)
    return float(np.mean(v))  # inf (never) stays inf


FAULT_CLAIMS = (
    ("fault_max", "fault: UKF fault-window maximum error >= 3 x RAUKF's"),
    ("ukf_reconvergence", "fault: the UKF needs >= 300 s after the fault to get back under 0.1 deg"),
    ("raukf_fault_max", "fault: RAUKF fault-window maximum < max(0.1 deg, 2 x its own steady-state RMSE)"),
    ("fault_mag_bias_x", "fault: the UKF's x magnetometer-bias estimate absorbs the fault, the RAUKF's stays good (Fig. 5)"),
)


def evaluate_claims(res: BenchmarkResult) -> list[dict]:
    """The paper's claims (spec section 6, issue thresholds), each with its measured numbers."""
    claims: list[dict] = []

    def add(cid: str, text: str, passed: bool | None, measured: str) -> None:
        claims.append({"id": cid, "claim": text, "passed": passed, "measured": measured})

    u_ss = _mean(res, "nominal", "ukf", "ss_rmse_deg")
    r_ss = _mean(res, "nominal", "raukf", "ss_rmse_deg")
    add(
        "nominal_rmse",
        "nominal: RAUKF steady-state attitude RMSE <= 0.5 x UKF's",
        bool(r_ss <= 0.5 * u_ss) if np.isfinite(u_ss + r_ss) else None,
        f"RAUKF {r_ss:.4f} deg, UKF {u_ss:.4f} deg, ratio {r_ss / u_ss:.3f}",
    )
    s = res.scenarios.get("nominal")
    if s is not None and "raukf" in s.per_seed:
        q0 = res.cfg.filter.initial_q.q_q_rad2
        qa = np.array([np.mean(s.per_seed["raukf"][f"converged_q_q_{a}"]) for a in "xyz"])
        ratio = q0 / qa
        add(
            "q_adapted",
            "nominal: adapted attitude block of Q (median over the last 10000 s) differs from the initial one by > 100x",
            bool(np.all((ratio > 100) | (ratio < 0.01))) if np.all(np.isfinite(ratio)) else None,
            f"initial {q0:.3g} rad^2, adapted {', '.join(f'{x:.3g}' for x in qa)} rad^2 (x, y, z), factor {', '.join(f'{x:.3g}' for x in ratio)}",
        )
    u_mb = _mean(res, "nominal", "ukf", "mag_bias_rms_z_nT")
    r_mb = _mean(res, "nominal", "raukf", "mag_bias_rms_z_nT")
    add(
        "nominal_mag_bias_z",
        "nominal: RAUKF z magnetometer-bias error below the UKF's (Fig. 3)",
        bool(r_mb < u_mb) if np.isfinite(u_mb + r_mb) else None,
        f"RMS RAUKF {r_mb:.2f} nT, UKF {u_mb:.2f} nT",
    )
    s = res.scenarios.get("fault")
    if s is None or not s.fault_windows:
        why = "no 'fault' scenario" if s is None else "the 'fault' scenario has no faults"
        for cid, text in FAULT_CLAIMS:
            add(cid, text, None, f"not evaluated: {why}")
        return claims
    u_fw = _mean(res, "fault", "ukf", "fault_window_max_deg")
    r_fw = _mean(res, "fault", "raukf", "fault_window_max_deg")
    add(
        "fault_max",
        "fault: UKF fault-window maximum error >= 3 x RAUKF's",
        bool(u_fw >= 3 * r_fw) if np.isfinite(u_fw + r_fw) else None,
        f"UKF {u_fw:.3f} deg, RAUKF {r_fw:.4f} deg, ratio {u_fw / r_fw:.1f}",
    )
    if "ukf" in s.per_seed:
        rc = np.asarray(s.per_seed["ukf"]["reconvergence_s"], dtype=float)
        never = int(np.sum(np.isinf(rc)))
        finite = rc[np.isfinite(rc)]
        after = s.t_s[-1] - max(e for _, e in s.fault_windows)
        add(
            "ukf_reconvergence",
            "fault: the UKF needs >= 300 s after the fault to get back under 0.1 deg",
            bool(np.all(rc >= 300)),
            f"never within {after:.0f} s on {never}/{rc.size} seeds"
            + (f"; others {finite.min():.0f}-{finite.max():.0f} s" if finite.size else ""),
        )
    r_ss_f = _mean(res, "fault", "raukf", "ss_rmse_deg")
    lim = max(0.1, 2 * r_ss_f)
    add(
        "raukf_fault_max",
        "fault: RAUKF fault-window maximum < max(0.1 deg, 2 x its own steady-state RMSE)",
        bool(r_fw < lim) if np.isfinite(r_fw + lim) else None,
        f"RAUKF max {r_fw:.4f} deg, limit {lim:.4f} deg (steady-state RMSE {r_ss_f:.4f} deg)",
    )
    u_x = _mean(res, "fault", "ukf", "mag_bias_fault_window_max_x_nT")
    r_x = _mean(res, "fault", "raukf", "mag_bias_fault_window_max_x_nT")
    add(
        "fault_mag_bias_x",
        "fault: the UKF's x magnetometer-bias estimate absorbs the fault, the RAUKF's stays good (Fig. 5)",
        bool(u_x > 10 * r_x) if np.isfinite(u_x + r_x) else None,
        f"max |x bias error| in 30000-31500 s: UKF {u_x:.0f} nT, RAUKF {r_x:.1f} nT",
    )
    return claims


# ---------------------------------------------------------------------------------------------
# output
# ---------------------------------------------------------------------------------------------

SUMMARY_METRICS = [
    ("ss_rmse_deg", "steady-state RMSE [deg]", "{:.4f}"),
    ("fault_window_max_deg", "fault-window max [deg]", "{:.3f}"),
    ("reconvergence_s", "reconvergence [s]", "{:.0f}"),
    ("mag_bias_rms_x_nT", "mag bias RMS x [nT]", "{:.1f}"),
    ("mag_bias_rms_z_nT", "mag bias RMS z [nT]", "{:.1f}"),
    ("mag_bias_fault_window_max_x_nT", "max x mag bias err, fault window [nT]", "{:.0f}"),
    ("gyro_bias_rms_x_deg_h", "gyro bias RMS x [deg/h]", "{:.3f}"),
    ("nees_mean", "attitude NEES (mean, 3 dof)", "{:.2f}"),
    ("nis_mean", "NIS (mean, 3 dof)", "{:.2f}"),
    ("detection_delay_s", "detection delay [s]", "{:.1f}"),
    ("detection_rate", "fault samples flagged", "{:.3f}"),
    ("false_alarm_rate", "false-alarm rate", "{:.4f}"),
    ("converged_q_q_x", "converged Q_q x [rad^2]", "{:.3g}"),
    ("converged_q_gb_x", "converged Q_gb x [(rad/s)^2]", "{:.3g}"),
    ("converged_q_mb_x", "converged Q_mb x [nT^2]", "{:.3g}"),
    ("q_floor_share", "share of Q diagonal updates floored", "{:.3f}"),
    ("q_cross_bound_share", "share of Q cross terms clipped", "{:.3f}"),
    ("diverged", "diverged (share of seeds)", "{:.2f}"),
    ("lost", "lost: diverged or final error > 10 deg (share of seeds)", "{:.2f}"),
]


def _fmt_cell(values: np.ndarray, fmt: str) -> str:
    v = np.asarray(values, dtype=float)
    if v.size and np.all(np.isnan(v)):
        return "-"
    n_nan = int(np.sum(np.isnan(v)))
    if n_nan:
        # undefined for a diverged run: a mean over the others would let the lost run improve it
        return f"- ({n_nan}/{v.size} diverged)"
    n_inf = int(np.sum(np.isinf(v)))
    finite = v[np.isfinite(v)]
    if n_inf == v.size:
        return "never"
    mean = finite.mean()
    cell = fmt.format(mean)
    if finite.size > 1:
        sd = finite.std(ddof=1)
        cell += " ± " + ("0" if sd <= 1e-9 * abs(mean) else fmt.format(sd))
    if n_inf:
        cell += f" (never: {n_inf}/{v.size})"
    return cell


def summary_rows(res: BenchmarkResult) -> list[dict]:
    rows = []
    for scen, s in res.scenarios.items():
        for v, m in s.per_seed.items():
            for metric, vals in m.items():
                row = {"scenario": scen, "variant": v, "metric": metric}
                row.update(summarize(vals))
                rows.append(row)
    return rows


def summary_markdown(res: BenchmarkResult) -> str:
    b = res.cfg.benchmark
    lines = [
        "# Paper benchmark: UKF, AUKF, RUKF, RAUKF, the oracle UKF and the RAUKF with the process-fault response",
        "",
        f"Made by `{res.command or 'raukf-gym benchmark'}` on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"Python {platform.python_version()}, {platform.machine()}.",
        f"Monte-Carlo seeds {res.seeds[0]}..{res.seeds[-1]} ({len(res.seeds)}, paired: every variant sees the same "
        f"noise and faults); figures from seed {res.display_seed}. Values: mean ± standard deviation over seeds.",
        f"Windows: steady state {b.metrics.steady_state_s[0]:.0f}-{b.metrics.steady_state_s[1]:.0f} s, "
        f"fault window {b.metrics.fault_window_s[0]:.0f}-{b.metrics.fault_window_s[1]:.0f} s, reconvergence under "
        f"{b.metrics.reconvergence_deg} deg held {b.metrics.reconvergence_hold_s:.0f} s, converged Q = median over the last "
        f"{b.metrics.q_median_last_s:.0f} s. 'never' = not within the run.",
        "",
        "## Claims (spec section 6)",
        "",
        "| claim | result | measured |",
        "|---|---|---|",
    ]
    for c in res.claims:
        mark = {True: "PASS", False: "FAIL", None: "n/a"}[c["passed"]]
        lines.append(f"| {c['claim']} | {mark} | {c['measured']} |")
    lines += robustness_markdown(res)
    for scen, s in res.scenarios.items():
        if s.bench is not None and s.bench.group != "paper":
            continue
        lines += ["", f"## Scenario `{scen}`", ""]
        if s.scenario.faults:
            for f in s.scenario.faults:
                lines.append(
                    f"Fault: {f.kind} on {f.axis}, size {f.size:g}, {f.t_start_s:.0f}-{f.t_start_s + f.duration_s:.0f} s."
                )
        else:
            lines.append("No faults.")
        lines.append("")
        variants = list(s.per_seed)
        lines.append("| metric | " + " | ".join(VARIANT_LABELS[v] for v in variants) + " |")
        lines.append("|---|" + "---|" * len(variants))
        for key, label, fmt in SUMMARY_METRICS:
            if key in ("reconvergence_s", "detection_delay_s", "detection_rate") and not s.scenario.faults:
                continue
            cells = [_fmt_cell(s.per_seed[v][key], fmt) for v in variants]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        band = " | ".join(f"{s.nees_band[v][0]:.2f}" for v in variants)
        lo, hi = next(iter(s.nees_band.values()))[1:]
        lines.append(f"| steady-state steps with the seed-averaged NEES in [{lo:.2f}, {hi:.2f}] | {band} |")
    lines += ["", "## Timing", ""]
    for k, v in res.timings_s.items():
        lines.append(f"- {k}: {v:.2f} s")
    lines += ["", "## Configuration", "", "```yaml", dump_config(res.cfg).rstrip(), "```", ""]
    return "\n".join(lines)


def _per_seed_axes(res: BenchmarkResult, s: ScenarioResult) -> np.ndarray:
    return np.array(["xyz"[seed % 3] if (s.bench is not None and s.bench.fault_axis_per_seed) else "-" for seed in res.seeds])


def pf_targets(res: BenchmarkResult) -> list[dict]:
    """The process-fault variant's targets (issue 9), each with its measured numbers."""
    out: list[dict] = []
    sc = res.scenarios

    def add(target: str, passed: bool | None, measured: str) -> None:
        out.append({"target": target, "passed": passed, "measured": measured})

    def vals(name: str, v: str, metric: str) -> np.ndarray:
        return np.asarray(sc[name].per_seed[v][metric], float) if name in sc and v in sc[name].per_seed else np.array([])

    if not all(v in res.cfg.benchmark.variants for v in ("raukf", "raukf_pf")):
        return out
    big = [n for n in sc if n.startswith("gyro_step_") and float(n.split("_")[-1]) >= 20]
    if big:
        a = np.concatenate([vals(n, "raukf_pf", "ss_rmse_deg") for n in big])
        b = np.concatenate([vals(n, "raukf", "ss_rmse_deg") for n in big])
        r = a.mean() / b.mean()
        measured = f"{a.mean():.4f} vs {b.mean():.4f} deg, ratio {r:.3f} ({', '.join(big)})"
        add("gyro-bias steps >= 20 deg/h: mean RMSE <= 0.6 x the paper RAUKF's", bool(r <= 0.6), measured)
        d = np.concatenate([vals(n, "raukf_pf", "pf_detection_delay_s") for n in big])
        med = float(np.median(np.where(np.isnan(d), np.inf, d)))
        add(
            "detector median delay <= 100 s on steps >= 20 deg/h (undetected count as never)",
            bool(med <= 100),
            f"median {med:.0f} s over {d.size} runs, {int(np.isnan(d).sum())} undetected",
        )
    for name, metric, label in (
        ("nominal", "ss_rmse_deg", "nominal RMSE"),
        ("fault", "ss_rmse_deg", "paper fault RMSE"),
        ("fault", "fault_window_max_deg", "paper fault, fault-window max"),
    ):
        a, b = vals(name, "raukf_pf", metric), vals(name, "raukf", metric)
        if a.size:
            r = a.mean() / b.mean()
            add(f"{label} not worse than the paper RAUKF's by more than 5 %", bool(r <= 1.05), f"{a.mean():.4f} vs {b.mean():.4f} deg, ratio {r:.4f}")
    healthy = [n for n in sc if n == "nominal" or n.startswith("gyro_step_")]
    n_false = sum(vals(n, "raukf_pf", "pf_false_detections").sum() for n in healthy)
    t_healthy = sum(vals(n, "raukf_pf", "pf_healthy_s").sum() for n in healthy)
    if t_healthy > 0:
        per50 = n_false / t_healthy * 50 * 20000.0
        add(
            "<= 1 false detection per 50 healthy 20000-s episodes (nominal noise; R-mismatch runs in the table above)",
            bool(per50 <= 1.0),
            f"{n_false:.0f} in {t_healthy:,.0f} s of healthy data after {res.cfg.filter.process_fault.start_s:g} s "
            f"({', '.join(healthy)}, before the steps): {per50:.2f} per 50 episodes",
        )
    return out


def robustness_markdown(res: BenchmarkResult) -> list[str]:
    """The robustness tables: every variant under gyro-bias steps, R mismatch and a scale fault;
    the process-fault detector next to the chi-square test; the process-fault variant's targets."""
    rob = {n: s for n, s in res.scenarios.items() if s.bench is not None and s.bench.group == "robustness"}
    if not rob:
        return []
    variants = list(next(iter(rob.values())).per_seed)
    lines = ["", "## Robustness: gyro-bias steps, R mismatch, a scale fault", ""]
    lines.append(
        "Every variant on the same paired seeds. Cells: mean attitude RMSE [deg] over the scenario's window; in brackets the seeds lost "
        "(diverged or final error > 10 deg; lost runs count in the mean). The filter's R is always built for "
        f"{res.cfg.filter.measurement_sigma_nT:g} nT."
    )
    lines += ["", "| scenario | window [s] | " + " | ".join(VARIANT_LABELS[v] for v in variants) + " |", "|---|---|" + "---|" * len(variants)]
    rows = (["nominal"] if "nominal" in res.scenarios else []) + list(rob)
    for n in rows:
        s = res.scenarios[n]
        w = (s.windows or res.cfg.benchmark.metrics).steady_state_s
        cells = []
        for v in variants:
            m = s.per_seed[v]
            lost = int(np.sum(m["lost"]))
            cells.append(f"{np.mean(m['ss_rmse_deg']):.4g}" + (f" ({lost}/{len(m['lost'])} lost)" if lost else ""))
        label = s.bench.label if s.bench.label else ("the paper scenario, healthy" if n == "nominal" else n)
        lines.append(f"| `{n}`: {label} | {w[0]:.0f}-{w[1]:.0f} | " + " | ".join(cells) + " |")
    steps = [n for n in rob if n.startswith("gyro_step_")]
    if steps and "raukf_pf" in variants and "raukf" in variants:
        lines += ["", "Gyro-bias steps by axis (the step's axis cycles x, y, z over the seeds): mean RMSE [deg], RAUKF -> RAUKF + process-fault response (ratio).", ""]
        lines += ["| step | x | y | z |", "|---|---|---|---|"]
        for n in steps:
            s = res.scenarios[n]
            ax = _per_seed_axes(res, s)
            cells = []
            for a in "xyz":
                k = ax == a
                r0, r1 = np.mean(s.per_seed["raukf"]["ss_rmse_deg"][k]), np.mean(s.per_seed["raukf_pf"]["ss_rmse_deg"][k])
                cells.append(f"{r0:.3g} -> {r1:.3g} ({r1 / r0:.2f})")
            lines.append(f"| {n.split('_')[-1]} deg/h | " + " | ".join(cells) + " |")
        lines += [
            "",
            "### The process-fault detector and the chi-square test",
            "",
            "Delays from the step to the first detection (process-fault detector of the RAUKF + response; chi-square test of the RAUKF: "
            "first flagged sample). Undetected runs count as never in the median. False detections: detections on healthy data after the "
            f"detector's start ({res.cfg.filter.process_fault.start_s:g} s), per 20000 s; for the chi-square test, flagged samples per 20000 s "
            "(a per-sample test at alpha = 0.01 flags about 200).",
            "",
            "| step | detected | median delay [s] | 90th percentile [s] | chi-square: detected | chi-square: median delay [s] |",
            "|---|---|---|---|---|---|",
        ]
        for n in steps:
            d = np.asarray(res.scenarios[n].per_seed["raukf_pf"]["pf_detection_delay_s"], float)
            c = np.asarray(res.scenarios[n].per_seed["raukf"]["detection_delay_s"], float)
            dd, cc = np.where(np.isnan(d), np.inf, d), np.where(np.isnan(c), np.inf, c)
            fmt = lambda x: "never" if not np.isfinite(x) else f"{x:.0f}"  # noqa: E731
            lines.append(
                f"| {n.split('_')[-1]} deg/h | {int(np.isfinite(dd).sum())}/{dd.size} | {fmt(np.median(dd))} | {fmt(np.quantile(dd, 0.9))} "
                f"| {int(np.isfinite(cc).sum())}/{cc.size} | {fmt(np.median(cc))} |"
            )
        meas = [n for n in rob if n.startswith("mag_")]
        if meas:
            lines += ["", "| measurement fault | process-fault detections while it lasts | RAUKF -> RAUKF + response, mean RMSE [deg] |", "|---|---|---|"]
            for n in meas:
                m = res.scenarios[n].per_seed
                d = np.asarray(m["raukf_pf"]["pf_detection_delay_s"], float)
                r0, r1 = np.mean(m["raukf"]["ss_rmse_deg"]), np.mean(m["raukf_pf"]["ss_rmse_deg"])
                lines.append(f"| `{n}` | {int(np.isfinite(d).sum())}/{d.size} seeds | {r0:.4g} -> {r1:.4g} ({r1 / r0:.2f}) |")
        healthy = [n for n in res.scenarios if n == "nominal" or n.startswith(("r_mismatch_", "gyro_step_"))]
        lines += [
            "",
            "| healthy data | seconds | process-fault detector: false detections per 20000 s | chi-square test: flagged samples per 20000 s |",
            "|---|---|---|---|",
        ]
        for n in healthy:
            m = res.scenarios[n].per_seed
            t_h = float(np.sum(m["raukf_pf"]["pf_healthy_s"]))
            fd = float(np.nansum(m["raukf_pf"]["pf_false_detections"]))
            far = float(np.nanmean(m["raukf"]["false_alarm_rate"]))
            lines.append(f"| `{n}` | {t_h:,.0f} | {fd / t_h * 20000 if t_h else float('nan'):.3f} ({fd:.0f} in all) | {far * 20000:.0f} |")
    t = pf_targets(res)
    if t:
        lines += ["", "### Targets of the process-fault variant", "", "| target | result | measured |", "|---|---|---|"]
        for x in t:
            lines.append(f"| {x['target']} | {'PASS' if x['passed'] else 'FAIL'} | {x['measured']} |")
    return lines


def write_results(res: BenchmarkResult, out_dir: str | None = None, figures: bool = True) -> list[str]:
    """Write every result file of the campaign (each atomically). Returns the paths written."""
    out_dir = out_dir or res.cfg.benchmark.out_dir
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    rows = summary_rows(res)
    p = os.path.join(out_dir, "summary.csv")
    write_csv_atomic(p, rows)
    paths.append(p)
    per_seed = []
    for scen, s in res.scenarios.items():
        for v, m in s.per_seed.items():
            for i, seed in enumerate(res.seeds):
                row = {"scenario": scen, "variant": v, "seed": seed}
                row.update({k: float(np.asarray(val)[i]) for k, val in m.items()})
                per_seed.append(row)
    p = os.path.join(out_dir, "per_seed.csv")
    write_csv_atomic(p, per_seed)
    paths.append(p)
    summary = {
        "command": res.command,
        "seeds": res.seeds,
        "display_seed": res.display_seed,
        "claims": res.claims,
        "timings_s": res.timings_s,
        "results": {
            scen: {v: {metric: summarize(vals) for metric, vals in m.items()} | {"nees_band_fraction": s.nees_band[v][0]} for v, m in s.per_seed.items()}
            for scen, s in res.scenarios.items()
        },
    }
    p = os.path.join(out_dir, "summary.json")
    write_json_atomic(p, summary)
    paths.append(p)
    p = os.path.join(out_dir, "claims.json")
    write_json_atomic(p, res.claims)
    paths.append(p)
    p = os.path.join(out_dir, "summary.md")
    write_text_atomic(p, summary_markdown(res))
    paths.append(p)
    if figures:
        from raukf_gym.plots import benchmark_figures

        paths += benchmark_figures(res, out_dir)
    return paths
