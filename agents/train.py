"""Train a policy that sets the RAUKF's adaptation and process-fault settings online (stable-baselines3).

    raukf-gym train --config configs/agents/ppo.yaml [--set key=value ...] [--out RUN_DIR] [--force]
    raukf-gym train --resume RUN_DIR [--set total_timesteps=N]

Reads top to bottom: args -> run directory -> vector env -> VecNormalize -> SB3 algorithm ->
callbacks (checkpoints, validation) -> learn -> save.

The run directory is ``--out`` (relative to the working directory) or a new
``runs/<name>__<seed>__<time>``; a new run never writes into a non-empty directory unless
``--force`` (which first removes the old run's files). It holds ``model.zip`` and
``vecnormalize.pkl`` (the final policy), ``best_model.zip``, ``best_vecnormalize.pkl`` and
``best.json`` (the policy with the lowest selection score on the validation suite,
``eval_suite``, see :func:`selection_score`; the untrained policy is evaluated first, so with
the warm start the best model is never worse there than the env's action-0 setting over the
suite, nor by more than ``selection_tolerance`` on any scenario), ``manifest.json`` (SHA-256 of every saved policy file, checked on load),
``config.yaml`` (these args and the env config), ``run.json`` (every start of the run: command,
steps, wall time, how it ended), ``metrics.csv`` (validation during training),
``learning_curve.png``, and (not committed) ``checkpoints/step_<n>/`` and ``tb/`` (TensorBoard).
Every file is written whole or not at all; ``--resume`` verifies each checkpoint and falls back
to the newest good one.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass

import numpy as np
from raukf_gym.agents.common import add_config_args, arg, check_ranges, load_args

from raukf_gym.policy_io import ALGOS, algo_class
from raukf_gym.validation import ConfigError

RUN_FILES = (
    "model.zip", "vecnormalize.pkl", "best_model.zip", "best_vecnormalize.pkl", "best.json", "manifest.json",
    "config.yaml", "run.json", "metrics.csv", "learning_curve.png", "COMMAND.txt", "selection.csv",
)  # fmt: skip
RUN_DIRS = ("checkpoints", "tb")
WARM_STARTS = ("zero_action", "none")


@dataclass
class Args:
    name: str = arg("ppo_main", "run name: the default run directory is runs/<name>__<seed>__<time>")
    algo: str = arg(
        "ppo",
        "ppo, sac, recurrent_ppo (sb3-contrib's RecurrentPPO: an LSTM before the actor's MLP, its size in policy_kwargs.lstm_hidden_size), "
        "or ars (random search over a linear policy, every candidate on the same episodes: agents/ars.py)",
    )
    env_config: str = arg("configs/scenarios/train.yaml", "EnvConfig YAML of the training env (raukf_gym/RAUKF-v2 defaults)")
    obs_stack: int = arg(0, "frame stacking (EnvConfig.obs_stack): 0 keeps env_config's (1 by default); S >= 1: the observation is the last S observations")
    n_envs: int = arg(64, "sub-envs of the natively batched vector env")
    total_timesteps: int = arg(1_000_000, "env steps (decision intervals) to train for, over all sub-envs")
    max_minutes: float = arg(45.0, "[min] wall-clock budget: training stops (and saves) when it is used up")
    seed: int = arg(0, "seeds SB3, torch and the sub-envs (seed + i); >= 0")
    algo_kwargs: dict = arg(default_factory=dict, doc="keyword arguments of the SB3 algorithm (learning_rate, n_steps, policy_kwargs, ...)")
    lr_schedule: str = arg("constant", "constant, or linear: learning_rate decays linearly to 0 over total_timesteps")
    normalize_obs: bool = arg(True, "VecNormalize the observations (statistics saved with every model)")
    normalize_reward: bool = arg(True, "VecNormalize the rewards")
    clip_obs: float = arg(10.0, "VecNormalize observation clip")
    eval_every_steps: int = arg(100_000, "validation period (env steps); the untrained policy is evaluated first")
    eval_suite: str = arg("configs/scenarios/validation.yaml", "the validation suite: checkpoint selection and learning curves (never the test suite)")
    eval_seeds: int = arg(3, "validation seeds per scenario (the suite's first ones)")
    selection_tolerance: float = arg(
        0.03, "checkpoint selection: a policy more than this fraction worse than action 0 on any validation scenario is ranked by that loss, not by its suite mean"
    )
    warm_start: str = arg(
        "zero_action",
        "zero_action: the policy's mean action starts at exactly 0 (the env's action-0 setting; "
        "with configs/scenarios/train_best_constant.yaml the best constant); none: SB3's initialisation",
    )
    checkpoint_every_steps: int = arg(100_000, "checkpoint period (env steps)")
    torch_threads: int = arg(1, "torch threads (1 is fastest for these small networks)")
    progress_bar: bool = arg(True, "SB3's progress bar (needs rich, a dependency)")

    def check(self) -> None:
        if self.algo not in ALGOS:
            raise ConfigError(f"algo = {self.algo!r}: allowed {', '.join(repr(a) for a in ALGOS)}")
        if self.warm_start not in WARM_STARTS:
            raise ConfigError(f"warm_start = {self.warm_start!r}: allowed {list(WARM_STARTS)}")
        if self.lr_schedule not in ("constant", "linear"):
            raise ConfigError(f"lr_schedule = {self.lr_schedule!r}: allowed 'constant' or 'linear'")
        if not self.name or os.sep in self.name or self.name in (".", ".."):
            raise ConfigError(f"name = {self.name!r} must be a plain directory name (no '{os.sep}')")
        check_ranges(self, {k: 1 for k in ("n_envs", "total_timesteps", "eval_every_steps", "eval_seeds", "checkpoint_every_steps", "torch_threads")})
        check_ranges(self, {"seed": 0, "max_minutes": 1e-6, "clip_obs": 1e-6, "obs_stack": 0})
        if self.algo == "ars":
            n_delta = self.algo_kwargs.get("n_delta", 8)
            if not isinstance(n_delta, int) or n_delta < 1 or self.n_envs % (2 * n_delta):
                raise ConfigError(
                    f"n_envs = {self.n_envs} with algo_kwargs.n_delta = {n_delta!r}: allowed n_envs a multiple of 2 n_delta "
                    "(n_delta an int >= 1; each candidate runs n_envs / (2 n_delta) episodes)"
                )
        from raukf_gym.envs.config import EnvConfig

        stack_hi = next(f for f in dataclasses.fields(EnvConfig) if f.name == "obs_stack").metadata["hi"]  # EnvConfig's bound, checked before any file is written
        if self.obs_stack > stack_hi:
            raise ConfigError(f"obs_stack = {self.obs_stack} is out of range: allowed 0 (env_config's) or 1 .. {stack_hi:g}")


# ---------------------------------------------------------------------------------------------
# held-out evaluation during training
# ---------------------------------------------------------------------------------------------


class NormalizedModel:
    """The model being trained, fed with observations normalised by the current VecNormalize."""

    variant = "raukf"
    name = "model"

    def __init__(self, model, vecnorm):
        self.model, self.vecnorm = model, vecnorm

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        if self.vecnorm is not None:
            obs = self.vecnorm.normalize_obs(obs)
        return self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)


def scored_policy(policy, args: Args, env_cfg):
    """``policy`` as the validation during training and ``raukf-gym select`` score it: inside the
    NIS-jump guard (:class:`raukf_gym.evaluation.JumpGuardPolicy`) when the run was trained with
    ``algo_kwargs.guard_nis_jump: J`` (ARS, agents/ars.py), so that checkpoint selection and the
    learning curves price a run with the guard it was trained and is evaluated with
    (``model:RUN,nis_jump=J``); the action-0 reference gets the same guard. Else ``policy`` itself."""
    jump = (args.algo_kwargs or {}).get("guard_nis_jump")
    if jump is None:
        return policy
    from raukf_gym.evaluation import JumpGuardPolicy

    return JumpGuardPolicy(policy, float(jump), env_cfg.action.learned(), env_cfg.decision_interval_s, env_cfg.startup_hold_s)


def validation_rmse(suite, env_cfg, policy, n_seeds: int) -> dict[str, np.ndarray]:
    """Attitude RMSE over each validation scenario's window (lost runs count, see
    :mod:`raukf_gym.metrics`) on each scenario's first ``n_seeds`` seeds: scenario -> (n_seeds,).
    The scenarios modify the training env ``env_cfg`` (its physics, filter and action mapping)."""
    from raukf_gym.evaluation import run_scenario

    return {
        sc.name: np.array([r["attitude_rmse_deg"] for r in run_scenario(suite, sc, lambda _: policy, "", suite.scenario_seeds(sc.name, n_seeds), base=env_cfg)])
        for sc in suite.scenarios
    }


def suite_mean(rmse: dict[str, np.ndarray]) -> float:
    """Mean RMSE [deg] over every scenario and seed of :func:`validation_rmse`'s result."""
    return float(np.mean(np.concatenate(list(rmse.values()))))


