"""Pick a run's best model again, on the validation suite, from the checkpoints it saved.

    raukf-gym select RUN_DIR [--seeds N] [--tolerance T] [--suite FILE] [--workers N]

``RUN_DIR`` is one training run or a multi-seed training directory (``raukf-gym train --seeds``:
every run in it). Training picks its best model with ``eval_seeds`` validation episodes per
scenario (3 by default, to keep training fast); this scores every candidate of the run on
``--seeds`` of them (default 10), with the same rule (:func:`raukf_gym.agents.train.selection_score`
against the run's action-0 policy): each verified checkpoint in ``checkpoints/``, the final model,
the current best model and, with the zero-action warm start, the untrained policy (a candidate's
model with its action head zeroed, as training starts it: action 0 everywhere, score 1), so a
second selection can still fall back to it after the first replaced the untrained best model.
A run trained with the NIS-jump guard (``algo_kwargs.guard_nis_jump``) is scored with it, the
reference too (:func:`raukf_gym.agents.train.scored_policy`), as during its training.
Each distinct policy is scored once: candidates with the same bytes (the final model and the
last checkpoint) share one row's numbers. With ``--workers N`` every distinct policy of every run is
a campaign job, and so is the action-0 reference, once for all runs with the same env and suite;
a run is written as soon as its last job is in.
The run's ``best_model.zip``, ``best_vecnormalize.pkl`` and ``best.json`` become the winner (the
winner's verified files copied byte for byte, the untrained policy's model bytes rebuilt; each
file atomically, the manifest updated last), and
``selection.csv`` records every candidate's score and per-scenario RMSE; for a multi-seed
directory, its ``learning_curves.png`` is redrawn from them. The suite is the run's
``eval_suite`` (the validation suite) unless ``--suite`` names another; the test suite is never
the right one. Only the named run directories are written.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from raukf_gym.config import ConfigError


def _candidates(run_dir: str) -> list:
    """(label, verified files) of every policy of the run that verifies against its manifest."""
    from raukf_gym.policy_io import checkpoint_dirs, read_policy_files

    places = [(f"step_{step}", path, "final") for step, path in sorted(checkpoint_dirs(os.path.join(run_dir, "checkpoints")))]
    out = []
    for label, directory, which in [*places, ("final", run_dir, "final"), ("best", run_dir, "best")]:
        try:
            out.append((label, read_policy_files(directory, which)))
        except ConfigError:
            continue  # a policy that does not verify is no candidate
    return out


def _run_args(run_dir: str):
    """The training args the run was started with (its config.yaml), defaults filled in."""
    from raukf_gym.agents.common import load_args
    from raukf_gym.agents.train import Args

    from raukf_gym.evaluation import _run_config

    saved = dict(_run_config(run_dir).get("args") or {})
    saved.pop("out_dir", None)  # runs written before --out existed
    return load_args(Args, saved, [])


def _untrained(files):
    """The warm-started, untrained policy (action 0 for every observation): ``files``' model with
    its action head zeroed, as ``train`` starts it (``zero_mean_action``). A run keeps no copy of it
    once a selection has replaced its first best model, and a later selection must still be able
    to fall back to it."""
    from raukf_gym.agents.train import zero_mean_action

    from raukf_gym.policy_io import load_model

    untrained = load_model(files)  # a fresh copy: the saved policy itself stays as it is
    zero_mean_action(untrained)
    return untrained


def _plan(run_dir: str) -> list[tuple]:
    """The run's candidates in ``selection.csv``'s order, each (label, verified files, policy key):
    the untrained policy first (zero-action warm start only; files None), then every saved policy
    that verifies. Candidates with the same bytes (the final model and the last checkpoint) get the
    first one's label as key, so each distinct policy is scored once."""
    candidates = _candidates(run_dir)
    if not candidates:
        raise ConfigError(f"{run_dir}: no checkpoint or model verifies against its manifest; nothing to select from")
    plan, first_label = [], {}
    if _run_args(run_dir).warm_start == "zero_action":
        plan.append(("untrained", None, "untrained"))
    for label, files in candidates:
        plan.append((label, files, first_label.setdefault((files.model, files.vecnormalize), label)))
    return plan


def _setting(run_dir: str, suite_path: str | None, tolerance: float | None) -> tuple:
    """(the run's env, the suite, its path, the tolerance) that one run is selected with."""
    from raukf_gym.evaluation import _run_env_config, load_suite
    from raukf_gym.paths import resolve_input

    run_args = _run_args(run_dir)
    suite_path = suite_path or run_args.eval_suite
    tol = run_args.selection_tolerance if tolerance is None else float(tolerance)
    return _run_env_config(run_dir), load_suite(resolve_input(suite_path)), suite_path, tol


