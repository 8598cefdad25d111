"""Campaigns on the local process pool and on Ray: the same numbers, faults retried and
reported, tuning studies that survive a SIGKILL and are shared by several workers."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from tiny import as_set, tiny_suite_file, train_args

from raukf_gym.campaign import Job, run_campaign
from raukf_gym.cli import main as cli_main


@pytest.fixture(scope="module")
def ray_local():
    """One local Ray instance (2 CPUs) for the module's Ray tests; skipped where Ray is not installed."""
    ray = pytest.importorskip("ray", reason='Ray is not installed: pip install -e ".[ray]" (.ci/run installs it)')
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield ray
    ray.shutdown()


def _fault_jobs(tmp):
    jobs = [Job(f"ok{i}", "raukf_gym.campaign:sleep_job", {"seconds": 0.05, "value": i}) for i in range(4)]
    jobs.append(Job("dies_once", "raukf_gym.campaign:dying_job", {"marker_dir": str(tmp / "once"), "key": "dies_once", "deaths": 1, "value": "back"}))
    jobs.append(Job("dies_always", "raukf_gym.campaign:dying_job", {"marker_dir": str(tmp / "always"), "key": "dies_always", "deaths": 99}))
    return jobs


def _check_fault_report(rep):
    by = {r.key: r for r in rep.results}
    assert [by[f"ok{i}"].value for i in range(4)] == [0, 1, 2, 3] and all(by[f"ok{i}"].attempts == 1 for i in range(4))
    assert by["dies_once"].ok and by["dies_once"].value == "back" and by["dies_once"].attempts == 2  # a dead worker costs only its job, retried once
    assert not by["dies_always"].ok and by["dies_always"].attempts == 2
    s = rep.summary()
    assert (s["jobs"], s["completed"], s["retried"], len(s["failed"])) == (6, 5, 2, 1)
    assert s["failed"][0]["job"] == "dies_always"


def test_a_killed_worker_is_retried_once_then_reported_local(tmp_path):
    _check_fault_report(run_campaign(_fault_jobs(tmp_path), "local", 2))


@pytest.mark.slow
def test_a_killed_worker_is_retried_once_then_reported_ray(tmp_path, ray_local):
    _check_fault_report(run_campaign(_fault_jobs(tmp_path), "ray", 2))


@pytest.fixture()
def small_suite(tiny_env_config):
    return tiny_suite_file(tiny_env_config)  # a healthy and a gyro-bias-step scenario of 1000 s


@pytest.mark.slow
def test_an_evaluation_gives_identical_runs_csv_on_both_backends(tmp_path, small_suite, ray_local):
    pols = ["paper", "ukf", "constant:gamma=0.02,chi2_threshold=3,pf_threshold=20"]
    outs = {}
    for backend in ("local", "ray"):
        out = tmp_path / backend
        assert cli_main(["evaluate", "--suite", small_suite, "--policies", *pols, "--out", str(out), "--backend", backend, "--workers", "2", "--quiet"]) == 0
        outs[backend] = (out / "runs.csv").read_bytes()
        camp = json.load(open(out / "summary.json"))["campaign"]
        assert (camp["backend"], camp["jobs"], camp["completed"], camp["retried"], camp["failed"]) == (backend, 6, 6, 0, [])
    assert outs["local"] == outs["ray"]


@pytest.mark.slow
def test_a_training_seed_is_the_same_run_on_both_backends(tmp_path, tiny_env_config, ray_local):
    args = as_set(train_args(tiny_env_config, total_timesteps=128, eval_every_steps=64, checkpoint_every_steps=64))
    for backend in ("local", "ray"):
        assert cli_main(["train", *args, "--seeds", "3", "5", "--out", str(tmp_path / backend), "--backend", backend, "--workers", "2", "--quiet"]) == 0
    for seed in (3, 5):
        a, b = (open(tmp_path / be / f"tiny__{seed}" / "metrics.csv").read().splitlines() for be in ("local", "ray"))
        strip = lambda lines: [",".join(x for i, x in enumerate(line.split(",")) if i != 1) for line in lines]  # noqa: E731  (column 1: wall time)
        assert strip(a) == strip(b)
        from raukf_gym.policy_io import read_policy_files

        assert read_policy_files(str(tmp_path / "local" / f"tiny__{seed}")).model != b""
    camp = json.load(open(tmp_path / "ray" / "campaign.json"))
    assert camp["completed"] == 2 and {r["seed"] for r in camp["runs"]} == {3, 5}
    assert all(not os.path.isabs(r["run_dir"]) and os.path.isfile(tmp_path / "ray" / r["run_dir"] / "config.yaml") for r in camp["runs"])


def _completed(storage_path):
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend
    from optuna.trial import TrialState

    if not os.path.exists(storage_path):
        return []
    try:
        study = optuna.load_study(study_name="raukf_tune", storage=JournalStorage(JournalFileBackend(storage_path)))
    except KeyError:
        return []
    return [(t.number, tuple(sorted(t.params.items())), t.value) for t in study.trials if t.state == TrialState.COMPLETE]


