"""A learned choice of the filter's settings once per episode, at the end of the start-up hold,
on development seeds only.

    python benchmarks/episode_choice.py    # -> results/episode_choice.md, results/episode_choice/choosers.json (about 15 minutes on 2 cores)

``results/episode_headroom.md`` found that no one-parameter change of the re-tuned constant is
the lower on most episodes, but that the best of them, chosen per episode in hindsight, is about
0.91 x it in median: the winner depends on the episode (a lower gamma in the paper scenarios, a
lower Q ceiling under an R mismatch). Here a classifier makes that choice without hindsight:

- each setting of :data:`benchmarks.episode_headroom.CHANGES` runs as a switched policy: the
  re-tuned constant until :data:`SWITCH_S` (the start-up hold's end), then the setting; every
  episode's records before the switch are therefore the same for all of them, and the choice made
  there from those records is causal;
- features (:data:`FEATURES`): statistics of the observations the policy saw up to the switch
  (the env's observation, :mod:`raukf_gym.envs.layout`), never truth;
- training: :data:`N_TRAIN` episodes of ``configs/scenarios/train_flatline.yaml`` (seeds from
  :data:`TRAIN_SEED_BASE`, in no suite and in no development seed set), every setting on each;
  per setting, a classifier (:func:`raukf_gym.trees.fit_classifier`) of "the setting's RMSE over
  the scored window [T/4, T) is below the re-tuned constant's", each episode weighted by
  |log10 of the ratio| (truth: labels and weights only);
- the choice (:class:`EpisodeChoicePolicy`, a policy of the env like any other: it reads only its
  observations): the setting with the highest probability where it is at least the row's
  threshold, else the re-tuned constant; and the cross-checked pair of that choice (first) with
  the guarded shipped constant (second), the smaller innovations over 1000 s where they disagree
  (the twenty-second pass's choice, :func:`raukf_gym.evaluation.cross_checked_records`).

Then development seed sets A-D of ``benchmarks/jump_guard.py`` (A and B: the validation suite's
11 scenarios; C and D: a magnetometer fault or a trained gyro fault in every episode; the
twenty-fourth pass ran C and D after A and B) in the filter with the check: the tables of ``results/episode_headroom.md`` for the
choice, the paired test against both constants, and the per-scenario ratios of the RMSE and the
fault-window maximum; beside them the pair of the two constants (the twenty-second pass's, the
re-tuned one first). Nothing here is shipped: a development measurement.
"""

from __future__ import annotations

import functools
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from benchmarks.campaign_args import dev_command, parse_dev_args  # noqa: E402
from benchmarks.episode_headroom import CHANGES, HINDSIGHT, filter_specs, scenario_rows, with_hindsight  # noqa: E402
from benchmarks.flatline import N_TEST_DRAWS, PAIR_TOLERANCE_DEG, TEST_SEEDS_PER_SCENARIO, paired_episode_rows, two_constants_rows  # noqa: E402
from benchmarks.innovation_select import CHOSEN_WINDOW_S, flatline_env  # noqa: E402
from benchmarks.jump_guard import SEED_SETS, suite_for  # noqa: E402

TRAIN_ENV = os.path.join(REPO, "configs", "scenarios", "train_flatline.yaml")
TRAIN_SEED_BASE = 1_800_000_000
N_TRAIN = 256  # training episodes
CHUNK = 16  # episodes per rollout job
SWITCH_S = 4000.0  # [s] the start-up hold of train_flatline.yaml: the choice is made here
FEATURE_WINDOW_S = 2000.0  # [s] the trailing statistics' window before the switch
THRESHOLDS = (0.5, 0.7)  # the choice's probability thresholds, one row each
TREE_KWARGS = {"max_depth": 2, "n_trees": 100, "learning_rate": 0.05, "min_samples_leaf": 10}
QUICK_CHANGES = ("gamma x 0.5", "q_max_ratio x 0.5")
#: the observation entries whose means over the last :data:`FEATURE_DECISIONS` decisions before the switch are inputs
MEAN_ENTRIES = (
    "nis_mean", "flagged_fraction", "nu_std_x", "nu_std_y", "nu_std_z", "log_p_attitude", "log_p_gyro_bias", "log_q_attitude",
    "log_q_gyro_bias", "field_magnitude", "mag_residual_rms", "pf_locked", "gyro_bias_move", "mag_bias_move",
)  # fmt: skip
FEATURE_DECISIONS = 20  # 2000 s of 100-s decisions
#: the choosers' inputs, per episode, from the observations up to the switch
FEATURES = (
    *(f"mean {e} over the last {FEATURE_DECISIONS} decisions" for e in MEAN_ENTRIES),
    "mean |mag_residual_mean| over them",
    "nis_mean_slow at the switch",
    "anomaly_time at the switch",
    "process-fault detections before the switch (sum of pf_detections)",
)
PAIR_TOLERANCES_DEG = (0.2, 1.0)  # the pair of the p >= THRESHOLDS[0] choice, one row each


