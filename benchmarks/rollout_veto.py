"""A learned veto on the NIS-jump guard: rollout classification over the best constant, three training seeds.

The guard (``best_constant,nis_jump=6.3``, :class:`raukf_gym.evaluation.JumpGuardPolicy`) takes
the chi-square threshold off for 1000 s after a jump of the interval NIS; on the third holdout
it also did so when a magnetometer axis read zero or stuck, and lost there. Here a classifier
learns, from the observation alone, which triggers to let stand: one step of rollout
classification policy iteration (Lagoudakis and Parr, ICML 2003) over the best constant, with
the two actions "keep the constant" and "threshold at the top of its range for 1000 s (dropped
at once when the field magnitude is unhealthy)".

    python benchmarks/rollout_veto.py train   # rollouts and the three classifiers -> results/rollout_veto/ (about 15 minutes on 2 cores)
    python benchmarks/rollout_veto.py dev     # constant, guard, guard + veto on development seeds -> results/rollout_veto.md
    python benchmarks/rollout_veto.py suite --suite configs/scenarios/validation.yaml --seeds 20 --out results/validation_rollout_veto

Training seed s: episodes of the training distribution with gyro-bias steps up to 120 deg/h
(``configs/scenarios/train_rmse_gain_cost_2_wide_gyro.yaml``), seeds 1,500,000,000 +
1,000,000 c + i for the chunks c = 3 s, 3 s + 1, 3 s + 2 (2000 episodes each), above every
suite's seeds. The best constant runs each episode; every decision after the start-up hold
whose interval NIS is at least twice its slow mean with the field magnitude healthy is a
candidate (at most six an episode, drawn with the training seed), and the episode is run again
with the threshold taken off there. The label is the change of the episode's RMSE (deg, over the
last three quarters of the episode): the classifier (gradient-boosted trees of depth 2,
:mod:`raukf_gym.trees`, fitted by scikit-learn) predicts whether it is a gain, each example
weighted by its size, from that interval's observation and the one before (truth only in the
labels). The veto lets a guard trigger stand where its probability is above 0.5
(:class:`raukf_gym.evaluation.VetoedJumpGuardPolicy`).

``dev``: the validation suite's scenarios on development seeds (the guard's seed sets of
``benchmarks/jump_guard.py``). ``suite``: any suite's own seeds, the output of ``raukf-gym
evaluate`` (summary.md with the targets, the across-seed IQM and CIs, runs.csv) for paper, the
best constant, the guard on it and the vetoed guard of every training seed (``learned``). With
``--inner model:RUN_SET[,option=value]`` (a multi-seed training) the guard and the vetoed guard
sit on that run set's run of each training seed instead of on the constant (``learned:<name>,...``).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from benchmarks.campaign_args import constant_values, fail, ratio_rows, run_set_specs  # noqa: E402

TRAIN_ENV = os.path.join(REPO, "configs", "scenarios", "train_rmse_gain_cost_2_wide_gyro.yaml")
CONSTANT = os.path.join(REPO, "results", "tuning", "best_constant.json")
OUT_DIR = os.path.join(REPO, "results", "rollout_veto")
TRAIN_SEEDS = (0, 1, 2)
CHUNKS_PER_SEED = 3
EPISODES_PER_CHUNK = 2000
MAX_CANDIDATES = 6  # per episode
CANDIDATE_JUMP = float(np.log10(2.0))  # nis_mean - nis_mean_slow at or above this
WINDOW = 10  # decisions the threshold stays off (1000 s at 100 s a decision)
GUARD = 6.3
TREE_KWARGS = {"max_depth": 2, "n_trees": 100, "learning_rate": 0.05, "min_samples_leaf": 20}


def chunk_seed(chunk: int, i: int) -> int:
    return 1_500_000_000 + 1_000_000 * chunk + i


def train_env():
    from raukf_gym.envs.config import env_config_from

    base = env_config_from(TRAIN_ENV)
    return env_config_from(base, record=True, reward=dataclasses.replace(base.reward, kind="log_error"))


def healthy(obs: np.ndarray) -> np.ndarray:
    """The guard's field-magnitude gate, row by row."""
    from raukf_gym.evaluation import JumpGuardPolicy, field_magnitude_healthy

    return field_magnitude_healthy(obs, JumpGuardPolicy.MEAN_GATE, JumpGuardPolicy.RMS_GATE)