def score_policy(run_dir: str, key: str, seeds: int, suite_path: str | None) -> tuple[int, dict]:
    """(timesteps, validation RMSE per scenario) of one policy of the run on the first ``seeds``
    seeds of its selection suite: the action-0 reference (``key`` "reference"), the untrained
    policy, or the saved policy labelled ``key``. A campaign job of ``select --workers N``."""
    from raukf_gym.agents.train import NormalizedModel, scored_policy, validation_rmse

    from raukf_gym.policies import PaperPolicy
    from raukf_gym.policy_io import load_model, load_vecnormalize

    env_cfg, suite, _, _ = _setting(run_dir, suite_path, None)
    run_args = _run_args(run_dir)
    if key == "reference":
        return 0, validation_rmse(suite, env_cfg, scored_policy(PaperPolicy(env_cfg), run_args, env_cfg), seeds)
    candidates = dict(_candidates(run_dir))
    if key == "untrained":
        files = list(candidates.values())[-1]
        model, timesteps = _untrained(files), 0
    else:
        files = candidates[key]
        model = load_model(files)
        timesteps = int(model.num_timesteps)
    return timesteps, validation_rmse(suite, env_cfg, scored_policy(NormalizedModel(model, load_vecnormalize(files)), run_args, env_cfg), seeds)


def _finish(run_dir: str, plan: list[tuple], scored: dict, ref: dict, setting: tuple, seeds: int, command: str) -> dict:
    """Write ``selection.csv`` (every candidate's row), install the winner as the run's best model and
    write ``best.json``; returns its row. ``scored`` maps each policy key to (timesteps, RMSE)."""
    from raukf_gym.agents.train import validation_fields, write_metrics

    from raukf_gym.atomic import write_json_atomic
    from raukf_gym.policy_io import copy_policy, with_model

    _, _, suite_path, tol = setting
    rows, best = [], None
    for label, files, key in plan:
        timesteps, rmse = scored[key]
        scores, per_scenario = validation_fields(rmse, ref, tol)
        row = {"candidate": label, "timesteps": timesteps, **scores, **per_scenario}
        rows.append(row)
        if best is None or row["selection_score"] < best[0]["selection_score"]:  # ties keep the earlier (fewer steps) candidate
            best = (row, files)
    write_metrics(os.path.join(run_dir, "selection.csv"), rows)
    row, files = best
    if files is None:  # the untrained policy: its model bytes rebuilt from the last saved policy's
        files = with_model(plan[-1][1], _untrained(plan[-1][1]))
    copy_policy(files, run_dir, "best")
    out = {**row, "selected_by": command, "eval_seeds": seeds, "selection_tolerance": tol, "suite": suite_path}
    write_json_atomic(os.path.join(run_dir, "best.json"), out)
    return out


def _policy_keys(plan: list[tuple]) -> list[str]:
    """The distinct policies a plan scores, in its order."""
    return list(dict.fromkeys(key for _, _, key in plan))


def select_run(run_dir: str, seeds: int, tolerance: float | None, suite_path: str | None, command: str) -> dict:
    """Score every candidate of one run, one after the other, and make the winner its best model;
    returns best.json's row."""
    plan = _plan(run_dir)
    setting = _setting(run_dir, suite_path, tolerance)
    _, ref = score_policy(run_dir, "reference", seeds, suite_path)
    scored = {key: score_policy(run_dir, key, seeds, suite_path) for key in _policy_keys(plan)}
    return _finish(run_dir, plan, scored, ref, setting, seeds, command)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from raukf_gym.campaign import add_backend_arguments

    p.add_argument("run_dir", metavar="RUN_DIR", help="a training run, or a multi-seed training directory (every run in it)")
    p.add_argument("--seeds", type=int, default=10, help="validation seeds per scenario (the suite's first ones; default %(default)s)")
    p.add_argument("--tolerance", type=float, default=None, help="selection tolerance (default: the run's selection_tolerance)")
    p.add_argument("--suite", default=None, metavar="FILE", help="the suite to select on (default: the run's eval_suite, the validation suite)")
    p.add_argument("--quiet", action="store_true", help="no per-run lines")
    add_backend_arguments(p, workers_default=1, workers_help="policies scored at the same time (a job per distinct policy of every run and per action-0 reference)")


