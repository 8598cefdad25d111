"""Filter speed: microseconds per filter step, batch sizes, filterpy ratio, compile time.

    python benchmarks/perf_filter.py            # writes the filter section of results/perf.md

Targets (issue 2): <= 4 us per step for one filter (whole run in one call), <= 3 us per filter
step at B = 64, >= 100x faster than filterpy's UnscentedKalmanFilter on the same model and
trajectory, the 40000-step paper run of one RAUKF in <= 0.3 s after compile.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from benchmarks.perf_report import update_section  # noqa: E402
from raukf_gym.filter.batch import BatchFilter  # noqa: E402
from raukf_gym.filter.config import FilterConfig  # noqa: E402
from raukf_gym.sim.scenario import ScenarioConfig  # noqa: E402
from raukf_gym.sim.trajectory import generate_batch  # noqa: E402

COMPILE_SNIPPET = """
import time, numpy as np
t0 = time.perf_counter()
from raukf_gym.filter.batch import BatchFilter
from raukf_gym.filter.config import FilterConfig
from raukf_gym.sim.scenario import ScenarioConfig
from raukf_gym.sim.trajectory import generate_batch
import dataclasses
sc = dataclasses.replace(ScenarioConfig(), duration_s=10.0)
tr = generate_batch(sc, [0])
bf = BatchFilter(1, FilterConfig(), 1.0)
bf.reset([0], tr.q_BI_est0, "raukf")
bf.run(tr, 10, record=True)
bf.run(tr, 10, record=False, truth=False)
print(time.perf_counter() - t0)
"""


def cpu_ghz() -> float:
    """The nominal clock [GHz] from /proc/cpuinfo (nan where it is not there)."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("cpu MHz"):
                return float(line.split(":")[1]) / 1e3
    except OSError:
        pass
    return float("nan")


def flops_per_step() -> dict[str, int]:
    """Floating-point operations of one RAUKF step with a measurement, counted by hand from the loops
    of raukf_gym/filter/kernel.py and process_fault.py (+, -, *, /, sqrt, a comparison-free
    min/max and a transcendental count 1 each; index arithmetic and copies do not count)."""
    n, s = 9, 19  # error states, sigma points
    chol9 = sum(2 * j for j in range(n)) + 2 * n + sum((n - 1 - j) * (2 * j + 1) for j in range(n))
    return {
        "sigma spread (M, chol 9x9)": 4 * n * (n + 1) // 2 + chol9,
        "sigma points (biases, 6 attitudes)": 6 * (s - 1) + 6 * (20 + 28),
        "propagation (13 rotations, 6 shared)": 13 * (3 + 26 + 28) + 6 * 28,
        "point errors (12 GRPs)": 12 * (28 + 8),
        "x-, D, P-": 2 * n * s + 2 * n * s + 2 * s * n * (n + 1) // 2,
        "predicted measurement, P_yy, P_xy": 30 * s + 2 * 3 * s + 3 * s + 3 * s * 6 + 2 * s * n * 3 + 3,
        "fault test (S, chol 3x3, NIS)": 9 + 15 + 9 + 5,
        "isolation terms (S^-1, J, h, r)": 20 + 80 + 25 + 15,
        "update (K, dx, P+)": 20 + 5 * n * 3 + 5 * n + 12 * n * (n + 1) // 2 + n,
        "attitude reset and checks": 20 + 28 + 12,
        "Q adaptation": 5 * n + 8 * 3,
        "process-fault detector (3 windows)": 3 * (27 * 2 + 25) + 20,
        "statistics (no truth)": 20,
    }


def compile_times() -> tuple[float, float]:
    """(cold compile, warm start from the on-disk cache) [s], each in a fresh process."""
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d, PYTHONPATH=REPO)
        cold = float(subprocess.run([sys.executable, "-c", COMPILE_SNIPPET], env=env, capture_output=True, text=True, check=True).stdout.split()[-1])
        warm = float(subprocess.run([sys.executable, "-c", COMPILE_SNIPPET], env=env, capture_output=True, text=True, check=True).stdout.split()[-1])
    return cold, warm


def time_batch(traj, cfg, B: int, n_steps: int, variant: str = "raukf", repeats: int = 3, threads: int = 1) -> float:
    """Best-of-``repeats`` microseconds per filter step (wall time) for ``B`` filters over ``n_steps`` on ``threads``."""
    best = np.inf
    for _ in range(repeats):
        bf = BatchFilter(B, cfg, 1.0, threads=threads)
        idx = np.arange(B) % traj.n_traj
        bf.reset(slice(None), traj.q_BI_est0[idx], variant, traj_idx=idx)
        t0 = time.perf_counter()
        bf.run(traj, n_steps, record=False, truth=False)
        best = min(best, time.perf_counter() - t0)
    return best / (B * n_steps) * 1e6


