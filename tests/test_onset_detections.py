"""benchmarks/onset_detections.py's table on a case worked out by hand."""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from benchmarks.onset_detections import section  # noqa: E402


def _row(label, rmse, fw, fire_s, lock_s=None):
    return {
        "label": label,
        "scenario": "sc",
        "seeds": [10, 11, 12, 13],
        "rmse": rmse,
        "fw_max": fw,
        "onset": [f is not None for f in fire_s],
        "fire_s": fire_s,
        "lock_s": lock_s or [None] * 4,
        "kinds": ["mag_scale"] * 4,
    }


def test_episodes_of_any_onset_detection_leave_every_column_of_without():
    # the constant fires on episode 0, run s0 on episode 2, run s1 never: episodes 0 and 2 are left out
    res = [
        _row("constant", [1.0, 1.0, 1.0, 1.0], [1.0, 2.0, 1.0, 2.0], [5.0, None, None, None]),
        _row("learned s0", [2.0, 0.5, 4.0, 0.5], [1.0, 1.0, 9.0, 1.0], [None, None, 30.0, None], [None, None, 155.0, None]),
        _row("learned s1", [1.0, 0.5, 1.0, 1.5], [1.0, 2.0, 1.0, 2.0], [None] * 4),
    ]
    lines, summary = section(res, "sc", ["constant", "learned s0", "learned s1"])
    text = "\n".join(lines)
    assert "4 episodes, 2 with an onset detection under some policy" in text
    # s0, every episode: RMSE 7 / 4, fault-window max 12 / 6; without episodes 0 and 2: 1 / 2 and 2 / 4
    assert "| learned s0 | 1/4 | 12 (mag_scale, +30 s, lockout +155 s) 9.00, 1.00 | 1.750, 2.000 | 0.500, 0.500 |" in text
    assert "| constant | 1/4 | 10 (mag_scale, +5 s, lockout none) 1.00, 1.00 | 1.000, 1.000 | 1.000, 1.000 |" in text
    # the mean over runs: RMSE (7/4 + 4/4) / 2 / 1 = 1.375 over every episode, ((0.5 + 0.5) / 2 + (0.5 + 1.5) / 2) / 2 / 1 = 0.75 without
    # fault-window max (3 + 1.5) / 2 / 1.5 = 1.5 and ((1 + 1) / 2 + (2 + 2) / 2) / 2 / 2 = 0.75
    assert "| learned, mean over training seeds (the IQM of 3) | - | - | 1.375, 1.500 | 0.750, 0.750 |" in text
    assert summary == ["4", "2", "1", "1.375, 1.500", "0.750, 0.750"]