def run(ns: argparse.Namespace, command: str) -> int:
    from raukf_gym.campaign import Job, JobResult, check_backend_arguments, run_campaign
    from raukf_gym.evaluation import _run_config, load_suite, run_dirs_of
    from raukf_gym.paths import resolve_input

    runs = run_dirs_of(ns.run_dir)
    if not runs:
        raise ConfigError(f"RUN_DIR {ns.run_dir}: not a training run (no config.yaml) nor a directory of runs")
    if not 1 <= ns.seeds <= 10000:
        raise ConfigError(f"--seeds {ns.seeds} is out of range: allowed 1 <= seeds <= 10000")
    if ns.tolerance is not None and not 0.0 <= ns.tolerance <= 10.0:
        raise ConfigError(f"--tolerance {ns.tolerance} is out of range: allowed 0 <= tolerance <= 10")
    check_backend_arguments(ns)
    for suite_path in dict.fromkeys(ns.suite or _run_args(r).eval_suite for r in runs):
        # a bad suite, or more seeds than it has per scenario, fails here, before any run is touched
        load_suite(resolve_input(suite_path)).all_seeds(ns.seeds)
    plans = {r: _plan(r) for r in runs}  # a run with nothing to select from fails here, before any is touched
    t0 = time.time()
    # one job per distinct policy of every run, and one action-0 reference per distinct env and
    # suite: N workers stay busy to the end whatever the number of runs
    settings = {r: _setting(r, ns.suite, ns.tolerance) for r in runs}
    jobs = []
    reference_of, reference_jobs = {}, {}  # run -> its reference job's key; (env, suite) -> that key
    for r in runs:
        same = (json.dumps(_run_config(r).get("env"), sort_keys=True, default=str), settings[r][2])
        if same not in reference_jobs:
            reference_jobs[same] = f"reference:{os.path.basename(r)}"
            jobs_args = {"run_dir": r, "key": "reference", "seeds": ns.seeds, "suite_path": ns.suite}
            jobs.append(Job(reference_jobs[same], "raukf_gym.agents.select_best:score_policy", jobs_args))
        reference_of[r] = reference_jobs[same]
    policy_job = {}
    for r in runs:
        for key in _policy_keys(plans[r]):
            policy_job[(r, key)] = f"{os.path.basename(r)}:{key}"
            jobs.append(Job(policy_job[(r, key)], "raukf_gym.agents.select_best:score_policy", {"run_dir": r, "key": key, "seeds": ns.seeds, "suite_path": ns.suite}))
    results: dict[str, object] = {}
    failed_runs: list[str] = []
    finished: set[str] = set()

    def done(res) -> None:
        results[res.key] = res
        for r in runs:
            if r in finished:
                continue
            needed = [reference_of[r], *(policy_job[(r, key)] for key in _policy_keys(plans[r]))]
            bad = [results[k] for k in needed if k in results and not results[k].ok]
            if not bad and not all(k in results for k in needed):
                continue  # still running
            finished.add(r)
            if not bad:
                scored = {key: results[policy_job[(r, key)]].value for key in _policy_keys(plans[r])}
                try:
                    v = _finish(r, plans[r], scored, results[reference_of[r]].value[1], settings[r], ns.seeds, command)
                except Exception as exc:  # e.g. a full disk: this run fails, the others go on
                    bad = [JobResult(f"{os.path.basename(r)}: writing its selection", False, error=f"{type(exc).__name__}: {exc}")]
            if bad:
                failed_runs.append(r)
                print(f"[select] {os.path.basename(r)}: FAILED: {bad[0].key}: {bad[0].error}", flush=True)
                continue
            if not ns.quiet:
                picked = f"{v['candidate']} (step {v['timesteps']}), score {v['selection_score']:.3f}, suite ratio {v['ratio_to_reference']:.3f}"
                print(f"[select] {os.path.basename(r)}: {picked}", flush=True)

    rep = run_campaign(jobs, ns.backend, ns.workers, ns.ray_address, on_done=done)
    if runs != [ns.run_dir]:  # a multi-seed training: its learning curves, now from selection.csv
        from raukf_gym.plots import seed_learning_curves

        seed_learning_curves(runs, os.path.join(ns.run_dir, "learning_curves.png"))
    print(f"select: {len(runs) - len(failed_runs)} of {len(runs)} runs selected; {rep.line()} in {time.time() - t0:.0f} s")
    return 1 if rep.failed or failed_runs else 0


def main(argv: list[str] | None = None) -> int:
    from raukf_gym.cli import main as cli_main

    return cli_main(["select", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
