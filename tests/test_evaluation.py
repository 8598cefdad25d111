"""The evaluation protocol (validation vs test suite) and the across-training-seed report, by hand."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil

import numpy as np
import pytest
import yaml

from raukf_gym import across_seeds
from raukf_gym.evaluation import campaign_jobs, expand_specs, load_suite, overall

REPO = os.path.join(os.path.dirname(__file__), "..")


def test_validation_and_test_suites_share_scenarios_and_no_seed():
    val = load_suite(os.path.join(REPO, "configs", "scenarios", "validation.yaml"))
    test = load_suite(os.path.join(REPO, "configs", "scenarios", "test.yaml"))
    holdout = load_suite(os.path.join(REPO, "configs", "scenarios", "validation_holdout.yaml"))
    assert val.scenarios == test.scenarios == holdout.scenarios and val.env_config == test.env_config == holdout.env_config
    reset = load_suite(os.path.join(REPO, "configs", "scenarios", "validation_holdout_lost_reset.yaml"))  # the holdout with lost filters re-initialised
    assert reset.scenarios == holdout.scenarios and reset.all_seeds() == holdout.all_seeds() and reset.env_config.endswith("train_lost_reset.yaml")
    holdout_2 = load_suite(os.path.join(REPO, "configs", "scenarios", "validation_holdout_2.yaml"))  # the second holdout
    assert holdout_2.scenarios == holdout.scenarios and holdout_2.env_config == holdout.env_config
    holdout_3 = load_suite(os.path.join(REPO, "configs", "scenarios", "validation_holdout_3.yaml"))  # the third holdout (the recurrent pass)
    assert holdout_3.scenarios == holdout.scenarios and holdout_3.env_config == holdout.env_config
    holdout_4 = load_suite(os.path.join(REPO, "configs", "scenarios", "validation_holdout_4.yaml"))  # the fourth holdout (the fifteenth pass)
    assert holdout_4.scenarios == holdout.scenarios and holdout_4.env_config == holdout.env_config
    flat = load_suite(os.path.join(REPO, "configs", "scenarios", "validation_flatline.yaml"))  # the twenty-first pass: the filter with the flat-line check
    holdout_5 = load_suite(os.path.join(REPO, "configs", "scenarios", "validation_holdout_5_flatline.yaml"))  # the fifth holdout (the twenty-first pass)
    test_flat = load_suite(os.path.join(REPO, "configs", "scenarios", "test_4500000_flatline.yaml"))
    test_4500000 = load_suite(os.path.join(REPO, "configs", "scenarios", "test_4500000.yaml"))
    assert flat.scenarios == val.scenarios and flat.all_seeds(50) == val.all_seeds(50) and flat.env_config.endswith("train_flatline.yaml")
    assert holdout_5.scenarios == holdout.scenarios and holdout_5.env_config == flat.env_config
    assert test_flat.scenarios == test_4500000.scenarios == test.scenarios and test_flat.all_seeds() == test_4500000.all_seeds()
    assert test_flat.env_config == flat.env_config
    reset_3 = load_suite(os.path.join(REPO, "configs", "scenarios", "validation_holdout_3_lost_reset.yaml"))  # the third holdout with the reset (the eighth pass)
    assert reset_3.scenarios == holdout.scenarios and reset_3.all_seeds() == holdout_3.all_seeds() and reset_3.env_config == reset.env_config
    val_reset = load_suite(os.path.join(REPO, "configs", "scenarios", "validation_lost_reset.yaml"))  # the selection episodes of runs/ppo_lost_reset
    assert val_reset.scenarios == val.scenarios and val_reset.all_seeds(50) == val.all_seeds(50) and val_reset.env_config == reset.env_config
    val_dt25 = load_suite(os.path.join(REPO, "configs", "scenarios", "validation_dt25.yaml"))  # the selection episodes of runs/ppo_dt25
    holdout_3_dt25 = load_suite(os.path.join(REPO, "configs", "scenarios", "validation_holdout_3_dt25.yaml"))  # the tenth pass's decision suite
    assert val_dt25.scenarios == val.scenarios and val_dt25.all_seeds(50) == val.all_seeds(50) and val_dt25.env_config.endswith("train_dt25.yaml")
    assert holdout_3_dt25.scenarios == holdout.scenarios and holdout_3_dt25.all_seeds() == holdout_3.all_seeds() and holdout_3_dt25.env_config == val_dt25.env_config
    kinds = {k for s in test.scenarios if s.randomize is not None for k in s.randomize.faults.kinds if s.randomize.faults.probability > 0}
    assert {"gyro_bias_step", "gyro_bias_ramp", "mag_scale"} <= kinds  # issue 11: trained-size process and scale faults
    assert any(s.randomize is not None and s.randomize.mag_sigma_nT[0] >= 600.0 for s in test.scenarios)  # an R mismatch
    ranges = {
        "validation as select --seeds 50 uses it": val.all_seeds(50),
        "validation holdout": holdout.all_seeds(),
        "second validation holdout": holdout_2.all_seeds(),
        "third validation holdout": holdout_3.all_seeds(),
        "fourth validation holdout": holdout_4.all_seeds(),
        "fifth validation holdout": holdout_5.all_seeds(),
        "test from 4,500,000": test_4500000.all_seeds(),
        "test": test.all_seeds(),
        "test before issue 11": range(1_000_000, 1_000_010),
        "test of RAUKF-v1 (issue 11)": range(2_000_000, 2_000_010),
        "test of the 606 k RAUKF-v2 runs": range(2_500_000, 2_500_010),
        "test of the 1 M RAUKF-v2 runs, shared draws": range(3_000_000, 3_000_010),
        "test of the ppo_main and ppo_q_hold picks": {3_500_000 + 1000 * k + i for k in range(len(test.scenarios)) for i in range(10)},
        "tuning": range(800_000, 800_096),  # 48 episodes; 96 for results/tuning_wide_gyro
        "training env streams": range(0, 1000),
    }
    assert len(val.all_seeds()) == len(test.all_seeds()) == len(test.scenarios) * test.seeds  # independent draws per scenario
    assert len(holdout_5.all_seeds()) == len(holdout.scenarios) * 50
    assert len(holdout.all_seeds()) == len(holdout_2.all_seeds()) == len(holdout_3.all_seeds()) == len(holdout_4.all_seeds()) == len(holdout.scenarios) * 50
    names = list(ranges)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert not set(ranges[a]) & set(ranges[b]), (a, b)


def test_scenario_seed_stride_gives_each_scenario_its_own_draws():
    import dataclasses

    from raukf_gym.config import ConfigError

    test = load_suite(os.path.join(REPO, "configs", "scenarios", "test.yaml"))
    names = [s.name for s in test.scenarios]
    assert test.scenario_seeds(names[0]) == list(range(4_000_000, 4_000_010))
    assert test.scenario_seeds(names[2], 3) == [4_002_000, 4_002_001, 4_002_002]  # scenario k: base + 1000 k + i
    shared = dataclasses.replace(test, scenario_seed_stride=0)
    assert shared.scenario_seeds(names[0]) == shared.scenario_seeds(names[-1]) == list(range(4_000_000, 4_000_010))
    with pytest.raises(ConfigError, match="at most 1000"):
        test.scenario_seeds(names[0], 1001)
    with pytest.raises(ConfigError, match="seeds = 1001"):
        dataclasses.replace(test, seeds=1001).check("suite")
    jobs = campaign_jobs(test, ["paper"], 2)
    assert [j.kwargs["seeds"] for j in jobs] == [test.scenario_seeds(n, 2) for n in names]
    some = campaign_jobs(test, ["paper", "ukf"], 2, scenarios=[names[4], names[1]])  # --scenarios: suite order, whole-suite seeds
    assert [(j.kwargs["scenario"], j.kwargs["seeds"]) for j in some] == [(n, test.scenario_seeds(n, 2)) for n in (names[1], names[4]) for _ in range(2)]
    assert some[2].kwargs["seeds"] == [4_004_000, 4_004_001]


def test_some_scenarios_of_a_suite_give_the_rows_of_the_whole_suites_run(tmp_path, tiny_env_config):
    """``evaluate --scenarios``: the named scenarios' rows are those of a run of the whole suite
    (the same seeds, so the same episodes), and the summary says that it covers them only."""
    from raukf_gym.cli import main as cli_main

    step = {"kind": "gyro_bias_step", "axis": "x", "t_start_s": 500.0, "duration_s": 400.0, "size": 20.0}
    suite = {"env_config": tiny_env_config, "seeds": 2, "base_seed": 1500000, "scenario_seed_stride": 10,
             "scenarios": [{"name": "a", "duration_s": 1000.0, "randomize": {"faults": {"probability": 0.0}}, "nominal": True},
                           {"name": "b", "duration_s": 1000.0, "randomize": {"faults": {"probability": 0.0}}, "nominal": True},
                           {"name": "c", "duration_s": 1000.0, "randomize": None, "faults": [step]}]}  # fmt: skip
    (tmp_path / "suite.yaml").write_text(yaml.safe_dump(suite))
    base = ["evaluate", "--suite", str(tmp_path / "suite.yaml"), "--policies", "paper", "ukf", "--workers", "1", "--quiet"]
    assert cli_main([*base, "--out", str(tmp_path / "whole")]) == 0
    assert cli_main([*base, "--scenarios", "c", "b", "--out", str(tmp_path / "some")]) == 0
    whole = list(csv.DictReader(open(tmp_path / "whole" / "runs.csv")))
    some = list(csv.DictReader(open(tmp_path / "some" / "runs.csv")))
    assert [r["scenario"] for r in some] == ["b"] * 4 + ["c"] * 4
    assert some == [r for r in whole if r["scenario"] in ("b", "c")]
    assert {r["seed"] for r in some if r["scenario"] == "c"} == {"1500020", "1500021"}  # scenario 2 of the whole suite: base + 2 x 10 + i
    text = open(tmp_path / "some" / "summary.md").read()
    assert "Scenarios: 2 of the suite's 3 (`--scenarios`)" in text and "- `a`:" not in text and "- `c`:" in text
    assert json.load(open(tmp_path / "some" / "summary.json"))["scenarios"] == ["b", "c"]
    assert "Scenarios:" not in open(tmp_path / "whole" / "summary.md").read()


def _rows(policy, scenario, values, train_seed="", fmax=None):
    return [
        {"scenario": scenario, "policy": policy, "seed": i, "train_seed": train_seed, "attitude_rmse_deg": v, "whole_rmse_deg": v,
         "fault_window_max_deg": (fmax if fmax is not None else 2 * v), "reconvergence_s": 0.0, "nees_mean": 3.0, "detection_delay_s": 0.0,
         "false_alarm_rate": 0.0, "final_error_deg": v, "diverged": False, "lost": v > 100.0, "fault_kind": ""}
        for i, v in enumerate(values)
    ]  # fmt: skip


def _campaign(seeds_per_scenario=2, jitter=0.0):
    """Two scenarios; paper, best_constant and three learned runs (see the hand numbers below)."""
    e = np.arange(seeds_per_scenario) * jitter  # distinct values per seed (no Wilcoxon ties)
    rows = []
    for sc, paper, best in (("A", 1.0, 0.5), ("B", 2.0, 1.0)):
        rows += _rows("paper", sc, paper + e) + _rows("best_constant", sc, best + e)
    for ts, (a, b) in enumerate([(0.25, 0.5), (0.5, 2.0), (0.25, 1.0)]):
        rows += _rows("learned", "A", a + e, ts) + _rows("learned", "B", b + e, ts)
    return rows


def test_collapse_runs_averages_training_runs_per_episode():
    rows = _campaign() + _rows("learned", "C", [1.0, 300.0], 0) + _rows("learned", "C", [3.0, 1.0], 1)
    flat = {(r["scenario"], r["policy"], r["seed"]): r for r in across_seeds.collapse_runs(rows)}
    assert flat[("B", "learned", 0)]["attitude_rmse_deg"] == pytest.approx((0.5 + 2.0 + 1.0) / 3)
    assert flat[("B", "learned", 0)]["n_runs"] == 3 and flat[("B", "paper", 0)]["n_runs"] == 1
    assert flat[("C", "learned", 0)]["attitude_rmse_deg"] == 2.0
    assert flat[("C", "learned", 1)]["lost"] == 1  # one of two runs lost: counted, not dropped
    assert across_seeds.set_policies(rows) == {"learned": [0, 1, 2]}


def test_across_seeds_by_hand():
    acr = across_seeds.across_seeds(_campaign(), reps=500)
    L, P, B = (acr["policies"][p] for p in ("learned", "paper", "best_constant"))
    # per-run suite means: (0.25 + 0.5) / 2, (0.5 + 2) / 2, (0.25 + 1) / 2; the IQM of three is their mean
    assert L["suite_mean_rmse_per_run"] == pytest.approx([0.375, 1.25, 0.625])
    assert L["suite_rmse_iqm"] == pytest.approx(0.75) and P["suite_rmse_iqm"] == 1.5 and B["suite_rmse_iqm"] == 0.75
    assert L["suite_rmse_iqm_ci"][0] <= 0.75 <= L["suite_rmse_iqm_ci"][1] and L["suite_rmse_iqm_ci"][0] < L["suite_rmse_iqm_ci"][1]
    assert P["suite_rmse_iqm_ci"] == [1.5, 1.5]  # one deterministic run: no seed spread
    # normalised by the paper's scenario means: [0.25, 0.25], [0.5, 1], [0.25, 0.5]; IQM of the six cuts one each side
    assert L["normalized"]["iqm"] == pytest.approx(0.375) and L["normalized"]["mean"] == pytest.approx(2.75 / 6)
    assert L["per_scenario"]["B"]["rmse_iqm"] == pytest.approx(3.5 / 3)
    poi = {x["baseline"]: x for x in acr["probability_of_improvement"]}
    # vs best_constant: A 2 wins + 1 tie of 3 = 5/6, B 1 win + 1 tie = 1/2; vs paper: A 1, B 5/6
    assert poi["best_constant"]["p"] == pytest.approx((5 / 6 + 0.5) / 2) and poi["paper"]["p"] == pytest.approx((1 + 5 / 6) / 2)
    assert set(poi) == {"paper", "best_constant"}


def test_targets_by_hand():
    rows = _campaign(seeds_per_scenario=6, jitter=0.01)
    by_target = {x["target"]: x for x in across_seeds.targets(rows, across_seeds.across_seeds(rows, reps=200), "learned")}
    assert len(by_target) == 4
    vs_paper = by_target["suite mean RMSE, IQM over training runs, <= 0.6 x paper (paired p < 0.01)"]
    assert vs_paper["passed"] and "ratio 0.5" in vs_paper["measured"]
    best = by_target["suite mean RMSE, IQM over training runs, <= 0.85 x best_constant (paired p < 0.01)"]
    assert not best["passed"] and "ratio 1.0" in best["measured"]  # equal IQM: not 0.85x
    worst = by_target["no scenario more than 5 % worse than best_constant (IQM; RMSE and fault-window max)"]
    assert not worst["passed"] and "worst: B" in worst["measured"]  # B: IQM 1.1767 vs 1.0 + jitter mean
    assert "CI over 6 episodes" in worst["measured"] and worst["measured"].endswith("1 of 2 scenarios above 1.05")
    # a learned policy better everywhere passes all four
    good = [
        dict(r, attitude_rmse_deg=r["attitude_rmse_deg"] * 0.2, fault_window_max_deg=r["fault_window_max_deg"] * 0.2) if r["policy"] == "learned" else r for r in rows
    ]
    assert all(x["passed"] for x in across_seeds.targets(good, across_seeds.across_seeds(good, reps=200), "learned"))


def test_targets_hold_the_learned_policy_to_every_static_baseline():
    """A second best constant (``constant:...``, e.g. re-tuned in the suite's filter) gets its own
    0.85 x and per-scenario targets beside best_constant's, by hand; a rule on the constant
    (``best_constant,nis_jump=...``) is not a static baseline and gets none."""
    good = [
        dict(r, attitude_rmse_deg=r["attitude_rmse_deg"] * 0.2, fault_window_max_deg=r["fault_window_max_deg"] * 0.2) if r["policy"] == "learned" else r
        for r in _campaign(seeds_per_scenario=6, jitter=0.01)
    ]
    second = "constant:gamma=0.03,chi2_threshold=2.0"
    # the second constant: 0.02 + 0.001 i deg on scenario A (mean 0.0225, against the learned runs' 0.05, 0.1, 0.05 + jitter:
    # about 3 x worse there), as best_constant on B (fault-window maxima as best_constant's everywhere)
    rows = good + [dict(r, policy=second, attitude_rmse_deg=0.02 + 0.001 * r["seed"] if r["scenario"] == "A" else r["attitude_rmse_deg"])
                   for r in good if r["policy"] == "best_constant"]  # fmt: skip
    rows += [dict(r, policy="best_constant,nis_jump=6.3", attitude_rmse_deg=0.01) for r in good if r["policy"] == "best_constant"]
    assert across_seeds.static_baselines(dict.fromkeys(r["policy"] for r in rows)) == ["best_constant", second]
    got = {x["target"]: x for x in across_seeds.targets(rows, across_seeds.across_seeds(rows, reps=200), "learned")}
    assert len(got) == 6 and not any("nis_jump" in t for t in got)
    assert got["suite mean RMSE, IQM over training runs, <= 0.85 x best_constant (paired p < 0.01)"]["passed"]
    assert got["no scenario more than 5 % worse than best_constant (IQM; RMSE and fault-window max)"]["passed"]
    worst = got[f"no scenario more than 5 % worse than {second} (IQM; RMSE and fault-window max)"]
    assert not worst["passed"] and worst["measured"].startswith("worst: A RMSE ratio")
    # suite: the learned runs' suite means 0.075, 0.25, 0.125 (+ jitter), IQM 0.155, against (0.0225 + 1.025) / 2 = 0.5237:
    # ratio 0.296, but the learned policy is worse on all 6 episodes of A, so the paired test misses p < 0.01
    vs_second = got[f"suite mean RMSE, IQM over training runs, <= 0.85 x {second} (paired p < 0.01)"]
    assert not vs_second["passed"] and "vs 0.5237 deg: ratio 0.296" in vs_second["measured"] and "over 12 paired episodes" in vs_second["measured"]


def test_the_suite_target_needs_the_signed_ranks_on_the_learned_side():
    """A lower mean and a two-sided p < 0.01 are not enough: by hand, a learned policy 1 % worse on
    36 of 40 episodes and 1 deg instead of 100 deg on the other 4 has the mean ratio
    (36 x 1.01 + 4) / (36 + 400) = 0.093 and Wilcoxon p = 3.6e-4 (exact), but the 36 small ranks (666)
    outweigh the 4 large ones (154): the test says it is worse, and the target fails."""
    base = np.r_[np.full(36, 1.0), np.full(4, 100.0)] + np.arange(40) * 1e-6
    learned = np.r_[base[:36] * 1.01, np.full(4, 1.0)]
    rows = _rows("paper", "A", base * 10) + _rows("best_constant", "A", base) + _rows("learned", "A", learned, 0)
    acr = across_seeds.across_seeds(rows, reps=200)
    got = {x["target"]: x for x in across_seeds.targets(rows, acr, "learned")}
    vs_best = got["suite mean RMSE, IQM over training runs, <= 0.85 x best_constant (paired p < 0.01)"]
    o = overall(rows, "learned", "best_constant")
    assert o["p"] < 0.01 and o["diff"] < 0 and (o["w_lower"], o["w_higher"]) == (154.0, 666.0)
    assert not vs_best["passed"] and "ratio 0.093" in vs_best["measured"] and "signed ranks against it: 154 lower, 666 higher" in vs_best["measured"]


def test_a_multi_seed_training_directory_is_one_policy(tmp_path, trained_run, tiny_env_config):
    from raukf_gym.cli import main as cli_main

    parent = tmp_path / "ppo"
    for seed in (3, 1):
        d = parent / f"tiny__{seed}"
        shutil.copytree(trained_run, d, ignore=shutil.ignore_patterns("checkpoints", "tb"))
        cfg = yaml.safe_load(open(d / "config.yaml"))
        cfg["args"]["seed"] = seed
        (d / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    runs = expand_specs(["paper", f"model:{parent}@best"])
    assert [(r.label, r.train_seed) for r in runs] == [("paper", None), ("learned", 1), ("learned", 3)]
    suite = {"env_config": tiny_env_config, "seeds": 2, "base_seed": 1500000,
             "scenarios": [{"name": "nominal", "duration_s": 1000.0, "randomize": {"faults": {"probability": 0.0}}, "nominal": True}]}  # fmt: skip
    (tmp_path / "suite.yaml").write_text(yaml.safe_dump(suite))
    out = tmp_path / "eval"
    assert (
        cli_main(
            [
                "evaluate",
                "--suite",
                str(tmp_path / "suite.yaml"),
                "--policies",
                "paper",
                "best_constant",
                f"model:{parent}@best",
                "--out",
                str(out),
                "--workers",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    rows = list(csv.DictReader(open(out / "runs.csv")))
    assert sorted((r["policy"], r["train_seed"]) for r in rows) == sorted(
        [("paper", "")] * 2 + [("best_constant", "")] * 2 + [("learned", "1")] * 2 + [("learned", "3")] * 2
    )
    s = json.load(open(out / "summary.json"))
    assert s["across_seeds"]["policies"]["learned"]["train_seeds"] == [1, 3]
    assert s["summary"]["nominal"]["learned"]["n"] == 2  # the paired tables: one value per episode (the runs' mean)
    md = (out / "summary.md").read_text()
    assert "## Across training seeds" in md and "## Probability of improvement" in md
    assert (out / "fig_probability_of_improvement.png").exists()


def test_model_spec_options_by_hand():
    from raukf_gym.evaluation import split_model_spec
    from raukf_gym.validation import ConfigError

    assert split_model_spec("model:runs/a") == ("runs/a", "", {})
    assert split_model_spec("model:runs/a@best") == ("runs/a", "best", {})
    assert split_model_spec("model:runs/a@best,fallback_nis=30") == ("runs/a", "best", {"fallback_nis": 30.0})
    assert split_model_spec("model:runs/a,fallback_nis=1e6") == ("runs/a", "", {"fallback_nis": 1e6})
    assert split_model_spec("model:runs/a@best,recover_nis=10") == ("runs/a", "best", {"recover_nis": 10.0})
    # a path may hold commas (and "@" inside a folder name): the options are the trailing NAME=VALUE parts
    assert split_model_spec("model:runs/a,b") == ("runs/a,b", "", {})
    assert split_model_spec("model:runs/a,b@best,recover_latched_nis=10") == ("runs/a,b", "best", {"recover_latched_nis": 10.0})
    assert split_model_spec("model:runs/lr=3,seed=1@best") == ("runs/lr=3,seed=1", "best", {})
    assert split_model_spec("model:runs/lr=3,seed=1/,fallback_nis=10") == ("runs/lr=3,seed=1/", "", {"fallback_nis": 10.0})
    assert split_model_spec("model:/home/u@h/run@best") == ("/home/u@h/run", "best", {})
    for bad, words in [
        ("model:runs/a@best,fallback_nis=10,recover_nis=10", "alternatives; give one"),
        ("model:runs/a@best,fallback_nis=1", "out of range"),
        ("model:runs/a@best,fallback_nis=inf", "out of range"),
        ("model:runs/a@best,fallback_nis=nan", "out of range"),
        ("model:runs/a@best,nis=3", "is not an option"),
        ("model:runs/lr=3,seed=1", "'seed=1' is not an option; .* end it with /"),
        ("model:runs/a@final,fallback_nis=3", "@final is not allowed"),
        ("model:,fallback_nis=3", "needs a run directory"),
    ]:
        with pytest.raises(ConfigError, match=words):
            split_model_spec(bad)


class _Ones:
    """A stand-in learned policy: action 1 in every entry, whatever it sees."""

    variant, train_seed, name = "raukf", 7, "ones"

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.ones(np.shape(observation)[:-1] + (3,), np.float32), None


def test_fallback_hands_control_to_action_zero_where_the_slow_nis_is_high():
    from raukf_gym.envs.layout import N_OBS, O_NIS_SLOW
    from raukf_gym.evaluation import FallbackPolicy

    pol = FallbackPolicy(_Ones(), nis_ratio=100.0)  # fall back at log10(mean NIS / 3) >= 2
    obs = np.zeros((4, N_OBS), np.float32)
    obs[:, O_NIS_SLOW] = [0.0, 1.99, 2.0, 3.5]
    action, _ = pol.predict(obs)
    assert action.tolist() == [[1.0] * 3, [1.0] * 3, [0.0] * 3, [0.0] * 3]
    single, _ = pol.predict(obs[3])
    assert single.tolist() == [0.0] * 3
    assert pol.predict(obs[0])[0].tolist() == [1.0] * 3
    assert (pol.train_seed, pol.name) == (7, "ones,fallback_nis=100")


def test_constant_spec_options_by_hand():
    from raukf_gym.evaluation import policy_labels, split_constant_spec
    from raukf_gym.validation import ConfigError

    assert split_constant_spec("best_constant") == ("", {})
    assert split_constant_spec("best_constant:b.json") == ("b.json", {})
    assert split_constant_spec("best_constant:b.json,recover_nis=10") == ("b.json", {"recover_nis": 10.0})
    assert split_constant_spec("best_constant:a,b.json,recover_latched_nis=10") == ("a,b.json", {"recover_latched_nis": 10.0})
    assert policy_labels(["best_constant:a,b.json,recover_nis=10"]) == {"best_constant:a,b.json,recover_nis=10": "best_constant,recover_nis=10"}
    for bad, words in [("best_constant,fallback_nis=10", "allowed: recover_nis=R"), ("best_constant,recover_nis=1", "out of range"),
                       ("best_constant,x", "'x' is not an option"), ("best_constant,recover_nis=x", "not a number")]:  # fmt: skip
        with pytest.raises(ConfigError, match=words):
            split_constant_spec(bad)
    labels = policy_labels(["best_constant", "best_constant,recover_nis=10"])
    assert labels == {"best_constant": "best_constant", "best_constant,recover_nis=10": "best_constant,recover_nis=10"}


def test_recovery_raises_gamma_and_threshold_where_lost_with_a_healthy_magnetometer():
    """Rows by hand: the slow NIS under and at the trigger (10 x healthy: log10 = 1), and at it with
    the field-magnitude residual's RMS or mean outside the healthy gate. Only gamma and the
    threshold (columns 0 and 1 of this action) move, to +1; the third entry keeps the policy's."""
    from raukf_gym.envs.layout import N_OBS, O_NIS_SLOW, O_R_MEAN, O_R_RMS
    from raukf_gym.evaluation import RecoverPolicy
    from raukf_gym.validation import ConfigError

    class _Halves(_Ones):
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.full(np.shape(observation)[:-1] + (3,), 0.5, np.float32), None

    pol = RecoverPolicy(_Halves(), nis_ratio=10.0, action_names=("chi2_threshold", "q_max_ratio", "gamma"))
    obs = np.zeros((6, N_OBS), np.float32)
    obs[:, O_NIS_SLOW] = [0.99, 1.0, 1.0, 1.0, 1.0, 3.0]
    obs[2, O_R_RMS] = 0.31  # RMS residual 2.04 x healthy: a magnetometer fault or an R mismatch
    obs[3, O_R_RMS] = -0.31
    obs[4, O_R_MEAN] = -2.5  # a magnitude bias
    action, _ = pol.predict(obs)
    up = [1.0, 0.5, 1.0]  # chi2_threshold and gamma at +1, q_max_ratio as the policy set it
    assert action.tolist() == [[0.5] * 3, up, [0.5] * 3, [0.5] * 3, [0.5] * 3, up]
    assert pol.predict(obs[1])[0].tolist() == up and pol.predict(obs[0])[0].tolist() == [0.5] * 3
    assert (pol.train_seed, pol.name) == (7, "ones,recover_nis=10")
    with pytest.raises(ConfigError, match="does not set gamma$"):
        RecoverPolicy(_Halves(), 10.0, ("chi2_threshold", "q_max_ratio"))


def test_latched_recovery_waits_for_a_healthy_filter_after_a_faulty_magnetometer():
    """``latched=True``, two rows over seven intervals by hand: (lost, magnetometer healthy) ->
    recovery. Row 0: a faulty field magnitude before the trigger keeps the recovery off through
    the lost stretch, until the filter is below the trigger once (interval 4). Row 1: recovering,
    a faulty interval stops it for the rest of the stretch; ``episode_start`` clears the latch."""
    from raukf_gym.envs.layout import N_OBS, O_NIS_SLOW, O_R_MEAN
    from raukf_gym.evaluation import RecoverPolicy

    class _Halves(_Ones):
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.full(np.shape(observation)[:-1] + (3,), 0.5, np.float32), None

    pol = RecoverPolicy(_Halves(), nis_ratio=10.0, action_names=("gamma", "chi2_threshold", "q_max_ratio"), latched=True)
    lost = [[0, 0, 1, 1, 0, 1, 1], [1, 1, 1, 1, 1, 1, 1]]
    faulty = [[0, 1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0, 0]]
    start = [[1, 0, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0, 1, 0]]
    recovering = []
    for k in range(7):
        obs = np.zeros((2, N_OBS), np.float32)
        obs[:, O_NIS_SLOW] = [2.0 * lost[r][k] for r in range(2)]
        obs[:, O_R_MEAN] = [5.0 * faulty[r][k] for r in range(2)]
        action, _ = pol.predict(obs, episode_start=np.array([start[0][k], start[1][k]], bool))
        recovering.append([bool(a[0] == 1.0 and a[1] == 1.0) for a in action])
        assert all(a[2] == 0.5 and a[0] == a[1] for a in action)  # the third entry is the policy's
    assert [r[0] for r in recovering] == [False, False, False, False, False, True, True]
    assert [r[1] for r in recovering] == [True, False, False, False, False, True, True]
    assert pol.name == "ones,recover_latched_nis=10"


def _elapsed_entry(t_s: float) -> float:
    from raukf_gym.envs.layout import ELAPSED_CAP_S, ELAPSED_SCALE_S

    return math.log10(1.0 + min(t_s, ELAPSED_CAP_S) / ELAPSED_SCALE_S) / math.log10(1.0 + ELAPSED_CAP_S / ELAPSED_SCALE_S)


def test_jump_guard_takes_the_threshold_off_after_two_gated_jumps_by_hand():
    """Four rows over seventeen 100-s intervals by hand, ``nis_jump=10`` (a jump: nis_mean -
    nis_mean_slow >= 1), the hold ending at 500 s, the window 1000 s = 10 decisions. Row 0: jumps
    on intervals 1-2 before the hold's end (no trigger), then on 5-6: the threshold (column 1) is
    at +1 from interval 6 through 15, ten decisions. Row 1: the same jumps, the field magnitude
    faulty on interval 6: never on. Row 2: triggered at 6, a faulty interval at 9 drops it at once
    and for good. Row 3: triggered at 6, ``episode_start`` at 8 clears it. The other entries keep
    the policy's 0.5."""
    from raukf_gym.envs.layout import N_OBS, O_ELAPSED, O_NIS_MEAN, O_NIS_SLOW, O_R_MEAN, O_R_RMS
    from raukf_gym.evaluation import JumpGuardPolicy
    from raukf_gym.validation import ConfigError

    class _Halves(_Ones):
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.full(np.shape(observation)[:-1] + (3,), 0.5, np.float32), None

    pol = JumpGuardPolicy(_Halves(), 10.0, ("gamma", "chi2_threshold", "q_max_ratio"), decision_interval_s=100.0, startup_hold_s=500.0)
    n_steps = 17
    on = []
    for k in range(n_steps):
        obs = np.zeros((4, N_OBS), np.float32)
        obs[:, O_ELAPSED] = _elapsed_entry(100.0 * k)
        obs[:, O_NIS_SLOW] = 0.3
        if k in (1, 2, 5, 6):
            obs[:, O_NIS_MEAN] = 1.5  # a jump of 1.2 (16 x the slow mean)
        if k == 6:
            obs[1, O_R_MEAN] = 0.6  # beyond the 0.5 gate
        if k == 9:
            obs[2, O_R_RMS] = 0.8  # beyond the 0.7 gate
        start = np.array([k == 0] * 3 + [k in (0, 8)])
        action, _ = pol.predict(obs, episode_start=start)
        assert np.all(action[:, [0, 2]] == 0.5)
        assert set(action[:, 1].tolist()) <= {0.5, 1.0}
        on.append((action[:, 1] == 1.0).tolist())
    rows = np.array(on).T
    assert rows[0].tolist() == [False] * 6 + [True] * 10 + [False]
    assert not rows[1].any()
    assert rows[2].tolist() == [False] * 6 + [True] * 3 + [False] * 8
    assert rows[3].tolist() == [False] * 6 + [True] * 2 + [False] * 9
    assert (pol.decisions_on, pol.decisions) == (15, 4 * n_steps)
    assert pol.name == "ones,nis_jump=10"
    single, _ = pol.predict(np.zeros(N_OBS, np.float32))  # a single observation: a new batch of one
    assert single.tolist() == [0.5] * 3
    with pytest.raises(ConfigError, match="sets chi2_threshold"):
        JumpGuardPolicy(_Halves(), 10.0, ("gamma", "q_max_ratio"), 100.0, 4000.0)
    with pytest.raises(ConfigError, match="saturates at 10000 s"):
        JumpGuardPolicy(_Halves(), 10.0, ("gamma", "chi2_threshold"), 100.0, 20000.0)


def test_locked_jump_guard_needs_the_detectors_lockout_on_the_trigger_interval_by_hand():
    """``nis_jump_locked=10``: the guard of the test above (hold 500 s, window 10 decisions) whose
    trigger also needs ``pf_locked`` > 0 on the interval where the second gated jump lands. All rows
    jump on intervals 5-7. Row 0: the lockout on interval 6: on from 6 through 15. Row 1: no
    lockout: never on. Row 2: the lockout on interval 5 only (before the second jump) and on 7:
    not at 6, on from 7 through 16 (the run of jumps still counts). The plain guard
    (``need_lockout`` off) on row 1 with a lockout at 6 ignores it: triggered at 6 and again at 7,
    on 6 through 16."""
    from raukf_gym.envs.layout import N_OBS, O_ELAPSED, O_NIS_MEAN, O_NIS_SLOW, O_PF_LOCKED
    from raukf_gym.evaluation import JumpGuardPolicy
    from raukf_gym.validation import ConfigError

    class _Halves(_Ones):
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.full(np.shape(observation)[:-1] + (3,), 0.5, np.float32), None

    names = ("gamma", "chi2_threshold", "q_max_ratio")
    locked = JumpGuardPolicy(_Halves(), 10.0, names, decision_interval_s=100.0, startup_hold_s=500.0, need_lockout=True)
    plain = JumpGuardPolicy(_Halves(), 10.0, names, decision_interval_s=100.0, startup_hold_s=500.0)
    on_locked, on_plain = [], []
    for k in range(18):
        obs = np.zeros((3, N_OBS), np.float32)
        obs[:, O_ELAPSED] = _elapsed_entry(100.0 * k)
        obs[:, O_NIS_SLOW] = 0.3
        if k in (5, 6, 7):
            obs[:, O_NIS_MEAN] = 1.5
        if k == 6:
            obs[0, O_PF_LOCKED] = 0.4
        if k in (5, 7):
            obs[2, O_PF_LOCKED] = 1.0
        start = np.full(3, k == 0)
        on_locked.append((locked.predict(obs, episode_start=start)[0][:, 1] == 1.0).tolist())
        obs[1, O_PF_LOCKED] = 0.4 if k == 6 else 0.0
        on_plain.append((plain.predict(obs, episode_start=start)[0][:, 1] == 1.0).tolist())
    rows, plain_rows = np.array(on_locked).T, np.array(on_plain).T
    assert rows[0].tolist() == [False] * 6 + [True] * 10 + [False] * 2
    assert not rows[1].any()
    assert rows[2].tolist() == [False] * 7 + [True] * 10 + [False]
    assert plain_rows[1].tolist() == [False] * 6 + [True] * 11 + [False]  # the third jump re-triggers the plain guard
    assert locked.name == "ones,nis_jump_locked=10" and plain.name == "ones,nis_jump=10"
    with pytest.raises(ConfigError, match="nis_jump_locked needs a policy that sets chi2_threshold"):
        JumpGuardPolicy(_Halves(), 10.0, ("gamma", "q_max_ratio"), 100.0, 4000.0, need_lockout=True)


def _hand_trees(n_features: int, nodes: list[tuple[int, float, int, int, float]], baseline: float = 0.0):
    """A one-tree classifier by hand: nodes (feature, threshold, left, right, leaf value); a node whose left is -1 is a leaf."""
    from raukf_gym.trees import BoostedTrees, Tree

    f, t, l, r, v = (np.array(c) for c in zip(*nodes))
    tree = Tree(np.maximum(f, 0).astype(np.int64), t.astype(float), np.maximum(l, 0).astype(np.int64), np.maximum(r, 0).astype(np.int64), l < 0, v.astype(float))
    return BoostedTrees(baseline, (tree,), n_features)


def test_vetoed_jump_guard_lets_only_the_triggers_the_classifier_passes_stand_by_hand():
    """The guard of the test above (nis_jump=10, hold 500 s, jumps on intervals 5-6) on three rows,
    and a tree by hand: the trigger stands (log-odds +5) where this interval's
    ``mag_residual_mean`` <= 0.2 and the previous interval's ``mag_residual_rms`` <= 0.4, else it
    is vetoed (-5). Row 0 stands: on from interval 6 for ten decisions. Row 1 has
    ``mag_residual_mean`` 0.3 on interval 6 (inside the guard's 0.5 gate): vetoed. Row 2 has
    ``mag_residual_rms`` 0.5 on interval 5 (inside the 0.7 gate), read as the previous interval at
    6: vetoed. Three triggers, two vetoed."""
    from raukf_gym.envs.layout import N_OBS, O_ELAPSED, O_NIS_MEAN, O_NIS_SLOW, O_R_MEAN, O_R_RMS
    from raukf_gym.evaluation import VetoedJumpGuardPolicy
    from raukf_gym.validation import ConfigError

    class _Halves(_Ones):
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.full(np.shape(observation)[:-1] + (3,), 0.5, np.float32), None

    leaf = (-1, 0.0, -1, -1)
    trees = _hand_trees(2 * N_OBS, [(O_R_MEAN, 0.2, 1, 4, 0.0), (N_OBS + O_R_RMS, 0.4, 2, 3, 0.0), (*leaf, 5.0), (*leaf, -5.0), (*leaf, -5.0)])
    pol = VetoedJumpGuardPolicy(_Halves(), 10.0, ("gamma", "chi2_threshold", "q_max_ratio"), 100.0, 500.0, trees)
    on = []
    for k in range(17):
        obs = np.zeros((3, N_OBS), np.float32)
        obs[:, O_ELAPSED] = _elapsed_entry(100.0 * k)
        obs[:, O_NIS_SLOW] = 0.3
        if k in (5, 6):
            obs[:, O_NIS_MEAN] = 1.5
        if k == 6:
            obs[1, O_R_MEAN] = 0.3
        if k == 5:
            obs[2, O_R_RMS] = 0.5
        action, _ = pol.predict(obs, episode_start=np.full(3, k == 0))
        on.append((action[:, 1] == 1.0).tolist())
    rows = np.array(on).T
    assert rows[0].tolist() == [False] * 6 + [True] * 10 + [False]
    assert not rows[1].any() and not rows[2].any()
    assert (pol.triggers, pol.vetoed, pol.decisions_on) == (3, 2, 10)
    assert pol.name == "ones,nis_jump=10,veto"
    with pytest.raises(ConfigError, match="takes 3 features"):
        VetoedJumpGuardPolicy(_Halves(), 10.0, ("gamma", "chi2_threshold"), 100.0, 500.0, _hand_trees(3, [(-1, 0.0, -1, -1, 1.0)]))


def test_jump_guard_spec_options():
    from raukf_gym.evaluation import policy_labels, split_constant_spec, split_model_spec
    from raukf_gym.validation import ConfigError

    assert split_model_spec("model:runs/a@best,fallback_nis=10,nis_jump=6.3") == ("runs/a", "best", {"fallback_nis": 10.0, "nis_jump": 6.3})
    assert split_model_spec("model:runs/a,nis_jump=6") == ("runs/a", "", {"nis_jump": 6.0})
    assert split_constant_spec("best_constant,nis_jump=6.3") == ("", {"nis_jump": 6.3})
    assert split_constant_spec("best_constant,recover_nis=10,nis_jump=6") == ("", {"recover_nis": 10.0, "nis_jump": 6.0})
    assert policy_labels(["best_constant", "best_constant,nis_jump=6.3"])["best_constant,nis_jump=6.3"] == "best_constant,nis_jump=6.3"
    assert split_model_spec("model:runs/a,fallback_nis=10,nis_jump_locked=6.3") == ("runs/a", "", {"fallback_nis": 10.0, "nis_jump_locked": 6.3})
    assert split_constant_spec("best_constant,nis_jump_locked=6.3") == ("", {"nis_jump_locked": 6.3})
    for bad, words in [("model:runs/a,fallback_nis=10,recover_nis=10,nis_jump=6", "fallback_nis and recover_nis are alternatives"),
                       ("best_constant,nis_jump=6.3,nis_jump_locked=6.3", "nis_jump and nis_jump_locked are alternatives"),
                       ("model:runs/a,nis_jump=1", "out of range"), ("best_constant,nis_jump=x", "not a number")]:  # fmt: skip
        with pytest.raises(ConfigError, match=words):
            split_model_spec(bad) if bad.startswith("model:") else split_constant_spec(bad)


def test_jump_guard_on_the_best_constant_answers_a_large_gyro_bias_step(tmp_path, tiny_env_config):
    """``best_constant,nis_jump=J``: with J so large that no jump reaches it, the same episodes as
    ``best_constant``; a 300 deg/h gyro-bias step after the start-up hold leaves the constant far
    off (43-51 deg), and the guard (J = 6.3) takes the threshold off while the NIS climbs and
    brings both episodes to under 5 deg (measured when this test was written); the guard that
    needs the detector's lockout (``nis_jump_locked``) does the same on these two."""
    from raukf_gym.cli import main as cli_main

    step = {"kind": "gyro_bias_step", "axis": "y", "t_start_s": 4100.0, "duration_s": 1900.0, "size": 300.0}
    suite = {"env_config": tiny_env_config, "seeds": 2, "base_seed": 1500000,
             "scenarios": [{"name": "step", "duration_s": 6000.0, "randomize": None, "faults": [step]}]}  # fmt: skip
    (tmp_path / "suite.yaml").write_text(yaml.safe_dump(suite))
    out = tmp_path / "eval"
    specs = ["best_constant", "best_constant,nis_jump=1e6", "best_constant,nis_jump=6.3", "best_constant,nis_jump_locked=6.3"]
    assert cli_main(["evaluate", "--suite", str(tmp_path / "suite.yaml"), "--policies", *specs, "--out", str(out), "--workers", "1", "--quiet"]) == 0
    by = {}
    for r in csv.DictReader(open(out / "runs.csv")):
        by.setdefault(r["policy"], []).append(float(r["attitude_rmse_deg"]))
    assert by["best_constant,nis_jump=1e6"] == by["best_constant"]
    assert min(by["best_constant"]) > 30.0 and max(by["best_constant,nis_jump=6.3"]) < 6.0, by  # 43.2, 50.8 -> 4.6, 4.3 deg
    # the detector takes this step for a measurement fault and locks itself out: the locked guard triggers as the plain one does
    assert by["best_constant,nis_jump_locked=6.3"] == by["best_constant,nis_jump=6.3"]


def test_recovery_on_the_best_constant_is_the_constant_until_the_filter_is_lost(tmp_path, tiny_env_config):
    """``best_constant,recover_nis=R``: with R so large that the slow NIS never reaches it, the same
    episodes as ``best_constant``. A 300 deg/h gyro-bias step after the 4000-s start-up hold leaves
    the constant 43-51 deg off; R = 3 fires on it, and gamma 1 without R scaling brings both
    episodes back to about 6 deg (measured when this test was written), with the latched gate too."""
    from raukf_gym.cli import main as cli_main

    step = {"kind": "gyro_bias_step", "axis": "y", "t_start_s": 4100.0, "duration_s": 1900.0, "size": 300.0}
    suite = {"env_config": tiny_env_config, "seeds": 2, "base_seed": 1500000,
             "scenarios": [{"name": "step", "duration_s": 6000.0, "randomize": None, "faults": [step]}]}  # fmt: skip
    (tmp_path / "suite.yaml").write_text(yaml.safe_dump(suite))
    out = tmp_path / "eval"
    specs = ["best_constant", "best_constant,recover_nis=1e6", "best_constant,recover_nis=3", "best_constant,recover_latched_nis=3"]
    assert cli_main(["evaluate", "--suite", str(tmp_path / "suite.yaml"), "--policies", *specs, "--out", str(out), "--workers", "1", "--quiet"]) == 0
    by = {}
    for r in csv.DictReader(open(out / "runs.csv")):
        by.setdefault(r["policy"], []).append(float(r["attitude_rmse_deg"]))
    assert by["best_constant,recover_nis=1e6"] == by["best_constant"]
    assert min(by["best_constant"]) > 30.0 and max(by["best_constant,recover_nis=3"]) < 10.0, by
    assert max(by["best_constant,recover_latched_nis=3"]) < 10.0, by  # a gyro fault leaves the field magnitude healthy


def test_a_fallback_policy_is_evaluated_beside_its_model(tmp_path, trained_run, tiny_env_config):
    """``model:DIR@best`` and ``model:DIR@best,fallback_nis=R`` are two policies of one campaign;
    with R so large that the slow NIS never reaches it, the fallback changes nothing; nor does the
    latched recovery, on a copy of the run in a directory whose name holds a comma, nor the
    fallback with the jump guard on top (J so large that no jump reaches it)."""
    from raukf_gym.cli import main as cli_main

    suite = {"env_config": tiny_env_config, "seeds": 2, "base_seed": 1500000,
             "scenarios": [{"name": "nominal", "duration_s": 1000.0, "randomize": {"faults": {"probability": 0.0}}, "nominal": True}]}  # fmt: skip
    (tmp_path / "suite.yaml").write_text(yaml.safe_dump(suite))
    out = tmp_path / "eval"
    comma_run = tmp_path / "runs" / "tiny,copy"  # a run directory with a comma takes options too
    shutil.copytree(trained_run, comma_run)
    both = f"model:{trained_run}@best,fallback_nis=1e6,nis_jump=1e6"
    specs = ["paper", f"model:{trained_run}@best", f"model:{trained_run}@best,fallback_nis=1e6", f"model:{comma_run}@best,recover_latched_nis=1e6", both]
    assert cli_main(["evaluate", "--suite", str(tmp_path / "suite.yaml"), "--policies", *specs, "--out", str(out), "--workers", "1", "--quiet"]) == 0
    rows = list(csv.DictReader(open(out / "runs.csv")))
    by = {}
    for r in rows:
        by.setdefault(r["policy"], []).append(float(r["attitude_rmse_deg"]))
    plain, gated, copied = "learned:tiny@best", "learned:tiny@best,fallback_nis=1e6", "learned:tiny,copy@best,recover_latched_nis=1e6"
    jumped = "learned:tiny@best,fallback_nis=1e6,nis_jump=1e6"
    assert sorted(by) == sorted(["paper", plain, gated, copied, jumped])
    assert by[gated] == by[plain] == by[copied] == by[jumped]


def test_a_suite_in_an_env_with_lost_reset_reports_its_resets(tmp_path, tiny_env_config):
    """The suite's env config decides the re-initialisation of lost filters for every policy: the
    300 deg/h gyro-bias step of the test above with ``lost_reset`` on (a trigger at 3 x healthy):
    runs.csv counts the resets, summary.md says the campaign ran with them, and the resets halve
    the constant's error after the step."""
    from raukf_gym.cli import main as cli_main
    from raukf_gym.envs.config import env_config_from
    from raukf_gym.validation import to_mapping

    env = to_mapping(env_config_from(tiny_env_config))
    env["lost_reset"] = {"enabled": True, "nis_ratio": 3.0}
    (tmp_path / "env.yaml").write_text(yaml.safe_dump(env))
    step = {"kind": "gyro_bias_step", "axis": "y", "t_start_s": 4100.0, "duration_s": 1900.0, "size": 300.0}
    rmse = {}
    for name, env_file in (("off", tiny_env_config), ("on", str(tmp_path / "env.yaml"))):
        suite = {"env_config": env_file, "seeds": 2, "base_seed": 1500000,
                 "scenarios": [{"name": "step", "duration_s": 6000.0, "randomize": None, "faults": [step]}]}  # fmt: skip
        (tmp_path / f"suite_{name}.yaml").write_text(yaml.safe_dump(suite))
        out = tmp_path / name
        assert cli_main(["evaluate", "--suite", str(tmp_path / f"suite_{name}.yaml"), "--policies", "best_constant", "--out", str(out), "--workers", "1", "--quiet"]) == 0
        rows = list(csv.DictReader(open(out / "runs.csv")))
        rmse[name] = [float(r["attitude_rmse_deg"]) for r in rows]
        resets = [int(r["lost_resets"]) for r in rows]
        summary = (out / "summary.md").read_text()
        if name == "off":
            assert resets == [0, 0] and "re-initialised" not in summary
        else:
            assert min(resets) >= 1 and f"{sum(resets)} resets" in summary, (resets, summary[:2000])
    assert max(rmse["on"]) < 0.7 * min(rmse["off"]), rmse  # 22-26 deg against 43-51 when this test was written


def test_cross_checked_records_take_the_first_filter_where_the_estimates_agree_by_hand():
    """Sample by sample: the first filter's row where its quaternion is within the tolerance of
    the second's (either sign), else the second's; NaN estimates and a run that stopped early take
    the other's rows."""
    from raukf_gym.evaluation import attitude_difference_deg, cross_checked_records
    from raukf_gym.filter import kernel as K

    def rec(angles_deg, marker):
        r = np.zeros((len(angles_deg), K.N_REC))
        r[:, K.REC_ERR] = marker
        half = np.radians(np.asarray(angles_deg, float)) / 2.0
        r[:, K.REC_Q_HAT + 2], r[:, K.REC_Q_HAT + 3] = np.sin(half), np.cos(half)  # about z, scalar last
        return r

    first, second = rec([0.0, 0.1, 0.3, 10.0, 0.0], 1.0), rec([0.0, 0.0, 0.0, 10.1, 0.0], 2.0)
    second[3, K.REC_Q_HAT : K.REC_Q_HAT + 4] *= -1.0  # the same attitude
    first[4, K.REC_Q_HAT] = np.nan
    q_first, q_second = first[:4, K.REC_Q_HAT : K.REC_Q_HAT + 4], second[:4, K.REC_Q_HAT : K.REC_Q_HAT + 4]
    np.testing.assert_allclose(attitude_difference_deg(q_first, q_second), [0.0, 0.1, 0.3, 0.1], atol=1e-9)
    out, share = cross_checked_records(first, second, 0.2, 5)
    assert out[:, K.REC_ERR].tolist() == [1.0, 1.0, 2.0, 1.0, 2.0] and share == 0.6
    out, share = cross_checked_records(first[:2], second, 0.2, 5)  # the first stopped after two samples
    assert out[:, K.REC_ERR].tolist() == [1.0, 1.0, 2.0, 2.0, 2.0] and share == 0.4
    out, _ = cross_checked_records(first, second[:3], 0.2, 5)  # both without an estimate: lost (NaN)
    assert out[:3, K.REC_ERR].tolist() == [1.0, 1.0, 2.0] and np.isnan(out[3:, K.REC_ERR]).all()


def test_trailing_mean_square_reads_the_samples_before_each_one_by_hand():
    from raukf_gym.evaluation import trailing_mean_square

    e = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [np.nan] * 3, [0.0, 0.0, 3.0], [1.0, 1.0, 1.0]])  # |e|^2: 1, 4, -, 9, 3
    np.testing.assert_allclose(trailing_mean_square(e, 2), [np.nan, 1.0, 2.5, 4.0, 9.0])
    np.testing.assert_allclose(trailing_mean_square(e, 10), [np.nan, 1.0, 2.5, 2.5, 14.0 / 3.0])


