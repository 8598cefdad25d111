"""Agent scripts end to end at tiny budgets: train (save, load, resume), tune, evaluate."""

from __future__ import annotations

import csv
import json
import os
import sys

import numpy as np
import pytest
import yaml
from raukf_gym.agents import train as train_mod
from raukf_gym.agents import tune as tune_mod
from tiny import N_ACT, N_OBS, as_set, train_args

from raukf_gym.cli import main as cli_main
from raukf_gym.validation import ConfigError


def test_training_writes_a_complete_run(trained_run):
    for f in ("model.zip", "vecnormalize.pkl", "manifest.json", "config.yaml", "run.json", "metrics.csv", "learning_curve.png", "COMMAND.txt"):
        assert os.path.exists(os.path.join(trained_run, f)), f
    meta = json.load(open(os.path.join(trained_run, "run.json")))
    assert meta["timesteps"] >= 256 and meta["algo"] == "ppo"
    rows = list(csv.DictReader(open(os.path.join(trained_run, "metrics.csv"))))
    assert len(rows) >= 2 and all(float(r["reference_rmse_deg"]) > 0 for r in rows)
    assert {"rmse_nominal", "rmse_gyro_step"} <= set(rows[0])  # every validation scenario, every evaluation
    # the warm start: the untrained policy is the action-0 policy, exactly
    assert int(rows[0]["timesteps"]) <= 4 and float(rows[0]["ratio_to_reference"]) == 1.0 and float(rows[0]["selection_score"]) == 1.0
    cfg = yaml.safe_load(open(os.path.join(trained_run, "config.yaml")))
    assert cfg["args"]["n_envs"] == 4 and cfg["env"]["episode_duration_s"] == 1000.0


def test_loaded_model_predicts_deterministically(trained_run, tiny_env_config):
    from raukf_gym.envs.config import env_config_from
    from raukf_gym.evaluation import LearnedPolicy, run_episodes

    pol = LearnedPolicy(trained_run)
    obs = np.random.default_rng(0).normal(size=(5, N_OBS)).astype(np.float32)
    a1, _ = pol.predict(obs)
    a2, _ = pol.predict(obs)
    np.testing.assert_array_equal(a1, a2)
    assert a1.shape == (5, N_ACT)
    cfg = env_config_from(tiny_env_config, record=True)
    _, r1 = run_episodes(cfg, pol, [3, 4])
    _, r2 = run_episodes(cfg, pol, [3, 4])
    for x, y in zip(r1, r2):
        np.testing.assert_array_equal(x, y)


def test_resume_continues_the_step_count(trained_run):
    before = json.load(open(os.path.join(trained_run, "run.json")))["timesteps"]
    assert cli_main(["train", "--resume", trained_run, "--set", "total_timesteps=512", "--quiet"]) == 0
    meta = json.load(open(os.path.join(trained_run, "run.json")))
    assert meta["timesteps"] >= 512 > before
    assert [s["status"] for s in meta["sessions"]] == ["completed", "completed"]
    assert meta["sessions"][1]["start_timesteps"] == before and meta["sessions"][1]["end_timesteps"] == meta["timesteps"]
    assert all(s["command"].startswith("raukf-gym train") and s["wall_s"] > 0 for s in meta["sessions"])
    steps = [int(r["timesteps"]) for r in csv.DictReader(open(os.path.join(trained_run, "metrics.csv")))]
    assert steps == sorted(steps) and steps[-1] >= 512


