"""Why no setting of (gamma, threshold) beats the paper on healthy data without losing to it under
a gyro-bias step.

    python benchmarks/gyro_step_tradeoff.py          # -> results/gyro_step_tradeoff.md

1. Constant settings on configs/scenarios/gyro_tradeoff.yaml (healthy, trained-size and large
   gyro-bias steps), paired seeds, as RMSE ratios to the paper policy.
2. Can the observation see a gyro-bias step? Under the paper policy, on held-out episodes of the
   training distribution: how many gyro-bias-step episodes push an observation entry above its
   healthy 99th percentile within 1, 3, 10 decisions (100 s each) after the step.
3. Detect and switch: threshold 3 on healthy data, the paper threshold (or none) once the slow NIS
   average rises, on the same scenarios.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from raukf_gym import evaluation as E  # noqa: E402
from raukf_gym.atomic import write_text_atomic  # noqa: E402
from raukf_gym.envs.config import env_config_from  # noqa: E402
from raukf_gym.envs.core import OBS_SPEC  # noqa: E402
from raukf_gym.policies import PaperPolicy  # noqa: E402

SUITE = os.path.join(REPO, "configs", "scenarios", "gyro_tradeoff.yaml")
GAMMAS = (0.003, 0.01, 0.03, 0.1)
THRESHOLDS = (3.0, 7.8, 11.34, 30.0, 1000.0)
WATCHED = (0, 1, 21, 22, 23, 24)  # mean NIS, max NIS, slow NIS, anomaly time, gyro-bias move, its slow average


TRAIN_ENV = env_config_from(os.path.join(REPO, "configs", "scenarios", "train.yaml"))


def threshold_action(thr: float) -> float:
    """The action entry that sets the threshold ``thr`` in the training env."""
    return float(TRAIN_ENV.action.chi2_threshold.to_action(thr, TRAIN_ENV.centers()["chi2_threshold"]))


class DetectAndSwitch:
    """Threshold ``low`` while the slow NIS average (obs 21) stays under ``trigger``; ``high`` above it."""

    variant = "raukf"

    def __init__(self, low: float, high: float, trigger: float):
        self.a_low, self.a_high, self.trigger = threshold_action(low), threshold_action(high), trigger

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        o = np.asarray(observation)
        learned = TRAIN_ENV.action.learned()
        a = np.zeros((o.shape[0], len(learned)), np.float32)  # the others at action 0: paper settings, process-fault response off
        a[:, learned.index("chi2_threshold")] = np.where(o[:, 21] > self.trigger, self.a_high, self.a_low)
        return a, state


def detectability(n_episodes: int, base_seed: int) -> list[str]:
    cfg = dataclasses.replace(TRAIN_ENV, record=True)
    obs_log = []

    class Recorder(PaperPolicy):
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            obs_log.append(np.array(observation))
            return super().predict(observation, state, episode_start, deterministic)

    core, _ = E.run_episodes(cfg, Recorder(cfg), [base_seed + i for i in range(n_episodes)])
    O = np.array(obs_log)  # (decisions, episodes, N_OBS); row k is the observation after k decisions
    hold = int(np.ceil(cfg.startup_hold_s / cfg.decision_interval_s))
    healthy = [i for i, s in enumerate(core.scenarios) if not s.faults]
    gyro = [(i, s.faults[0]) for i, s in enumerate(core.scenarios) if s.faults and s.faults[0].kind in ("gyro_bias_step", "gyro_bias_ramp")]
    p99 = np.percentile(O[hold:, healthy][:, :, WATCHED].reshape(-1, len(WATCHED)), 99, axis=0)
    lines = [
        f"{len(gyro)} gyro-bias-step episodes and {len(healthy)} healthy ones among {n_episodes} held-out training episodes "
        f"(seeds from {base_seed}), paper policy. Cell: episodes in which the entry exceeds its healthy 99th percentile "
        "(after the start-up hold) at least once within k decisions after the step.",
        "",
        "| entry | healthy 99th pct | k = 1 | k = 3 | k = 10 |",
        "|---|---|---|---|---|",
    ]
    for j, idx in enumerate(WATCHED):
        cells = []
        for k in (1, 3, 10):
            hit = 0
            for i, f in gyro:
                k0 = int(f.t_start_s // cfg.decision_interval_s) + 1  # first observation that includes the step
                hit += bool((O[k0 : k0 + k, i, idx] > p99[j]).any())
            cells.append(f"{hit}/{len(gyro)}")
        lines.append(f"| {idx}: {OBS_SPEC[idx][0]} | {p99[j]:.3f} | " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=os.path.join(REPO, "results", "gyro_step_tradeoff.md"))
    ap.add_argument("--quick", action="store_true", help="a smoke run (tests): 1 seed, 2 x 2 constants, 16 detectability episodes, one switch; not the benchmark")
    args = ap.parse_args()
    gammas, thresholds, n_detect, switches = GAMMAS, THRESHOLDS, 128, [(h, t) for h in (11.3449, 1000.0) for t in (0.03, 0.1)]
    if args.quick:
        args.seeds, gammas, thresholds, n_detect, switches = 1, GAMMAS[:2], THRESHOLDS[:2], 16, switches[:1]
    t0 = time.time()
    suite = E.load_suite(SUITE)
    seeds = [suite.base_seed + i for i in range(args.seeds)]
    names = [sc.name for sc in suite.scenarios]

    # 1. constant settings
    specs = ["paper"] + [f"constant:gamma={g},chi2_threshold={t}" for g in gammas for t in thresholds]
    rows = E.run_campaign(suite, specs, seeds=args.seeds, workers=args.workers, progress=False)
    mean = {(r["scenario"], r["policy"]): [] for r in rows}
    for r in rows:
        mean[(r["scenario"], r["policy"])].append(r["attitude_rmse_deg"])
    paper = {sc: np.mean(mean[(sc, "paper")]) for sc in names}
    out = [
        "# Gyro-bias steps: the price of beating the paper on healthy data",
        "",
        f"Made by `python benchmarks/gyro_step_tradeoff.py --seeds {args.seeds}{' --quick' if args.quick else ''}` ({time.strftime('%Y-%m-%d')}, {{elapsed}} s). "
        f"Suite `configs/scenarios/gyro_tradeoff.yaml`, {args.seeds} paired seeds; the start-up hold of the env applies to every policy.",
        "",
        "## 1. Constant settings: mean attitude RMSE as a ratio to the paper policy",
        "",
        "Paper policy (gamma 0.01, threshold 11.34): " + ", ".join(f"{sc} {paper[sc]:.4f} deg" for sc in names) + ".",
        "",
        "| gamma | threshold | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for g in gammas:
        for t in thresholds:
            label = E.policy_labels([f"constant:gamma={g},chi2_threshold={t}"])[f"constant:gamma={g},chi2_threshold={t}"]
            cells = [f"{np.mean(mean[(sc, label)]) / paper[sc]:.2f}" for sc in names]
            out.append(f"| {g:g} | {t:g} | " + " | ".join(cells) + " |")

    # 2. detectability
    out += ["", "## 2. Does the observation show a gyro-bias step?", ""] + detectability(n_detect, 900000)

    # 3. detect and switch
    out += [
        "",
        "## 3. Detect and switch: threshold 3, raised once the slow NIS average (obs 21) exceeds a trigger",
        "",
        "| after the trigger | trigger | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for high, trigger in switches:
        pol = DetectAndSwitch(3.0, high, trigger)
        rows = {sc.name: E.run_scenario(suite, sc, lambda env_cfg, pol=pol: pol, "detect_and_switch", seeds) for sc in suite.scenarios}
        cells = [f"{np.mean([r['attitude_rmse_deg'] for r in rows[sc.name]]) / paper[sc.name]:.2f}" for sc in suite.scenarios]
        out.append(f"| threshold {high:g} | {trigger:g} | " + " | ".join(cells) + " |")
    text = "\n".join(out).replace("{elapsed}", f"{time.time() - t0:.0f}") + "\n"
    write_text_atomic(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
