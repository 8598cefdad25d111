"""Filter speed with the process-fault detector's single-axis isolation off and on.

    python benchmarks/perf_single_axis.py    # -> results/perf_single_axis.md (about a minute)

256 ``raukf_pf`` filters over a 3000-s run in one ``BatchFilter.run`` call, the detector from 600 s,
``filter.process_fault.single_axis_level`` 0 (off, the shipped filter) and 0.25, alternating, the best of
``REPEATS`` calls each after a warm-up. With the rule off the kernel does the work it did before the
rule existed plus one test per step; with it on it keeps, per magnetometer axis, that axis's share of
every window (``raukf_gym/filter/process_fault.py``).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from benchmarks.filter_timing import filter_rates  # noqa: E402
from raukf_gym.filter.config import FilterConfig, ProcessFaultConfig  # noqa: E402

REPEATS = 5
LEVELS = (0.0, 0.25)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(REPO, "results", "perf_single_axis.md"))
    ap.add_argument("--quick", action="store_true", help="a smoke run (tests): 8 filters, 200 s; not the benchmark")
    args = ap.parse_args()
    from raukf_gym.atomic import write_text_atomic

    n_filters, duration_s = (8, 200.0) if args.quick else (256, 3000.0)
    start_s = min(600.0, duration_s / 2)
    configs = {level: FilterConfig(process_fault=ProcessFaultConfig(start_s=start_s, single_axis_level=level)) for level in LEVELS}
    rate = filter_rates(configs, n_filters, duration_s, REPEATS)
    lines = [
        "# Filter speed with the single-axis isolation off and on",
        "",
        f"Command: `python benchmarks/perf_single_axis.py{' --quick' if args.quick else ''}` on {time.strftime('%Y-%m-%d', time.gmtime())}, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores. {n_filters} `raukf_pf` filters, a {duration_s:g}-s run in one call, "
        f"best of {REPEATS} after a warm-up, the two settings alternating (the script's docstring).",
        "",
        "| `single_axis_level` | M filter-steps/s | x off |",
        "|---|---|---|",
        *[f"| {level:g}{' (off, shipped)' if level == 0 else ''} | {rate[level]:.3f} | {rate[level] / rate[0.0]:.3f} |" for level in LEVELS],
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
