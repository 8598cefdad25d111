"""Reference policies: SB3 predict signature, mappings, variants."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from tiny import N_ACT, N_OBS

import raukf_gym  # noqa: F401
from raukf_gym.envs.config import ActionParam, EnvConfig
from raukf_gym.envs.post import N_ACTION_ROWS, map_actions
from raukf_gym.policies import ConstantPolicy, make_policy
from raukf_gym.validation import ConfigError

SHORT = dict(episode_duration_s=300.0, decision_interval_s=50.0, startup_hold_s=0.0)


@pytest.mark.parametrize("name", ["paper", "ukf", "q_only", "r_only", "oracle", "random"])
def test_predict_signature_single_and_batch(name):
    p = make_policy(name)
    a, state = p.predict(np.zeros(N_OBS, np.float32), state=None, episode_start=None, deterministic=True)
    assert a.shape == (N_ACT,) and state is None and a.dtype == np.float32
    a, _ = p.predict(np.zeros((5, N_OBS), np.float32))
    assert a.shape == (5, N_ACT) and np.all(np.abs(a) <= 1)


def test_variants():
    assert [make_policy(n).variant for n in ("paper", "ukf", "q_only", "r_only", "oracle")] == ["raukf", "ukf", "aukf", "rukf", "oracle"]


def test_constant_policy_sets_exactly_its_values_in_the_env():
    cfg = EnvConfig(**SHORT)
    p = ConstantPolicy(gamma=0.003, chi2_threshold=25.0, env_cfg=cfg)
    env = gym.make("raukf_gym/RAUKF-v2", **SHORT)
    obs, _ = env.reset(seed=0)
    a, _ = p.predict(obs)
    _, _, _, _, info = env.step(a)
    assert info["gamma"] == pytest.approx(0.003, rel=1e-6)
    assert info["chi2_threshold"] == pytest.approx(25.0, rel=1e-6)
    with pytest.raises(ValueError, match="gamma"):
        ConstantPolicy(gamma=2.0, chi2_threshold=10.0)


def test_paper_policy_is_action_zero_and_maps_exactly():
    cfg = EnvConfig()
    centers = cfg.centers()
    for name in ("gamma", "chi2_threshold"):
        p = getattr(cfg.action, name)
        assert p.to_value(0.0, centers[name]) == centers[name]
        assert p.to_action(centers[name], centers[name]) == 0.0


def _map(a, row, p, center):
    """Run the compiled action map on action column ``a`` for parameter ``row`` described by ``p``."""
    from raukf_gym.filter import process_fault as PF

    n = a.size
    params = np.zeros((N_ACTION_ROWS, n))
    act = np.array(
        [
            [1e-4, 1.0, 1.0, 0.01, 0.0, 1.0],
            [1.0, 1000.0, 1.0, 11.34, 0.0, 1.0],
            [2.0, 60.0, 0.0, 15.0, 0.0, 1.0],
            [10.0, 1000.0, 1.0, 1.0, 1.0, 1.0],
            [5.0, 300.0, 1.0, 60.0, 0.0, 1.0],
            [100.0, 1e4, 1.0, 1000.0, 0.0, 1.0],
            [0.25, 1e4, 1.0, 1.0, 1.0, 0.0],
        ]
    )
    act[row] = [p.lo, p.hi, float(p.log), center, float(p.off_at_zero), float(p.hold)]
    g, t, mu, pfp, qmax = np.zeros(n), np.zeros(n), np.zeros(n, np.int64), np.zeros((n, PF.N_PF_PARAM)), np.zeros(n)
    out = (g, t, mu, pfp, qmax)
    assert map_actions(a[:, None].copy(), np.array([row]), act, params, np.zeros(n, np.int64), 0.0, np.zeros(N_ACTION_ROWS), out, (64.0, 1.0, 25.0)) == -1
    return params, pfp


@pytest.mark.parametrize("log", [True, False])
def test_compiled_action_map_equals_the_documented_one(log):
    p = ActionParam(True, 2.0, 60.0, log, 15.0)
    a = np.linspace(-1.5, 1.5, 31)
    params, _ = _map(a, 2, p, 15.0)
    expected = np.round(p.to_value(np.clip(a, -1, 1), 15.0))
    np.testing.assert_allclose(params[2], expected, rtol=1e-12)
    # the inverse
    v = p.to_value(np.clip(a, -1, 1), 15.0)
    np.testing.assert_allclose(p.to_action(v, 15.0), np.clip(a, -1, 1), atol=1e-12)


@pytest.mark.parametrize("log", [True, False])
def test_a_one_sided_range_never_leaves_its_side_of_the_center(log):
    """center == lo: actions <= 0 all give the center, > 0 the documented map up to hi; center ==
    hi the mirror image. The inverse (the observation's action-scale settings) stays finite: a
    value past the empty side (the paper value held at the start) is -1 or 1."""
    from raukf_gym.envs.post import _to_action

    a = np.linspace(-1.5, 1.5, 31)
    up = ActionParam(True, 4.0, 1000.0, log, 4.0)
    down = ActionParam(True, 100.0, 400.0, log, 400.0)
    for p, row in ((up, 1), (down, 5)):
        p.check("action.x")
        params, _ = _map(a, row, p, p.center)
        np.testing.assert_allclose(params[row], p.to_value(np.clip(a, -1, 1), p.center), rtol=1e-12)
    np.testing.assert_array_equal(up.to_value(a[a <= 0], 4.0), 4.0)
    np.testing.assert_array_equal(down.to_value(a[a >= 0], 400.0), 400.0)
    assert up.to_value(1.0, 4.0) == pytest.approx(1000.0) and down.to_value(-1.0, 400.0) == pytest.approx(100.0)
    # inverse, on the open side and past the empty one
    np.testing.assert_allclose(up.to_action(np.array([4.0, 1000.0, 2.0]), 4.0), [0.0, 1.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(down.to_action(np.array([400.0, 100.0, 1000.0]), 400.0), [0.0, -1.0, 1.0], atol=1e-12)
    for p, vs in ((up, (4.0, 1000.0, 2.0)), (down, (400.0, 100.0, 1000.0))):
        got = [_to_action(v, p.lo, p.hi, log, p.center) for v in vs]
        np.testing.assert_allclose(got, p.to_action(np.array(vs), p.center), atol=1e-12)
    with pytest.raises(ConfigError, match="center = 3.0 is out of range: allowed lo = 4.0 <= center <= hi = 1000.0"):
        ActionParam(True, 4.0, 1000.0, log, 3.0).check("action.x")


def test_the_process_fault_threshold_is_off_at_action_zero():
    """a <= 0: the response off (the paper filter); a > 0: on, threshold hi .. lo on a log scale."""
    from raukf_gym.filter import process_fault as PF

    p = ActionParam(True, 10.0, 1000.0, True, None, True)
    a = np.array([-1.0, -0.3, 0.0, 1e-9, 0.5, 1.0, 2.0])
    params, pfp = _map(a, 3, p, 1.0)
    np.testing.assert_array_equal(pfp[:, PF.PP_ON], [0, 0, 0, 1, 1, 1, 1])
    np.testing.assert_array_equal(pfp[:3, PF.PP_THRESHOLD], 25.0)  # off: the detector still runs, at the config threshold
    np.testing.assert_allclose(params[3, 3:], [1000.0, 100.0, 10.0, 10.0], rtol=1e-7)
    np.testing.assert_allclose(p.to_value(a, 1.0)[3:], [1000.0, 100.0, 10.0, 10.0], rtol=1e-7)
    assert np.all(np.isinf(p.to_value(a[:3], 1.0)))
    np.testing.assert_allclose(p.to_action(np.array([np.inf, 1000.0, 100.0, 10.0]), 1.0), [0.0, 0.0, 0.5, 1.0], atol=1e-12)


def test_the_q_ceiling_is_none_at_action_zero_and_not_held():
    """a <= 0: no ceiling (inf, the paper filter); a > 0: 1e4 .. 0.25 x Q0 on a log scale, written to
    the filter's q_max_ratio; the start-up hold keeps the held rows at the paper values but not it."""
    from raukf_gym.envs.config import ActionConfig
    from raukf_gym.envs.post import A_GAMMA, A_Q_MAX

    p = ActionConfig().q_max_ratio
    assert p.off_at_zero and not p.hold and (p.lo, p.hi) == (0.25, 1e4)
    a = np.array([-1.0, 0.0, 1e-9, 0.5, 1.0, 2.0])
    params, _ = _map(a, A_Q_MAX, p, 1.0)
    assert np.all(np.isinf(params[A_Q_MAX, :2]))
    np.testing.assert_allclose(params[A_Q_MAX, 2:], [1e4, 50.0, 0.25, 0.25], rtol=1e-7)
    np.testing.assert_allclose(p.to_action(np.array([np.inf, 1e4, 50.0, 0.25]), 1.0), [0.0, 0.0, 0.5, 1.0], atol=1e-12)
    # held slots (step 0 < hold 100 samples): gamma goes back to the paper value, the ceiling does not
    n = 3
    act = np.array([[1e-4, 1.0, 1.0, 0.01, 0.0, 1.0]] * 6 + [[p.lo, p.hi, 1.0, 1.0, 1.0, 0.0]])
    params = np.zeros((N_ACTION_ROWS, n))
    paper = np.full(N_ACTION_ROWS, 0.01)
    paper[A_Q_MAX] = np.inf
    out = (np.zeros(n), np.zeros(n), np.zeros(n, np.int64), np.zeros((n, 4)), np.zeros(n))
    acts = np.array([[1.0, 1.0]] * n)
    assert map_actions(acts, np.array([A_GAMMA, A_Q_MAX]), act, params, np.zeros(n, np.int64), 100.0, paper, out, (64.0, 1.0, 25.0)) == -1
    np.testing.assert_array_equal(out[0], 0.01)  # gamma held
    np.testing.assert_allclose(out[4], 0.25)  # the ceiling in force


def test_unknown_policy():
    with pytest.raises(ValueError, match="unknown policy"):
        make_policy("greedy")