def choice_label(threshold: float) -> str:
    return f"the learned choice at {SWITCH_S:g} s (probability >= {threshold:g})"


def features(hold_obs: np.ndarray) -> np.ndarray:
    """:data:`FEATURES` ``(n, len(FEATURES))`` from the observations ``(decisions, n, N_OBS)`` up to the switch."""
    from raukf_gym.envs.layout import OBS_INDEX

    recent = hold_obs[-FEATURE_DECISIONS:]
    cols = [np.mean(recent[:, :, OBS_INDEX[e]], axis=0) for e in MEAN_ENTRIES]
    cols += [np.mean(np.abs(recent[:, :, OBS_INDEX["mag_residual_mean"]]), axis=0)]
    cols += [hold_obs[-1, :, OBS_INDEX["nis_mean_slow"]], hold_obs[-1, :, OBS_INDEX["anomaly_time"]], np.sum(hold_obs[:, :, OBS_INDEX["pf_detections"]], axis=0)]
    return np.nan_to_num(np.stack(cols, axis=1).astype(float), nan=0.0, posinf=0.0, neginf=0.0)


class SwitchedPolicy:
    """``first`` until ``switch_s`` of each episode, then ``then`` (SB3's ``predict``; the decision
    count is the state). Keeps the observations up to the switch (``hold_obs``) for :func:`features`."""

    variant = "raukf"

    def __init__(self, first, then, switch_s: float, decision_interval_s: float):
        self.first, self.then = first, then
        self.switch_decision = int(round(switch_s / decision_interval_s))
        self.hold_obs: list[np.ndarray] = []

    def then_action(self, obs: np.ndarray) -> np.ndarray:
        return self.then.predict(obs)[0]

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(observation)
        k = np.zeros(obs.shape[0], dtype=np.int64) if state is None else np.where(episode_start, 0, state)
        if state is None or np.all(episode_start):
            self.hold_obs = []
        if k[0] <= self.switch_decision:  # every slot of a batch starts together
            self.hold_obs.append(obs.astype(float))
        a_first = self.first.predict(obs)[0]
        if k[0] < self.switch_decision:
            return a_first, k + 1
        return np.where((k >= self.switch_decision)[:, None], self.then_action(obs), a_first), k + 1


class EpisodeChoicePolicy(SwitchedPolicy):
    """The re-tuned constant until the switch; there, per slot, the setting the choosers rate most
    probably better than it, where that probability is at least ``threshold`` (else the re-tuned
    constant), kept to the episode's end. Reads its observations only (``picks``: what it chose)."""

    def __init__(self, retuned, settings: dict, choosers: dict, threshold: float, decision_interval_s: float):
        super().__init__(retuned, None, SWITCH_S, decision_interval_s)
        self.settings, self.choosers, self.threshold = settings, choosers, threshold
        self.picks: list[str] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if state is None or np.all(episode_start):
            self.picks = []  # a new episode chooses again
        return super().predict(observation, state, episode_start, deterministic)

    def then_action(self, obs: np.ndarray) -> np.ndarray:
        if not self.picks:
            x = features(np.array(self.hold_obs))
            prob = np.stack([self.choosers[lab].probability(x) for lab in self.settings], axis=1)
            names = list(self.settings)
            best = np.argmax(prob, axis=1)
            self.picks = [names[j] if prob[i, j] >= self.threshold else "re-tuned constant" for i, j in enumerate(best)]
        actions = {lab: p.predict(obs)[0] for lab, p in self.settings.items()} | {"re-tuned constant": self.first.predict(obs)[0]}
        return np.stack([actions[p][i] for i, p in enumerate(self.picks)])


