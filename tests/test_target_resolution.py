"""benchmarks/target_resolution.py's estimator on cases worked out by hand."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))

from target_resolution import resolution  # noqa: E402

NO_FAULT = np.nan


def _pairs(rmse, fw=None):
    return np.column_stack([rmse, np.full(len(rmse), NO_FAULT) if fw is None else fw])


def test_equal_policies_always_pass_and_a_ten_percent_loss_never_does():
    base = _pairs(np.linspace(0.1, 2.0, 20))
    same = resolution(base.copy(), base, 10, 500, np.random.default_rng(0))
    assert same["ratio"] == pytest.approx(1.0) and same["ratio_ci"] == pytest.approx((1.0, 1.0)) and same["p_pass"] == 1.0
    worse = resolution(base * 1.1, base, 10, 500, np.random.default_rng(0))
    assert worse["ratio"] == pytest.approx(1.1) and worse["p_pass"] == 0.0


def test_two_episodes_by_hand():
    # baseline 1 deg on both episodes, learned 0.5 and 2.0: the campaign ratio is 1.25; a test of
    # two episodes draws (0.5, 0.5) w.p. 1/4 (ratio 0.5, pass), (2, 2) w.p. 1/4 (2.0) or one of
    # each w.p. 1/2 (1.25): it passes w.p. 1/4
    base, learned = _pairs([1.0, 1.0]), _pairs([0.5, 2.0])
    r = resolution(learned, base, 2, 40000, np.random.default_rng(1))
    assert r["ratio"] == pytest.approx(1.25)
    assert r["p_pass"] == pytest.approx(0.25, abs=0.01)
    assert r["small_range"] == pytest.approx((0.5, 2.0))


def test_a_fault_window_loss_fails_a_scenario_its_rmse_passes():
    base = _pairs([1.0, 1.0, 1.0], fw=[1.0, 1.0, 1.0])
    learned = _pairs([0.9, 0.9, 0.9], fw=[1.2, 1.2, 1.2])
    r = resolution(learned, base, 3, 200, np.random.default_rng(0))
    assert r["ratio"] == pytest.approx(0.9) and r["fw_ratio"] == pytest.approx(1.2) and r["p_pass"] == 0.0


def test_policies_names_any_policy_of_the_campaign_and_an_unknown_one_is_an_error(tmp_path):
    """``--policies`` judges a non-learned policy (a perturbed constant) against the baseline;
    a name not in runs.csv gives one line, exit status 2 and no file."""
    import csv
    import subprocess

    from raukf_gym.across_seeds import METRIC_COLUMNS

    script = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "target_resolution.py")
    camp = tmp_path / "camp"
    camp.mkdir()
    with open(camp / "runs.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, ["scenario", "policy", "train_seed", "seed", *METRIC_COLUMNS])
        w.writeheader()
        for seed in range(4):
            for policy, rmse in (("best_constant", 1.0), ("constant:gamma=0.1,chi2_threshold=3", 1.0 + 0.1 * (seed % 2))):
                w.writerow({"scenario": "s", "policy": policy, "train_seed": "", "seed": seed, **{m: rmse for m in METRIC_COLUMNS}})
    out = tmp_path / "res.md"
    cmd = [sys.executable, script, "--campaign", str(camp), "--reps", "200", "--out", str(out)]
    p = subprocess.run([*cmd, "--policies", "constant:gamma=0.1,chi2_threshold=3"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    text = out.read_text()
    assert "## constant:gamma=0.1,chi2_threshold=3" in text and "| s | 4 | 1.050 " in text, text
    out.unlink()
    p = subprocess.run([*cmd, "--policies", "nope"], capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.strip().startswith("error: --policies nope") and p.stderr.count("\n") == 1, p.stderr
    assert not out.exists()
