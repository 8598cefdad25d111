"""Run directories: whole files, verified loads, resume that falls back, runs that never mix."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from tiny import N_OBS, as_set, train_args

from raukf_gym.cli import main as cli_main
from raukf_gym.evaluation import LearnedPolicy
from raukf_gym.policy_io import checkpoint_dirs, read_policy_files
from raukf_gym.validation import ConfigError


@pytest.fixture()
def run_copy(trained_run, tmp_path):
    dst = tmp_path / "run"
    shutil.copytree(trained_run, dst)
    return str(dst)


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_checkpoints_are_verified_directories(trained_run):
    steps = [s for s, _ in checkpoint_dirs(os.path.join(trained_run, "checkpoints"))]
    assert steps and steps == sorted(steps, reverse=True) and steps[-1] == 128
    for _, path in checkpoint_dirs(os.path.join(trained_run, "checkpoints")):
        files = read_policy_files(path)
        assert files.model and files.vecnormalize  # both verified against the checkpoint's manifest
    assert not [n for n in os.listdir(os.path.join(trained_run, "checkpoints")) if n.startswith(".tmp")]


def test_resume_skips_a_truncated_checkpoint_and_records_it(run_copy, capsys):
    ckpts = checkpoint_dirs(os.path.join(run_copy, "checkpoints"))
    newest_step, newest = ckpts[0]
    older_step = ckpts[1][0]
    open(os.path.join(newest, "model.zip"), "wb").close()  # what a SIGKILL during a non-atomic save left: 0 bytes
    assert cli_main(["train", "--resume", run_copy, "--set", f"total_timesteps={newest_step + 128}", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert f"skipped checkpoint step_{newest_step:012d}" in err and "does not match its SHA-256" in err
    meta = json.load(open(os.path.join(run_copy, "run.json")))
    s = meta["sessions"][-1]
    assert s["start_timesteps"] == older_step and s["resumed_from"].endswith(f"step_{older_step:012d}") and s["skipped_checkpoints"]
    assert s["status"] == "completed" and meta["timesteps"] >= newest_step + 128


def test_resume_refuses_a_checkpoint_without_its_normalisation(run_copy, capsys):
    """A missing vecnormalize.pkl made resume train on raw observations; now that checkpoint is skipped."""
    for _, path in checkpoint_dirs(os.path.join(run_copy, "checkpoints")):
        os.unlink(os.path.join(path, "vecnormalize.pkl"))
    assert cli_main(["train", "--resume", run_copy, "--quiet"]) == 2
    err = _one_error_line(capsys)
    assert "no usable checkpoint" in err and "vecnormalize.pkl is missing" in err


def test_resume_of_a_directory_that_is_no_run(tmp_path, capsys):
    assert cli_main(["train", "--resume", str(tmp_path)]) == 2
    assert "not a run directory" in _one_error_line(capsys)


def test_a_new_run_never_writes_into_another_runs_directory(run_copy, tiny_env_config, capsys):
    before = {n: os.path.getmtime(os.path.join(run_copy, n)) for n in os.listdir(run_copy)}
    assert cli_main(["train", *as_set(train_args(tiny_env_config)), "--out", run_copy, "--quiet"]) == 2
    err = _one_error_line(capsys)
    assert "not empty" in err and "--force" in err
    assert {n: os.path.getmtime(os.path.join(run_copy, n)) for n in os.listdir(run_copy)} == before


def test_force_starts_clean(run_copy, tiny_env_config):
    old_steps = [s for s, _ in checkpoint_dirs(os.path.join(run_copy, "checkpoints"))]
    with open(os.path.join(run_copy, "metrics.csv"), "a") as fh:
        fh.write("999999,0,0,0,0,0,old,0\n")
    open(os.path.join(run_copy, "notes.txt"), "w").write("mine")
    args = train_args(tiny_env_config, total_timesteps=128, checkpoint_every_steps=64)
    assert cli_main(["train", *as_set(args), "--out", run_copy, "--force", "--quiet"]) == 0
    assert "999999" not in open(os.path.join(run_copy, "metrics.csv")).read()  # no old rows appended to
    new_steps = [s for s, _ in checkpoint_dirs(os.path.join(run_copy, "checkpoints"))]
    assert max(new_steps) <= 192 < max(old_steps)  # a later resume cannot start from the old run
    assert len(json.load(open(os.path.join(run_copy, "run.json")))["sessions"]) == 1
    assert open(os.path.join(run_copy, "notes.txt")).read() == "mine"  # only the run's own files are removed


def test_force_with_several_seeds_starts_each_seed_clean(trained_run, tmp_path, tiny_env_config):
    """train --seeds ... --force once appended to the old seed's metrics.csv and kept its best model."""
    seed_dir = tmp_path / "campaign" / "tiny__0"
    shutil.copytree(trained_run, seed_dir)
    with open(seed_dir / "metrics.csv", "a") as fh:
        fh.write("999999,0,0,0,0,0,old,0\n")
    (seed_dir / "selection.csv").write_text("old selection\n")
    args = train_args(tiny_env_config, total_timesteps=128, checkpoint_every_steps=64)
    argv = ["train", *as_set(args), "--seeds", "0", "--workers", "1", "--out", str(tmp_path / "campaign"), "--force", "--quiet"]
    assert cli_main(argv) == 0
    assert "999999" not in (seed_dir / "metrics.csv").read_text()
    assert not (seed_dir / "selection.csv").exists()  # the old run's selection does not describe the new one
    assert max(s for s, _ in checkpoint_dirs(str(seed_dir / "checkpoints"))) <= 192
    assert len(json.load(open(seed_dir / "run.json"))["sessions"]) == 1


