"""benchmarks/choice_headroom.py on hand-made records and results: the hindsight choices and the campaign chance."""

from __future__ import annotations

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from benchmarks.choice_headroom import campaign_draws, draw_targets, hindsight_per_sample, per_episode_choice  # noqa: E402
from benchmarks.flatline import paired_episode_rows  # noqa: E402
from benchmarks.innovation_select import pair_records  # noqa: E402
from raukf_gym.filter import kernel as K  # noqa: E402


def _records(errors_deg: list[float], angle_deg: float) -> np.ndarray:
    """Records with true errors ``errors_deg`` and the estimate a rotation about z by ``angle_deg``."""
    rec = np.zeros((len(errors_deg), K.N_REC))
    rec[:, K.REC_ERR] = errors_deg
    half = np.radians(angle_deg) / 2
    rec[:, K.REC_Q_HAT + 2], rec[:, K.REC_Q_HAT + 3] = np.sin(half), np.cos(half)
    return rec


def test_hindsight_per_sample_believes_the_smaller_true_error_and_the_pair_is_the_elementwise_minimum():
    """Errors 1, 3, 2, 2 against 2, 1, 2, NaN: the first, the second, the first on the tie, the first
    where the second has none; the second stopped after 3 samples is padded (no estimate: the first).
    The two estimates are 5 deg apart (they disagree everywhere), so the pair's error is the smaller one."""
    first, second = _records([1.0, 3.0, 2.0, 2.0], 0.0), _records([2.0, 1.0, 2.0, np.nan], 5.0)
    assert hindsight_per_sample(first, second, 4).tolist() == [True, False, True, True]
    assert hindsight_per_sample(first, second[:3], 4).tolist() == [True, False, True, True]
    pair = pair_records(first, second, 4, hindsight_per_sample(first, second, 4))
    assert pair[:, K.REC_ERR].tolist() == [1.0, 1.0, 2.0, 2.0]


def test_per_episode_choice_prefers_the_lower_rmse_the_first_on_a_tie_and_never_an_undefined_one():
    assert per_episode_choice([1.0, 2.0, 1.0, np.nan, np.nan], [2.0, 1.0, 1.0, 1.0, np.nan]) == [True, False, True, False, True]


def test_the_draws_are_those_of_the_paired_tables():
    """Two scenarios of 12 seeds: the draws' indices pick the same episodes as paired_episode_rows,
    whose chance column reads them; a policy at 0.5 x everywhere meets the target in every draw of both."""
    draws = campaign_draws(2, 12, 5)
    assert [len(d) for d in draws] == [20] * 5
    assert all(len(set(d[:10])) == 10 and set(d[:10]) <= set(range(12)) and set(d[10:]) <= set(range(12, 24)) for d in draws)
    rng = np.random.default_rng(1)
    ref = {sc: rng.uniform(1.0, 2.0, 12) for sc in ("a", "b")}
    factors = (("constant", 1.0), ("re-tuned constant", 1.0), ("p", 0.5))
    res = [{"label": lab, "scenario": sc, "rmse": list(ref[sc] * f), "fw_max": list(ref[sc] * f)} for sc in ref for lab, f in factors]
    assert paired_episode_rows(res, ["a", "b"], ["p"], 5)[-1].count("; 1.00") == 2
    assert draw_targets(res, ["a", "b"], "p", draws, 12) == (1.0, 1.0, 1.0)


def test_draw_targets_by_hand():
    """One scenario, 10 seeds, one draw of all of them. The policy is 0.5 x both constants on nine
    episodes and 1.0 x on the tenth: the suite target holds (ratio 32.5 / 55 = 0.591 <= 0.85, p = 2 / 2^9 = 0.0039 < 0.01).
    Its fault-window maxima are 0.5 x on all but one episode, where they are 10 x: the ratio of means
    is (0.5 x 45 + 10 x 10) / 55 = 2.23, beyond 1.05, so the per-scenario target fails; with a NaN-free
    reference without a fault window (NaN maxima) only the RMSE counts and it holds."""
    ref = np.arange(1.0, 11.0)
    rmse = ref * np.r_[np.full(9, 0.5), 1.0]
    fw = ref * np.r_[np.full(9, 0.5), 10.0]
    res = [{"label": lab, "scenario": "s", "rmse": list(ref), "fw_max": list(ref)} for lab in ("constant", "re-tuned constant")]
    res.append({"label": "p", "scenario": "s", "rmse": list(rmse), "fw_max": list(fw)})
    assert draw_targets(res, ["s"], "p", [np.arange(10)], 10) == (1.0, 0.0, 0.0)
    no_fault = [r | {"fw_max": [np.nan] * 10} for r in res]
    assert draw_targets(no_fault, ["s"], "p", [np.arange(10)], 10) == (1.0, 1.0, 1.0)