class ThresholdOffAt:
    """Action 0 (the best constant) on every slot, the threshold at +1 from decision ``starts[i]``
    for ``WINDOW`` decisions (never for -1), dropped at once on an unhealthy field magnitude;
    records the observations when asked."""

    variant = "raukf"
    name = "threshold_off_at"

    def __init__(self, n_actions: int, column: int, starts, record: bool = False):
        self.starts = np.asarray(starts, dtype=np.int64)
        self.n_actions, self.column = n_actions, column
        self.decision = 0
        self.left = np.zeros(len(self.starts), dtype=np.int64)
        self.observations: list[np.ndarray] | None = [] if record else None

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float32)
        if self.observations is not None:
            self.observations.append(obs.copy())
        self.left = np.where(self.decision == self.starts, WINDOW, np.where(healthy(obs), self.left, 0))
        action = np.zeros((len(self.starts), self.n_actions), dtype=np.float32)
        action[self.left > 0, self.column] = 1.0
        self.left = np.maximum(self.left - 1, 0)
        self.decision += 1
        return action, None


def episode_rmse(core, recs) -> np.ndarray:
    """Per episode: the RMSE [deg] over its last three quarters (lost samples filled)."""
    from raukf_gym.evaluation import nan_padded
    from raukf_gym.filter import kernel as K
    from raukf_gym.metrics import lost_filled

    n = core.n_samples
    t = (np.arange(n) + 1) * core.cfg.scenario.dt_s
    window = t > core.cfg.episode_duration_s / 4.0
    out = []
    for rec in recs:
        rec = nan_padded(rec, n)
        out.append(float(np.sqrt(np.mean(lost_filled(rec[window, K.REC_ERR]) ** 2))))
    return np.array(out)


def rollout_chunk(chunk: int, n_episodes: int, seed: int, batch: int = 64) -> dict:
    """One chunk's examples: features (this interval's observation and the one before), the RMSE
    gain [deg] of taking the threshold off there, and the candidates' episode and decision."""
    from raukf_gym.envs.layout import O_NIS_MEAN, O_NIS_SLOW
    from raukf_gym.evaluation import run_episodes

    cfg = train_env()
    names = cfg.action.learned()
    column = names.index("chi2_threshold")
    hold = int(round(cfg.startup_hold_s / cfg.decision_interval_s))
    rng = np.random.default_rng([seed, chunk])
    seeds = [chunk_seed(chunk, i) for i in range(n_episodes)]
    base_rmse, observations = [], []
    for lo in range(0, n_episodes, batch):
        part = seeds[lo : lo + batch]
        pol = ThresholdOffAt(len(names), column, [-1] * len(part), record=True)
        core, recs = run_episodes(cfg, pol, part)
        base_rmse.append(episode_rmse(core, recs))
        observations.append(np.stack(pol.observations, axis=1))  # (episodes, decisions, N_OBS)
    base = np.concatenate(base_rmse)
    obs = np.concatenate(observations)
    cands = []
    for i in range(n_episodes):
        jump = obs[i, :, O_NIS_MEAN] - obs[i, :, O_NIS_SLOW]
        ks = [k for k in np.nonzero((jump >= CANDIDATE_JUMP) & healthy(obs[i]))[0] if hold <= k < obs.shape[1] - 1]
        if len(ks) > MAX_CANDIDATES:
            ks = sorted(rng.choice(ks, MAX_CANDIDATES, replace=False))
        cands += [(i, int(k)) for k in ks]
    branch = np.zeros(len(cands))
    for lo in range(0, len(cands), batch):
        part = cands[lo : lo + batch]
        pol = ThresholdOffAt(len(names), column, [k for _, k in part])
        core, recs = run_episodes(cfg, pol, [seeds[i] for i, _ in part])
        branch[lo : lo + len(part)] = episode_rmse(core, recs)
    ep = np.array([i for i, _ in cands], dtype=np.int64)
    k = np.array([k for _, k in cands], dtype=np.int64)
    x = np.concatenate([obs[ep, k], obs[ep, k - 1]], axis=1) if cands else np.zeros((0, 2 * obs.shape[2]))
    return {"x": x, "gain": base[ep] - branch, "episode": ep, "decision": k, "episodes": n_episodes, "base_rmse_mean": float(base.mean())}


def veto_path(out_dir: str, seed: int) -> str:
    return os.path.join(out_dir, f"veto_seed{seed}.json")