def time_filterpy(traj, cfg, n_steps: int) -> float:
    from raukf_gym.filter.filterpy_reference import FilterpyUSQUE

    bf = BatchFilter(1, cfg, 1.0)
    fp = FilterpyUSQUE(traj.q_BI_est0[0], cfg.initial_P(), bf.Q[0], cfg.R(), cfg.sigma_point_lambda, 1.0)
    t0 = time.perf_counter()
    for k in range(n_steps):
        fp.step(traj.gyro_rad_s[0, k], traj.mag_nT[0, k + 1], traj.b_ref_filter_I_nT[0, k + 1])
    return (time.perf_counter() - t0) / n_steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(REPO, "results", "perf.md"))
    ap.add_argument("--filterpy-steps", type=int, default=500)
    ap.add_argument("--quick", action="store_true", help="a smoke run (tests): short runs, no compile timing; the numbers are not the benchmark's")
    args = ap.parse_args()

    cold, warm = compile_times() if not args.quick else (float("nan"), float("nan"))
    sc = ScenarioConfig() if not args.quick else dataclasses.replace(ScenarioConfig(), duration_s=2000.0)
    cfg = FilterConfig()
    traj = generate_batch(sc, list(range(8)))
    n = sc.n_steps

    # warm this process's dispatcher
    time_batch(traj, cfg, 1, 10, repeats=1)
    t0 = time.perf_counter()
    bf = BatchFilter(1, cfg, 1.0)
    bf.reset([0], traj.q_BI_est0[:1], "raukf")
    bf.run(traj, n, record=False, truth=False)
    paper_run_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    bf.reset([0], traj.q_BI_est0[:1], "raukf")
    bf.run(traj, n, record=True, truth=True)
    paper_run_rec_s = time.perf_counter() - t0

    rows = []
    for variant in ("ukf", "raukf"):
        rows.append((f"1 filter, {variant}, whole {n}-step run in one call", time_batch(traj, cfg, 1, n, variant)))
    cases = ((1, 4000), (8, 4000), (64, 4000), (256, 2000), (1024, 1000), (4096, 250)) if not args.quick else ((1, 400), (64, 400), (1024, 20))
    for threads in (1, 2):
        for B, steps in cases:
            if threads == 1 or B > 1:
                rows.append((f"B = {B}, raukf, {steps} steps per call, {threads} thread{'s' if threads > 1 else ''}", time_batch(traj, cfg, B, steps, threads=threads)))
    fp_us = time_filterpy(traj, cfg, args.filterpy_steps)
    ukf_us = rows[0][1]

    lines = [
        f"Command: `python benchmarks/perf_filter.py` on {time.strftime('%Y-%m-%d', time.gmtime())}, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        "wall time per filter step; the batch is split over the given number of threads (`RAUKF_GYM_THREADS`, default: every core).",
        "",
        "| case | us per filter step | target |",
        "|---|---|---|",
    ]
    targets = {"B = 64, raukf, 4000 steps per call, 1 thread": "<= 0.5 (issue 12; <= 3 before)", "B = 1024, raukf, 1000 steps per call, 1 thread": "<= 0.5 (issue 12)"}
    targets.update({rows[0][0]: "<= 4", rows[1][0]: "<= 4"})
    for label, us in rows:
        lines.append(f"| {label} | {us:.2f} | {targets.get(label, '')} |")
    lines += [
        f"| filterpy UnscentedKalmanFilter, same USQUE model and trajectory ({args.filterpy_steps} steps) | {fp_us:.1f} | |",
        "",
        f"- kernel vs filterpy (UKF, one filter): **{fp_us / ukf_us:.0f}x** faster (target >= 100x).",
        f"- 40000-step paper run of one RAUKF: **{paper_run_s:.3f} s** (target <= 0.3 s); "
        f"with per-step records and truth metrics: {paper_run_rec_s:.3f} s.",
        f"- compile: {cold:.1f} s cold (empty cache, fresh process), {warm:.2f} s warm start from the on-disk "
        "numba cache (import, load and first call).",
    ]
    counts = flops_per_step()
    total = sum(counts.values())
    one = next(us for label, us in rows if label.startswith("B = 64,") and label.endswith("1 thread"))
    two = next((us for label, us in rows if label.startswith("B = 64,") and label.endswith("2 threads")), float("nan"))
    ghz = cpu_ghz()
    lines += [
        "",
        "Cost model (RAUKF step with a measurement; `flops_per_step` counts the kernel's loops by hand):",
        "",
        "| stage | floating-point operations |",
        "|---|---|",
        *[f"| {k} | {v:,} |" for k, v in counts.items()],
        f"| total | **{total:,}** |",
        "",
        f"- achieved: {total / one / 1e3:.2f} GFLOP/s on one core (B = 64), {total / two / 1e3:.2f} GFLOP/s on two; "
        f"peak of one core at the nominal {ghz:.2f} GHz: {4 * ghz:.1f} GFLOP/s scalar (2 FMA per cycle), "
        f"{32 * ghz:.0f} GFLOP/s with AVX-512 (2 x 8-wide FMA per cycle), so the kernel runs at "
        f"{total / one / 1e3 / (4 * ghz):.0%} of the scalar and {total / one / 1e3 / (32 * ghz):.0%} of the vector peak. "
        "The batch axis is outer (one filter after another): LLVM vectorises some point sums, nothing runs across filters.",
    ]
    update_section(args.out, "Filter kernel", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
