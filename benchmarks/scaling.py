"""Campaign scaling: wall time on 1 and 2 workers for both backends, Ray's per-job overhead, and a
projection for a 1000-job campaign on 100 nodes.

    python benchmarks/scaling.py [--seeds 3] [--out results/scaling.md] [--quick]

The campaign is a real one: the test suite (configs/scenarios/test.yaml) for seven reference
policies on ``--seeds`` paired seeds, one job per (scenario, policy). The overhead is measured with
empty jobs (``campaign.sleep_job(0)``): the wall time per job beyond its own work, once the
workers are up. The projection assumes nodes like this one (2 cores, the same job times).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from raukf_gym.atomic import write_text_atomic  # noqa: E402
from raukf_gym.campaign import Job, run_campaign  # noqa: E402

POLICIES = ["paper", "ukf", "q_only", "r_only", "oracle", "process_fault", "constant:gamma=0.02,chi2_threshold=3"]


def eval_campaign(backend: str, workers: int, seeds: int, suite_path: str, policies: list[str]) -> tuple[float, float, int]:
    """(wall time [s], mean time inside a job [s], jobs) of the evaluation campaign, Ray start included."""
    from raukf_gym.evaluation import campaign_jobs, load_suite

    jobs = campaign_jobs(load_suite(suite_path), policies, seeds)
    t0 = time.perf_counter()
    rep = run_campaign(jobs, backend, workers)
    wall = time.perf_counter() - t0
    assert not rep.failed, rep.line()
    return wall, float(np.mean([r.wall_s for r in rep.results])), len(jobs)


def overhead(backend: str, workers: int, n: int) -> tuple[float, float]:
    """(start-up [s], per-job overhead [s]) from ``n`` empty jobs after a warm-up round."""
    warm = [Job(f"w{i}", "raukf_gym.campaign:sleep_job", {"seconds": 0.0}) for i in range(workers)]
    jobs = [Job(f"e{i}", "raukf_gym.campaign:sleep_job", {"seconds": 0.0}) for i in range(n)]
    if backend == "ray":
        import ray

        t0 = time.perf_counter()
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
        start = time.perf_counter() - t0
        try:
            run_campaign(warm, "ray", workers)
            t0 = time.perf_counter()
            run_campaign(jobs, "ray", workers)
            per_job = (time.perf_counter() - t0) * workers / n
        finally:
            ray.shutdown()
        return start, per_job
    # every local campaign starts its own processes: the difference between a campaign of n empty
    # jobs and one of a single round is the per-job cost
    t0 = time.perf_counter()
    run_campaign(warm, "local", workers)
    start = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_campaign(jobs, "local", workers)
    return start, max(time.perf_counter() - t0 - start, 0.0) * workers / (n - workers)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--suite", default=os.path.join(REPO, "configs", "scenarios", "test.yaml"))
    ap.add_argument("--overhead-jobs", type=int, default=400)
    ap.add_argument("--out", default=os.path.join(REPO, "results", "scaling.md"))
    ap.add_argument("--quick", action="store_true", help="a smoke run (tests): 1 seed, two policies, 2 workers only, 40 empty jobs; the numbers are not the benchmark's")
    a = ap.parse_args()
    policies = POLICIES
    if a.quick:
        a.seeds, a.overhead_jobs, policies = 1, 40, POLICIES[:2]
    try:
        import ray  # noqa: F401

        backends = ["local", "ray"]
    except ImportError:
        backends = ["local"]
    rows, walls = [], {}
    for backend in backends:
        for w in (2,) if a.quick else (1, 2):
            wall, job_s, n = eval_campaign(backend, w, a.seeds, a.suite, policies)
            walls[(backend, w)] = wall
            rows.append(f"| {backend} | {w} | {n} | {wall:.1f} | {job_s:.2f} |")
            print(rows[-1], flush=True)
    oh = {b: overhead(b, 2, a.overhead_jobs) for b in backends}
    job_s = float(np.mean([float(r.split("|")[5]) for r in rows]))
    o_ray = oh.get("ray", oh["local"])[1]
    nodes, cores, n_jobs = 100, 2, 1000
    waves = int(np.ceil(n_jobs / (nodes * cores)))
    start = oh.get("ray", oh["local"])[0]
    t_proj = start + waves * (job_s + o_ray)
    min_job = 19.0 * o_ray  # overhead / (job + overhead) < 5 %
    lines = [
        "# Campaign scaling",
        "",
        f"Made by `python benchmarks/scaling.py{' --quick' if a.quick else ''}` on {time.strftime('%Y-%m-%d', time.gmtime())}, {platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}.",
        "",
        f"## Measured: the test-suite evaluation ({len(POLICIES)} policies x {n // len(POLICIES)} scenarios, {a.seeds} paired seeds per job)",
        "",
        "Wall time from the first job sent to the last result, worker start-up (and a local Ray instance's start) included. "
        "'job' is the mean time a job spends in its own work, on the worker.",
        "",
        "| backend | workers | jobs | wall [s] | job [s] |",
        "|---|---|---|---|---|",
        *rows,
        "",
    ]
    for b in backends:
        if (b, 1) in walls and (b, 2) in walls:
            lines.append(f"- {b}: 2 workers {walls[(b, 1)] / walls[(b, 2)]:.2f} x faster than 1 (2 cores here).")
    lines += [
        "",
        f"## Overhead per job ({a.overhead_jobs} empty jobs on 2 workers, after a warm-up)",
        "",
        "| backend | start-up [s] | overhead per job [ms] |",
        "|---|---|---|",
        *[f"| {b} | {oh[b][0]:.2f} | {oh[b][1] * 1e3:.2f} |" for b in backends],
        "",
        "Start-up: a local Ray instance's `ray.init`, or the local pool's first round (process start, imports).",
        "",
        f"## Projection: {n_jobs} jobs on {nodes} nodes of {cores} cores",
        "",
        f"- Jobs of the measured size ({job_s:.2f} s) run in {waves} waves of {nodes * cores}: about {start:.0f} s start + {waves} x "
        f"({job_s:.2f} s + {o_ray * 1e3:.1f} ms) = **{t_proj:.0f} s**, against {n_jobs * job_s / cores:.0f} s on this machine.",
        f"- Ray's overhead stays under 5 % of a job's time for jobs of at least **{min_job * 1e3:.0f} ms** (19 x the {o_ray * 1e3:.1f}-ms overhead); "
        f"the evaluation's jobs ({job_s:.2f} s) are {job_s / o_ray:.0f} x the overhead. A cluster adds network latency and scheduling "
        "across nodes to the measured per-job figure, and the start-up of the workers on every node once.",
        "",
    ]
    write_text_atomic(a.out, "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
