"""benchmarks/candidates.py: a campaign's targets table read back, with a second constant."""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from benchmarks.candidates import parse_summary, table  # noqa: E402

SECOND = "constant:gamma=0.03,chi2_threshold=2.0"


def _summary(tmp_path, second_suite: str, second_scenario: str) -> str:
    ci = "(CI of the IQM 0.2-0.4), Wilcoxon p = {} over 40 paired episodes, 3 training runs"
    boot = "(ratio of its episode means, paired bootstrap 95 % CI over 20 episodes: {}); {} of 2 scenarios above 1.05"
    rows = [
        ("suite mean RMSE, IQM over training runs, <= 0.6 x paper (paired p < 0.01)", "PASS", "0.3 vs 30 deg: ratio 0.010 " + ci.format("1e-09")),
        ("suite mean RMSE, IQM over training runs, <= 0.85 x best_constant (paired p < 0.01)", "PASS", "0.3 vs 0.5 deg: ratio 0.600 " + ci.format("1e-05")),
        (f"suite mean RMSE, IQM over training runs, <= 0.85 x {SECOND} (paired p < 0.01)", second_suite, "0.3 vs 1.1 deg: ratio 0.273 " + ci.format("0.1")),
        ("no scenario more than 5 % worse than best_constant (IQM; RMSE and fault-window max)", "PASS", "worst: A RMSE ratio 1.010 " + boot.format("0.9-1.1", 0)),
        (f"no scenario more than 5 % worse than {SECOND} (IQM; RMSE and fault-window max)", second_scenario, "worst: B RMSE ratio 1.200 " + boot.format("1.1-1.3", 1)),
        ("never worse than paper on the fault-window maximum (IQM per scenario)", "PASS", "worst: B ratio 0.100"),
    ]
    text = "\n".join(
        [
            "# Evaluation",
            "",
            "Made by `raukf-gym evaluate --suite configs/scenarios/validation_flatline.yaml --policies paper best_constant "
            f"{SECOND} model:results/runs/x --seeds 20 --out o` in 1 s (2026-12-24). More text.",
            "",
            "## Targets",
            "",
            "| learned policy | target | result | measured |",
            "|---|---|---|---|",
            *[f"| learned | {t} | {v} | {m} |" for t, v, m in rows],
            "",
            "## Across training seeds",
        ]
    )
    d = tmp_path / f"c_{second_suite}_{second_scenario}"
    d.mkdir()
    (d / "summary.md").write_text(text)
    return str(d / "summary.md")


def test_a_second_constant_must_be_passed_too(tmp_path):
    (both,) = parse_summary(_summary(tmp_path, "PASS", "PASS"))
    assert [both[k] for k in ("paper", "constant", "per_scenario", "fw_paper")] == ["PASS"] * 4
    assert both["ratio"] == 0.6 and both["worst"] == "A (RMSE) 1.010" and both["role"] == "selection" and both["policy"] == "x"
    assert "**all four**" in table([both])[-1]
    (fails,) = parse_summary(_summary(tmp_path, "FAIL", "FAIL"))
    assert [fails[k] for k in ("paper", "constant", "per_scenario", "fw_paper")] == ["PASS", "FAIL", "FAIL", "PASS"]
    assert fails["ratio"] == 0.6  # the cells stay best_constant's
    assert table([fails])[-1].endswith("| 2 of 4 (fails the 0.85 x and the per-scenario target against the second constant) |")
    (one,) = parse_summary(_summary(tmp_path, "PASS", "FAIL"))
    assert one["constant"] == "PASS" and one["per_scenario"] == "FAIL"


def test_the_signed_ranks_are_read_from_runs_csv_and_can_fail_a_pass(tmp_path):
    """Beside the summary, ``runs.csv``: on 40 episodes the learned policy is 1 % worse than
    best_constant on 36 and 1 deg instead of 100 deg on 4, the second constant's every value 1 deg
    above best_constant's. Against best_constant the 36 small ranks (1..36: 666) outweigh the 4
    large ones (37..40: 154), so the summary's 0.85 x PASS counts as a FAIL; against the second
    constant every rank is the learned policy's (820)."""
    import csv

    path = _summary(tmp_path, "PASS", "PASS")
    base = [1.0 + 1e-6 * i for i in range(36)] + [100.0 + 1e-6 * i for i in range(4)]
    learned = [b * 1.01 for b in base[:36]] + [1.0] * 4
    with open(os.path.join(os.path.dirname(path), "runs.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["scenario", "policy", "train_seed", "seed", "attitude_rmse_deg", "lost", "diverged"])
        w.writeheader()
        for policy, values in (("paper", [10 * b for b in base]), ("best_constant", base), (SECOND, [b + 1.0 for b in base]), ("learned", learned)):
            rows = ({"scenario": "A", "policy": policy, "seed": i, "attitude_rmse_deg": v, "lost": False, "diverged": False} for i, v in enumerate(values))
            w.writerows(r | {"train_seed": ""} for r in rows)
    (row,) = parse_summary(path)
    assert row["ranks"] == {"best_constant": (154.0, 666.0), SECOND: (820.0, 0.0)}
    assert row["constant"] == "FAIL" and row["paper"] == "PASS"
    line = table([row])[-1]
    assert "| best constant: against (154 / 666); second constant: for (820 / 0) |" in line and line.endswith("| 3 of 4 |")