def validation_fields(rmse: dict[str, np.ndarray], ref_rmse: dict[str, np.ndarray], tolerance: float) -> tuple[dict, dict]:
    """The validation columns of ``metrics.csv`` and ``selection.csv``: the scores (suite RMSE of the
    policy and of the reference, their ratio, :func:`selection_score` and the scenario that set it)
    and each scenario's mean RMSE (``rmse_<scenario>``)."""
    score, ratio, group = selection_score(rmse, ref_rmse, tolerance)
    scores = {
        "validation_rmse_deg": suite_mean(rmse),
        "reference_rmse_deg": suite_mean(ref_rmse),
        "ratio_to_reference": ratio,
        "selection_score": score,
        "score_group": group,
    }
    return scores, {f"rmse_{sc}": float(np.mean(v)) for sc, v in rmse.items()}


def selection_score(rmse: dict[str, np.ndarray], ref_rmse: dict[str, np.ndarray], tolerance: float = 0.0) -> tuple[float, float, str]:
    """Model-selection score on the validation suite (lower is better; the untrained, warm-started
    policy scores 1.0). A policy whose every scenario mean RMSE is within ``1 + tolerance`` of the
    reference (the action-0 policy of the training env) scores its suite mean-RMSE ratio; one
    that loses more than that on any scenario scores its worst per-scenario ratio (> 1 +
    tolerance), so a policy that wins on average but loses on one kind of scenario is not picked.
    Returns (score, suite ratio, the scenario that set the score, or "all")."""
    overall = suite_mean(rmse) / suite_mean(ref_rmse)
    worst, worst_sc = -np.inf, "all"
    for sc, v in rmse.items():
        r = float(np.mean(v) / np.mean(ref_rmse[sc]))
        if r > worst:
            worst, worst_sc = r, sc
    if worst > 1.0 + tolerance and worst > overall:
        return worst, overall, worst_sc
    return overall, overall, "all"


