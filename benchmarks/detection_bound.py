"""How early can any detector see a gyro-bias step? The clairvoyant bound behind issue 9's 100-s target.

    python benchmarks/detection_bound.py        # -> results/detection_bound.md (about 1 minute)

Each development seed (200-219, never the benchmark's 1-20) is run twice through the paper RAUKF
on the same noise: healthy, and with the benchmark's gyro-bias step (20 or 60 deg/h at 20000 s).
The difference of the two innovation sequences, ``de_k``, is the filter's own innovation response
to that step. A detector that knew the onset, the axis and the size of the step in advance could
do no better than the matched filter on ``de``, whose statistic is ``N(sqrt(lam), 1)`` with

    lam(t) = sum_{onset < k <= onset + t} de_k^T S_k^-1 de_k   (S_k taken as R: S >= R, so lam is an upper bound)

``lam`` is the squared signal-to-noise ratio of the best possible test. A realisable detector
(unknown onset and direction: a GLR over onset hypotheses, 3 dof) needs its statistic, about
``lam + 3`` under the fault, over a threshold of 25-30 to keep one false detection per 50 healthy
episodes (``results/detector_sweep.md``). The table gives ``lam`` per seed at fixed delays, and
the delay at which ``lam`` first crosses a level ``h``: the pooled median of that delay over both
step sizes is what issue 9 asks to be <= 100 s, here for an idealised detector that fires the
moment ``lam`` reaches ``h``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

SEEDS = list(range(200, 220))
DELAYS_S = (30, 50, 75, 100, 130, 175, 250)
LEVELS = (10.0, 15.0, 20.0, 25.0, 30.0)
STEP_AT_S = 20000.0


def innovations(cfg, name: str, seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """(t_s (N,), innovations (seeds, N, 3) [nT]) of the paper RAUKF on benchmark scenario ``name``."""
    from raukf_gym.benchmark import run_filters, scenario_for
    from raukf_gym.filter import kernel as K
    from raukf_gym.sim.trajectory import generate_batch

    traj = generate_batch([scenario_for(cfg, name, s) for s in seeds], seeds)
    _, out = run_filters(cfg, scenario_for(cfg, name), traj, "raukf")
    return traj.t_s[0, 1:], out.rec[:, :, K.REC_INNOV : K.REC_INNOV + 3].copy()


def bound(cfg, seeds: list[int]) -> dict:
    """``lam(t)`` per seed and step size, and the first delay at which it crosses each level."""
    t, e0 = innovations(cfg, "nominal", seeds)
    sigma2 = cfg.filter.measurement_sigma_nT**2
    k0 = int(np.searchsorted(t, STEP_AT_S))
    dt = float(t[1] - t[0])
    out = {"dt": dt}
    for name in ("gyro_step_20", "gyro_step_60"):
        _, e1 = innovations(cfg, name, seeds)
        d = e1 - e0
        same_before = float(np.nanmax(np.abs(d[:, :k0]))) if k0 else 0.0
        lam = np.nancumsum(np.sum(d[:, k0:] ** 2, axis=2), axis=1) / sigma2
        first = {h: np.array([(np.argmax(row >= h) + 1) * dt if np.any(row >= h) else np.inf for row in lam]) for h in LEVELS}
        out[name] = {"lam": lam, "first": first, "same_before": same_before}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(REPO, "results", "detection_bound.md"))
    ap.add_argument("--quick", action="store_true", help="3 seeds (tests)")
    args = ap.parse_args()
    from raukf_gym.atomic import write_text_atomic
    from raukf_gym.config import load_config

    seeds = SEEDS[:3] if args.quick else SEEDS
    cfg = load_config(os.path.join(REPO, "configs", "paper.yaml"))
    t0 = time.perf_counter()
    res = bound(cfg, seeds)
    if any(res[n]["same_before"] != 0.0 for n in ("gyro_step_20", "gyro_step_60")):
        raise SystemExit("error: the healthy and faulty runs differ before the step (not the same noise); nothing written")
    dt = res["dt"]
    lines = [
        "# How early can any detector see a gyro-bias step? (issue 9)",
        "",
        f"Made by `python benchmarks/detection_bound.py` on {time.strftime('%Y-%m-%d', time.gmtime())} in {time.perf_counter() - t0:.0f} s; "
        f"paper RAUKF, seeds {seeds[0]}-{seeds[-1]} (development, not the benchmark's), step at {STEP_AT_S:g} s on the seed's axis. "
        "`lam(t)`: squared signal-to-noise ratio of the clairvoyant matched filter (onset, axis and size known) over the first t s "
        "after the step; see the script's docstring.",
        "",
        "Check: the two runs' innovations agree exactly before the step (largest difference "
        + ", ".join(f"{res[n]['same_before']:.1e} nT ({n})" for n in ("gyro_step_20", "gyro_step_60"))
        + ").",
        "",
        "| step | " + " | ".join(f"lam({d} s): median [min, max]" for d in DELAYS_S) + " |",
        "|---|" + "---|" * len(DELAYS_S),
    ]
    for name in ("gyro_step_20", "gyro_step_60"):
        lam = res[name]["lam"]
        cells = []
        for d in DELAYS_S:
            col = lam[:, int(round(d / dt)) - 1]
            cells.append(f"{np.median(col):.1f} [{col.min():.1f}, {col.max():.1f}]")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Idealised detector that fires the moment `lam` reaches the level h (no noise, onset known): delay [s].",
        "",
        "| level h | 20 deg/h: median [min, max] | 60 deg/h: median [max] | pooled median (issue 9: <= 100) |",
        "|---|---|---|---|",
    ]
    for h in LEVELS:
        f20, f60 = res["gyro_step_20"]["first"][h], res["gyro_step_60"]["first"][h]
        lines.append(
            f"| {h:g} | {np.median(f20):.0f} [{f20.min():.0f}, {f20.max():.0f}] | {np.median(f60):.0f} [{f60.max():.0f}] | "
            f"{np.median(np.concatenate([f20, f60])):.1f} |"
        )
    pooled = {h: float(np.median(np.concatenate([res["gyro_step_20"]["first"][h], res["gyro_step_60"]["first"][h]]))) for h in (20.0, 25.0)}
    med20 = {h: float(np.median(res["gyro_step_20"]["first"][h])) for h in (20.0, 25.0)}
    lines += [
        "",
        "Reading: a realisable detector (unknown onset and direction) needs its statistic, about `lam + 3`, over 25-30 to "
        "keep false detections at or under 1 per 50 healthy episodes (`results/detector_sweep.md`), i.e. it fires near "
        f"h = 20-25. There the median 20 deg/h step is seen after {med20[20.0]:.0f}-{med20[25.0]:.0f} s even by this "
        f"noiseless detector, and the pooled median is {pooled[20.0]:.1f}-{pooled[25.0]:.1f} s: it rests on the slowest "
        "60 deg/h and the fastest 20 deg/h seeds, and the 100-s target lies at the edge of what the measurements carry. "
        "The noise moves a real detector's crossing earlier or later by a few tens of seconds either way.",
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
