"""Environment throughput: env steps/s and filter steps/s, single env and vector env, resets included.

    python benchmarks/perf_env.py           # writes the "Environment" section of results/perf.md

Targets (issue 3): the vector env at N = 64 runs >= 200,000 filter steps per second on one core,
truth generation and observations included; the single env adds <= 50 us per env step beyond
the filter work. "Filter steps" counts the agent's filter; the paper-policy reference filter
that the default relative reward runs beside it on the same trajectory is reported as well.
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

import gymnasium as gym  # noqa: E402

import raukf_gym  # noqa: E402,F401
from benchmarks.perf_report import update_section  # noqa: E402
from raukf_gym.envs.config import EnvConfig  # noqa: E402
from raukf_gym.envs.vector_env import RAUKFVectorEnv  # noqa: E402


def bench_vector(n: int, seconds: float) -> dict:
    venv = RAUKFVectorEnv(num_envs=n)
    venv.reset(seed=0)
    a = np.zeros((n, venv.single_action_space.shape[0]), np.float32)
    rng = np.random.default_rng(0)
    venv.step(a)
    steps = 0
    resets = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = venv.step(rng.uniform(-1, 1, a.shape).astype(np.float32))
        resets += int(np.sum(term | trunc))
        steps += 1
    el = time.perf_counter() - t0
    k = venv.cfg.interval_steps
    return {"env_steps_s": steps * n / el, "filter_steps_s": steps * n * k / el, "resets": resets}


def bench_single(seconds: float) -> dict:
    env = gym.make("raukf_gym/RAUKF-v2")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    k = env.unwrapped.cfg.interval_steps
    # the filter work: every compiled kernel call (agent + reference) the env makes, timed inside the env loop
    from raukf_gym.filter import kernel

    run = kernel.run_batch
    t_filter = [0.0]

    def timed_run(*args, **kwargs):
        ts = time.perf_counter()
        out = run(*args, **kwargs)
        t_filter[0] += time.perf_counter() - ts
        return out

    env.reset(seed=1)
    kernel.run_batch = timed_run
    steps = resets = 0
    t_reset = 0.0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        steps += 1
        if term or trunc:
            ts = time.perf_counter()
            env.reset()
            t_reset += time.perf_counter() - ts
            resets += 1
    el = time.perf_counter() - t0
    kernel.run_batch = run
    step_us = (el - t_reset) / steps * 1e6
    filter_us = t_filter[0] / steps * 1e6
    return {
        "env_steps_s": steps / el,
        "filter_steps_s": steps * k / el,
        "step_us": step_us,
        "filter_us": filter_us,
        "overhead_us": step_us - filter_us,
        "reset_ms": t_reset / max(resets, 1) * 1e3,
        "with_resets_us": el / steps * 1e6,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--out", default=os.path.join(REPO, "results", "perf.md"))
    args = ap.parse_args()
    from raukf_gym.filter.batch import THREADS_ENV

    user_threads = os.environ.get(THREADS_ENV)
    os.environ[THREADS_ENV] = "1"
    s = bench_single(args.seconds)
    rows = [("single env (gymnasium.make, wrappers included), 1 thread", s["env_steps_s"], s["filter_steps_s"])]
    at64 = {}
    for threads in (1, 2):
        os.environ[THREADS_ENV] = str(threads)  # read by every BatchFilter.run
        for n in (1, 16, 64, 256):
            if threads == 2 and n == 1:
                continue  # one slot's call is below the threading threshold
            v = bench_vector(n, args.seconds)
            rows.append((f"vector env, N = {n}, {threads} thread{'s' if threads > 1 else ''}", v["env_steps_s"], v["filter_steps_s"]))
            if n == 64:
                at64[threads] = v["filter_steps_s"]
    if user_threads is None:
        del os.environ[THREADS_ENV]
    else:
        os.environ[THREADS_ENV] = user_threads
    k = EnvConfig().interval_steps
    lines = [
        f"Command: `python benchmarks/perf_env.py` on {time.strftime('%Y-%m-%d', time.gmtime())}, "
        f"{platform.machine()}, {args.seconds:.0f} s per case, the filter kernel on 1 or 2 threads (`RAUKF_GYM_THREADS`), random actions, "
        f"RAUKF-v2 defaults: {k} filter steps per env step, 20000-s episodes (200 env steps), each reset generates "
        "a new truth trajectory (counted in the time).",
        "",
        "| case | env steps/s | agent filter steps/s | all filter steps/s (agent + paper reference) |",
        "|---|---|---|---|",
    ]
    for label, es, fs in rows:
        lines.append(f"| {label} | {es:,.0f} | {fs:,.0f} | {2 * fs:,.0f} |")
    lines += [
        "",
        f"- vector env at N = 64: **{at64[1]:,.0f}** agent filter steps/s on one thread (target >= 200,000), "
        f"**{at64[2]:,.0f}** on two (issue 12 target >= 1,000,000 on two cores; {at64[2] / at64[1]:.2f}x).",
        f"- single env: {s['step_us']:.1f} us per env step, of which {s['filter_us']:.1f} us is spent in the compiled filter "
        f"kernel (agent + reference, {k} steps each, timed inside the same env steps); **{s['overhead_us']:.1f} us** beyond "
        "the filter work (target <= 50 us). "
        f"A reset (new truth, 20000 s) takes {s['reset_ms']:.1f} ms, {s['reset_ms'] * 1e3 / 200:.0f} us per env step over an episode.",
    ]
    update_section(args.out, "Environment", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