def write_metrics(path: str, rows: list[dict]) -> None:
    from raukf_gym.atomic import write_csv_atomic

    fields = list(dict.fromkeys(k for r in rows for k in r))
    write_csv_atomic(path, rows, fields)


def read_metrics(path: str) -> list[dict]:
    if not os.path.exists(path):
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def make_callbacks(args: Args, run_dir: str, env_cfg, vecnorm_getter, t_start: float, metrics: list[dict], verbose: bool):
    from stable_baselines3.common.callbacks import BaseCallback

    from raukf_gym.atomic import write_json_atomic
    from raukf_gym.evaluation import load_suite
    from raukf_gym.paths import resolve_input
    from raukf_gym.policies import PaperPolicy
    from raukf_gym.policy_io import save_checkpoint, save_policy

    suite = load_suite(resolve_input(args.eval_suite))
    # the reference: the action-0 policy of the training env (the paper settings, or the best
    # constant with train_best_constant.yaml), on the same validation episodes; with the guard
    # the run trains with, as every candidate is scored
    ref_rmse = validation_rmse(suite, env_cfg, scored_policy(PaperPolicy(env_cfg), args, env_cfg), args.eval_seeds)
    metrics_path = os.path.join(run_dir, "metrics.csv")

    class TrainCallback(BaseCallback):
        """Checkpoints, held-out evaluation (metrics.csv, TensorBoard eval/*) and the time budget."""

        def __init__(self):
            super().__init__()
            self.next_eval = 0
            self.next_ckpt = 0
            self.last_eval: int | None = None  # step count of the last held-out evaluation
            self.last_ckpt: int | None = None
            self.eval_s = 0.0  # how long it took [s]
            self.best_score = np.inf

        def _on_training_start(self) -> None:
            n = self.model.num_timesteps
            self.next_eval = (n // args.eval_every_steps + 1) * args.eval_every_steps if n else 0
            self.next_ckpt = (n // args.checkpoint_every_steps + 1) * args.checkpoint_every_steps
            best_path = os.path.join(run_dir, "best.json")
            if n and os.path.exists(best_path):  # a resumed run keeps the best model it already has
                with open(best_path) as fh:
                    self.best_score = float(json.load(fh).get("selection_score", np.inf))

        def evaluate(self) -> None:
            if self.model.num_timesteps == self.last_eval:
                return  # already evaluated at this step count (e.g. the time budget ended on it)
            self.last_eval = self.model.num_timesteps
            t_eval = time.time()
            rmse = validation_rmse(suite, env_cfg, scored_policy(NormalizedModel(self.model, vecnorm_getter()), args, env_cfg), args.eval_seeds)
            scores, per_scenario = validation_fields(rmse, ref_rmse, args.selection_tolerance)
            score, ratio, worst_group = scores["selection_score"], scores["ratio_to_reference"], scores["score_group"]
            row = {
                "timesteps": self.model.num_timesteps,
                "wall_s": round(time.time() - t_start, 1),
                **scores,
                "ep_rew_mean": float(np.mean([e["r"] for e in self.model.ep_info_buffer])) if self.model.ep_info_buffer else float("nan"),
                **per_scenario,
            }
            metrics.append(row)
            write_metrics(metrics_path, metrics)
            self.eval_s = time.time() - t_eval
            self.logger.record("eval/validation_rmse_deg", row["validation_rmse_deg"])
            self.logger.record("eval/ratio_to_reference", ratio)
            best = score < self.best_score
            if best:
                # model selection on the validation suite (never the test suite)
                self.best_score = score
                save_policy(self.model, vecnorm_getter(), run_dir, "best", args.algo)
                write_json_atomic(os.path.join(run_dir, "best.json"), row)
            if verbose:
                print(
                    f"[eval] step {row['timesteps']:>9,}  {time.time() - t_start:6.0f} s  validation RMSE {row['validation_rmse_deg']:.4f} deg "
                    f"= {ratio:.3f} x action 0  (selection score {score:.3f}, {worst_group}){'  new best' if best else ''}",
                    flush=True,
                )

        def save_checkpoint(self) -> None:
            n = self.model.num_timesteps
            if n == self.last_ckpt:
                return
            self.last_ckpt = n
            save_checkpoint(self.model, vecnorm_getter(), os.path.join(run_dir, "checkpoints"), n, args.algo)

        def _on_step(self) -> bool:
            n = self.model.num_timesteps
            if n >= self.next_eval:
                self.evaluate()
                self.next_eval += args.eval_every_steps
            if n >= self.next_ckpt:
                self.save_checkpoint()
                self.next_ckpt += args.checkpoint_every_steps
            # stop early enough for the final evaluation and save to fit in the budget
            return (time.time() - t_start + 1.5 * self.eval_s) / 60.0 < args.max_minutes

    return TrainCallback()


def zero_mean_action(model) -> None:
    """Warm start: the last layer of the policy's mean (PPO and RecurrentPPO ``action_net``, SAC ``actor.mu``) set
    to zero, so the untrained policy's deterministic action is exactly 0 for every observation,
    the env's action-0 setting. Its gradients are not zero (they scale with the hidden
    activations), so learning starts from there."""
    import torch

    if hasattr(model, "weights") and hasattr(model.policy, "load_from_vector"):  # ARS: the searched weights are the whole policy
        model.weights = torch.zeros_like(model.weights)
        model.policy.load_from_vector(model.weights.cpu())
        return
    layer = model.policy.action_net if hasattr(model.policy, "action_net") else model.actor.mu
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.zero_()


def load_checkpoint(args: Args, run_dir: str, venv):
    """The newest checkpoint of ``run_dir`` that verifies and loads, with its VecNormalize on ``venv``.

    Returns (model, venv, step, notes). A checkpoint whose files are missing, truncated or do
    not match the manifest is skipped (noted); one that lacks the VecNormalize statistics the run
    trains with is skipped too (resuming would train on raw observations). None left: ConfigError.
    """
    from raukf_gym.policy_io import checkpoint_dirs, load_model, load_vecnormalize, read_policy_files

    needs_norm = args.normalize_obs or args.normalize_reward
    notes: list[str] = []
    for step, path in checkpoint_dirs(os.path.join(run_dir, "checkpoints")):
        try:
            files = read_policy_files(path, "final")
            if needs_norm and files.vecnormalize is None:
                raise ConfigError(f"{path}: no VecNormalize statistics, but the run normalises (normalize_obs/normalize_reward)")
            vn = load_vecnormalize(files, venv)
            model = load_model(files, env=vn if vn is not None else venv)
        except ConfigError as exc:
            notes.append(f"skipped checkpoint {os.path.basename(path)}: {exc}")
            continue
        return model, (vn if vn is not None else venv), step, notes
    why = "; ".join(notes) if notes else "it has none"
    raise ConfigError(f"--resume {run_dir}: no usable checkpoint in {os.path.join(run_dir, 'checkpoints')} ({why})")


def prepare_run_dir(args: Args, out: str | None, resume: str | None, force: bool) -> str:
    """The run directory (absolute), checked before anything is written (see the module docstring)."""
    from raukf_gym.paths import check_out_dir, default_out, resolve_input

    if resume:
        run_dir = os.path.abspath(resolve_input(resume))
        if not os.path.isfile(os.path.join(run_dir, "config.yaml")):
            raise ConfigError(f"--resume {resume}: not a run directory (no config.yaml)")
        return run_dir
    run_dir = check_out_dir(out or default_out(args.name, args.seed), force=force)
    if force:  # the new run appends nothing to the old metrics.csv, inherits no checkpoint, best model or selection
        for name in RUN_FILES:
            p = os.path.join(run_dir, name)
            if os.path.isfile(p):
                os.unlink(p)
        for name in RUN_DIRS:
            shutil.rmtree(os.path.join(run_dir, name), ignore_errors=True)
    return run_dir


def record_session(run_dir: str, meta: dict) -> None:
    from raukf_gym.atomic import write_json_atomic, write_text_atomic

    meta["train_wall_s_total"] = round(sum(s.get("wall_s", 0.0) for s in meta["sessions"]), 1)
    write_json_atomic(os.path.join(run_dir, "run.json"), meta)
    write_text_atomic(os.path.join(run_dir, "COMMAND.txt"), "\n".join(s["command"] for s in meta["sessions"]) + "\n")


# ---------------------------------------------------------------------------------------------
# main
# ---------------------------------------------------------------------------------------------


def train(args: Args, run_dir: str, resume: bool = False, command: str = "", verbose: bool = True) -> str:
    import torch
    import yaml
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from raukf_gym.atomic import write_text_atomic
    from raukf_gym.envs.config import env_config_from
    from raukf_gym.envs.sb3 import SB3VecEnvAdapter
    from raukf_gym.envs.vector_env import RAUKFVectorEnv
    from raukf_gym.paths import resolve_input
    from raukf_gym.plots import learning_curve
    from raukf_gym.policy_io import save_checkpoint, save_policy
    from raukf_gym.validation import to_mapping

    t_start = time.time()
    torch.set_num_threads(args.torch_threads)
    set_random_seed(args.seed)

    # 1. env: one natively batched vector env, SB3's VecEnv interface, episode stats, normalisation
    env_cfg = env_config_from(resolve_input(args.env_config), **({"obs_stack": args.obs_stack} if args.obs_stack else {}))
    venv = SB3VecEnvAdapter(RAUKFVectorEnv(num_envs=args.n_envs, config=env_cfg))
    venv.seed(args.seed)
    venv = VecMonitor(venv)
    algo_cls = algo_class(args.algo)
    metrics = read_metrics(os.path.join(run_dir, "metrics.csv"))
    meta_path = os.path.join(run_dir, "run.json")
    meta = json.load(open(meta_path)) if (resume and os.path.exists(meta_path)) else {"sessions": []}
    if resume:
        for s in meta["sessions"]:
            if s.get("status") == "running":  # that process never recorded its end
                s["status"] = "ended without a record (killed)"
        model, venv, n_done, notes = load_checkpoint(args, run_dir, venv)
        for note in notes:
            print(f"warning: {note}", file=sys.stderr)
        dropped = [r for r in metrics if int(float(r["timesteps"])) > n_done]
        metrics = [r for r in metrics if int(float(r["timesteps"])) <= n_done]  # rows of a session cut short after that checkpoint
        session = {"command": command, "start_timesteps": n_done, "resumed_from": f"checkpoints/step_{n_done:012d}", "skipped_checkpoints": notes,
                   "dropped_metrics_rows": len(dropped)}  # fmt: skip
        print(f"resuming {run_dir} from {n_done} steps")
    else:
        if args.normalize_obs or args.normalize_reward:
            venv = VecNormalize(venv, norm_obs=args.normalize_obs, norm_reward=args.normalize_reward, clip_obs=args.clip_obs, gamma=args.algo_kwargs.get("gamma", 0.99))
        # 2. algorithm
        kwargs = dict(args.algo_kwargs)
        if args.lr_schedule == "linear":
            lr0 = float(kwargs.get("learning_rate", 3e-4))
            kwargs["learning_rate"] = lambda progress_remaining: lr0 * progress_remaining
        try:
            model = algo_cls(ALGOS[args.algo].policy, venv, seed=args.seed, device="cpu", tensorboard_log=os.path.join(run_dir, "tb"), verbose=0, **kwargs)
        except (TypeError, ValueError, AssertionError) as exc:
            raise ConfigError(f"algo_kwargs = {args.algo_kwargs!r}: {args.algo.upper()} rejects them ({exc})") from None
        if args.warm_start == "zero_action":
            zero_mean_action(model)
        write_text_atomic(os.path.join(run_dir, "config.yaml"), yaml.safe_dump({"args": dataclasses.asdict(args), "env": to_mapping(env_cfg)}, sort_keys=False))
        session = {"command": command, "start_timesteps": 0}
    vecnorm = venv if isinstance(venv, VecNormalize) else None
    # every start is on record before training begins, so an interrupted session shows too
    meta.update(algo=args.algo, name=args.name, env_config=args.env_config, seed=args.seed, timesteps=int(model.num_timesteps))
    session.update(started=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), status="running")
    meta["sessions"].append(session)
    record_session(run_dir, meta)
    if resume and session["dropped_metrics_rows"]:
        mpath = os.path.join(run_dir, "metrics.csv")
        if metrics:
            write_metrics(mpath, metrics)
        else:
            os.unlink(mpath)

    # 3. learn, with checkpoints and held-out evaluation
    cb = make_callbacks(args, run_dir, env_cfg, lambda: vecnorm, t_start, metrics, verbose)
    remaining = max(args.total_timesteps - model.num_timesteps, 0)
    try:
        model.learn(total_timesteps=remaining, callback=cb, progress_bar=args.progress_bar, reset_num_timesteps=not resume, tb_log_name=args.name)
    except KeyboardInterrupt:
        session.update(status="interrupted", end_timesteps=int(model.num_timesteps), wall_s=round(time.time() - t_start, 1))
        record_session(run_dir, meta)
        print(f"interrupted at {model.num_timesteps} steps; resume with: raukf-gym train --resume {run_dir}", file=sys.stderr)
        raise
    cb.evaluate()
    save_checkpoint(model, vecnorm, os.path.join(run_dir, "checkpoints"), model.num_timesteps, args.algo)

    # 4. save: the policy, its normalisation statistics, what produced them
    save_policy(model, vecnorm, run_dir, "final", args.algo)
    meta["timesteps"] = int(model.num_timesteps)
    session.update(status="completed", end_timesteps=int(model.num_timesteps), wall_s=round(time.time() - t_start, 1))
    record_session(run_dir, meta)
    learning_curve(os.path.join(run_dir, "metrics.csv"), os.path.join(run_dir, "learning_curve.png"))
    if verbose:
        last = metrics[-1] if metrics else None
        best = json.load(open(os.path.join(run_dir, "best.json"))) if os.path.exists(os.path.join(run_dir, "best.json")) else None
        print(f"trained {model.num_timesteps} steps in {time.time() - t_start:.0f} s -> {run_dir}")
        if last:
            print(f"  final model: validation RMSE {float(last['validation_rmse_deg']):.4f} deg = {float(last['ratio_to_reference']):.3f} x action 0")
        if best:
            print(f"  best model (step {int(float(best['timesteps']))}): selection score {float(best['selection_score']):.3f}  -> model:{run_dir}@best")
    return run_dir


def train_job(args: dict, run_dir: str, command: str, verbose: bool = False) -> dict:
    """One training seed as a campaign job: small arguments in, a summary of the run out."""
    a = Args(**args)
    train(a, run_dir, resume=False, command=command, verbose=verbose)
    meta = json.load(open(os.path.join(run_dir, "run.json")))
    rows = read_metrics(os.path.join(run_dir, "metrics.csv"))
    return {
        "seed": a.seed,
        "run_dir": run_dir,
        "timesteps": meta["timesteps"],
        "wall_s": meta["train_wall_s_total"],
        "final_ratio": float(rows[-1]["ratio_to_reference"]) if rows else None,
    }


def train_seeds(args: Args, seeds: list[int], out: str | None, force: bool, command: str, backend: str, workers: int, ray_address: str | None, verbose: bool) -> int:
    """Several training seeds, one campaign job each: ``<out>/<name>__<seed>/`` (default out: a new
    ``runs/<name>__<time>``), and ``campaign.json`` and ``learning_curves.png`` (every seed) there."""
    from raukf_gym.atomic import write_json_atomic
    from raukf_gym.campaign import Job, run_campaign
    from raukf_gym.paths import check_out_dir, default_out

    parent = check_out_dir(out or default_out(args.name), force=force)
    jobs = []
    for sd in seeds:
        run_dir = prepare_run_dir(args, os.path.join(parent, f"{args.name}__{sd}"), None, force)
        a = dataclasses.replace(args, seed=sd, progress_bar=False)
        jobs.append(Job(f"seed {sd}", "raukf_gym.agents.train:train_job", {"args": dataclasses.asdict(a), "run_dir": run_dir, "command": command, "verbose": verbose}))

    def done(r) -> None:
        if verbose:
            v = r.value or {}
            print(
                f"[train] {r.key}: "
                + (
                    f"{v['timesteps']} steps in {v['wall_s']:.0f} s, final validation ratio to action 0 {v['final_ratio']:.3f} -> {v['run_dir']}"
                    if r.ok
                    else f"FAILED after {r.attempts} attempts: {r.error}"
                ),
                flush=True,
            )

    rep = run_campaign(jobs, backend, workers, ray_address, on_done=done)
    # run directories relative to the campaign's: the folder can be moved or shipped whole
    runs = [{**r.value, "run_dir": os.path.relpath(r.value["run_dir"], parent)} for r in rep.results if r.ok]
    write_json_atomic(os.path.join(parent, "campaign.json"), {"command": command, **rep.summary(), "runs": runs})
    from raukf_gym.plots import seed_learning_curves

    seed_learning_curves([r.value["run_dir"] for r in rep.results if r.ok], os.path.join(parent, "learning_curves.png"))
    print("campaign: " + rep.line() + f" -> {parent}")
    return 1 if rep.failed else 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    from raukf_gym.campaign import add_backend_arguments

    add_config_args(p, Args, "configs/agents/ppo.yaml")
    p.add_argument("--out", default=None, metavar="RUN_DIR", help="run directory, relative to the working directory (default: a new runs/<name>__<seed>__<time>)")
    p.add_argument("--force", action="store_true", help="start a new run in --out even if it holds an old run (its files are removed first)")
    p.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue the run in RUN_DIR from its newest good checkpoint (--set applies, e.g. total_timesteps)")
    p.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        metavar="SEED",
        help="train these seeds, one campaign job each, into <out>/<name>__<seed>/ (replaces the seed field)",
    )
    add_backend_arguments(p, 2, "with --seeds: seeds trained at a time, processes or Ray workers (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no per-evaluation lines")


