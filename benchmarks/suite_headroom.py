"""How far below the best constant can any setting go, scenario by scenario? Issue 11's 0.85 x target
against what the constant settings and one hand rule reach on the validation suite.

    python benchmarks/suite_headroom.py        # -> results/suite_headroom.md (about 15 minutes on 2 cores)

Every candidate runs every validation scenario on the suite's paired seeds through the env:
- the tuned best constant (``results/tuning/best_constant.json``) and constants that change one or two
  of its values (gamma, threshold, Q ceiling, process-fault response), the UKF and the RUKF;
- a hand rule: the best constant, with gamma raised while the 100-s process-fault statistic is high
  or a detection is recent (what a policy could do about a gyro-bias step before and after its
  detector fires);
- lost-state rules: the best constant, with gamma 1 and no R scaling (threshold 1000, the
  clairvoyant switch's best values) while the innovations say the filter is off (the slow mean NIS
  10 x healthy, or the interval mean NIS above 3 x healthy for 100 or 300 s) and the field
  magnitude, which does not depend on the attitude, says the magnetometer is healthy (what a
  policy could do once a large step has pulled the filter away, without a process-fault detection).

- a clairvoyant switch, for the gyro-bias-step scenarios only: the best constant until the true
  fault onset, then other values for a while. It reads the truth (the onset), so it is a bound on
  what reacting to the step can gain, not a policy: the fastest detector is 80-170 s late
  (``results/detection_bound.md``).

The per-scenario minimum over the constants is chosen in hindsight on the same seeds (optimistic:
it knows the scenario and its seeds); its suite mean is what a policy that recognised each
scenario at once and switched to that scenario's best constant would reach. Lost runs count as
every evaluation counts them (``raukf_gym.metrics``).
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
PAPER_THRESHOLD = 11.3449  # chi2(3) at alpha = 0.01, the paper's
#: (label, reference policy or None for a constant, changes to the best constant)
CONSTANTS: list[tuple[str, str | None, dict]] = [
    ("best constant", None, {}),
    ("gamma 0.01", None, {"gamma": 0.01}),
    ("gamma 0.1", None, {"gamma": 0.1}),
    ("gamma 0.3", None, {"gamma": 0.3}),
    ("gamma 1", None, {"gamma": 1.0}),
    ("threshold 11.3 (paper)", None, {"chi2_threshold": PAPER_THRESHOLD}),
    ("threshold 1000 (no R scaling)", None, {"chi2_threshold": 1000.0}),
    ("gamma 0.3, threshold 11.3", None, {"gamma": 0.3, "chi2_threshold": PAPER_THRESHOLD}),
    ("gamma 0.3, threshold 1000", None, {"gamma": 0.3, "chi2_threshold": 1000.0}),
    ("gamma 1, threshold 1000", None, {"gamma": 1.0, "chi2_threshold": 1000.0}),
    ("Q ceiling 1 x Q0", None, {"q_max_ratio": 1.0}),
    ("Q ceiling 100 x Q0", None, {"q_max_ratio": 100.0}),
    ("response off", None, {"pf_threshold": math.inf}),
    ("response cap 300 deg/h", None, {"pf_cap_deg_h": 300.0}),
    ("response refractory 100 s", None, {"pf_refractory_s": 100.0}),
    ("UKF", "ukf", {}),
    ("RUKF (r_only)", "r_only", {}),
]
#: (label, gamma while on, on within this long after a detection [s], or while z over 100 s exceeds this)
RULES: list[tuple[str, float, float, float]] = [
    ("rule: gamma 0.3 while z_100 > 4 or < 1000 s after a detection", 0.3, 1000.0, 4.0),
    ("rule: gamma 0.3 while z_100 > 10 or < 1000 s after a detection", 0.3, 1000.0, 10.0),
    ("rule: gamma 1 while z_100 > 8 or < 1000 s after a detection", 1.0, 1000.0, 8.0),
]
#: (label, trigger): gamma 1 and threshold 1000 while the slow mean NIS is at least trigger x healthy
#: (> 0) or the interval mean NIS has stayed above 3 x healthy for -trigger seconds (< 0), and the field
#: magnitude looks healthy (``lost_rule_gates.GatedRecovery`` with its "magnitude" gate)
LOST_RULES: list[tuple[str, float]] = [
    ("lost rule: gamma 1, threshold 1000 while slow NIS > 10 x healthy", 10.0),
    ("lost rule: gamma 1, threshold 1000 while NIS > 3 x healthy for 300 s", -300.0),
    ("lost rule: gamma 1, threshold 1000 while NIS > 3 x healthy for 100 s", -100.0),
]
#: (label, changes to the best constant from the true onset on, for this long [s])
CLAIRVOYANT: list[tuple[str, dict, float]] = [
    ("at the onset: gamma 0.3 for 1000 s", {"gamma": 0.3}, 1000.0),
    ("at the onset: gamma 1 to the end", {"gamma": 1.0}, math.inf),
    ("at the onset: threshold 1000 for 1000 s", {"chi2_threshold": 1000.0}, 1000.0),
]
CLAIRVOYANT_SCENARIOS = ("gyro_bias_step", "large_gyro_bias_step")
#: development seeds (no suite, training stream, or tuning uses them) for the acquisition check
DEV_BASE_SEED = 9000
DEV_SEEDS = 50
DEV_STRIDE = 100  # scenario k: development seeds 9000 + 100 k + i (as the suite's scenario_seed_stride)
DEV_CASES = ("best constant", "Q ceiling 100 x Q0")
#: the final models (1 M steps) of the shipped learned runs (results/runs/ppo_main), on the development seeds
LEARNED_RUNS = tuple(f"model:results/runs/ppo_main/ppo_main__{k}" for k in range(3))


BOOT_REPS = 2000


def ratio_ci(policy: list, reference: list, reps: int = BOOT_REPS, level: float = 0.95) -> tuple[float, float]:
    """Percentile CI of suite-mean(policy) / suite-mean(reference): seeds resampled within each
    scenario (stratified), the same draw for both (paired). Lists of per-scenario per-seed values."""
    rng = np.random.default_rng(0)
    ratios = np.empty(reps)
    for r in range(reps):
        num = den = 0.0
        for a, b in zip(policy, reference):
            idx = rng.integers(0, len(a), len(a))
            num += np.mean(np.asarray(a)[idx])
            den += np.mean(np.asarray(b)[idx])
        ratios[r] = num / den
    tail = 100.0 * (1.0 - level) / 2.0
    lo, hi = np.percentile(ratios, [tail, 100.0 - tail])
    return float(lo), float(hi)


class DetectionRule:
    """The best constant, with ``changes`` while the process-fault evidence is high: a detection
    less than ``window_s`` ago, or the 100-s perpendicular statistic above ``z_on`` (inf: the
    detection alone). Observations only (entries ``pf_z_100`` and ``pf_since_detection``); SB3's
    predict signature. Counts the decisions on which it was on (``decisions_on`` of ``decisions``)."""

    def __init__(self, env_cfg, values: dict, changes: dict, window_s: float, z_on: float = math.inf):
        from raukf_gym.envs.layout import OBS_INDEX, PF_SINCE_DECADES, PF_SINCE_SCALE_S
        from raukf_gym.policies import ConstantPolicy

        self.variant = "raukf"
        self._off = ConstantPolicy(env_cfg=env_cfg, **values)._a
        self._on = ConstantPolicy(env_cfg=env_cfg, **{**values, **changes})._a
        self._i_z, self._i_since = OBS_INDEX["pf_z_100"], OBS_INDEX["pf_since_detection"]
        self._z_on = math.log10(1.0 + z_on)  # the entry is log10(1 + z)
        self._since_on = math.log10(1.0 + window_s / PF_SINCE_SCALE_S) / PF_SINCE_DECADES
        self.decisions_on = self.decisions = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        batch = obs.reshape(1, -1) if obs.ndim == 1 else obs
        on = (batch[:, self._i_z] > self._z_on) | (batch[:, self._i_since] < self._since_on)
        self.decisions_on += int(on.sum())
        self.decisions += on.size
        a = np.where(on[:, None], self._on[None], self._off[None]).astype(np.float32)
        return (a[0] if obs.ndim == 1 else a), state


class OnsetSwitch:
    """The best constant until each episode's true fault onset (plus ``delay_s``), then ``changes``
    for ``window_s``. It reads the truth (the onset, drawn from the episode seed exactly as the env
    draws it), so it is a bound, not a policy. SB3's predict signature, one call per decision for
    the whole batch."""

    def __init__(self, env_cfg, values: dict, changes: dict, window_s: float, seeds: list[int], delay_s: float = 0.0):
        from gymnasium.utils import seeding

        from raukf_gym.envs.config import draw_scenario
        from raukf_gym.policies import ConstantPolicy

        self.variant = "raukf"
        self._before = ConstantPolicy(env_cfg=env_cfg, **values)._a
        self._after = ConstantPolicy(env_cfg=env_cfg, **{**values, **changes})._a
        faults = [draw_scenario(env_cfg, seeding.np_random(int(s))[0]).faults for s in seeds]
        self._onset_s = np.array([min((f.t_start_s for f in fs), default=math.inf) for fs in faults]) + delay_s
        self._window_s, self._step_s, self._decision = window_s, env_cfg.decision_interval_s, 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if episode_start is not None and np.all(episode_start):
            self._decision = 0
        t0_s = self._decision * self._step_s
        self._decision += 1
        on = (t0_s + self._step_s > self._onset_s) & (t0_s < self._onset_s + self._window_s)  # the decision that holds the onset switches
        return np.where(on[:, None], self._after[None], self._before[None]).astype(np.float32), state


def load(shared: bool):
    """The validation suite, or with ``shared`` its seeds shared by every scenario (``scenario_seed_stride: 0``)."""
    import dataclasses

    from raukf_gym.evaluation import load_suite

    suite = load_suite(SUITE)
    return dataclasses.replace(suite, scenario_seed_stride=0) if shared else suite


def seed_list(suite, scenario: str, seeds: int, dev: bool, shared: bool) -> list[int]:
    """The suite's seeds of the scenario, or the development seeds laid out the same way."""
    if not dev:
        return suite.scenario_seeds(scenario, seeds)
    k = 0 if shared else [s.name for s in suite.scenarios].index(scenario)
    return [DEV_BASE_SEED + k * DEV_STRIDE + i for i in range(seeds)]