@pytest.mark.slow
def test_a_tuning_study_killed_with_sigkill_resumes_with_every_finished_trial(tmp_path, tiny_env_config):
    out = tmp_path / "tune"
    args = as_set([f"env_config={tiny_env_config}", "n_trials=30", "episodes=4", "n_jobs=1"])
    proc = subprocess.Popen([sys.executable, "-m", "raukf_gym.cli", "tune", *args, "--out", str(out), "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.time()
        while len(_completed(str(out / "study.journal"))) < 6 and time.time() - t0 < 180:
            time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    before = _completed(str(out / "study.journal"))
    assert 6 <= len(before) < 30
    assert not (out / "best_constant.json").exists()  # the killed run wrote no result
    # as if the kill had landed while the process held Optuna's journal lock (a symlink to the journal)
    # (it often does: then the killed process left that lock itself)
    if not os.path.lexists(out / "study.journal.lock"):
        os.symlink(str(out / "study.journal"), str(out / "study.journal.lock"))
    moved = tmp_path / "moved"
    os.rename(out, moved)  # tune.json keeps its journal relative to the run directory; the lock now dangles
    out = moved
    assert cli_main(["tune", "--resume", str(out), "--quiet"]) == 0
    after = _completed(str(out / "study.journal"))
    assert set(before) <= set(after) and len(after) == 30  # every finished trial kept, the study completed
    best = json.load(open(out / "best_constant.json"))
    assert best["finished_trials"] == 30 and best["objective_mean_rmse_deg"] == min(v for *_, v in after)


def test_a_stale_journal_lock_is_released_after_its_grace_period(tmp_path):
    """A lock left by a process killed inside it (the journal still where it was) delays the next
    writer by the grace period, and no longer."""
    import optuna
    from raukf_gym.agents.tune import JOURNAL_LOCK_GRACE_S, open_storage

    path = tmp_path / "study.journal"
    optuna.create_study(storage=open_storage(f"journal:{path}"), study_name="s")
    os.symlink(str(path), str(path) + ".lock")
    t0 = time.time()
    optuna.create_study(storage=open_storage(f"journal:{path}"), study_name="t")
    assert JOURNAL_LOCK_GRACE_S <= time.time() - t0 < JOURNAL_LOCK_GRACE_S + 10
    assert not os.path.lexists(str(path) + ".lock")


def test_a_worker_gives_back_a_trial_another_worker_took_the_last_place_for(tmp_path, tiny_env_config, monkeypatch):
    """Two workers can both count one free place; the trial numbered past n_trials is not run."""
    import optuna
    from optuna.trial import TrialState
    from raukf_gym.agents.tune import open_storage, tune_worker

    url = f"journal:{tmp_path / 'study.journal'}"
    study = optuna.create_study(study_name="s", storage=open_storage(url), direction="minimize")
    for v in (1.0, 2.0):
        study.add_trial(optuna.trial.create_trial(params={}, distributions={}, value=v))
    other = optuna.load_study(study_name="s", storage=open_storage(url))
    real_ask = optuna.Study.ask
    taken = []

    def ask_after_the_other_worker(self, *args, **kwargs):
        if not taken:  # the other worker asks between this worker's count and its ask
            taken.append(real_ask(other))
        return real_ask(self, *args, **kwargs)

    monkeypatch.setattr(optuna.Study, "ask", ask_after_the_other_worker)
    args = {"env_config": tiny_env_config, "n_trials": 3, "episodes": 1, "base_seed": 0, "seed": 0, "n_jobs": 1}
    assert tune_worker(args, url, "s", worker=1)["trials"] == 0
    states = [t.state for t in optuna.load_study(study_name="s", storage=open_storage(url)).trials]
    assert states == [TrialState.COMPLETE, TrialState.COMPLETE, TrialState.RUNNING, TrialState.PRUNED]


@pytest.mark.slow
def test_two_workers_share_one_study(tmp_path, tiny_env_config):
    out = tmp_path / "tune2"
    args = as_set([f"env_config={tiny_env_config}", "n_trials=12", "episodes=2", "n_jobs=1"])
    assert cli_main(["tune", *args, "--out", str(out), "--workers", "2", "--quiet"]) == 0
    rows = (out / "trials.csv").read_text().splitlines()
    header = rows[0].split(",")
    workers = {r.split(",")[header.index("worker")] for r in rows[1:]}
    assert len(rows) - 1 == 12 and workers == {"0", "1"}
    best = json.load(open(out / "best_constant.json"))
    assert best["campaign"]["completed"] == 2 and best["storage"] == "journal:study.journal"


def test_backend_errors_are_one_line(capsys):
    assert cli_main(["evaluate", "--ray-address", "auto"]) == 2
    assert "--ray-address needs --backend ray" in capsys.readouterr().err
    assert cli_main(["tune", "--storage", "nonsense", "--quiet", "--out", "/tmp/raukf_never_written"]) == 2
    assert "--storage 'nonsense'" in capsys.readouterr().err
    assert not os.path.exists("/tmp/raukf_never_written")


def test_ctrl_c_stops_an_evaluation_campaign_and_writes_nothing(tmp_path):
    out = tmp_path / "eval"
    proc = subprocess.Popen(  # the shipped test suite: about 40 s of work
        [sys.executable, "-m", "raukf_gym.cli", "evaluate", "--policies", "paper", "ukf", "q_only", "r_only", "--seeds", "10", "--out", str(out), "--workers", "2"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        # a shell's background job starts with SIGINT ignored, and Python then installs no Ctrl-C
        # handler: the child gets the default disposition whoever started the tests
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    # wait for the first finished job: the pool is up and working (not a fixed sleep)
    first = proc.stderr.readline()
    assert first.startswith("[evaluate]"), first
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    err = first + err
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted" in err and "Traceback" not in err
    assert not out.exists() or not any(f.endswith((".csv", ".json", ".md")) for f in os.listdir(out))


def test_local_jobs_run_where_they_are_sent():
    """Results come back in job order whatever the completion order."""
    jobs = [Job(f"j{i}", "raukf_gym.campaign:sleep_job", {"seconds": s, "value": i}) for i, s in enumerate([0.3, 0.0, 0.2, 0.0])]
    rep = run_campaign(jobs, "local", 2)
    assert [r.value for r in rep.results] == [0, 1, 2, 3] and rep.summary()["completed"] == 4
    assert np.isfinite(rep.wall_s)