def test_cross_checked_records_with_a_selection_window_take_the_smaller_innovations_where_they_disagree():
    """With ``select_window``: where the estimates agree, the first's row as before; where they
    disagree, the row of the filter whose innovations had the smaller mean square over the samples
    before (a tie: the first); no innovations yet, or no estimate of the first: the second's."""
    from raukf_gym.evaluation import cross_checked_records
    from raukf_gym.filter import kernel as K

    n = 6
    first, second = np.zeros((n, K.N_REC)), np.zeros((n, K.N_REC))
    first[:, K.REC_ERR], second[:, K.REC_ERR] = 1.0, 2.0
    first[:, K.REC_Q_HAT + 3] = 1.0
    second[:, K.REC_Q_HAT + 2], second[:, K.REC_Q_HAT + 3] = np.sin(np.radians(5.0) / 2), np.cos(np.radians(5.0) / 2)  # 5 deg apart throughout
    first[:, K.REC_INNOV] = [1.0, 1.0, 5.0, 5.0, 1.0, 1.0]
    second[:, K.REC_INNOV] = [2.0, 2.0, 2.0, 2.0, 1.0, 1.0]
    # window 1: sample k reads sample k - 1's squares (first, second): -, (1, 4), (1, 4), (25, 4), (25, 4), (1, 1) a tie
    out, share = cross_checked_records(first, second, 0.2, n, select_window=1)
    assert out[:, K.REC_ERR].tolist() == [2.0, 1.0, 1.0, 2.0, 2.0, 1.0] and share == 0.5
    out, _ = cross_checked_records(first, second, 0.2, n)  # without the window: the second wherever they disagree
    assert out[:, K.REC_ERR].tolist() == [2.0] * n
    agree = second.copy()
    agree[:, K.REC_Q_HAT : K.REC_Q_HAT + 4], agree[:, K.REC_INNOV] = first[:, K.REC_Q_HAT : K.REC_Q_HAT + 4], 0.0
    out, share = cross_checked_records(first, agree, 0.2, n, select_window=1)  # agreeing estimates: the first, whatever the innovations
    assert out[:, K.REC_ERR].tolist() == [1.0] * n and share == 1.0
    out, _ = cross_checked_records(first[:3], second, 0.2, n, select_window=1)  # the first stopped after three samples
    assert out[:, K.REC_ERR].tolist() == [2.0, 1.0, 1.0, 2.0, 2.0, 2.0]


