"""raukf-gym select: every verified candidate scored on the validation suite with the training
rule, the winner becomes the run's best model, only the named runs are written."""

from __future__ import annotations

import csv
import json
import os
import shutil

import numpy as np
import pytest
from tiny import as_set, train_args

from raukf_gym.cli import main as cli_main


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory, tiny_env_config):
    """A multi-seed training of two tiny runs, checkpoints every 128 steps."""
    parent = tmp_path_factory.mktemp("sel") / "multi"
    assert cli_main(["train", "--quiet", *as_set(train_args(tiny_env_config)), "--seeds", "0", "1", "--workers", "1", "--out", str(parent)]) == 0
    return parent


def test_select_scores_every_candidate_and_installs_the_winner(two_runs, tmp_path):
    parent = tmp_path / "copy"
    shutil.copytree(two_runs, parent)
    (parent / "learning_curves.png").unlink()  # written by train --seeds; select redraws it
    run0 = parent / "tiny__0"
    n_ckpt = len([d for d in os.listdir(run0 / "checkpoints") if d.startswith("step_")])
    trained_best = {r: json.load(open(parent / r / "best.json")) for r in ("tiny__0", "tiny__1")}
    # the training's own seeds (eval_seeds 2) and tolerance: select must reproduce its scores
    assert cli_main(["select", str(parent), "--seeds", "2", "--quiet"]) == 0
    for run in ("tiny__0", "tiny__1"):
        rows = list(csv.DictReader(open(parent / run / "selection.csv")))
        assert [r["candidate"] for r in rows][-2:] == ["final", "best"] and rows[0]["candidate"] == "untrained"
        assert len(rows) == (n_ckpt if run == "tiny__0" else len(rows) - 3) + 3
        # the untrained policy is the action-0 reference itself: the same episodes, the same errors
        assert float(rows[0]["selection_score"]) == 1.0 and float(rows[0]["ratio_to_reference"]) == 1.0 and rows[0]["timesteps"] == "0"
        scores = np.array([float(r["selection_score"]) for r in rows])
        best = json.load(open(parent / run / "best.json"))
        assert best["selection_score"] == pytest.approx(scores.min())
        assert best["candidate"] == rows[int(np.argmin(scores))]["candidate"]  # the first of equal scores
        assert best["eval_seeds"] == 2 and best["selected_by"].startswith("raukf-gym select")
        # the old best model rescored on the same episodes gets the score training gave it, so the winner is never worse
        assert float(rows[-1]["selection_score"]) == pytest.approx(trained_best[run]["selection_score"], rel=1e-12)
        assert best["selection_score"] <= trained_best[run]["selection_score"]
        # a checkpoint taken at an evaluation step scores what training measured there
        measured = {int(r["timesteps"]): float(r["validation_rmse_deg"]) for r in csv.DictReader(open(parent / run / "metrics.csv"))}
        same = [r for r in rows if r["candidate"].startswith("step_") and int(r["timesteps"]) in measured]
        assert same
        for r in same:
            assert float(r["validation_rmse_deg"]) == pytest.approx(measured[int(r["timesteps"])], rel=1e-12)
    assert (parent / "learning_curves.png").stat().st_size > 0
    # the installed best model loads and verifies against the updated manifest
    from raukf_gym.evaluation import LearnedPolicy

    LearnedPolicy(str(run0), which="best")
    # the original runs were not touched
    assert not (two_runs / "tiny__0" / "selection.csv").exists()


def test_a_second_selection_can_still_fall_back_to_the_untrained_policy(two_runs, tmp_path, monkeypatch):
    """Once a selection has installed a checkpoint as the best model, the untrained policy is no
    longer on disk; the next selection rebuilds it (action head zeroed) and installs it when it wins."""
    import raukf_gym.agents.train as train_mod
    from raukf_gym.agents.select_best import select_run

    from raukf_gym.evaluation import LearnedPolicy

    run = tmp_path / "run"
    shutil.copytree(two_runs / "tiny__0", run)
    real = train_mod.validation_fields

    def only_action_zero_passes(rmse, ref_rmse, tolerance):
        scores, per_scenario = real(rmse, ref_rmse, tolerance)
        same = all(np.array_equal(rmse[k], ref_rmse[k]) for k in ref_rmse)
        return {**scores, "selection_score": 1.0 if same else 2.0}, per_scenario

    monkeypatch.setattr(train_mod, "validation_fields", only_action_zero_passes)
    assert select_run(str(run), 2, None, None, "test")["candidate"] == "untrained"
    best = json.load(open(run / "best.json"))
    assert (best["candidate"], best["timesteps"]) == ("untrained", 0)
    policy = LearnedPolicy(str(run), which="best")  # verifies against the updated manifest
    obs = np.random.default_rng(0).normal(size=(6, *policy.model.observation_space.shape)).astype(np.float32)
    action, _ = policy.predict(obs, deterministic=True)
    assert action.shape == (6, *policy.model.action_space.shape) and np.all(action == 0.0)


