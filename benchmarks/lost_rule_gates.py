"""Lost-state rules on development seeds: which trigger and which magnetometer gate let gamma 1
without R scaling help after a large gyro-bias step without firing on healthy episodes or during
magnetometer faults.

    python benchmarks/lost_rule_gates.py      # -> results/lost_rule_gates.md (3-5 minutes on 2 cores)

Every case is the tuned best constant (``results/tuning/best_constant.json``) with gamma 1 and
threshold 1000 while its trigger and gate hold (observations only):
- trigger: the slow mean NIS at least R x healthy, or the interval mean NIS above 3 x healthy for
  100 or 300 s (``anomaly_time``), or none (the gates alone);
- gate: none; the field magnitude healthy (the gate of ``raukf_gym.evaluation.RecoverPolicy``,
  ``,recover_nis=R``); that and the interval's magnetometer-bias movement small
  (``mag_bias_move``); that and no measurement-fault lockout of the process-fault detector
  (``pf_locked`` = 0); the field magnitude healthy on every interval since the filter was last
  below the trigger (latched: ``RecoverPolicy(latched=True)``, ``,recover_latched_nis=R``), or on
  every interval of the anomaly before the trigger, frozen while it holds; with a process-fault
  detection less than 1000 s ago (``pf_since_detection``) on top.

Development seeds only (9000 + 100 k + i for the validation suite's scenario k, as
``suite_headroom.py``'s): no suite, training stream or tuning uses them. Mean attitude RMSE [deg]
over each scenario's window; lost runs count as every evaluation counts them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

BEST = os.path.join(REPO, "results", "tuning", "best_constant.json")
SUITE = os.path.join(REPO, "configs", "scenarios", "validation.yaml")
DEV_BASE_SEED, DEV_STRIDE = 9000, 100  # suite_headroom.py's development seeds
SCENARIOS = ("train_like_nominal", "r_mismatch", "gyro_bias_step", "gyro_bias_ramp", "mag_scale_fault", "unseen_dropout_and_zero",
             "large_gyro_bias_step", "large_bias_step")  # fmt: skip
RECOVERY = {"gamma": 1.0, "chi2_threshold": 1000.0}
DETECTED_WITHIN_S = 1000.0  # the "detected" gate: a process-fault detection at most this long ago
#: (label, trigger: R >= 1 for the slow NIS at R x healthy, -T for the interval NIS above 3 x healthy for T s,
#: a value in (0, 1) for none, gate)
CASES: list[tuple[str, float | None, str]] = [
    ("best constant", None, ""),
    ("slow NIS > 10 x, no gate", 10.0, "none"),
    ("slow NIS > 10 x, field magnitude", 10.0, "magnitude"),
    ("slow NIS > 10 x, magnitude + bias movement < 0.3", 10.0, "magnitude+bias_move_0.3"),
    ("slow NIS > 10 x, magnitude + bias movement < 0.15", 10.0, "magnitude+bias_move_0.15"),
    ("slow NIS > 10 x, magnitude + no lockout", 10.0, "magnitude+unlocked"),
    ("slow NIS > 3 x, magnitude + no lockout", 3.0, "magnitude+unlocked"),
    ("slow NIS > 10 x, magnitude healthy since the filter was last below the trigger (latched: recover_latched_nis=10)", 10.0, "magnitude+latched"),
    ("slow NIS > 10 x, magnitude healthy during the anomaly before the trigger (frozen)", 10.0, "magnitude+frozen"),
    ("NIS > 3 x, a detection < 1000 s ago, magnitude latched", -100.0, "magnitude+detected+latched"),
    ("a detection < 1000 s ago, magnitude latched", 1e-9, "magnitude+detected+latched"),
    ("NIS > 3 x for 300 s, magnitude", -300.0, "magnitude"),
    ("NIS > 3 x for 100 s, magnitude", -100.0, "magnitude"),
]


class GatedRecovery:
    """The best constant, with gamma 1 and threshold 1000 while the trigger and the gate hold."""

    def __init__(self, env_cfg, values: dict, trigger: float, gate: str):
        from raukf_gym.envs.layout import ANOMALY_DECADES, ANOMALY_SCALE_S, OBS_INDEX, PF_SINCE_DECADES, PF_SINCE_SCALE_S
        from raukf_gym.evaluation import RecoverPolicy, latch_faulty
        from raukf_gym.policies import ConstantPolicy

        self._latch = latch_faulty  # RecoverPolicy's latch
        self.variant = "raukf"
        self._off = ConstantPolicy(env_cfg=env_cfg, **values)._a
        self._on = ConstantPolicy(env_cfg=env_cfg, **{**values, **RECOVERY})._a
        if 0 < trigger < 1:  # no NIS trigger: the gates decide
            self._i, self._level = OBS_INDEX["nis_mean_slow"], -np.inf
        elif trigger > 0:
            self._i, self._level = OBS_INDEX["nis_mean_slow"], math.log10(trigger)
        else:
            self._i, self._level = OBS_INDEX["anomaly_time"], math.log10(1.0 - trigger / ANOMALY_SCALE_S) / ANOMALY_DECADES
        self._gate = gate
        self._ix = OBS_INDEX
        self._magnetometer_healthy = RecoverPolicy.magnetometer_healthy  # the shipped gate
        self._tainted = None  # per row: the magnetometer looked faulty (frozen and latched gates)
        self._since_level = math.log10(1.0 + DETECTED_WITHIN_S / PF_SINCE_SCALE_S) / PF_SINCE_DECADES

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        b = obs.reshape(1, -1) if obs.ndim == 1 else obs
        ix = self._ix
        on = b[:, self._i] >= self._level
        if "detected" in self._gate:
            on &= b[:, ix["pf_since_detection"]] < self._since_level
        if self._gate.startswith("magnitude"):
            healthy = self._magnetometer_healthy(b)
            if self._gate.endswith("frozen"):  # faulty at any time in the anomaly before the trigger; frozen while it holds
                if self._tainted is None or self._tainted.shape[0] != b.shape[0]:
                    self._tainted = np.zeros(b.shape[0], bool)
                if episode_start is not None:
                    self._tainted[np.asarray(episode_start, bool).reshape(-1)] = False
                anomaly = b[:, ix["anomaly_time"]] > 0.0
                self._tainted = np.where(on, self._tainted, ~healthy | (self._tainted & anomaly))
                on &= ~self._tainted
            elif self._gate.endswith("latched"):
                self._tainted = self._latch(self._tainted, healthy, on, episode_start)
                on &= ~self._tainted
            else:
                on &= healthy
        if "bias_move_" in self._gate:
            on &= b[:, ix["mag_bias_move"]] < float(self._gate.rsplit("_", 1)[1])
        if self._gate.endswith("unlocked"):
            on &= b[:, ix["pf_locked"]] <= 0.0
        a = np.where(on[:, None], self._on[None], self._off[None]).astype(np.float32)
        return (a[0] if obs.ndim == 1 else a), state


def mean_table(cases: list[str], scenarios: list[str], values: dict, counts: dict) -> list[str]:
    """Markdown rows: per case the mean of ``values[(case, scenario)]`` per scenario, with
    ``counts[(case, scenario)]`` in brackets where it is not 0, and the sum over scenarios
    (shared with ``lost_reset.py``)."""
    lines = ["| case | " + " | ".join(scenarios) + " | sum |", "|---|" + "---|" * (len(scenarios) + 1)]
    for c in cases:
        means = [float(np.mean(values[(c, s)])) for s in scenarios]
        cells = [f"{m:.4g}" + (f" ({counts[(c, s)]})" if counts[(c, s)] else "") for m, s in zip(means, scenarios)]
        lines.append(f"| {c} | " + " | ".join(cells) + f" | {sum(means):.4g} |")
    return lines


def run_case(label: str, scenario: str, seeds: int) -> tuple[str, str, list[float], int]:
    from raukf_gym.evaluation import RecoverPolicy, load_suite, run_scenario
    from raukf_gym.policies import ConstantPolicy

    suite = load_suite(SUITE)
    k = [s.name for s in suite.scenarios].index(scenario)
    values = json.load(open(BEST))["values"]
    _, trigger, gate = next(c for c in CASES if c[0] == label)

    def make(env_cfg):
        if trigger is None:
            return ConstantPolicy(env_cfg=env_cfg, **values)
        if gate == "magnitude+latched":  # the rule as evaluate runs it: best_constant,recover_latched_nis=R
            return RecoverPolicy(ConstantPolicy(env_cfg=env_cfg, **values), trigger, env_cfg.action.learned(), latched=True)
        return GatedRecovery(env_cfg, values, trigger, gate)

    rows = run_scenario(suite, suite.scenarios[k], make, label, [DEV_BASE_SEED + DEV_STRIDE * k + i for i in range(seeds)])
    return label, scenario, [r["attitude_rmse_deg"] for r in rows], int(sum(r["lost"] for r in rows))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=30, help="development seeds per scenario (default: %(default)s)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=os.path.join(REPO, "results", "lost_rule_gates.md"))
    ap.add_argument("--quick", action="store_true", help="a smoke run (tests): 1 seed, 2 scenarios, 2 cases; not the benchmark")
    args = ap.parse_args()
    from raukf_gym.atomic import write_text_atomic

    os.environ.setdefault("RAUKF_GYM_THREADS", "1")  # one process per core
    cases, scenarios = [c[0] for c in CASES], list(SCENARIOS)
    if args.quick:
        cases, scenarios, args.seeds, args.workers = cases[:1] + cases[2:3], ["train_like_nominal", "large_bias_step"], 1, 1
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        res = [f.result() for f in [pool.submit(run_case, c, s, args.seeds) for s in scenarios for c in cases]]
    el = time.perf_counter() - t0
    by = {(c, s): (v, lost) for c, s, v, lost in res}
    lines = [
        "# Lost-state rules: triggers and magnetometer gates on development seeds",
        "",
        f"Made by `python benchmarks/lost_rule_gates.py{' --quick' if args.quick else ''}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. "
        f"{args.seeds} development seeds per scenario (scenario k of `configs/scenarios/validation.yaml`: {DEV_BASE_SEED} + {DEV_STRIDE} k + i). "
        "Each rule is the best constant with gamma 1 and threshold 1000 while its trigger and gate hold. Mean attitude RMSE [deg] "
        "over each scenario's window; lost runs in brackets (they stay in the mean).",
        "",
        *mean_table(cases, scenarios, {k: v[0] for k, v in by.items()}, {k: v[1] for k, v in by.items()}),
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