def test_crosscheck_spec_options():
    from raukf_gym.evaluation import split_constant_spec, split_model_spec
    from raukf_gym.validation import ConfigError

    assert split_model_spec("model:runs/a,fallback_nis=10,nis_jump=6.3,crosscheck_deg=0.2") == (
        "runs/a",
        "",
        {"fallback_nis": 10.0, "nis_jump": 6.3, "crosscheck_deg": 0.2},
    )
    assert split_model_spec("model:runs/a@best,crosscheck_deg=180") == ("runs/a", "best", {"crosscheck_deg": 180.0})
    assert split_model_spec("model:runs/a,crosscheck_deg=0.2,select_window_s=1000")[2] == {"crosscheck_deg": 0.2, "select_window_s": 1000.0}
    for bad, words in [("model:runs/a,crosscheck_deg=0", "out of range: allowed 0 < crosscheck_deg <= 180"),
                       ("model:runs/a,crosscheck_deg=181", "out of range"), ("best_constant,crosscheck_deg=0.2", "is not an option"),
                       ("model:runs/a,crosscheck_deg=0.2,select_window_s=0", "out of range: allowed 0 < select_window_s"),
                       ("best_constant,select_window_s=100", "is not an option")]:  # fmt: skip
        with pytest.raises(ConfigError, match=words):
            split_model_spec(bad) if bad.startswith("model:") else split_constant_spec(bad)


