"""benchmarks/episode_choice.py's switched and choice policies, and the paired-test table of
benchmarks/flatline.py that the development scripts print, on hand-made inputs."""

from __future__ import annotations

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from benchmarks.episode_choice import FEATURE_DECISIONS, FEATURES, MEAN_ENTRIES, EpisodeChoicePolicy, SwitchedPolicy, features  # noqa: E402
from benchmarks.flatline import paired_episode_rows  # noqa: E402
from raukf_gym.envs.layout import N_OBS, OBS_INDEX  # noqa: E402


class _Fixed:
    """A policy whose action is ``value`` in every slot (SB3's ``predict``)."""

    def __init__(self, value: float):
        self.value = value

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full((np.atleast_2d(obs).shape[0], 1), self.value), state


def _run(policy, n_slots: int, n_decisions: int, obs_fn) -> np.ndarray:
    """The actions of ``n_decisions`` decisions from a reset, as ``run_episodes`` calls the policy."""
    state, actions = None, []
    start = np.ones(n_slots, bool)
    for k in range(n_decisions):
        a, state = policy.predict(obs_fn(k), state=state, episode_start=start)
        start[:] = False
        actions.append(np.asarray(a)[:, 0])
    return np.array(actions)


def test_switched_policy_takes_the_second_from_the_switch_and_starts_again_at_a_reset():
    """Switch at 300 s of 100-s decisions: decisions 0-2 are the first's, 3 on the second's; the
    observations of decisions 0-3 are kept; a new episode starts the count again."""
    p = SwitchedPolicy(_Fixed(1.0), _Fixed(2.0), 300.0, 100.0)
    a = _run(p, 2, 5, lambda k: np.full((2, N_OBS), float(k)))
    assert a.tolist() == [[1.0, 1.0]] * 3 + [[2.0, 2.0]] * 2
    assert [o[0, 0] for o in p.hold_obs] == [0.0, 1.0, 2.0, 3.0]
    assert _run(p, 2, 2, lambda k: np.zeros((2, N_OBS))).tolist() == [[1.0, 1.0]] * 2 and len(p.hold_obs) == 2


def test_features_read_the_observations_up_to_the_switch_by_hand():
    """Per slot, the mean of each entry over the last FEATURE_DECISIONS observations, then
    |mag_residual_mean|'s mean, the last nis_mean_slow and anomaly_time, and the summed detections."""
    n_dec = FEATURE_DECISIONS + 5
    obs = np.zeros((n_dec, 2, N_OBS))
    obs[:, 1, OBS_INDEX["nis_mean"]] = np.arange(n_dec)  # slot 1: 0..24, its last 20: 5..24, mean 14.5
    obs[:, 0, OBS_INDEX["mag_residual_mean"]] = np.where(np.arange(n_dec) % 2, -2.0, 2.0)
    obs[-1, :, OBS_INDEX["nis_mean_slow"]] = [0.3, 0.7]
    obs[3, 0, OBS_INDEX["pf_detections"]] = 2.0
    x = features(obs)
    assert x.shape == (2, len(FEATURES)) and len(FEATURES) == len(MEAN_ENTRIES) + 4
    assert x[1, MEAN_ENTRIES.index("nis_mean")] == 14.5 and x[0, MEAN_ENTRIES.index("nis_mean")] == 0.0
    assert x[0, len(MEAN_ENTRIES)] == 2.0  # |mag_residual_mean|
    assert x[:, len(MEAN_ENTRIES) + 1].tolist() == [0.3, 0.7] and x[:, -1].tolist() == [2.0, 0.0]


class _Chooser:
    """A chooser whose probability is one feature's value (the first observation entry's mean)."""

    def __init__(self, scale: float):
        self.scale = scale

    def probability(self, x):
        return self.scale * x[:, 0]


def test_the_choice_takes_the_most_probable_setting_above_the_threshold_else_the_retuned_constant():
    """Slot 0's nis_mean is 0.9, slot 1's 0.6, slot 2's 0.2: chooser a rates them 0.9, 0.6, 0.2,
    chooser b half that. Threshold 0.5: slots 0 and 1 take a (action 3), slot 2 the re-tuned constant (1).
    A second episode with other observations picks again."""
    settings = {"a": _Fixed(3.0), "b": _Fixed(4.0)}
    p = EpisodeChoicePolicy(_Fixed(1.0), settings, {"a": _Chooser(1.0), "b": _Chooser(0.5)}, 0.5, 100.0)
    level = np.array([0.9, 0.6, 0.2])

    def obs(k):
        o = np.zeros((3, N_OBS))
        o[:, OBS_INDEX["nis_mean"]] = level
        return o

    a = _run(p, 3, p.switch_decision + 3, obs)
    assert p.picks == ["a", "a", "re-tuned constant"]
    assert a[: p.switch_decision].tolist() == [[1.0] * 3] * p.switch_decision
    assert a[p.switch_decision :].tolist() == [[3.0, 3.0, 1.0]] * 3
    level[:] = [0.2, 0.2, 0.9]  # the next episode chooses again, from its own observations
    _run(p, 3, p.switch_decision + 1, obs)
    assert p.picks == ["re-tuned constant", "re-tuned constant", "a"]


def test_paired_episode_rows_by_hand():
    """Two scenarios of 10 seeds, so every draw of 10 seeds per scenario is the whole set. Against
    the shipped constant (1 deg everywhere) the policy is 0.5 deg on all 20: every draw meets the
    target. Against the re-tuned constant (0.49 deg on 19 episodes, 100 deg on one) the policy is
    the higher on 19 (ranks 1-19: 190) and the lower on one (rank 20): p < 0.01 and the mean
    ratio 0.09, but the signed ranks point against it, so no draw meets the target."""
    tiny = np.arange(10) * 1e-6  # distinct differences: no tied ranks
    retuned = {"s1": np.full(10, 0.49) + tiny, "s2": np.r_[np.full(9, 0.49), 100.0] + tiny}
    res = [{"label": "constant", "scenario": sc, "rmse": np.ones(10).tolist()} for sc in ("s1", "s2")]
    res += [{"label": "re-tuned constant", "scenario": sc, "rmse": v.tolist()} for sc, v in retuned.items()]
    res += [{"label": "policy", "scenario": sc, "rmse": (0.5 + 2 * tiny + (sc == "s2") * 1e-5).tolist()} for sc in ("s1", "s2")]
    (row,) = paired_episode_rows(res, ["s1", "s2"], ["policy"], 5)[2:]
    against_shipped, against_retuned = (c.strip() for c in row.strip("|").split("|")[1:])
    assert against_shipped.endswith(", 20 / 0, 0.500; 1.00")
    p = float(against_retuned.split(",")[0])
    assert p < 0.01 and against_retuned.endswith(", 1 / 19, 1.020; 0.00")