def train(args) -> None:
    from raukf_gym.atomic import write_json_atomic, write_text_atomic
    from raukf_gym.trees import fit_classifier

    n_eps = 16 if args.quick else EPISODES_PER_CHUNK
    seeds = TRAIN_SEEDS[:1] if args.quick else TRAIN_SEEDS
    jobs = [(s, CHUNKS_PER_SEED * s + c) for s in seeds for c in range(CHUNKS_PER_SEED)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        chunks = list(pool.map(rollout_chunk, [c for _, c in jobs], [n_eps] * len(jobs), [s for s, _ in jobs]))
    el = time.perf_counter() - t0
    lines = ["| training seed | episodes | candidates | gains > 0 | sum of gains > 0 [deg] | sum of losses [deg] | trees |", "|---|---|---|---|---|---|---|"]
    written = {}
    for s in seeds:
        mine = [ch for (js, _), ch in zip(jobs, chunks) if js == s]
        x = np.concatenate([ch["x"] for ch in mine])
        gain = np.concatenate([ch["gain"] for ch in mine])
        if len(gain) < 2 or len(set((gain > 0).tolist())) < 2:
            fail(f"error: training seed {s}: {len(gain)} candidates, not both gains and losses; nothing written")
        trees = fit_classifier(x, gain > 0, np.abs(gain) / np.abs(gain).mean(), seed=s, **TREE_KWARGS)
        training = {
            "seed": s, "chunks": [c for js, c in jobs if js == s], "episodes": int(sum(ch["episodes"] for ch in mine)), "candidates": int(len(gain)),
            "features": "observation of the interval, then of the interval before (2 x N_OBS)",
            "label": "episode RMSE gain of taking the threshold off [deg] > 0, weighted by its size",
            "tree_kwargs": TREE_KWARGS, "candidate_jump_log10": CANDIDATE_JUMP, "max_candidates": MAX_CANDIDATES, "window_decisions": WINDOW,
            "env": os.path.relpath(TRAIN_ENV, REPO),
        }  # fmt: skip
        written[veto_path(args.out, s)] = {**trees.to_json(), "training": training}
        cells = [s, training["episodes"], len(gain), f"{(gain > 0).mean():.3f}", f"{gain[gain > 0].sum():.1f}", f"{gain[gain < 0].sum():.1f}", len(trees.trees)]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    os.makedirs(args.out, exist_ok=True)
    for path, data in written.items():
        write_json_atomic(path, data)
    cmd = "python benchmarks/rollout_veto.py train" + (" --quick" if args.quick else "")
    text = [f"# Rollouts and veto classifiers\n\nMade by `{cmd}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s (rollouts).\n", *lines]
    write_text_atomic(os.path.join(args.out, "README.md"), "\n".join(text) + "\n")
    print(f"wrote {', '.join(sorted(written))} ({el:.0f} s)")


def load_veto(path: str):
    from raukf_gym.trees import BoostedTrees
    from raukf_gym.validation import ConfigError

    try:
        with open(path) as fh:
            data = json.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: not found (python benchmarks/rollout_veto.py train writes it)") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: not a JSON file ({type(exc).__name__})") from None
    return BoostedTrees.from_json(data, path)


@dataclasses.dataclass(frozen=True)
class Entry:
    """One policy run of a campaign: its table label, the spec of the policy under the guard,
    the guard (``none``, ``plain`` or ``veto``), the veto's classifier file and the training seed."""

    label: str
    base: str
    guard: str = "none"
    veto_file: str | None = None
    train_seed: int | None = None


def make_policy(entry: Entry, env_cfg):
    from raukf_gym.evaluation import JumpGuardPolicy, VetoedJumpGuardPolicy, policy_from_spec

    base = policy_from_spec(entry.base, env_cfg)
    if entry.guard == "none":
        return base
    own = base.adapt_env(env_cfg) if hasattr(base, "adapt_env") else env_cfg  # a learned run's own action mapping
    args = (base, GUARD, own.action.learned(), own.decision_interval_s, own.startup_hold_s)
    return JumpGuardPolicy(*args) if entry.guard == "plain" else VetoedJumpGuardPolicy(*args, load_veto(entry.veto_file))