@pytest.mark.parametrize(
    "overrides, words",
    [
        (["algo=dqn"], ["algo = 'dqn'", "'ppo', 'sac', 'recurrent_ppo'"]),
        (["n_env=4"], ["n_env", "unknown key"]),
        (["seed=-1"], ["seed = -1", ">= 0"]),
        (["total_timesteps=abc"], ["total_timesteps = 'abc'", "int"]),
        (["name=a/b"], ["name = 'a/b'"]),
        (["obs_stack=17"], ["obs_stack = 17", "1 .. 16"]),
        (["algo_kwargs={n_steps: [1"], ["--set", "not valid YAML"]),
    ],
)
def test_bad_training_args_give_one_line_and_write_nothing(tmp_path, capsys, overrides, words):
    out = tmp_path / "run"
    assert cli_main(["train", *as_set(overrides), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)
    assert not out.exists()


def test_tune_force_removes_the_old_results_before_it_starts(tmp_path, tiny_env_config, monkeypatch):
    for name in ("best_constant.json", "trials.csv", "tuning.png", "study.journal", "tune.json", "notes.txt"):
        (tmp_path / name).write_text("old run")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(tune_mod, "tune", interrupted)
    argv = as_set((f"env_config={tiny_env_config}", "n_trials=2", "episodes=1"))
    from raukf_gym.cli import EXIT_INTERRUPTED

    assert tune_mod.main([*argv, "--out", str(tmp_path), "--force", "--quiet"]) == EXIT_INTERRUPTED
    assert sorted(os.listdir(tmp_path)) == ["notes.txt"]  # the old run's results are gone, a foreign file stays


def test_tune_finds_a_setting_and_writes_its_files(tmp_path, tiny_env_config):
    argv = as_set((f"env_config={tiny_env_config}", "n_trials=6", "episodes=3", "n_jobs=1"))
    assert cli_main(["tune", *argv, "--out", str(tmp_path), "--force", "--quiet"]) == 0
    best = json.load(open(tmp_path / "best_constant.json"))
    assert best["objective_mean_rmse_deg"] <= best["paper_mean_rmse_deg"] + 1e-12  # the paper setting is trial 0
    assert 1e-4 <= best["gamma"] <= 1.0 and 1.0 <= best["chi2_threshold"] <= 1000.0
    assert len(list(csv.DictReader(open(tmp_path / "trials.csv")))) == 6
    assert (tmp_path / "tuning.png").exists()


@pytest.fixture()
def tiny_suite(tmp_path, tiny_env_config):
    suite = {
        "env_config": tiny_env_config,
        "seeds": 2,
        "base_seed": 1000,
        "scenarios": [
            {"name": "nominal", "duration_s": 1000.0, "randomize": {"faults": {"probability": 0.0}}, "nominal": True},
            {"name": "fault", "duration_s": 1000.0, "randomize": None,
             "faults": [{"kind": "mag_bias_step", "axis": "x", "t_start_s": 600.0, "duration_s": 100.0, "size": 20000.0}]},
        ],
    }
    p = tmp_path / "suite.yaml"
    p.write_text(yaml.safe_dump(suite))
    return str(p)


def test_evaluation_of_a_tiny_suite_writes_all_its_files(tmp_path, tiny_suite, trained_run):
    out = tmp_path / "eval"
    best = tmp_path / "best.json"
    best.write_text(json.dumps({"gamma": 0.008, "chi2_threshold": 2.0}))
    pols = ["paper", "ukf", "oracle", f"best_constant:{best}", f"model:{trained_run}"]
    assert cli_main(["evaluate", "--suite", tiny_suite, "--policies", *pols, "--out", str(out), "--workers", "1", "--quiet"]) == 0
    for f in ("runs.csv", "summary.md", "summary.json", "fig_nominal.png", "fig_fault.png"):
        assert (out / f).exists(), f
    rows = list(csv.DictReader(open(out / "runs.csv")))
    assert len(rows) == 2 * 5 * 2
    assert {r["policy"] for r in rows} == {"paper", "ukf", "oracle", "best_constant", "learned"}
    # paired: the same seeds for every policy
    per_policy = {}
    for r in rows:
        per_policy.setdefault((r["scenario"], r["policy"]), set()).add(r["seed"])
    assert len({frozenset(v) for v in per_policy.values()}) == 1
    assert next(iter(per_policy.values())) == {"1000", "1001"}
    fault_rows = [r for r in rows if r["scenario"] == "fault"]
    assert all(float(r["fault_window_max_deg"]) > 0 for r in fault_rows)
    summary = json.load(open(out / "summary.json"))
    assert "vs_paper" in summary["summary"]["fault"]["learned"]["attitude_rmse_deg"]
    assert len(summary["targets"]) == 4 and {t["policy"] for t in summary["targets"]} == {"learned"}
    assert summary["across_seeds"]["policies"]["learned"]["n_runs"] == 1
    md = (out / "summary.md").read_text()
    assert "Ratio to the oracle UKF" in md and "| nominal |" in md
    # benchmarks/candidates.py reads this targets table back: the same verdicts and ratio
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
    from benchmarks.candidates import parse_summary

    (row,) = parse_summary(str(out / "summary.md"))
    verdicts = {t["target"].split(" (")[0]: t["passed"] for t in summary["targets"]}
    assert len(verdicts) == 4
    assert {k: row[k] == "PASS" for k in ("paper", "constant", "per_scenario", "fw_paper")} == {
        "paper": verdicts["suite mean RMSE, IQM over training runs, <= 0.6 x paper"],
        "constant": verdicts["suite mean RMSE, IQM over training runs, <= 0.85 x best_constant"],
        "per_scenario": verdicts["no scenario more than 5 % worse than best_constant"],
        "fw_paper": verdicts["never worse than paper on the fault-window maximum"],
    }
    iqm = {p: v["suite_rmse_iqm"] for p, v in summary["across_seeds"]["policies"].items()}
    assert row["ratio"] == pytest.approx(iqm["learned"] / iqm["best_constant"], abs=5e-4)
    assert row["runs"] == 1 and row["policy"] == str(trained_run) and row["seeds"] == "" and row["role"] == "other"


def test_workers_give_the_same_rows_as_serial(tmp_path, tiny_suite):
    from raukf_gym.evaluation import load_suite, run_campaign

    suite = load_suite(tiny_suite)
    a = run_campaign(suite, ["paper", "constant:gamma=0.02,chi2_threshold=3"], workers=1, progress=False)
    b = run_campaign(suite, ["paper", "constant:gamma=0.02,chi2_threshold=3"], workers=2, progress=False)
    key = lambda r: (r["scenario"], r["policy"], r["seed"])  # noqa: E731
    assert len(a) == len(b) == 2 * 2 * 2
    for x, y in zip(sorted(a, key=key), sorted(b, key=key)):
        for k in x:
            if k != "job_s":
                np.testing.assert_equal(x[k], y[k], err_msg=k)  # NaN == NaN here


@pytest.mark.parametrize(
    "patch, words",
    [
        ({"scenarios": [{"name": "a", "faults": [{"kind": "bogus"}]}]}, ["suite.scenarios[0].faults[0].kind", "mag_bias_step"]),
        ({"scenarios": [{"name": "a", "duration_s": -5.0}]}, ["suite.scenarios[0].duration_s"]),
        ({"scenarios": [{"name": "a"}, {"name": "a"}]}, ["duplicate names", "'a'"]),
        ({"scenarios": [{"name": "a", "nominal": True, "faults": [{"kind": "mag_zero", "t_start_s": 100.0}]}]}, ["suite.scenarios[0].nominal"]),
        ({"scenarios": [{"name": "a", "rmse_window_s": [5.0, 1e9]}]}, ["suite.scenarios[0].rmse_window_s"]),
        ({"scenarios": [{"name": "a", "randomize": {"mag_sigma_nT": [5.0]}}]}, ["suite.scenarios[0].randomize.mag_sigma_nT", "2 entries"]),
        ({"seeds": 0}, ["suite.seeds"]),
        ({"scenario": []}, ["suite.scenario", "unknown key"]),
    ],
)
def test_malformed_suite_names_the_entry(tmp_path, patch, words):
    from raukf_gym.evaluation import load_suite

    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump({"seeds": 2, **patch}))
    with pytest.raises(ConfigError) as exc:
        load_suite(str(p))
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))