def test_default_run_directory_is_new_and_under_the_working_directory(tiny_env_config, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = as_set(train_args(tiny_env_config, total_timesteps=64, eval_every_steps=64, checkpoint_every_steps=64))
    assert cli_main(["train", *args, "--quiet"]) == 0
    assert cli_main(["train", *args, "--quiet"]) == 0
    runs = sorted(os.listdir(tmp_path / "runs"))
    assert len(runs) == 2 and all(r.startswith("tiny__0__") for r in runs)


def test_loading_checks_the_manifest(run_copy):
    pol = LearnedPolicy(run_copy)
    obs = np.zeros((2, N_OBS), np.float32)
    a0, _ = pol.predict(obs)
    with open(os.path.join(run_copy, "vecnormalize.pkl"), "ab") as fh:
        fh.write(b"\0")  # changed after it was written
    with pytest.raises(ConfigError, match="vecnormalize.pkl does not match its SHA-256"):
        LearnedPolicy(run_copy)
    os.unlink(os.path.join(run_copy, "manifest.json"))
    with pytest.raises(ConfigError, match="no manifest.json"):
        LearnedPolicy(run_copy)


def test_a_sigkill_during_training_leaves_a_resumable_run(tiny_env_config, tmp_path):
    """Kill training at random points with SIGKILL: every checkpoint left verifies, run.json has the
    killed session, and resume continues from the newest checkpoint."""
    run = str(tmp_path / "run")
    args = train_args(tiny_env_config, total_timesteps=100000, checkpoint_every_steps=32, eval_every_steps=100000, max_minutes=5)
    proc = subprocess.Popen(
        [sys.executable, "-m", "raukf_gym.cli", "train", *as_set(args), "--out", run, "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        t0 = time.time()
        while len(checkpoint_dirs(os.path.join(run, "checkpoints"))) < 3 and time.time() - t0 < 120:
            time.sleep(0.05)
        time.sleep(np.random.default_rng().uniform(0.0, 0.3))
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    ckpts = checkpoint_dirs(os.path.join(run, "checkpoints"))
    assert len(ckpts) >= 3
    for _, path in ckpts:
        read_policy_files(path)  # whole: each verifies
    meta = json.load(open(os.path.join(run, "run.json")))
    assert [s["status"] for s in meta["sessions"]] == ["running"]
    newest = ckpts[0][0]
    assert cli_main(["train", "--resume", run, "--set", f"total_timesteps={newest + 64}", "--set", "eval_every_steps=64", "--quiet"]) == 0
    meta = json.load(open(os.path.join(run, "run.json")))
    assert [s["status"] for s in meta["sessions"]] == ["ended without a record (killed)", "completed"]
    assert meta["sessions"][1]["start_timesteps"] == newest