def run_job(suite, scenario: str, entry: Entry, seeds: list[int]) -> dict:
    from raukf_gym.evaluation import run_scenario

    sc = next(s for s in suite.scenarios if s.name == scenario)
    made = []

    def make(env_cfg):
        made.append(make_policy(entry, env_cfg))
        return made[-1]

    rows = run_scenario(suite, sc, make, entry.label, seeds)
    p = made[0]
    for r in rows:
        r["train_seed"] = "" if entry.train_seed is None else int(entry.train_seed)
    return {"rows": rows, "on": p.decisions_on / p.decisions if getattr(p, "decisions", 0) else 0.0, "vetoed": (getattr(p, "vetoed", 0), getattr(p, "triggers", 0))}


def policy_runs(veto_dir: str, quick: bool, inner: str | None = None) -> list[Entry]:
    """The constant, the guard on it, and the vetoed guard of every training seed (``learned``) on
    the constant or, with ``inner`` (``model:RUN_SET[,option=...]``, a multi-seed training), on
    that run set's run of the same training seed, beside the same runs under the plain guard."""
    from raukf_gym.evaluation import split_model_spec
    from raukf_gym.validation import ConfigError

    seeds = TRAIN_SEEDS[:1] if quick else TRAIN_SEEDS
    const = f"best_constant:{CONSTANT}"
    out = [Entry("best_constant", const), Entry(f"best_constant,nis_jump={GUARD}", const, "plain")]
    for s in seeds:
        load_veto(veto_path(veto_dir, s))  # a missing or broken classifier stops here, before any episode
    if inner is None:
        return out + [Entry("learned", const, "veto", veto_path(veto_dir, s), s) for s in seeds]
    runs = run_set_specs(inner)
    missing = [s for s in seeds if s not in runs]
    if missing:
        raise ConfigError(f"--inner {inner!r}: no run of training seed {missing} (it has {sorted(k for k in runs if k is not None)})")
    path = split_model_spec(inner)[0]
    name = os.path.basename(os.path.normpath(path)) + inner[6 + len(path) :]
    return out + [Entry(f"learned:{name},nis_jump={GUARD}", runs[s], "plain", None, s) for s in seeds] + [
        Entry(f"learned:{name},nis_jump={GUARD},veto", runs[s], "veto", veto_path(veto_dir, s), s) for s in seeds
    ]


def dev(args) -> None:
    from benchmarks.jump_guard import SEED_SETS, suite_for
    from raukf_gym.atomic import write_text_atomic
    from raukf_gym.validation import ConfigError

    try:
        runs = policy_runs(args.veto_dir, args.quick, args.inner)
    except ConfigError as exc:
        fail(f"error: {exc}")
    seed_sets = [(SEED_SETS[0][0], 1, SEED_SETS[0][2], False)] if args.quick else SEED_SETS
    t0 = time.perf_counter()
    sections = []
    with ProcessPoolExecutor(args.workers) as pool:
        for name, n, base, extra in seed_sets:
            suite = suite_for(base, extra)
            scenarios = [s.name for s in suite.scenarios]
            jobs = list(itertools.product(runs, scenarios))
            futs = [pool.submit(run_job, suite, sc, e, suite.scenario_seeds(sc, n)) for e, sc in jobs]
            by = {}
            for (e, sc), fu in zip(jobs, futs):
                res = fu.result()
                key = "constant" if e.label == "best_constant" else (f"{e.label}, training seed {e.train_seed}" if e.train_seed is not None else "guard")
                by[(key, sc)] = {"rmse": [r["attitude_rmse_deg"] for r in res["rows"]], "fw_max": [r["fault_window_max_deg"] for r in res["rows"]], "on": res["on"]}
            labels = list(dict.fromkeys(k for k, _ in by))
            sections += ["", f"## Seed set {name}, {n} seeds per scenario", "",
                         "| policy | suite mean [deg] (x constant) | " + " | ".join(f"`{sc}`" for sc in scenarios) + " |", "|" + "---|" * (2 + len(scenarios)),
                         *ratio_rows(by, labels, scenarios, on_digits=3)]  # fmt: skip
    el = time.perf_counter() - t0
    cmd = "python benchmarks/rollout_veto.py dev" + (f" --inner {args.inner}" if args.inner else "") + (f" --out {args.out}" if args.out else "")
    cmd += " --quick" if args.quick else ""
    head = [
        "# The NIS-jump guard with a learned veto, on development seeds",
        "",
        f"Made by `{cmd}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. The best constant, the guard on it (`best_constant,nis_jump={GUARD}`) "
        "and the guard whose triggers the classifier of each training seed may veto (`benchmarks/rollout_veto.py`'s docstring). Cells: "
        "the mean RMSE / the constant's, then the mean fault-window maximum / the constant's where the scenario has a fault, then the "
        "share of decisions with the threshold off. Development seeds only, in no suite: the guard's seed sets (`results/jump_guard.md`), whose "
        "labels say when the guard saw them; the classifiers saw none of them.",
    ]
    write_text_atomic(args.out or os.path.join(REPO, "results", "rollout_veto.md"), "\n".join(head + sections) + "\n")
    print(f"wrote {args.out or 'results/rollout_veto.md'} ({el:.0f} s)")