def test_unknown_policy_fails_before_any_episode(tmp_path, tiny_suite, capsys):
    assert cli_main(["evaluate", "--suite", tiny_suite, "--policies", "paper", "greedy", "--out", str(tmp_path / "e"), "--quiet"]) == 2
    assert "policy 'greedy' is not known" in capsys.readouterr().err
    assert not (tmp_path / "e").exists()


def test_selection_score_takes_the_worst_validation_scenario():
    ref = {"a": np.ones(4), "b": np.ones(4), "c": np.full(4, 2.0)}
    learned = {"a": np.full(4, 0.2), "b": np.full(4, 1.5), "c": np.full(4, 1.0)}
    score, overall, group = train_mod.selection_score(learned, ref)
    assert overall == pytest.approx(2.7 / 4.0)  # suite means: 0.675 / 1.0
    assert (score, group) == (pytest.approx(1.5), "b")
    score, overall, group = train_mod.selection_score({k: v * 0.5 for k, v in ref.items()}, ref)
    assert (score, group) == (pytest.approx(0.5), "all")
    # within the tolerance on every scenario: the suite ratio decides
    near = {"a": np.full(4, 0.5), "b": np.full(4, 1.02), "c": np.full(4, 2.0)}
    assert train_mod.selection_score(near, ref, tolerance=0.03) == (pytest.approx(3.52 / 4.0), pytest.approx(3.52 / 4.0), "all")
    assert train_mod.selection_score(near, ref, tolerance=0.01) == (pytest.approx(1.02), pytest.approx(3.52 / 4.0), "b")