def run(ns: argparse.Namespace, command: str) -> int:
    if ns.ray_address and ns.backend != "ray":
        raise ConfigError("--ray-address needs --backend ray")
    if ns.seeds is not None:
        if ns.resume:
            raise ConfigError("--seeds starts new runs; resume each run with --resume RUN_DIR")
        if any(sd < 0 for sd in ns.seeds) or len(set(ns.seeds)) != len(ns.seeds):
            raise ConfigError(f"--seeds {' '.join(map(str, ns.seeds))}: allowed distinct seeds >= 0")
        from raukf_gym.campaign import check_backend_arguments

        check_backend_arguments(ns)
        args = load_args(Args, ns.config, ns.overrides)
        return train_seeds(args, ns.seeds, ns.out, ns.force, command, ns.backend, ns.workers, ns.ray_address, verbose=not ns.quiet)
    if ns.backend != "local":
        raise ConfigError("--backend ray runs campaign jobs: give the training seeds with --seeds")
    if ns.resume:
        if ns.out or ns.force:
            raise ConfigError("--resume continues a run in its own directory: leave out --out and --force")
        run_dir = prepare_run_dir(Args(), None, ns.resume, False)
        import yaml

        from raukf_gym.config import safe_load_yaml

        try:
            with open(os.path.join(run_dir, "config.yaml")) as fh:
                saved = safe_load_yaml(fh)["args"]
        except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
            raise ConfigError(f"--resume {ns.resume}: config.yaml is not readable ({type(exc).__name__})") from None
        # a resumed run keeps the arguments it started with (overrides still apply, e.g. total_timesteps)
        saved.pop("out_dir", None)  # runs written before --out existed
        args = load_args(Args, saved, ns.overrides)
    else:
        args = load_args(Args, ns.config, ns.overrides)
        run_dir = prepare_run_dir(args, ns.out, None, ns.force)
    if ns.quiet:
        args = dataclasses.replace(args, progress_bar=False)
    train(args, run_dir, resume=bool(ns.resume), command=command, verbose=not ns.quiet)
    return 0


def main(argv: list[str] | None = None) -> int:
    from raukf_gym.cli import main as cli_main

    return cli_main(["train", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