def run_case(label: str, scenario: str, seeds: int, dev: bool = False, shared: bool = False) -> dict:
    from raukf_gym.evaluation import run_scenario
    from raukf_gym.policies import ConstantPolicy, make_policy

    suite = load(shared)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    values = json.load(open(BEST))["values"]
    const = {c[0]: c for c in CONSTANTS}
    rules = {r[0]: r for r in RULES}
    lost_rules = {r[0]: r for r in LOST_RULES}
    clairvoyant = {c[0]: c for c in CLAIRVOYANT}
    episode_seeds = seed_list(suite, scenario, seeds, dev, shared)
    if label.startswith("model:"):
        from raukf_gym.evaluation import policy_from_spec

        spec = "model:" + os.path.join(REPO, label[len("model:"):])

        def make(env_cfg):
            return policy_from_spec(spec, env_cfg)
    elif label in clairvoyant:
        _, changes, window_s = clairvoyant[label]

        def make(env_cfg):
            return OnsetSwitch(env_cfg, values, changes, window_s, episode_seeds)
    elif label in rules:
        _, g, w, z = rules[label]

        def make(env_cfg):
            return DetectionRule(env_cfg, values, {"gamma": g}, w, z)
    elif label in lost_rules:
        from lost_rule_gates import GatedRecovery

        trigger = lost_rules[label][1]

        def make(env_cfg):
            return GatedRecovery(env_cfg, values, trigger, "magnitude")
    elif const[label][1] is not None:
        def make(env_cfg):
            return make_policy(const[label][1], env_cfg)
    else:
        def make(env_cfg):
            return ConstantPolicy(env_cfg=env_cfg, **{**values, **const[label][2]})
    rows = run_scenario(suite, sc, make, label, episode_seeds)
    r = np.array([x["attitude_rmse_deg"] for x in rows])
    return {"case": label, "scenario": scenario, "mean": float(r.mean()), "lost": int(sum(x["lost"] for x in rows)), "per_seed": r.tolist()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join(REPO, "results", "suite_headroom.md"))
    ap.add_argument("--seeds", type=int, default=None, help="paired seeds per scenario (default: the suite's)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--shared-draws", action="store_true", help="every scenario on the same seeds (the suite before scenario_seed_stride), development seeds too")
    ap.add_argument(
        "--quick", action="store_true", help="a smoke run (tests): 1 seed of 2 scenarios, 2 development seeds, a few candidates; not the benchmark"
    )
    args = ap.parse_args()
    from raukf_gym.atomic import write_text_atomic

    os.environ.setdefault("RAUKF_GYM_THREADS", "1")  # one process per core
    shared = args.shared_draws
    suite = load(shared)
    names = [s.name for s in suite.scenarios]
    seeds = args.seeds or suite.seeds
    consts = [c[0] for c in CONSTANTS]
    rules = [r[0] for r in RULES] + [r[0] for r in LOST_RULES]
    clair = [c[0] for c in CLAIRVOYANT]
    if args.quick:
        names, seeds, consts, rules, clair, args.workers = ["train_like_nominal", "gyro_bias_step"], 1, consts[:2], rules[:1] + rules[-1:], clair[:1], 1
    labels = consts + rules
    clair_names = [s for s in CLAIRVOYANT_SCENARIOS if s in names]
    dev_seeds = 2 if args.quick else DEV_SEEDS
    t0 = time.perf_counter()
    jobs = [(c, s) for s in names for c in labels] + [(c, s) for s in clair_names for c in clair]
    with ProcessPoolExecutor(args.workers) as pool:
        futures = [pool.submit(run_case, c, s, seeds, shared=shared) for c, s in jobs]
        dev_cases = DEV_CASES + (LEARNED_RUNS[:1] if args.quick else LEARNED_RUNS)
        dev_futures = [pool.submit(run_case, c, s, dev_seeds, True, shared) for s in names for c in dev_cases]
        res = [f.result() for f in futures]
        dev = {(r["case"], r["scenario"]): r for r in (f.result() for f in dev_futures)}
    el = time.perf_counter() - t0
    by = {(r["case"], r["scenario"]): r for r in res}
    mean = {c: float(np.mean([by[(c, s)]["mean"] for s in names])) for c in labels}
    best_const = consts[0]
    ref = mean[best_const]
    hindsight = {s: min(consts, key=lambda c: by[(c, s)]["mean"]) for s in names}
    hind_mean = float(np.mean([by[(hindsight[s], s)]["mean"] for s in names]))

    def cell(c: str, s: str) -> str:
        r = by[(c, s)]
        return f"{r['mean']:.3g}" + (f" ({r['lost']})" if r["lost"] else "")

    lines = [
        "# Headroom under the best constant, per validation scenario (issue 11's 0.85 x target)",
        "",
        f"Made by `python benchmarks/suite_headroom.py` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. Validation suite only "
        f"(`configs/scenarios/validation.yaml`, {seeds} paired seeds per scenario from {suite.base_seed}"
        + (", the same draws in every scenario: `--shared-draws`" if shared else f", scenario k from {suite.base_seed} + {suite.scenario_seed_stride} k")
        + "). Mean attitude RMSE [deg] "
        "over each scenario's window; lost runs in brackets (they stay in the mean). Each constant is the tuned best constant "
        "(`tuning/best_constant.json`) with the named values changed.",
        "",
        "| candidate | " + " | ".join(names) + " | suite mean | x best constant |",
        "|---|" + "---|" * (len(names) + 2),
    ]
    for c in labels:
        lines.append(f"| {c} | " + " | ".join(cell(c, s) for s in names) + f" | {mean[c]:.3g} | {mean[c] / ref:.3f} |")
    lines.append(
        "| **per-scenario best constant, in hindsight** | " + " | ".join(cell(hindsight[s], s) for s in names) + f" | {hind_mean:.3g} | {hind_mean / ref:.3f} |"
    )
    share = {s: by[(best_const, s)]["mean"] / (ref * len(names)) for s in names}
    lines += [
        "",
        "Per scenario: the best constant's share of its suite sum, and the constant that is best in hindsight.",
        "",
        "| scenario | share of the best constant's suite sum | best in hindsight | its RMSE / the best constant's |",
        "|---|---|---|---|",
    ]
    for s in names:
        lines.append(f"| {s} | {share[s]:.3f} | {hindsight[s]} | {by[(hindsight[s], s)]['mean'] / by[(best_const, s)]['mean']:.3f} |")
    lines += [
        "",
        "Clairvoyant switch at the true onset of the gyro-bias step (uses the truth: a bound on reacting to the step, not a policy). "
        "Last column: the suite mean with the best constant's values on these scenarios replaced by the switch's.",
        "",
        "| switch | " + " | ".join(clair_names) + " | suite mean | x best constant |",
        "|---|" + "---|" * (len(clair_names) + 2),
        "| none (the best constant) | " + " | ".join(cell(best_const, s) for s in clair_names) + f" | {ref:.3g} | 1.000 |",
    ]
    for c in clair:
        swapped = float(np.mean([by[(c if s in clair_names else best_const, s)]["mean"] for s in names]))
        lines.append(f"| {c} | " + " | ".join(cell(c, s) for s in clair_names) + f" | {swapped:.3g} | {swapped / ref:.3f} |")
    per_seed = np.array([by[(best_const, s)]["per_seed"] for s in names])  # scenarios x seeds
    if shared:
        seed_share = per_seed.sum(axis=0) / per_seed.sum()
        worst = int(np.argmax(seed_share))
        one_draw = (
            f"One draw sets the validation means: seed {suite.base_seed + worst} (the same orbit, initial error and noise in every "
            f"randomised scenario) holds {seed_share[worst]:.0%} of the best constant's suite sum "
            f"({', '.join(f'{v:.3g}' for v in per_seed[:, worst])} deg per scenario)."
        )
    else:
        k, i = np.unravel_index(int(np.argmax(per_seed)), per_seed.shape)
        one_draw = (
            f"With independent draws per scenario the largest single episode of the best constant ({names[k]}, seed "
            f"{suite.scenario_seeds(names[k], seeds)[i]}, {per_seed[k, i]:.3g} deg) holds {per_seed[k, i] / per_seed.sum():.0%} of its suite sum."
        )
    lines += [
        "",
        one_draw + " How often does a draw end above 1 deg? The training distribution without faults (`train_like_nominal`) on "
        f"{dev_seeds} development seeds from {seed_list(suite, 'train_like_nominal', 1, True, shared)[0]}:",
        "",
        "| constant | mean [deg] | median [deg] | runs above 1 deg | lost |",
        "|---|---|---|---|---|",
    ]
    for c in DEV_CASES:
        r = dev[(c, "train_like_nominal")] if "train_like_nominal" in names else None
        if r is None:
            continue
        v = np.array(r["per_seed"])
        lines.append(f"| {c} | {v.mean():.3g} | {np.median(v):.3g} | {int((v > 1.0).sum())} of {v.size} | {r['lost']} |")
    dev_mean = {c: float(np.mean([dev[(c, s)]["mean"] for s in names])) for c in dev_cases}
    dev_ref = dev_mean[best_const]
    dev_ci = {c: ratio_ci([dev[(c, s)]["per_seed"] for s in names], [dev[(best_const, s)]["per_seed"] for s in names]) for c in dev_cases}
    lines += [
        "",
        f"The whole suite on {dev_seeds} development seeds per scenario ("
        + ("the same in every scenario" if shared else f"scenario k from {DEV_BASE_SEED} + {DEV_STRIDE} k")
        + "): the best constant and the final model (1 M steps) of each "
        "learned run (`runs/ppo_main`). Mean attitude RMSE [deg]; the ratio is to the best constant on these seeds, with its 95 % "
        f"bootstrap CI ({BOOT_REPS} resamples of the seeds within each scenario, the same seeds for both policies).",
        "",
        "| policy | " + " | ".join(names) + " | suite mean | x best constant [95 % CI] |",
        "|---|" + "---|" * (len(names) + 2),
    ]
    for c in dev_cases:
        label = c.replace("model:results/runs/", "")
        lines.append(f"| {label} | " + " | ".join(f"{dev[(c, s)]['mean']:.3g}" + (f" ({dev[(c, s)]['lost']})" if dev[(c, s)]["lost"] else "") for s in names)
                     + f" | {dev_mean[c]:.3g} | {dev_mean[c] / dev_ref:.3f} [{dev_ci[c][0]:.3f}, {dev_ci[c][1]:.3f}] |")  # fmt: skip
    learned = [dev_mean[c] / dev_ref for c in dev_cases if c.startswith("model:")]
    lines += ["", f"The learned runs' suite ratios average {np.mean(learned):.3f} x the best constant (with three runs the IQM is the mean)."]
    lines += [
        "",
        f"A policy that knew each scenario and its best constant from the first decision would reach {hind_mean / ref:.3f} x the best "
        f"constant over this suite (target: 0.85 x). The hand rules reach "
        + ", ".join(f"{mean[r] / ref:.3f} x" for r in rules)
        + ".",
        "",
    ]
    write_text_atomic(args.out, "\n".join(lines))
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