@pytest.mark.parametrize(
    "hold_s, pf, q_max", [(0.0, False, None), (250.0, False, None), (2000.0, False, None), (250.0, True, None), (250.0, False, 1.0), (2000.0, False, 0.5)]
)
def test_tune_scores_a_constant_as_the_env_runs_it(hold_s, pf, q_max):
    """The tuner's fast path gives the RMSE of ConstantPolicy run through the env, start-up hold,
    the process-fault response (detector started at 0 s, so it acts in the short run) and the Q
    ceiling (not held: in force from the start, also inside a hold that covers the whole run) included."""
    from raukf_gym.envs.config import EnvConfig
    from raukf_gym.evaluation import run_episodes
    from raukf_gym.filter import kernel as K
    from raukf_gym.filter.config import FilterConfig, ProcessFaultConfig
    from raukf_gym.policies import ConstantPolicy

    filt = FilterConfig(process_fault=ProcessFaultConfig(start_s=0.0, min_rise_s=0.0))
    cfg = EnvConfig(episode_duration_s=2000.0, decision_interval_s=100.0, startup_hold_s=hold_s, record=True, filter=filt)
    seeds = [31, 32, 33]
    values = {"gamma": 0.05, "chi2_threshold": 3.0} | ({"pf_threshold": 12.0, "pf_cap_deg_h": 30.0, "pf_refractory_s": 300.0} if pf else {})
    values |= {"q_max_ratio": q_max} if q_max else {}
    fast = tune_mod.EpisodeSet(cfg, seeds).rmse(values)
    core, recs = run_episodes(cfg, ConstantPolicy(env_cfg=cfg, **values), seeds)
    env_rmse = [np.sqrt(np.mean(r[len(r) // 4 :, K.REC_ERR] ** 2)) for r in recs]
    np.testing.assert_allclose(fast, env_rmse, rtol=1e-6)
    assert (core.bf.counters[:3, K.CNT_PF_BUMPS].sum() > 0) == pf
    assert (core.bf.counters[:3, K.CNT_Q_CEILING].sum() > 0) == bool(q_max)


def test_a_frame_stacked_run_is_evaluated_with_its_own_stacking(tmp_path, tiny_env_config):
    """obs_stack=2: the model takes two frames, the run's config.yaml says so, and the evaluation
    of a suite without stacking runs it with two (the stacked frames differ once it has stepped)."""
    from raukf_gym.envs.config import env_config_from
    from raukf_gym.evaluation import LearnedPolicy, run_episodes

    run = os.path.join(tmp_path, "tiny_stack")
    assert cli_main(["train", *as_set(train_args(tiny_env_config, obs_stack=2)), "--out", run, "--quiet"]) == 0
    assert yaml.safe_load(open(os.path.join(run, "config.yaml")))["env"]["obs_stack"] == 2
    pol = LearnedPolicy(run)
    assert pol.model.observation_space.shape == (2 * N_OBS,)
    suite_env = env_config_from(tiny_env_config, record=True)
    assert suite_env.obs_stack == 1
    pol.check_spaces(suite_env, "model:tiny_stack")
    env_cfg = pol.adapt_env(suite_env)
    assert env_cfg.obs_stack == 2
    seen = []
    pol_predict = pol.predict

    def recording_predict(obs, **kw):
        seen.append(np.array(obs))
        return pol_predict(obs, **kw)

    pol.predict = recording_predict
    core, recs = run_episodes(env_cfg, pol, [3, 4])
    assert all(len(r) == 1000 for r in recs) and not core.bf.diverged.any()
    assert seen[0].shape == (2, 2 * N_OBS)
    np.testing.assert_array_equal(seen[0][:, :N_OBS], seen[0][:, N_OBS:])  # the first observation twice
    np.testing.assert_array_equal(seen[2][:, N_OBS:], seen[1][:, :N_OBS])  # frame 1 is the previous frame 0


def test_sac_trains_saves_and_loads(tmp_path, tiny_env_config):
    from raukf_gym.evaluation import LearnedPolicy

    sac = ["algo=sac", "name=tiny_sac", "algo_kwargs={learning_starts: 64, buffer_size: 2000, batch_size: 32, train_freq: 8}"]
    run = os.path.join(tmp_path, "tiny_sac")
    assert cli_main(["train", *as_set([a for a in train_args(tiny_env_config) if not a.startswith(("algo_kwargs", "name"))] + sac), "--out", run, "--quiet"]) == 0
    assert json.load(open(os.path.join(run, "run.json")))["algo"] == "sac"
    obs = np.zeros((3, N_OBS), np.float32)
    a1, _ = LearnedPolicy(run).predict(obs)
    a2, _ = LearnedPolicy(run).predict(obs)
    np.testing.assert_array_equal(a1, a2)
    assert a1.shape == (3, N_ACT) and np.all(np.abs(a1) <= 1)


def test_recurrent_ppo_trains_warm_starts_carries_memory_and_selects(tmp_path, tiny_env_config):
    """algo recurrent_ppo (sb3-contrib's RecurrentPPO): the untrained policy is action 0 exactly, the
    saved model loads with its LSTM, its action depends on the history (the state passed back),
    each episode of a batch keeps its own state, and checkpoint selection and --resume run on it."""
    import torch
    from raukf_gym.agents.train import zero_mean_action

    from raukf_gym.envs.config import env_config_from
    from raukf_gym.evaluation import LearnedPolicy, run_episodes
    from raukf_gym.policy_io import load_model, read_policy_files

    lstm = "policy_kwargs: {lstm_hidden_size: 8, enable_critic_lstm: false}"
    rppo = ["algo=recurrent_ppo", "name=tiny_rppo", f"algo_kwargs={{n_steps: 32, batch_size: 64, n_epochs: 2, {lstm}}}"]
    run = os.path.join(tmp_path, "tiny_rppo")
    assert cli_main(["train", *as_set([a for a in train_args(tiny_env_config) if not a.startswith(("algo_kwargs", "name"))] + rppo), "--out", run, "--quiet"]) == 0
    assert json.load(open(os.path.join(run, "run.json")))["algo"] == "recurrent_ppo"
    assert json.load(open(os.path.join(run, "manifest.json")))["policies"]["final"]["algo"] == "recurrent_ppo"
    rows = list(csv.DictReader(open(os.path.join(run, "metrics.csv"))))
    assert float(rows[0]["ratio_to_reference"]) == 1.0  # the warm start holds through the LSTM

    pol = LearnedPolicy(run)
    assert type(pol.model).__name__ == "RecurrentPPO" and pol.model.policy.lstm_actor.hidden_size == 8
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(3, N_OBS)).astype(np.float32)
    fresh, _ = pol.predict(obs, state=None, episode_start=np.ones(3, bool))
    _, state = pol.predict(rng.normal(size=(3, N_OBS)).astype(np.float32), state=None, episode_start=np.ones(3, bool))
    after_history, _ = pol.predict(obs, state=state, episode_start=np.zeros(3, bool))
    restarted, _ = pol.predict(obs, state=state, episode_start=np.ones(3, bool))
    assert not np.allclose(after_history, fresh)  # memory: same observation, another history, another action
    np.testing.assert_array_equal(restarted, fresh)  # episode_start clears the state

    cfg = env_config_from(tiny_env_config, record=True)
    _, both = run_episodes(cfg, pol, [3, 4])
    _, alone = run_episodes(cfg, pol, [4])
    np.testing.assert_allclose(both[1], alone[0], rtol=1e-6, atol=1e-9)  # one state per episode of the batch

    untrained = load_model(read_policy_files(run))
    zero_mean_action(untrained)
    a, _ = untrained.predict(obs, episode_start=np.ones(3, bool), deterministic=True)
    np.testing.assert_array_equal(a, np.zeros_like(a))
    assert not torch.all(untrained.policy.lstm_actor.weight_ih_l0 == 0)  # only the action head is zeroed

    assert cli_main(["select", run, "--seeds", "2", "--quiet"]) == 0
    best = json.load(open(os.path.join(run, "best.json")))
    assert best["candidate"] in {r["candidate"] for r in csv.DictReader(open(os.path.join(run, "selection.csv")))}
    assert type(LearnedPolicy(run, which="best").model).__name__ == "RecurrentPPO"
    assert cli_main(["train", "--resume", run, "--set", "total_timesteps=384", "--quiet"]) == 0  # resumes with its LSTM
    assert json.load(open(os.path.join(run, "run.json")))["timesteps"] >= 384


def test_tune_gives_the_same_study_with_parallel_trials(tmp_path, tiny_env_config):
    """Ask-and-tell rounds: with 2 threads the trials, their order and the result repeat exactly."""
    argv = as_set((f"env_config={tiny_env_config}", "n_trials=8", "episodes=2", "n_jobs=2"))
    outs = []
    for k in range(2):
        assert cli_main(["tune", *argv, "--out", str(tmp_path / f"t{k}"), "--quiet"]) == 0
        outs.append((tmp_path / f"t{k}" / "trials.csv").read_text())
    assert outs[0] == outs[1]
    best = [json.load(open(tmp_path / f"t{k}" / "best_constant.json")) for k in range(2)]
    assert best[0]["gamma"] == best[1]["gamma"] and best[0]["chi2_threshold"] == best[1]["chi2_threshold"]
