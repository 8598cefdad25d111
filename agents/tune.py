"""The best constant setting of every learnable parameter on the training distribution (Optuna).

    raukf-gym tune --config configs/agents/tune.yaml [--set key=value ...] [--out DIR] [--force]

This is the strongest static baseline: a learned policy is compared with it, not only with the
paper's settings. The search covers every parameter the env's action sets (gamma, the fault
threshold and, by default, the process-fault response: its threshold, with "off" below action 0,
its bump cap and refractory time), each on the action scale [-1, 1], so the constant is one
action the env could hold. Each trial runs the RAUKF with one constant setting on the same fixed
episodes of the training distribution (drawn exactly as the env draws them for those seeds) and
scores the mean attitude RMSE over [T/4, T) (the evaluation's default window; a diverged
episode's missing samples count as 180 deg). The episodes' truth is generated once. An env
with ``lost_reset`` on (``configs/scenarios/train_lost_reset.yaml``) runs its re-initialisation
of lost filters between the same decision intervals as the env.

Trials run ``n_jobs`` at a time (threads: the compiled kernel releases the GIL) through Optuna's
ask-and-tell interface: each round asks ``n_jobs`` trials, scores them in parallel and tells the
results in order, so the study, and its result, are the same on every run whatever the threads'
timing. Writes ``--out`` (default ``runs/tune__<time>``): ``best_constant.json``,
``trials.csv``, ``tuning.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from raukf_gym.agents.common import add_config_args, arg, check_ranges, load_args

from raukf_gym.validation import ConfigError


@dataclass
class Args:
    env_config: str = arg("configs/scenarios/train.yaml", "EnvConfig YAML: the training distribution and the action ranges searched")
    n_trials: int = arg(120, "Optuna trials (the paper setting is trial 0)")
    episodes: int = arg(48, "fixed training-distribution episodes every trial is scored on")
    base_seed: int = arg(800_000, "episode seeds base_seed, base_seed + 1, ... (distinct from training's held-out seeds)")
    seed: int = arg(0, "Optuna TPE sampler seed")
    n_jobs: int = arg(2, "trials scored in parallel per ask-and-tell round (threads); with one worker the result does not depend on it")

    def check(self) -> None:
        check_ranges(self, {"n_trials": 1, "episodes": 1, "n_jobs": 1, "base_seed": 0, "seed": 0})


class EpisodeSet:
    """Fixed episodes and their truth; scores constant settings on them."""

    def __init__(self, env_cfg, seeds):
        from gymnasium.utils import seeding

        from raukf_gym.envs.config import draw_scenario
        from raukf_gym.sim.trajectory import TRUTH_BYTES_PER_SAMPLE, check_fits_in_memory, generate_batch

        self.cfg = env_cfg
        check_fits_in_memory(len(seeds) * (env_cfg.n_samples + 1) * TRUTH_BYTES_PER_SAMPLE, f"{len(seeds)} tuning episodes of {env_cfg.episode_duration_s:g} s")
        scenarios, traj_seeds = [], []
        for s in seeds:
            rng = seeding.np_random(int(s))[0]  # the env's np_random after reset(seed=s)
            scenarios.append(draw_scenario(env_cfg, rng))
            traj_seeds.append(int(rng.integers(0, 2**31 - 1)))  # as EnvCore.reset_slot draws it
        self.scenarios = scenarios
        self.traj = generate_batch(scenarios, traj_seeds)

    def rmse(self, values: dict[str, float]) -> np.ndarray:
        """Per-episode RMSE [deg] over [T/4, T) of the constant ``values`` (``config.ACTION_NAMES``
        keys; missing ones keep the filter config's); samples a diverged filter did not run count as lost."""
        from raukf_gym.filter import kernel as K
        from raukf_gym.filter.batch import BatchFilter
        from raukf_gym.metrics import LOST_ERROR_DEG

        n = self.traj.n_traj
        bf = BatchFilter(n, self.cfg.filter, self.cfg.scenario.dt_s)
        bf.reset(slice(None), self.traj.q_BI_est0, "raukf")
        if self.cfg.filter_knows_mag_sigma:
            bf.R[:] = np.array([np.eye(3) * s.magnetometer.sigma_nT**2 for s in self.scenarios])
        cfg = self.cfg
        N = self.traj.n_steps
        n_hold = min(cfg.startup_hold_steps, N)  # as the env: the held parameters at the paper's until then
        err_sq = np.zeros(n)
        steps = np.zeros(n)
        # the env's re-initialisation of lost filters acts between decision intervals: run those
        lost_reset = None
        if cfg.lost_reset.enabled:
            from raukf_gym.envs.lost_reset import LostReset

            lost_reset = LostReset(cfg, bf, n, N)
            for j in range(n):
                lost_reset.install([j], j, self.traj.mag_nT[j], self.traj.b_ref_filter_I_nT[j])
        t = 0
        for t_end in sorted({n_hold, N // 4, N}):  # segments: held or not, scored (after N/4) or not
            if t_end <= t:
                continue
            in_force = {k: x for k, x in values.items() if t >= n_hold or not getattr(cfg.action, k).hold}
            v = {**cfg.paper_values(), **in_force}
            on = bool(np.isfinite(v["pf_threshold"]))
            bf.set_params(
                gamma=v["gamma"], chi2_threshold=v["chi2_threshold"], mu=int(round(v["mu"])),
                pf_on=on, pf_threshold=v["pf_threshold"] if on else cfg.filter.process_fault.threshold,
                pf_cap_deg_h=v["pf_cap_deg_h"], pf_refractory_s=v["pf_refractory_s"], q_max_ratio=v["q_max_ratio"],
            )  # fmt: skip
            chunk = cfg.interval_steps if lost_reset is not None else t_end - t
            for t0 in range(t, t_end, chunk):
                before = bf.step.copy()
                st = bf.run(self.traj, min(chunk, t_end - t0)).stats
                if lost_reset is not None:
                    lost_reset.after_interval(st, before)
                if t >= N // 4:
                    err_sq += st[:, K.ST_ERR_SQ_SUM]
                    steps += st[:, K.ST_STEPS]
            t = t_end
        scored = N - N // 4
        return np.sqrt((err_sq + (scored - steps) * LOST_ERROR_DEG**2) / scored)


class Search:
    """The search space and the objective, built from the args in whichever process runs trials."""

    def __init__(self, args: Args, verbose: bool = False):
        from raukf_gym.envs.config import env_config_from
        from raukf_gym.paths import resolve_input

        self.args = args
        self.env_cfg = env_config_from(resolve_input(args.env_config))
        self.action = self.env_cfg.action
        self.learned = self.action.learned()
        self.centers = self.env_cfg.centers()
        self.verbose = verbose
        self._episodes: EpisodeSet | None = None

    @property
    def episodes(self) -> EpisodeSet:
        """The fixed episodes (their truth is generated on first use)."""
        if self._episodes is None:
            if self.verbose:
                print(f"generating {self.args.episodes} episodes of {self.env_cfg.episode_duration_s:g} s ...", flush=True)
            self._episodes = EpisodeSet(self.env_cfg, [self.args.base_seed + i for i in range(self.args.episodes)])
        return self._episodes

    def distributions(self) -> dict:
        import optuna

        return {f"a_{k}": optuna.distributions.FloatDistribution(-1.0, 1.0) for k in self.learned}

    def values_of(self, params: dict) -> dict[str, float]:
        """Trial parameters (actions in [-1, 1]) -> the settings they map to."""
        return {k: float(getattr(self.action, k).to_value(params[f"a_{k}"], self.centers[k])) for k in self.learned}

    def score(self, params: dict) -> float:
        return float(np.mean(self.episodes.rmse(self.values_of(params))))

    def seed_trials(self) -> list[dict]:
        """Trials every study starts with: the paper setting (response off, no Q ceiling), the
        process-fault response at the filter config's settings (raukf_pf), and that with the
        adapted Q capped at Q0 (``q_max_ratio`` 1)."""
        a, c = self.action, self.centers
        out = [{f"a_{k}": 0.0 for k in self.learned}]
        targets = []
        if "pf_threshold" in self.learned:
            pf = self.env_cfg.filter.process_fault
            targets.append({"pf_threshold": pf.threshold, "pf_cap_deg_h": pf.bump_cap_deg_h, "pf_refractory_s": pf.refractory_s})
        if "q_max_ratio" in self.learned and a.q_max_ratio.lo <= 1.0 <= a.q_max_ratio.hi:
            targets.append({**(targets[0] if targets else {}), "q_max_ratio": 1.0})
        for target in targets:
            out.append({f"a_{k}": float(getattr(a, k).to_action(target[k], c[k])) if k in target else 0.0 for k in self.learned})
        return out


def storage_url(storage: str, out_dir: str) -> str:
    """``--storage``: an RDB URL (``sqlite:///study.db``, ``postgresql://...``), ``journal:PATH``, or
    empty for the journal file ``study.journal`` in the run directory."""
    if not storage:
        return "journal:" + os.path.join(out_dir, "study.journal")
    return storage


def recorded_storage(url: str, out_dir: str) -> str:
    """The storage as ``tune.json`` keeps it: a journal inside the run directory relative to it, so
    the directory can be moved or shipped and still resumed."""
    if url.startswith("journal:"):
        path = os.path.abspath(url[len("journal:") :])
        if os.path.dirname(path) == os.path.abspath(out_dir):
            return "journal:" + os.path.basename(path)
    return url


def resolved_storage(recorded: str, out_dir: str) -> str:
    """Inverse of ``recorded_storage``: a relative journal path is relative to the run directory."""
    if recorded.startswith("journal:") and not os.path.isabs(recorded[len("journal:") :]):
        return "journal:" + os.path.join(out_dir, recorded[len("journal:") :])
    return recorded


#: [s] a journal lock this old is taken as left by a killed process and released
JOURNAL_LOCK_GRACE_S = 10


def open_storage(url: str):
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    if url.startswith("journal:"):
        from optuna.storages.journal import JournalFileSymlinkLock

        # absolute: Optuna's lock is a symlink to this path, and a relative one would dangle, so a
        # lock left by a killed process would never be seen as stale (an endless wait on resume)
        path = os.path.abspath(url[len("journal:") :])
        os.makedirs(os.path.dirname(path), exist_ok=True)
        lock = path + ".lock"
        if os.path.islink(lock) and not os.path.exists(lock):
            os.unlink(lock)  # a dangling lock (its run directory was moved after a kill) is no live writer's
        return JournalStorage(JournalFileBackend(path, lock_obj=JournalFileSymlinkLock(path, grace_period=JOURNAL_LOCK_GRACE_S)))
    if "://" not in url:
        raise ConfigError(f"--storage {url!r}: give an RDB URL (sqlite:///study.db, postgresql://...) or journal:PATH")
    try:
        return optuna.storages.RDBStorage(url)
    except Exception as exc:  # a bad URL, a missing driver, an unreachable server
        raise ConfigError(f"--storage {url!r}: {type(exc).__name__}: {' '.join(str(exc).split())[:200]}") from None


SEARCH_KEYS = ("env_config", "episodes", "base_seed")


def _fail_dead_trials(study, resume: bool) -> int:
    """Trials this host started in a process that is gone (a SIGKILL) are failed, not left
    running. With ``resume`` (the user says the earlier run is dead) so are running trials that
    never got their owner recorded (killed between ask and the first write)."""
    import socket

    from optuna.trial import TrialState

    host, n = socket.gethostname(), 0
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        pid = t.user_attrs.get("pid")
        dead = t.user_attrs.get("host") == host and pid is not None and not os.path.exists(f"/proc/{pid}")
        if dead or (resume and pid is None):
            study._storage.set_trial_state_values(t._trial_id, state=TrialState.FAIL)
            n += 1
    return n


def tune_worker(args: dict, storage: str, study_name: str, worker: int = 0, verbose: bool = False, resume: bool = False) -> dict:
    """One worker of a study: ask-and-tell rounds of ``n_jobs`` trials until the study holds
    ``n_trials`` finished or running ones (the campaign job of ``--workers N``)."""
    import socket

    import optuna
    from optuna.trial import TrialState

    from raukf_gym.progress import Progress

    a = Args(**args)
    search = Search(a, verbose=verbose)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.load_study(study_name=study_name, storage=open_storage(storage), sampler=optuna.samplers.TPESampler(seed=a.seed + worker))
    _fail_dead_trials(study, resume and worker == 0)
    dists = search.distributions()
    n_done = lambda: len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))  # noqa: E731
    live_states = (TrialState.COMPLETE, TrialState.RUNNING, TrialState.WAITING)  # finished, or some worker's
    bar = Progress(a.n_trials, "tune", "trial", enabled=verbose)
    bar.update(n_done(), "resuming" if n_done() else "")
    mine = 0
    host, pid = socket.gethostname(), os.getpid()
    with ThreadPoolExecutor(max_workers=a.n_jobs) as pool:
        while True:
            busy = len(study.get_trials(deepcopy=False, states=live_states))
            k = min(a.n_jobs, a.n_trials - busy)
            if k <= 0:
                break
            trials = [study.ask(dists) for _ in range(k)]
            # another worker may have counted the same free places: the storage numbers every
            # trial once, so only the first n_trials live ones (by number) run, and a trial past
            # them is given back unrun (pruned; the results read the complete trials only)
            live = sorted(t.number for t in study.get_trials(deepcopy=False, states=live_states))
            keep = set(live[: a.n_trials])
            for tr in trials:
                if tr.number not in keep:
                    study.tell(tr, state=TrialState.PRUNED)
            trials = [tr for tr in trials if tr.number in keep]
            if not trials:
                break
            for tr in trials:
                tr.set_user_attr("host", host)
                tr.set_user_attr("pid", pid)
                tr.set_user_attr("worker", worker)
            values = list(pool.map(lambda tr: search.score(tr.params), trials))
            for tr, v in zip(trials, values):
                study.tell(tr, v)
            mine += len(trials)
            best = search.values_of(study.best_params)
            bar.update(len(trials), f"best {study.best_value:.4f} deg (" + ", ".join(f"{n} {x:.3g}" for n, x in best.items()) + ")")
    bar.close()
    return {"worker": worker, "trials": mine}


def tune(
    args: Args,
    out_dir: str,
    command: str = "",
    verbose: bool = True,
    storage: str = "",
    study_name: str = "raukf_tune",
    backend: str = "local",
    workers: int = 1,
    ray_address: str | None = None,
    resume: bool = False,
) -> dict:
    import optuna

    from raukf_gym.atomic import save_figure_atomic, write_csv_atomic, write_json_atomic
    from raukf_gym.campaign import Job, make_backend, run_campaign

    t0 = time.time()
    search = Search(args, verbose=False)  # validates the env config before anything is written
    if backend != "local" or workers != 1:
        make_backend(backend, workers, ray_address)  # an unknown backend or a missing Ray, likewise
    url = storage_url(storage, out_dir)
    st = open_storage(url)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name=study_name, storage=st, direction="minimize", load_if_exists=True)
    search_args = {k: getattr(args, k) for k in SEARCH_KEYS}
    if not study.trials and not study.user_attrs:
        study.set_user_attr("search", search_args)
        for params in search.seed_trials():
            study.enqueue_trial(params)
    elif study.user_attrs.get("search") != search_args:
        raise ConfigError(f"--storage {url}: study {study_name!r} was made with {study.user_attrs.get('search')}, not {search_args}; name another study or storage")
    write_json_atomic(os.path.join(out_dir, "tune.json"), {"args": dataclasses.asdict(args), "storage": recorded_storage(url, out_dir), "study_name": study_name})
    if backend == "local" and workers == 1:
        report = None
        tune_worker(dataclasses.asdict(args), url, study_name, 0, verbose, resume)  # in this process: its output, one deterministic stream of trials
    else:
        job_kwargs = {"args": dataclasses.asdict(args), "storage": url, "study_name": study_name, "resume": resume}
        jobs = [Job(f"tune-worker-{w}", "raukf_gym.agents.tune:tune_worker", {**job_kwargs, "worker": w}) for w in range(workers)]
        rep = run_campaign(jobs, backend, workers, ray_address)
        report = rep.summary()
        if verbose:
            print("campaign: " + rep.line())
    study = optuna.load_study(study_name=study_name, storage=open_storage(url))
    from optuna.trial import TrialState

    done = [t for t in study.trials if t.state == TrialState.COMPLETE]
    if not done:
        raise ConfigError(f"tune: no trial of study {study_name!r} finished")
    paper_trial = next((t for t in done if all(v == 0.0 for v in t.params.values())), None)
    paper = paper_trial.value if paper_trial is not None else float(np.mean(search.episodes.rmse({})))
    values_of = search.values_of
    env_cfg = search.env_cfg
    best = study.best_trial
    best_values = values_of(best.params)
    result = {
        **best_values,
        "values": best_values,
        "actions": {k: best.params[f"a_{k}"] for k in search.learned},
        "objective_mean_rmse_deg": best.value,
        "paper_mean_rmse_deg": paper,
        "ratio_to_paper": best.value / paper,
        "episodes": args.episodes,
        "base_seed": args.base_seed,
        "n_trials": args.n_trials,
        "finished_trials": len(done),
        "n_jobs": args.n_jobs,
        "workers": workers,
        "backend": backend,
        "sampler_seed": args.seed,
        "storage": recorded_storage(url, out_dir),
        "study_name": study_name,
        "campaign": report,
        "wall_s": round(time.time() - t0, 1),
        "command": command,
        "env_config": args.env_config,
    }
    trials = [{"number": t.number, **values_of(t.params), "mean_rmse_deg": t.value, "worker": t.user_attrs.get("worker", 0)} for t in done]
    write_csv_atomic(os.path.join(out_dir, "trials.csv"), trials)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    on = np.array([np.isfinite(t.get("pf_threshold", np.inf)) for t in trials])
    g = np.array([t["gamma"] for t in trials])
    th = np.array([t["chi2_threshold"] for t in trials])
    c = np.log10([t["mean_rmse_deg"] for t in trials])
    sc = ax.scatter(g[~on], th[~on], c=c[~on], cmap="viridis_r", s=18, marker="o", vmin=c.min(), vmax=c.max(), label="process-fault response off")
    if on.any():
        ax.scatter(g[on], th[on], c=c[on], cmap="viridis_r", s=26, marker="^", vmin=c.min(), vmax=c.max(), label="response on")
    ax.plot(env_cfg.filter.gamma, env_cfg.filter.chi2_threshold, "k^", ms=9, label="paper")
    ax.plot(result["gamma"], result["chi2_threshold"], "r*", ms=14, label="best constant")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("gamma")
    ax.set_ylabel("chi-square threshold")
    fig.colorbar(sc, label="log10 mean RMSE [deg]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure_atomic(fig, os.path.join(out_dir, "tuning.png"), dpi=100)
    plt.close(fig)
    write_json_atomic(os.path.join(out_dir, "best_constant.json"), result)  # last: its presence means the study finished
    if verbose:
        print(
            "best: " + ", ".join(f"{k} {x:.4g}" for k, x in best_values.items()) + f": mean RMSE {best.value:.4f} deg "
            f"({result['ratio_to_paper']:.3f} x paper {paper:.4f} deg) over {args.episodes} episodes, {args.n_trials} trials in {result['wall_s']:.0f} s -> {out_dir}"
        )
    return result


def add_arguments(p: argparse.ArgumentParser) -> None:
    from raukf_gym.campaign import add_backend_arguments

    add_config_args(p, Args, "configs/agents/tune.yaml")
    p.add_argument("--out", default=None, metavar="DIR", help="output directory, relative to the working directory (default: a new runs/tune__<time>)")
    p.add_argument(
        "--force",
        action="store_true",
        help="write into --out even if it is not empty: the old run's results are removed first, and a study in its default storage is replaced by a new one",
    )
    p.add_argument(
        "--storage",
        default="",
        metavar="URL",
        help="Optuna storage: an RDB URL (sqlite:///study.db, postgresql://...) or journal:PATH (default: the journal file study.journal in the run directory)",
    )
    p.add_argument("--study-name", default="raukf_tune", help="the study in the storage (default: %(default)s); workers and machines that name the same study share it")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the study of an earlier run in DIR (after an interruption), with its args and storage")
    add_backend_arguments(p, 1, "processes (or Ray workers) that share the study, each running n_jobs trials at a time (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary line")


def run(ns: argparse.Namespace, command: str) -> int:
    import json

    from raukf_gym.campaign import check_backend_arguments
    from raukf_gym.paths import check_out_dir, default_out, resolve_input

    check_backend_arguments(ns)
    if ns.resume:
        out = os.path.abspath(resolve_input(ns.resume))
        try:
            with open(os.path.join(out, "tune.json")) as fh:
                saved = json.load(fh)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"--resume {ns.resume}: not a tuning run directory (no readable tune.json: {type(exc).__name__})") from None
        args = load_args(Args, saved["args"], ns.overrides)
        storage, study_name = resolved_storage(saved["storage"], out), saved["study_name"]
    else:
        args = load_args(Args, ns.config, ns.overrides)
        out = check_out_dir(ns.out or default_out("tune"), force=ns.force)
        storage, study_name = ns.storage, ns.study_name
        if ns.force:
            # --force starts a new run: no result of the old one may stand next to it (an interrupted
            # new study would otherwise leave the old best_constant.json looking like its result),
            # and a new study in the run's own default storage
            old = ["best_constant.json", "trials.csv", "tuning.png"] + ([] if storage else ["study.journal", "tune.json"])
            for name in old:
                if os.path.isfile(os.path.join(out, name)):
                    os.unlink(os.path.join(out, name))
    tune(
        args,
        out,
        command=command,
        verbose=not ns.quiet,
        storage=storage,
        study_name=study_name,
        backend=ns.backend,
        workers=ns.workers,
        ray_address=ns.ray_address,
        resume=bool(ns.resume),
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    from raukf_gym.cli import main as cli_main

    return cli_main(["tune", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