def switched_runs(cfg, seeds, changes, reduce, scenario_fn=None) -> dict:
    """label -> ``reduce(label, core, records)`` of the shipped constant, the re-tuned one and each
    change switched in at :data:`SWITCH_S` (one run's records at a time in memory)."""
    from raukf_gym.evaluation import policy_from_spec, run_episodes

    specs = filter_specs(changes)
    retuned = policy_from_spec(specs["re-tuned constant"], cfg)
    out = {}
    for lab, spec in specs.items():
        policy = policy_from_spec(spec, cfg)
        if lab != "constant":  # the re-tuned constant switched to itself: its observations are kept
            policy = SwitchedPolicy(retuned, policy, SWITCH_S, cfg.decision_interval_s)
        out[lab] = reduce(lab, policy, *run_episodes(cfg, policy, seeds, scenario_fn))
    return out


def scored_rmse(rec: np.ndarray, n_samples: int) -> float:
    """RMSE [deg] over the scored window [T/4, T) of a training episode; a sample without an estimate counts as lost."""
    from raukf_gym.evaluation import nan_padded
    from raukf_gym.filter import kernel as K
    from raukf_gym.metrics import lost_filled

    return float(np.sqrt(np.mean(lost_filled(nan_padded(rec, n_samples)[n_samples // 4 :, K.REC_ERR]) ** 2)))


def rollout_chunk(chunk: int, changes: tuple[str, ...]) -> dict:
    """One chunk of training episodes: features (re-tuned constant before the switch) and every setting's scored RMSE."""
    from raukf_gym.envs.config import env_config_from

    cfg = env_config_from(env_config_from(TRAIN_ENV), record=True)
    seeds = [TRAIN_SEED_BASE + CHUNK * chunk + i for i in range(CHUNK)]
    x = []

    def reduce(lab, policy, core, recs):
        if lab == "re-tuned constant":
            x.extend(features(np.array(policy.hold_obs)))
        return [scored_rmse(r, core.n_samples) for r in recs]

    rmse = switched_runs(cfg, seeds, changes, reduce)
    return {"x": np.array(x), "rmse": rmse}


def fit_choosers(examples: list[dict], changes: tuple[str, ...]) -> dict:
    """Per change, the classifier of "below the re-tuned constant's RMSE" (weights |log10 ratio|, mean 1);
    a change that is below it on every training episode or on none gets no classifier."""
    from raukf_gym.trees import fit_classifier

    x = np.concatenate([e["x"] for e in examples])
    base = np.concatenate([e["rmse"]["re-tuned constant"] for e in examples])
    out = {}
    for lab in changes:
        log_ratio = np.log10(np.concatenate([e["rmse"][lab] for e in examples]) / base)
        w = np.abs(log_ratio)
        if np.all(log_ratio < 0) or not np.any(log_ratio < 0):
            continue  # one class only: nothing to learn, and the change is never chosen
        out[lab] = fit_classifier(x, log_ratio < 0, w / max(float(np.mean(w)), 1e-300), 0, **TREE_KWARGS)
    return out


def pair_label(first: str, tolerance_deg: float) -> str:
    return f"pair of {first} and the guarded constant, {tolerance_deg:g} deg"


def dev_cell(scenario: str, n_seeds: int, base_seed: int, extra: bool, changes: tuple[str, ...], choosers_json: dict) -> list[dict]:
    """The constants, the switched settings, the choices and their pairs on one scenario's first
    ``n_seeds`` development seeds. Each choice is its own run of :class:`EpisodeChoicePolicy`; its
    RMSE on every episode must be that of the switched run of the setting it picked (checked)."""
    from raukf_gym.evaluation import cross_checked_records, policy_from_spec, run_episodes, run_metrics, scenario_draw
    from raukf_gym.trees import BoostedTrees

    choosers = {lab: BoostedTrees.from_json(j) for lab, j in choosers_json.items()}
    suite = suite_for(base_seed, extra)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    cfg = flatline_env(suite, sc)
    seeds = suite.scenario_seeds(scenario, n_seeds)
    draw = scenario_draw(cfg, sc.faults)
    kept: dict[str, list] = {}

    def result(lab, core, recs):
        rows = run_metrics(sc, core, recs)
        return {"label": lab, "scenario": scenario, "rmse": [r["attitude_rmse_deg"] for r in rows], "fw_max": [r["fault_window_max_deg"] for r in rows]}

    def reduce(lab, policy, core, recs):
        if lab == "re-tuned constant":
            kept[lab] = recs
        return result(lab, core, recs)

    out = switched_runs(cfg, seeds, changes, reduce, draw)
    core, second = run_episodes(cfg, policy_from_spec("best_constant,nis_jump=6.3", cfg), seeds, draw)
    out["guarded constant"] = result("guarded constant", core, second)
    window = int(round(CHOSEN_WINDOW_S / cfg.scenario.dt_s))

    def pair(lab, first, tolerance_deg):
        picked = [cross_checked_records(a, b, tolerance_deg, core.n_samples, window)[0] for a, b in zip(first, second, strict=True)]
        out[lab] = result(lab, core, picked)

    specs = filter_specs(changes)
    retuned = policy_from_spec(specs["re-tuned constant"], cfg)
    settings = {lab: policy_from_spec(specs[lab], cfg) for lab in choosers}
    pair(pair_label("the re-tuned constant", PAIR_TOLERANCE_DEG), kept["re-tuned constant"], PAIR_TOLERANCE_DEG)
    for threshold in THRESHOLDS:
        policy = EpisodeChoicePolicy(retuned, settings, choosers, threshold, cfg.decision_interval_s)
        core_c, recs = run_episodes(cfg, policy, seeds, draw)
        lab = choice_label(threshold)
        out[lab] = result(lab, core_c, recs) | {"picks": policy.picks}
        switched = [out[p]["rmse"][i] for i, p in enumerate(policy.picks)]
        if not np.allclose(out[lab]["rmse"], switched, rtol=1e-9, equal_nan=True):
            raise RuntimeError(f"{scenario}: the choice's episodes differ from the switched runs of its picks")
        if threshold == THRESHOLDS[0]:
            for tolerance_deg in PAIR_TOLERANCES_DEG:
                pair(pair_label(f"the learned choice (probability >= {threshold:g})", tolerance_deg), recs, tolerance_deg)
    return list(out.values())


def main() -> None:
    ap, args = parse_dev_args(
        __doc__.split("\n\n")[0],
        os.path.join(REPO, "results", "episode_choice.md"),
        "a smoke run (tests): 1 rollout chunk, two changes, 2 seeds of one scenario of the first seed set; not the benchmark",
    )
    from raukf_gym.atomic import write_json_atomic, write_text_atomic

    changes = QUICK_CHANGES if args.quick else tuple(CHANGES)
    n_chunks = 1 if args.quick else N_TRAIN // CHUNK
    n_draws = 20 if args.quick else N_TEST_DRAWS
    choosers_path = os.path.join(os.path.splitext(args.out)[0], "choosers.json")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        examples = list(pool.map(functools.partial(rollout_chunk, changes=changes), range(n_chunks)))
        choosers = fit_choosers(examples, changes)
        t_fit = time.perf_counter() - t0
        seed_sets = [(SEED_SETS[0][0], 2, SEED_SETS[0][2], False)] if args.quick else SEED_SETS
        choosers_json = {lab: c.to_json() for lab, c in choosers.items()}
        sections = []
        for name, n, base, extra in seed_sets:
            scenarios = ["r_mismatch"] if args.quick else [s.name for s in suite_for(base, extra).scenarios]
            res = [r for f in [pool.submit(dev_cell, sc, n, base, extra, changes, choosers_json) for sc in scenarios] for r in f.result()]
            res = with_hindsight(res, scenarios, changes)
            by = {(r["label"], r["scenario"]): r for r in res}
            choices = [choice_label(t) for t in THRESHOLDS]
            pairs = [pair_label("the re-tuned constant", PAIR_TOLERANCE_DEG)]
            pairs += [pair_label(f"the learned choice (probability >= {THRESHOLDS[0]:g})", t) for t in PAIR_TOLERANCES_DEG]
            pick_rows = [
                f"| {lab} | "
                + " | ".join(f"`{sc}`: " + ", ".join(f"{p} {by[(lab, sc)]['picks'].count(p)}" for p in dict.fromkeys(by[(lab, sc)]["picks"])) for sc in scenarios)
                + " |"
                for lab in choices
            ]
            sections += [
                "",
                f"## Seed set {name}, {n} seeds per scenario",
                "",
                "Against the re-tuned constant, per scenario: the episodes with the lower / the higher RMSE, and the median per-episode ratio.",
                "",
                *scenario_rows(res, scenarios, [*changes, *choices, *pairs]),
                "",
                "The paired test over the set:",
                "",
                *paired_episode_rows(res, scenarios, ["re-tuned constant", "guarded constant", *choices, *pairs, HINDSIGHT], n_draws),
                "",
                "The mean RMSE / the reference's, then the mean fault-window maximum / the reference's where the scenario has a fault:",
                "",
                *two_constants_rows(res, scenarios, ["constant", "re-tuned constant", "guarded constant", *choices, *pairs]),
                "",
                "What each choice picked (episodes):",
                "",
                "| choice | per scenario |",
                "|---|---|",
                *pick_rows,
            ]
    el = time.perf_counter() - t0
    cmd = dev_command(ap, args, "episode_choice.py")
    lines = [
        "# A learned choice of the settings once per episode (development seeds)",
        "",
        f"Made by `{cmd}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s ({t_fit:.0f} s of it the rollouts and the fit). All in the filter with "
        f"the flat-line check. Each change of the re-tuned constant (`results/episode_headroom.md`) runs switched in at {SWITCH_S:g} s, the "
        "re-tuned constant before; per change a classifier (gradient-boosted trees "
        f"{TREE_KWARGS}, fitted on {n_chunks * CHUNK} episodes of `{os.path.relpath(TRAIN_ENV, REPO)}`; `{os.path.relpath(choosers_path, REPO)}`) "
        "of whether it beats the re-tuned constant on the episode, from the re-tuned constant's records before the switch: "
        + "; ".join(FEATURES)
        + ". The choice takes the most probable change where its probability reaches the row's threshold, else the re-tuned constant. "
        "A pair (`pair of X and the guarded constant, T deg`): X's filter first, the guarded shipped constant's second, X's estimate "
        f"while the two are within T deg, else that of the filter whose innovations had the smaller mean square over the last {CHOSEN_WINDOW_S:g} s "
        "(the twenty-second pass's `,select_window_s=1000`). "
        "The hindsight row is not a policy (each episode's smallest RMSE of the switched changes and the re-tuned constant). The paired "
        "test as in `results/innovation_select.md`: the two-sided Wilcoxon p, the episodes lower / higher, the median per-episode "
        f"ratio, and the share of {n_draws} draws of {TEST_SEEDS_PER_SCENARIO} seeds per scenario (the test suite's size) on which the "
        "suite-mean target holds (ratio of means <= 0.85, p < 0.01, the mean and the signed ranks lower). Development seeds only, in no suite.",
        *sections,
    ]
    os.makedirs(os.path.dirname(choosers_path), exist_ok=True)
    write_json_atomic(
        choosers_path,
        {"choosers": choosers_json, "features": list(FEATURES), "switch_s": SWITCH_S, "tree_kwargs": TREE_KWARGS, "train_env": os.path.relpath(TRAIN_ENV, REPO)},
    )
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} and {choosers_path} ({el:.0f} s)")


if __name__ == "__main__":
    main()
