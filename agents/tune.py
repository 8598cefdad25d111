"""The best constant (gamma, fault threshold) on the training distribution, found with Optuna.

    raukf-gym tune --config configs/agents/tune.yaml [--set key=value ...]

This is the strongest static baseline: a learned policy is compared with it, not only with the
paper's settings. Each trial runs the RAUKF with one constant setting on the same fixed
episodes of the training distribution (drawn exactly as the env draws them for those seeds) and
scores the mean attitude RMSE over [T/4, T) (the evaluation's default window). The episodes'
truth is generated once; trials run in ``n_jobs`` threads (the compiled kernel releases the GIL).
Writes ``results/tuning/``: ``best_constant.json``, ``trials.csv``, ``tuning.png``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agents.common import load_args, repo_path  # noqa: E402
from raukf_gym.validation import ConfigError  # noqa: E402


@dataclass
class Args:
    env_config: str = "configs/scenarios/train.yaml"
    """EnvConfig YAML: the training distribution and the action ranges searched"""
    n_trials: int = 120
    episodes: int = 48
    """fixed training-distribution episodes every trial is scored on"""
    base_seed: int = 800_000
    """episode seeds (distinct from the evaluation's held-out seeds)"""
    seed: int = 0
    """Optuna sampler seed"""
    n_jobs: int = 2
    """parallel trials (threads); with n_jobs > 1 the trial order, and so the result, can vary"""
    out_dir: str = "results/tuning"

    def check(self) -> None:
        for k in ("n_trials", "episodes", "n_jobs"):
            if getattr(self, k) < 1:
                raise ConfigError(f"{k} = {getattr(self, k)} is out of range: allowed >= 1")


class EpisodeSet:
    """Fixed episodes and their truth; scores constant settings on them."""

    def __init__(self, env_cfg, seeds):
        from gymnasium.utils import seeding

        from raukf_gym.envs.config import draw_scenario
        from raukf_gym.sim.trajectory import generate_batch

        self.cfg = env_cfg
        scenarios, traj_seeds = [], []
        for s in seeds:
            rng = seeding.np_random(int(s))[0]  # the env's np_random after reset(seed=s)
            scenarios.append(draw_scenario(env_cfg, rng))
            traj_seeds.append(int(rng.integers(0, 2**31 - 1)))  # as EnvCore.reset_slot draws it
        self.scenarios = scenarios
        self.traj = generate_batch(scenarios, traj_seeds)

    def rmse(self, gamma: float, chi2_threshold: float) -> np.ndarray:
        from raukf_gym.filter import kernel as K
        from raukf_gym.filter.batch import BatchFilter

        n = self.traj.n_traj
        bf = BatchFilter(n, self.cfg.filter, self.cfg.scenario.dt_s)
        bf.reset(slice(None), self.traj.q_BI_est0, "raukf")
        if self.cfg.filter_knows_mag_sigma:
            bf.R[:] = np.array([np.eye(3) * s.magnetometer.sigma_nT**2 for s in self.scenarios])
        cfg = self.cfg
        N = self.traj.n_steps
        n_hold = min(cfg.startup_hold_steps, N)  # as the env: the paper settings until then
        err_sq = np.zeros(n)
        steps = np.zeros(n)
        t = 0
        for t_end in sorted({n_hold, N // 4, N}):  # segments: held or not, scored (after N/4) or not
            if t_end <= t:
                continue
            if t >= n_hold:
                bf.set_params(gamma=gamma, chi2_threshold=chi2_threshold)
            st = bf.run(self.traj, t_end - t).stats
            if t >= N // 4:
                err_sq += st[:, K.ST_ERR_SQ_SUM]
                steps += st[:, K.ST_STEPS]
            t = t_end
        rmse = np.sqrt(err_sq / np.maximum(steps, 1))
        return np.where(bf.diverged, np.nan, rmse)


def tune(args: Args, command: str = "") -> dict:
    import optuna

    from raukf_gym.atomic import save_figure_atomic, write_csv_atomic, write_json_atomic
    from raukf_gym.envs.config import env_config_from

    t0 = time.time()
    env_cfg = env_config_from(repo_path(args.env_config))
    a = env_cfg.action
    episodes = EpisodeSet(env_cfg, [args.base_seed + i for i in range(args.episodes)])
    paper = episodes.rmse(env_cfg.filter.gamma, env_cfg.filter.chi2_threshold)

    def objective(trial):
        g = trial.suggest_float("gamma", a.gamma.lo, a.gamma.hi, log=True)
        th = trial.suggest_float("chi2_threshold", a.chi2_threshold.lo, a.chi2_threshold.hi, log=True)
        r = episodes.rmse(g, th)
        return float(np.mean(np.where(np.isfinite(r), r, 180.0)))  # a diverged episode scores 180 deg

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=args.seed))
    study.enqueue_trial({"gamma": env_cfg.filter.gamma, "chi2_threshold": env_cfg.filter.chi2_threshold})  # the paper setting
    study.optimize(objective, n_trials=args.n_trials, n_jobs=args.n_jobs, show_progress_bar=sys.stderr.isatty())
    best = study.best_trial
    out = repo_path(args.out_dir)
    os.makedirs(out, exist_ok=True)
    result = {
        "gamma": best.params["gamma"],
        "chi2_threshold": best.params["chi2_threshold"],
        "objective_mean_rmse_deg": best.value,
        "paper_mean_rmse_deg": float(np.mean(paper)),
        "ratio_to_paper": best.value / float(np.mean(paper)),
        "episodes": args.episodes,
        "base_seed": args.base_seed,
        "n_trials": args.n_trials,
        "n_jobs": args.n_jobs,
        "sampler_seed": args.seed,
        "wall_s": round(time.time() - t0, 1),
        "command": command,
        "env_config": args.env_config,
    }
    write_json_atomic(os.path.join(out, "best_constant.json"), result)
    trials = [
        {"number": t.number, "gamma": t.params["gamma"], "chi2_threshold": t.params["chi2_threshold"], "mean_rmse_deg": t.value}
        for t in study.trials
        if t.value is not None
    ]
    write_csv_atomic(os.path.join(out, "trials.csv"), trials)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    sc = ax.scatter([t["gamma"] for t in trials], [t["chi2_threshold"] for t in trials], c=np.log10([t["mean_rmse_deg"] for t in trials]), cmap="viridis_r", s=18)
    ax.plot(env_cfg.filter.gamma, env_cfg.filter.chi2_threshold, "k^", ms=9, label="paper")
    ax.plot(result["gamma"], result["chi2_threshold"], "r*", ms=14, label="best constant")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("gamma")
    ax.set_ylabel("chi-square threshold")
    fig.colorbar(sc, label="log10 mean RMSE [deg]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure_atomic(fig, os.path.join(out, "tuning.png"), dpi=100)
    plt.close(fig)
    print(
        f"best: gamma {result['gamma']:.4g}, threshold {result['chi2_threshold']:.4g}: "
        f"mean RMSE {best.value:.4f} deg ({result['ratio_to_paper']:.3f} x paper) in {result['wall_s']:.0f} s"
    )
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/agents/tune.yaml")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    args = load_args(Args, a.config, a.overrides)
    tune(args, command="raukf-gym tune " + " ".join(argv if argv is not None else sys.argv[1:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