def test_candidates_with_the_same_bytes_are_scored_once(two_runs, tmp_path, monkeypatch):
    """The final model is the last checkpoint and the best model an earlier candidate, byte for
    byte: each distinct policy runs the validation episodes once, and its duplicates share its numbers."""
    import raukf_gym.agents.train as train_mod
    from raukf_gym.agents.select_best import select_run

    run = tmp_path / "run"
    shutil.copytree(two_runs / "tiny__0", run)
    ckpts = sorted(d for d in os.listdir(run / "checkpoints") if d.startswith("step_"))
    assert open(run / "model.zip", "rb").read() == open(run / "checkpoints" / ckpts[-1] / "model.zip", "rb").read()
    calls = []
    real = train_mod.validation_rmse
    monkeypatch.setattr(train_mod, "validation_rmse", lambda *a, **k: calls.append(a[2]) or real(*a, **k))
    on_disk = [(run / "checkpoints" / c / "model.zip", run / "checkpoints" / c / "vecnormalize.pkl") for c in ckpts]
    on_disk += [(run / "model.zip", run / "vecnormalize.pkl"), (run / "best_model.zip", run / "best_vecnormalize.pkl")]
    distinct = {(m.read_bytes(), v.read_bytes()) for m, v in on_disk}  # before select replaces the best model
    assert len(distinct) < len(on_disk)
    select_run(str(run), 2, None, None, "test")
    assert len(calls) == 1 + 1 + len(distinct)  # the action-0 reference, the untrained policy, each distinct saved policy
    rows = {r["candidate"]: r for r in csv.DictReader(open(run / "selection.csv"))}
    last = rows[f"step_{int(ckpts[-1].split('_')[1])}"]
    assert {k: v for k, v in rows["final"].items() if k != "candidate"} == {k: v for k, v in last.items() if k != "candidate"}


def test_select_refuses_bad_input_in_one_line(two_runs, tmp_path, capsys):
    for argv, msg in (
        ([str(tmp_path / "nothing")], "not a training run"),
        ([str(two_runs), "--seeds", "0"], "--seeds 0 is out of range"),
        ([str(two_runs), "--tolerance", "-1"], "--tolerance -1.0 is out of range"),
        ([str(two_runs), "--suite", str(tmp_path / "missing.yaml")], "missing.yaml"),
    ):
        assert cli_main(["select", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error:") and msg in err[0], err
    assert not (two_runs / "tiny__0" / "selection.csv").exists()


def test_select_on_workers_scores_each_policy_as_a_job_and_writes_what_one_worker_writes(two_runs, tmp_path, capsys):
    """With --workers 2 every distinct policy of every run is a job, the action-0 reference one job
    for both runs (same env, same suite), and each run's selection.csv and best model are those of
    the one-after-the-other selection."""
    import torch
    from raukf_gym.agents.select_best import _plan, _policy_keys, select_run

    from raukf_gym.policy_io import load_model, read_policy_files

    parallel, serial = tmp_path / "parallel", tmp_path / "serial"
    shutil.copytree(two_runs, parallel)
    shutil.copytree(two_runs, serial)
    n_jobs = 1 + sum(len(_policy_keys(_plan(str(parallel / run)))) for run in ("tiny__0", "tiny__1"))
    assert cli_main(["select", str(parallel), "--seeds", "1", "--workers", "2"]) == 0
    out = capsys.readouterr().out
    assert f"select: 2 of 2 runs selected; {n_jobs} jobs on local (2 workers): {n_jobs} completed" in out
    assert sorted(line.split(":")[0] for line in out.splitlines() if line.startswith("[select]")) == ["[select] tiny__0", "[select] tiny__1"]
    for run in ("tiny__0", "tiny__1"):
        select_run(str(serial / run), 1, None, None, "test")
        for name in ("selection.csv", "best_vecnormalize.pkl"):
            assert (parallel / run / name).read_bytes() == (serial / run / name).read_bytes(), (run, name)
        # the model's weights (an untrained winner's zip is rebuilt, its timestamps differ)
        weights = [load_model(read_policy_files(str(d / run), "best")).policy.state_dict() for d in (parallel, serial)]
        assert weights[0].keys() == weights[1].keys() and all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
        best_parallel, best_serial = (json.load(open(d / run / "best.json")) for d in (parallel, serial))
        assert best_parallel.pop("selected_by").startswith("raukf-gym select") and best_serial.pop("selected_by") == "test"
        assert best_parallel == best_serial


def test_a_run_whose_policy_fails_to_score_is_reported_and_the_others_are_selected(two_runs, tmp_path, monkeypatch, capsys):
    import raukf_gym.agents.select_best as select_best

    parent = tmp_path / "copy"
    shutil.copytree(two_runs, parent)
    real = select_best.score_policy

    def fails_on_run_1(run_dir, key, seeds, suite_path):
        if run_dir.endswith("tiny__1") and key == "untrained":
            raise RuntimeError("scoring broke")
        return real(run_dir, key, seeds, suite_path)

    monkeypatch.setattr(select_best, "score_policy", fails_on_run_1)
    monkeypatch.setenv("RAUKF_GYM_LOCAL_INPROCESS", "1")  # one worker, jobs run in this process: the patch holds
    assert cli_main(["select", str(parent), "--seeds", "1"]) == 1
    out = capsys.readouterr().out
    assert "[select] tiny__1: FAILED: tiny__1:untrained: RuntimeError: scoring broke" in out and "select: 1 of 2 runs selected" in out
    assert (parent / "tiny__0" / "selection.csv").exists() and not (parent / "tiny__1" / "selection.csv").exists()
    assert (parent / "tiny__1" / "best.json").read_bytes() == (two_runs / "tiny__1" / "best.json").read_bytes()  # untouched
