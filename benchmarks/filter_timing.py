"""Filter throughput of a few filter configurations on the same trajectories, what the speed
scripts share (``perf_single_axis.py``, ``flatline.py``)."""

from __future__ import annotations

import dataclasses
import time


def filter_rates(configs: dict, n_filters: int, duration_s: float, repeats: int, variant: str = "raukf_pf") -> dict:
    """M filter-steps/s per ``configs`` entry (label -> :class:`FilterConfig`): ``n_filters``
    filters of ``variant`` over one ``duration_s`` run of the paper scenario in one
    ``BatchFilter.run`` call, the best of ``repeats`` calls each after a warm-up round, the
    configurations alternating."""
    from raukf_gym.filter.batch import BatchFilter
    from raukf_gym.sim.scenario import ScenarioConfig
    from raukf_gym.sim.trajectory import generate_batch

    sc = dataclasses.replace(ScenarioConfig(), duration_s=duration_s)
    traj = generate_batch([sc] * n_filters, list(range(n_filters)))
    filters = {key: BatchFilter(n_filters, cfg, sc.dt_s) for key, cfg in configs.items()}
    best = dict.fromkeys(filters, float("inf"))
    for rep in range(repeats + 1):  # the first round compiles and warms up
        for key, bf in filters.items():
            bf.reset(slice(None), traj.q_BI_est0, variant)
            t0 = time.perf_counter()
            bf.run(traj, sc.n_steps, record=False)
            if rep:
                best[key] = min(best[key], time.perf_counter() - t0)
    return {key: n_filters * sc.n_steps / best[key] / 1e6 for key in filters}
