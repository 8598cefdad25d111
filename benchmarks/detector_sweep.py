"""Can a retuned process-fault detector reach the 100-s median delay of issue 9? Settings near the
shipped ones on development seeds only (never the benchmark's 1-20).

    python benchmarks/detector_sweep.py        # -> results/detector_sweep.md (about 4 minutes)

Per setting and seed block (20 seeds each): the benchmark's gyro-bias steps of 20 and 60 deg/h at
20000 s (median delay to the first detection; undetected count as never), false detections on
healthy data after 4000 s (nominal and the gyro-step runs before their steps, 100 episodes of
data), and the RAUKF + response's mean RMSE over the paper RAUKF's on the nominal, the
magnetometer-scale-fault and the 1-sigma (300 nT) magnetometer-bias-step runs. Issue 9 asks for a pooled median <= 100 s with <= 1 false detection
per 50 healthy episodes and nominal RMSE within 5 %.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

SETTINGS = [
    {},
    {"threshold": 18.0, "min_rise_s": 12.0},
    {"detect_from_horizon": 0, "threshold": 22.0, "min_rise_s": 10.0},
    {"horizons_s": [30.0, 45.0, 200.0], "threshold": 18.0, "min_rise_s": 12.0},
    {"horizons_s": [30.0, 70.0, 200.0], "threshold": 16.0, "min_rise_s": 12.0},
    # the bias-step GLR (process_fault.py) beside the windows, and alone (window threshold out of reach)
    {"glr": True, "glr_threshold": 30.0},
    {"glr": True, "glr_threshold": 26.0, "min_rise_s": 10.0},
    {"glr": True, "glr_threshold": 30.0, "threshold": 1e9},
    # ... with the magnetometer-bias-step hypothesis as the isolation test (zg - zm > margin)
    {"glr": True, "glr_threshold": 26.0, "min_rise_s": 10.0, "glr_margin": 6.0},
    {"glr": True, "glr_threshold": 26.0, "threshold": 1e9, "min_rise_s": 0.0, "glr_margin": 6.0},
]
BLOCKS = (200, 400)  # first seeds of the development blocks
SCENARIOS = ("nominal", "gyro_step_20", "gyro_step_60", "mag_scale", "mag_bias_300")


def score(setting: dict, base_seed: int, seeds: int = 20) -> dict:
    from raukf_gym.benchmark import run_benchmark
    from raukf_gym.config import load_config

    cfg0 = load_config(os.path.join(REPO, "configs", "paper.yaml"))
    pf = dataclasses.replace(cfg0.filter.process_fault, **{k: tuple(v) if isinstance(v, list) else v for k, v in setting.items()})
    b = dataclasses.replace(
        cfg0.benchmark, base_seed=base_seed, display_seed=base_seed, seeds=seeds, variants=("raukf", "raukf_pf"),
        scenarios={k: cfg0.benchmark.scenarios[k] for k in SCENARIOS},
    )
    res = run_benchmark(dataclasses.replace(cfg0, filter=dataclasses.replace(cfg0.filter, process_fault=pf), benchmark=b), progress=False)

    def delays(name):
        d = np.asarray(res.scenarios[name].per_seed["raukf_pf"]["pf_detection_delay_s"], float)
        return np.where(np.isnan(d), np.inf, d)

    def ratio(name):
        m = res.scenarios[name].per_seed
        return float(np.mean(m["raukf_pf"]["ss_rmse_deg"]) / np.mean(m["raukf"]["ss_rmse_deg"]))

    d20, d60 = delays("gyro_step_20"), delays("gyro_step_60")
    false = sum(float(np.sum(res.scenarios[n].per_seed["raukf_pf"]["pf_false_detections"])) for n in ("nominal", "gyro_step_20", "gyro_step_60"))
    return {
        "setting": setting, "block": base_seed, "seeds": seeds, "median_20": float(np.median(d20)), "median_60": float(np.median(d60)),
        "median_pooled": float(np.median(np.concatenate([d20, d60]))), "false": false,
        "nominal_ratio": ratio("nominal"), "mag_scale_ratio": ratio("mag_scale"), "mag_bias_ratio": ratio("mag_bias_300"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(REPO, "results", "detector_sweep.md"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="the shipped setting on 3 seeds of one block (tests)")
    args = ap.parse_args()
    from raukf_gym.atomic import write_text_atomic

    n_seeds = 3 if args.quick else 20
    jobs = [(s, blk, n_seeds) for s in (SETTINGS[:1] if args.quick else SETTINGS) for blk in (BLOCKS[:1] if args.quick else BLOCKS)]
    t0 = time.perf_counter()
    os.environ.setdefault("RAUKF_GYM_THREADS", "1")  # one process per core
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(score, *zip(*jobs)))
    lines = [
        "# Process-fault detector: delay against false detections (issue 9)",
        "",
        f"Made by `python benchmarks/detector_sweep.py` on {time.strftime('%Y-%m-%d', time.gmtime())} in {time.perf_counter() - t0:.0f} s. "
        "Development seeds only: blocks 200-219 and 400-419 (the shipped setting was chosen on 200-247 and 300-311; "
        "the benchmark uses 1-20). Changes against `configs/paper.yaml`'s `filter.process_fault`; the RAUKF + response "
        "against the paper RAUKF on the same seeds.",
        "",
        "| setting | seeds | median delay, 20 deg/h [s] | 60 deg/h [s] | pooled (target <= 100) "
        "| false detections in 100 healthy episodes (target <= 2) | nominal RMSE ratio (<= 1.05) | scale-fault RMSE ratio "
        "| 300-nT bias-step RMSE ratio |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        name = json.dumps(r["setting"]) if r["setting"] else "shipped"
        lines.append(
            f"| `{name}` | {r['block']}-{r['block'] + n_seeds - 1} | {r['median_20']:.0f} | {r['median_60']:.0f} | {r['median_pooled']:.1f} | "
            f"{r['false']:.0f} | {r['nominal_ratio']:.3f} | {r['mag_scale_ratio']:.3f} | {r['mag_bias_ratio']:.3f} |"
        )
    lines += [
        "",
        "A 20 deg/h step is found after 130-175 s whatever the setting: the attitude error it drives grows about the",
        "field direction and shows in the perpendicular statistic only as fast as the filter lets it. The pooled median",
        "falls under 100 s only where the 60 deg/h steps are caught in about 60 s, and the settings that do that on one",
        "block miss on the other (more false detections, nominal RMSE up to 6 % worse). The bias-step GLR (`glr`,",
        "near the clairvoyant bound of `results/detection_bound.md`) does no better on the 20 deg/h steps; it catches the",
        "60 deg/h steps in 66 s only with the rise-time rule at 10 s (pooled 105.5 and 113.5 s), and every GLR setting",
        "takes 1-sigma magnetometer bias steps for gyro faults more often than the windows (RMSE 2.9-5.7 x the paper",
        "RAUKF's there, against 1.7-1.8 x), with or without the competing magnetometer-bias-step hypothesis",
        "(`glr_margin`). The shipped setting stays.",
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