def test_a_cross_checked_pair_is_its_learned_filter_or_the_guarded_constant_at_the_tolerances_ends_or_chosen_by_innovations(tmp_path, trained_run, tiny_env_config):
    """``model:DIR,crosscheck_deg=T``: with T = 180 deg every sample is the learned filter's (the
    model's own rows); with T so small that only identical estimates agree, every sample is the
    second filter's, the best constant with the spec's guard; in between, no sample's error is
    above the second's by more than T (the triangle inequality). With ``,select_window_s=W``: the
    two runs' records chosen by :func:`cross_checked_records` with the window in samples."""
    from raukf_gym.envs.config import env_config_from
    from raukf_gym.evaluation import (
        CrossCheckedPair,
        cross_checked_records,
        load_suite,
        policy_from_spec,
        run_episodes,
        run_metrics,
        run_scenario,
        scenario_draw,
        scenario_env_config,
    )
    from raukf_gym.validation import ConfigError

    step = {"kind": "gyro_bias_step", "axis": "y", "t_start_s": 4100.0, "duration_s": 1900.0, "size": 300.0}
    suite = {"env_config": tiny_env_config, "seeds": 2, "base_seed": 1500000,
             "scenarios": [{"name": "step", "duration_s": 6000.0, "randomize": None, "faults": [step]}]}  # fmt: skip
    (tmp_path / "suite.yaml").write_text(yaml.safe_dump(suite))
    s = load_suite(str(tmp_path / "suite.yaml"))
    sc, seeds = s.scenarios[0], s.scenario_seeds("step", 2)

    def rows(spec):
        return [(r["attitude_rmse_deg"], r["fault_window_max_deg"], r["final_error_deg"]) for r in run_scenario(s, sc, lambda e: policy_from_spec(spec, e), spec, seeds)]

    model, guarded = rows(f"model:{trained_run}@best"), rows("best_constant,nis_jump=6.3")
    assert model != guarded
    assert rows(f"model:{trained_run}@best,nis_jump=6.3,crosscheck_deg=180") == model  # the guard goes to the second filter only
    assert rows(f"model:{trained_run}@best,nis_jump=6.3,crosscheck_deg=1e-12") == guarded
    mid = rows(f"model:{trained_run}@best,nis_jump=6.3,crosscheck_deg=1")
    assert all(m[1] <= g[1] + 1.0 + 1e-9 for m, g in zip(mid, guarded)), (mid, guarded)
    pair = policy_from_spec(f"model:{trained_run}@best,crosscheck_deg=1", env_config_from(tiny_env_config))
    assert isinstance(pair, CrossCheckedPair) and pair.second.name == "best_constant" and pair.name.endswith(",crosscheck_deg=1")
    with pytest.raises(TypeError, match="two filters"):
        pair.predict(np.zeros((1, 3)))
    # with a selection window: the rows of the two runs chosen by cross_checked_records with the window in samples
    spec = f"model:{trained_run}@best,nis_jump=6.3,crosscheck_deg=1,select_window_s=300"
    pair = policy_from_spec(spec, env_config_from(tiny_env_config))
    assert pair.select_window_s == 300.0 and pair.name.endswith(",crosscheck_deg=1,select_window_s=300")
    selected = rows(spec)
    assert selected != mid, (selected, mid)
    env_cfg = scenario_env_config(s, sc)
    first_cfg = pair.adapt_env(env_cfg)
    _, recs_first = run_episodes(first_cfg, pair.first, seeds, scenario_draw(first_cfg, sc.faults))
    core, recs_second = run_episodes(env_cfg, pair.second, seeds, scenario_draw(env_cfg, sc.faults))
    window = int(300.0 / env_cfg.scenario.dt_s)
    by_hand = run_metrics(sc, core, [cross_checked_records(a, b, 1.0, core.n_samples, window)[0] for a, b in zip(recs_first, recs_second)])
    assert [(r["attitude_rmse_deg"], r["fault_window_max_deg"], r["final_error_deg"]) for r in by_hand] == selected
    with pytest.raises(ConfigError, match="give crosscheck_deg=T with it"):
        policy_from_spec(f"model:{trained_run}@best,select_window_s=300", env_config_from(tiny_env_config))
