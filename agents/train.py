"""Train a policy that sets the RAUKF's gamma and fault threshold online (stable-baselines3).

    raukf-gym train --config configs/agents/ppo.yaml [--set key=value ...] [--resume RUN_DIR]

Reads top to bottom: args -> vector env -> VecNormalize -> SB3 algorithm -> callbacks
(checkpoints, held-out evaluation) -> learn -> save. A run writes ``results/runs/<name>/``:
``model.zip`` and ``vecnormalize.pkl`` (the final policy), ``best_model.zip``,
``best_vecnormalize.pkl`` and ``best.json`` (the policy with the lowest held-out RMSE ratio, selected
on held-out episodes of the training distribution), ``config.yaml`` (these args and the env config),
``run.json`` (steps, time, command), ``metrics.csv`` (held-out evaluation during training),
``learning_curve.png``, and (not committed) ``checkpoints/`` and ``tb/`` (TensorBoard).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import glob
import json
import os
import re
import sys
import time
from dataclasses import dataclass, field

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agents.common import load_args, repo_path  # noqa: E402
from raukf_gym.validation import ConfigError  # noqa: E402


@dataclass
class Args:
    name: str = "ppo_main"
    """run name: results go to <out_dir>/<name>/"""
    algo: str = "ppo"
    """ppo or sac"""
    env_config: str = "configs/scenarios/train.yaml"
    """EnvConfig YAML of the training env (raukf_gym/RAUKF-v0 defaults)"""
    n_envs: int = 64
    """sub-envs of the natively batched vector env"""
    total_timesteps: int = 1_000_000
    """env steps (decision intervals) to train for, over all sub-envs"""
    max_minutes: float = 45.0
    """wall-clock budget: training stops (and saves) when it is used up"""
    seed: int = 0
    """seeds SB3, torch and the sub-envs (seed + i)"""
    algo_kwargs: dict = field(default_factory=dict)
    """keyword arguments of the SB3 algorithm (learning_rate, n_steps, ...)"""
    lr_schedule: str = "constant"
    """constant, or linear: learning_rate decays linearly to 0 over total_timesteps"""
    normalize_obs: bool = True
    normalize_reward: bool = True
    clip_obs: float = 10.0
    eval_every_steps: int = 100_000
    """held-out evaluation period (env steps)"""
    eval_seeds: int = 16
    """held-out episodes of the training distribution per evaluation"""
    eval_base_seed: int = 900_000
    checkpoint_every_steps: int = 100_000
    out_dir: str = "results/runs"
    torch_threads: int = 1
    progress_bar: bool = True

    def check(self) -> None:
        if self.algo not in ("ppo", "sac"):
            raise ConfigError(f"algo = {self.algo!r}: allowed 'ppo' or 'sac'")
        if self.lr_schedule not in ("constant", "linear"):
            raise ConfigError(f"lr_schedule = {self.lr_schedule!r}: allowed 'constant' or 'linear'")
        for k in ("n_envs", "total_timesteps", "eval_every_steps", "eval_seeds", "checkpoint_every_steps", "torch_threads"):
            if getattr(self, k) < 1:
                raise ConfigError(f"{k} = {getattr(self, k)} is out of range: allowed >= 1")
        if self.max_minutes <= 0:
            raise ConfigError(f"max_minutes = {self.max_minutes} is out of range: allowed > 0")


# ---------------------------------------------------------------------------------------------
# held-out evaluation during training
# ---------------------------------------------------------------------------------------------


class NormalizedModel:
    """The model being trained, fed with observations normalised by the current VecNormalize."""

    variant = "raukf"

    def __init__(self, model, vecnorm):
        self.model, self.vecnorm = model, vecnorm

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        if self.vecnorm is not None:
            obs = self.vecnorm.normalize_obs(obs)
        return self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)


def heldout_rmse(env_cfg, policy, seeds) -> tuple[np.ndarray, list[str]]:
    """Attitude RMSE over [T/4, T) of each held-out episode (the evaluation's default window),
    and each episode's fault kind ("none" without a fault)."""
    from raukf_gym.evaluation import run_episodes
    from raukf_gym.filter import kernel as K

    cfg = dataclasses.replace(env_cfg, record=True, reward=dataclasses.replace(env_cfg.reward, kind="log_error"))
    core, recs = run_episodes(cfg, policy, seeds)
    out = []
    for rec in recs:
        e = rec[rec.shape[0] // 4 :, K.REC_ERR]
        out.append(np.sqrt(np.nanmean(e**2)) if e.size else np.nan)
    kinds = [sc.faults[0].kind if sc.faults else "none" for sc in core.scenarios]
    return np.array(out), kinds


def selection_score(rmse: np.ndarray, paper_rmse: np.ndarray, kinds: list[str], min_group: int = 8) -> tuple[float, float, str]:
    """Model-selection score on held-out episodes: the larger of the overall mean-RMSE ratio to
    the paper policy and the worst such ratio within a fault kind with >= ``min_group`` episodes.
    A policy that wins on average but loses on one common kind of episode does not get picked.
    Returns (score, overall ratio, the group that set the score)."""
    overall = float(np.nanmean(rmse) / np.nanmean(paper_rmse))
    score, arg = overall, "all"
    k = np.array(kinds)
    for g in sorted(set(kinds)):
        m = k == g
        if m.sum() >= min_group:
            r = float(np.nanmean(rmse[m]) / np.nanmean(paper_rmse[m]))
            if r > score:
                score, arg = r, g
    return score, overall, arg


def save_policy(model, vecnorm, model_path: str, vecnorm_path: str) -> None:
    """The policy and, when there is one, the VecNormalize statistics it needs."""
    model.save(model_path)
    if vecnorm is not None:
        vecnorm.save(vecnorm_path)


def make_callbacks(args: Args, run_dir: str, env_cfg, vecnorm_getter, t_start: float):
    from stable_baselines3.common.callbacks import BaseCallback

    from raukf_gym.atomic import write_json_atomic
    from raukf_gym.policies import PaperPolicy

    seeds = [args.eval_base_seed + i for i in range(args.eval_seeds)]
    paper_rmse, kinds = heldout_rmse(env_cfg, PaperPolicy(env_cfg), seeds)
    metrics_path = os.path.join(run_dir, "metrics.csv")

    class TrainCallback(BaseCallback):
        """Checkpoints, held-out evaluation (metrics.csv, TensorBoard eval/*) and the time budget."""

        def __init__(self):
            super().__init__()
            self.next_eval = 0
            self.next_ckpt = 0
            self.last_eval: int | None = None  # step count of the last held-out evaluation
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
            rmse, _ = heldout_rmse(env_cfg, NormalizedModel(self.model, vecnorm_getter()), seeds)
            score, ratio, worst_group = selection_score(rmse, paper_rmse, kinds)
            row = {
                "timesteps": self.model.num_timesteps,
                "wall_s": round(time.time() - t_start, 1),
                "heldout_rmse_deg": float(np.nanmean(rmse)),
                "paper_rmse_deg": float(np.nanmean(paper_rmse)),
                "rmse_ratio_to_paper": ratio,
                "selection_score": score,
                "score_group": worst_group,
                "ep_rew_mean": float(np.mean([e["r"] for e in self.model.ep_info_buffer])) if self.model.ep_info_buffer else float("nan"),
            }
            new = not os.path.exists(metrics_path)
            with open(metrics_path, "a", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=list(row))
                if new:
                    w.writeheader()
                w.writerow(row)
            self.eval_s = time.time() - t_eval
            self.logger.record("eval/heldout_rmse_deg", row["heldout_rmse_deg"])
            self.logger.record("eval/rmse_ratio_to_paper", ratio)
            if score < self.best_score:
                # model selection on the held-out episodes of the training distribution (never the test suite)
                self.best_score = score
                save_policy(self.model, vecnorm_getter(), os.path.join(run_dir, "best_model.zip"), os.path.join(run_dir, "best_vecnormalize.pkl"))
                write_json_atomic(os.path.join(run_dir, "best.json"), row)

        def save_checkpoint(self) -> None:
            d = os.path.join(run_dir, "checkpoints")
            os.makedirs(d, exist_ok=True)
            n = self.model.num_timesteps
            save_policy(self.model, vecnorm_getter(), os.path.join(d, f"model_{n}.zip"), os.path.join(d, f"vecnormalize_{n}.pkl"))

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


def latest_checkpoint(run_dir: str) -> tuple[str, str | None, int]:
    files = glob.glob(os.path.join(run_dir, "checkpoints", "model_*.zip"))
    if not files:
        raise FileNotFoundError(f"no checkpoint in {run_dir}/checkpoints")
    steps = {int(re.search(r"model_(\d+)\.zip$", f).group(1)): f for f in files}
    n = max(steps)
    vn = os.path.join(run_dir, "checkpoints", f"vecnormalize_{n}.pkl")
    return steps[n], (vn if os.path.exists(vn) else None), n


def learning_curve(run_dir: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from raukf_gym.atomic import save_figure_atomic

    path = os.path.join(run_dir, "metrics.csv")
    if not os.path.exists(path):
        return
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return
    x = np.array([float(r["timesteps"]) for r in rows])
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(x, [float(r["rmse_ratio_to_paper"]) for r in rows], "r.-", label="learned / paper (held-out RMSE)")
    if "selection_score" in rows[0]:
        ax.plot(x, [float(r["selection_score"]) for r in rows], "b.--", lw=0.8, label="selection score (worst of all and common fault kinds)")
    ax.set_yscale("log")
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="paper policy")
    ax.set_xlabel("env steps")
    ax.set_ylabel("RMSE ratio to the paper policy")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure_atomic(fig, os.path.join(run_dir, "learning_curve.png"), dpi=100)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# main
# ---------------------------------------------------------------------------------------------


def train(args: Args, resume: str | None = None, command: str = "") -> str:
    import torch
    import yaml
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from raukf_gym.atomic import write_json_atomic, write_text_atomic
    from raukf_gym.envs.config import env_config_from
    from raukf_gym.envs.sb3 import SB3VecEnvAdapter
    from raukf_gym.envs.vector_env import RAUKFVectorEnv
    from raukf_gym.validation import to_mapping

    t_start = time.time()
    torch.set_num_threads(args.torch_threads)
    set_random_seed(args.seed)
    run_dir = repo_path(resume) if resume else os.path.join(repo_path(args.out_dir), args.name)
    os.makedirs(run_dir, exist_ok=True)

    # 1. env: one natively batched vector env, SB3's VecEnv interface, episode stats, normalisation
    env_cfg = env_config_from(repo_path(args.env_config))
    venv = SB3VecEnvAdapter(RAUKFVectorEnv(num_envs=args.n_envs, config=env_cfg))
    venv.seed(args.seed)
    venv = VecMonitor(venv)
    algo_cls = {"ppo": PPO, "sac": SAC}[args.algo]
    if resume:
        model_path, vn_path, n_done = latest_checkpoint(run_dir)
        if vn_path:
            venv = VecNormalize.load(vn_path, venv)
        model = algo_cls.load(model_path, env=venv, device="cpu")
        print(f"resuming {run_dir} from {n_done} steps")
    else:
        if args.normalize_obs or args.normalize_reward:
            venv = VecNormalize(venv, norm_obs=args.normalize_obs, norm_reward=args.normalize_reward, clip_obs=args.clip_obs, gamma=args.algo_kwargs.get("gamma", 0.99))
        # 2. algorithm
        kwargs = dict(args.algo_kwargs)
        if args.lr_schedule == "linear":
            lr0 = float(kwargs.get("learning_rate", 3e-4))
            kwargs["learning_rate"] = lambda progress_remaining: lr0 * progress_remaining
        model = algo_cls("MlpPolicy", venv, seed=args.seed, device="cpu", tensorboard_log=os.path.join(run_dir, "tb"), verbose=0, **kwargs)
        with open(os.path.join(run_dir, "config.yaml"), "w") as fh:
            yaml.safe_dump({"args": dataclasses.asdict(args), "env": to_mapping(env_cfg)}, fh, sort_keys=False)
    vecnorm = venv if isinstance(venv, VecNormalize) else None

    # 3. learn, with checkpoints and held-out evaluation
    cb = make_callbacks(args, run_dir, env_cfg, lambda: vecnorm, t_start)
    remaining = max(args.total_timesteps - model.num_timesteps, 0)
    model.learn(total_timesteps=remaining, callback=cb, progress_bar=args.progress_bar, reset_num_timesteps=not resume, tb_log_name=args.name)
    cb.evaluate()
    cb.save_checkpoint()

    # 4. save: the policy, its normalisation statistics, what produced them
    save_policy(model, vecnorm, os.path.join(run_dir, "model.zip"), os.path.join(run_dir, "vecnormalize.pkl"))
    meta_path = os.path.join(run_dir, "run.json")
    meta = json.load(open(meta_path)) if (resume and os.path.exists(meta_path)) else {"sessions": []}
    meta.update(algo=args.algo, name=args.name, timesteps=int(model.num_timesteps), env_config=args.env_config, seed=args.seed)
    meta["sessions"].append({"command": command, "wall_s": round(time.time() - t_start, 1), "end_timesteps": int(model.num_timesteps)})
    meta["train_wall_s_total"] = round(sum(s["wall_s"] for s in meta["sessions"]), 1)
    write_json_atomic(meta_path, meta)
    learning_curve(run_dir)
    write_text_atomic(os.path.join(run_dir, "COMMAND.txt"), "\n".join(s["command"] for s in meta["sessions"]) + "\n")
    print(f"trained {model.num_timesteps} steps in {time.time() - t_start:.0f} s -> {run_dir}")
    return run_dir


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/agents/ppo.yaml")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue the run in RUN_DIR from its latest checkpoint")
    a = ap.parse_args(argv)
    if a.resume:
        # a resumed run keeps the arguments it started with (overrides still apply, e.g. total_timesteps)
        import yaml

        with open(os.path.join(repo_path(a.resume), "config.yaml")) as fh:
            args = load_args(Args, yaml.safe_load(fh)["args"], a.overrides)
    else:
        args = load_args(Args, a.config, a.overrides)
    command = "raukf-gym train " + " ".join(argv if argv is not None else sys.argv[1:])
    train(args, resume=a.resume, command=command)
    return 0


if __name__ == "__main__":
    sys.exit(main())