def suite_campaign(args) -> None:
    from raukf_gym.evaluation import load_suite, write_outputs
    from raukf_gym.paths import check_out_dir
    from raukf_gym.validation import ConfigError

    try:
        suite = load_suite(args.suite)
        runs = policy_runs(args.veto_dir, args.quick, args.inner)
        n = 1 if args.quick else args.seeds
        scenario_seeds = {sc.name: suite.scenario_seeds(sc.name, n) for sc in suite.scenarios}
        out = check_out_dir(args.out, force=False)
    except ConfigError as exc:
        fail(f"error: {exc}")
    runs = [Entry("paper", "paper"), *runs]
    t0 = time.perf_counter()
    jobs = list(itertools.product(suite.scenarios, runs))
    with ProcessPoolExecutor(args.workers) as pool:
        futs = [pool.submit(run_job, suite, sc.name, e, scenario_seeds[sc.name]) for sc, e in jobs]
        results = [fu.result() for fu in futs]
    el = time.perf_counter() - t0
    rows = [r for res in results for r in res["rows"]]
    cmd = f"python benchmarks/rollout_veto.py suite --suite {args.suite} --seeds {n} --out {args.out}"
    cmd += (f" --inner {args.inner}" if args.inner else "") + (" --quick" if args.quick else "")
    write_outputs(rows, suite, out, cmd, el)
    vetoed = {f"{e.label}/{sc.name}#{e.train_seed}": res["vetoed"] for (sc, e), res in zip(jobs, results) if e.guard == "veto"}
    from raukf_gym.atomic import write_json_atomic

    write_json_atomic(os.path.join(out, "vetoed.json"), {"vetoed_of_triggers": vetoed, "command": cmd})
    print(f"wrote {out} ({el:.0f} s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mode", choices=("train", "dev", "suite"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--veto-dir", default=OUT_DIR, help="where train wrote the classifiers (dev, suite)")
    ap.add_argument("--out", default=None, help="train: the classifiers' folder (default results/rollout_veto); dev: the table; suite: the campaign folder")
    ap.add_argument("--suite", default=os.path.join(REPO, "configs", "scenarios", "validation.yaml"))
    ap.add_argument("--seeds", type=int, default=20, help="suite: seeds per scenario")
    ap.add_argument(
        "--inner", default=None, help="dev, suite: model:RUN_SET[,option=value], a multi-seed training whose run of each training seed goes under the guard and the veto"
    )
    ap.add_argument("--quick", action="store_true", help="a smoke run (tests): one training seed on 16 episodes a chunk, one seed a scenario; not the benchmark")
    args = ap.parse_args()
    if args.workers < 1:
        ap.exit(2, f"error: --workers {args.workers}: at least 1\n")
    if args.seeds < 1:
        ap.exit(2, f"error: --seeds {args.seeds}: at least 1\n")
    if args.mode == "suite" and not args.out:
        ap.exit(2, "error: suite needs --out DIR (a new campaign folder)\n")
    if args.mode == "train" and args.out and os.path.exists(args.out) and not os.path.isdir(args.out):
        ap.exit(2, f"error: --out {args.out}: a file; train writes the classifiers into a folder\n")
    if args.mode == "dev" and args.out and os.path.isdir(args.out):
        ap.exit(2, f"error: --out {args.out}: a folder; dev writes one markdown file\n")
    os.environ.setdefault("RAUKF_GYM_THREADS", "1")
    constant_values(CONSTANT)
    if args.mode == "train":
        args.out = args.out or OUT_DIR
        train(args)
    elif args.mode == "dev":
        dev(args)
    else:
        suite_campaign(args)


if __name__ == "__main__":
    main()
