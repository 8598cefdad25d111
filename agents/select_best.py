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
Each distinct policy is scored once: candidates with the same bytes (the final model and the
last checkpoint) share one row's numbers.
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


def _untrained(candidate: tuple) -> tuple:
    """The warm-started, untrained policy (action 0 for every observation) as a candidate: a
    candidate's model with its action head zeroed, as ``train`` starts it (``zero_mean_action``).
    A run keeps no copy of it once a selection has replaced its first best model, and a later
    selection must still be able to fall back to it."""
    from raukf_gym.agents.train import zero_mean_action

    from raukf_gym.policy_io import load_model, with_model

    _, files, _, vn = candidate
    untrained = load_model(files)  # a fresh copy: the candidate itself stays as it is
    zero_mean_action(untrained)
    return ("untrained", with_model(files, untrained), untrained, vn)


def select_run(run_dir: str, seeds: int, tolerance: float | None, suite_path: str | None, command: str) -> dict:
    """Score every candidate of one run and make the winner its best model; returns best.json's row."""
    from raukf_gym.agents.train import NormalizedModel, validation_fields, validation_rmse, write_metrics

    from raukf_gym.atomic import write_json_atomic
    from raukf_gym.evaluation import _run_env_config, load_suite
    from raukf_gym.paths import resolve_input
    from raukf_gym.policies import PaperPolicy
    from raukf_gym.policy_io import copy_policy, load_model, load_vecnormalize

    run_args = _run_args(run_dir)
    env_cfg = _run_env_config(run_dir)
    suite_path = suite_path or run_args.eval_suite
    suite = load_suite(resolve_input(suite_path))
    tol = run_args.selection_tolerance if tolerance is None else float(tolerance)
    ref = validation_rmse(suite, env_cfg, PaperPolicy(env_cfg), seeds)
    candidates = [(label, files, load_model(files), load_vecnormalize(files)) for label, files in _candidates(run_dir)]
    if not candidates:
        raise ConfigError(f"{run_dir}: no checkpoint or model verifies against its manifest; nothing to select from")
    if run_args.warm_start == "zero_action":
        candidates.insert(0, _untrained(candidates[-1]))
    rows, best, scored = [], None, {}
    for label, files, model, vn in candidates:
        same_bytes = (files.model, files.vecnormalize)  # the final model is the last checkpoint, the best one an earlier candidate
        if same_bytes not in scored:
            scored[same_bytes] = validation_fields(validation_rmse(suite, env_cfg, NormalizedModel(model, vn), seeds), ref, tol)
        scores, per_scenario = scored[same_bytes]
        row = {"candidate": label, "timesteps": 0 if label == "untrained" else int(model.num_timesteps), **scores, **per_scenario}
        rows.append(row)
        if best is None or row["selection_score"] < best[0]["selection_score"]:  # ties keep the earlier (fewer steps) candidate
            best = (row, files)
    write_metrics(os.path.join(run_dir, "selection.csv"), rows)
    row, files = best
    copy_policy(files, run_dir, "best")
    out = {**row, "selected_by": command, "eval_seeds": seeds, "selection_tolerance": tol, "suite": suite_path}
    write_json_atomic(os.path.join(run_dir, "best.json"), out)
    return out


def select_job(run_dir: str, seeds: int, tolerance: float | None, suite_path: str | None, command: str) -> dict:
    """One run as a campaign job."""
    row = select_run(run_dir, seeds, tolerance, suite_path, command)
    return {"run_dir": run_dir, **{k: row[k] for k in ("candidate", "timesteps", "selection_score", "ratio_to_reference")}}


def add_arguments(p: argparse.ArgumentParser) -> None:
    from raukf_gym.campaign import add_backend_arguments

    p.add_argument("run_dir", metavar="RUN_DIR", help="a training run, or a multi-seed training directory (every run in it)")
    p.add_argument("--seeds", type=int, default=10, help="validation seeds per scenario (the suite's first ones; default %(default)s)")
    p.add_argument("--tolerance", type=float, default=None, help="selection tolerance (default: the run's selection_tolerance)")
    p.add_argument("--suite", default=None, metavar="FILE", help="the suite to select on (default: the run's eval_suite, the validation suite)")
    p.add_argument("--quiet", action="store_true", help="no per-run lines")
    add_backend_arguments(p, workers_default=1, workers_help="runs scored at the same time (one job per run)")


def run(ns: argparse.Namespace, command: str) -> int:
    from raukf_gym.campaign import Job, check_backend_arguments, run_campaign
    from raukf_gym.evaluation import load_suite, run_dirs_of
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
    for r in runs:
        if not _candidates(r):
            raise ConfigError(f"{r}: no checkpoint or model verifies against its manifest; nothing to select from")
    t0 = time.time()
    job_kwargs = {"seeds": ns.seeds, "tolerance": ns.tolerance, "suite_path": ns.suite, "command": command}
    jobs = [Job(os.path.basename(r), "raukf_gym.agents.select_best:select_job", {"run_dir": r, **job_kwargs}) for r in runs]

    def done(res) -> None:
        if not ns.quiet or not res.ok:
            v = res.value or {}
            picked = f"{v['candidate']} (step {v['timesteps']}), score {v['selection_score']:.3f}, suite ratio {v['ratio_to_reference']:.3f}" if res.ok else ""
            print(f"[select] {res.key}: " + (picked if res.ok else f"FAILED: {res.error}"), flush=True)

    rep = run_campaign(jobs, ns.backend, ns.workers, ns.ray_address, on_done=done)
    if runs != [ns.run_dir]:  # a multi-seed training: its learning curves, now from selection.csv
        from raukf_gym.plots import seed_learning_curves

        seed_learning_curves(runs, os.path.join(ns.run_dir, "learning_curves.png"))
    print(f"select: {rep.line()} in {time.time() - t0:.0f} s")
    return 1 if rep.failed else 0


def main(argv: list[str] | None = None) -> int:
    from raukf_gym.cli import main as cli_main

    return cli_main(["select", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
