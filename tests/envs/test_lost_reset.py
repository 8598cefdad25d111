"""Re-initialising lost filters (raukf_gym.envs.lost_reset, EnvConfig.lost_reset)."""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np
import pytest

from raukf_gym.envs.config import EnvConfig, LostResetConfig, env_config_from
from raukf_gym.envs.layout import NIS_HEALTHY
from raukf_gym.envs.lost_reset import DEG_H, LostReset
from raukf_gym.filter import kernel as K
from raukf_gym.filter.batch import BatchFilter
from raukf_gym.validation import ConfigError

REPO = os.path.join(os.path.dirname(__file__), "..", "..")
INTERVAL = 100  # samples of 1 s per decision interval
N_SAMPLES = 20000


def _supervisor(n: int = 2, **overrides) -> tuple[LostReset, BatchFilter]:
    cfg = dataclasses.replace(EnvConfig(), lost_reset=LostResetConfig(enabled=True, **overrides))
    bf = BatchFilter(n, cfg.filter, 1.0)
    sup = LostReset(cfg, bf, n, N_SAMPLES)
    b_ref = np.tile([30000.0, 0.0, 0.0], (N_SAMPLES + 1, 1))
    for j in range(n):
        sup.install([j], j, b_ref.copy(), b_ref)  # a healthy magnitude: |y| = |B_ref|
    return sup, bf


def _interval(sup: LostReset, bf: BatchFilter, nis: np.ndarray) -> np.ndarray:
    """One decision interval whose every update had NIS ``nis`` (per row); returns the rows reset."""
    before = bf.step.copy()
    bf.step += INTERVAL
    stats = np.zeros((bf.n, K.N_STATS))
    stats[:, K.ST_STEPS] = INTERVAL
    stats[:, K.ST_UPDATES] = INTERVAL
    stats[:, K.ST_NIS_SUM] = INTERVAL * np.asarray(nis, float)
    return sup.after_interval(stats, before)


def test_the_trigger_fires_when_worked_out_by_hand_and_the_cooldown_holds_the_next():
    # NIS 100 x healthy: the slow mean after k intervals is 2 (1 - exp(-0.1 k)) (1000-s time
    # constant, 100-s intervals), first >= log10(30) at k = 14; 300 s above it -> the reset after
    # interval 16; the next one 3000 s later (interval 46), the trigger having held throughout
    a = 1.0 - math.exp(-0.1)
    slow = [2.0 * (1.0 - (1.0 - a) ** k) for k in range(1, 60)]
    first_high = next(k for k, s in enumerate(slow, 1) if s >= math.log10(30.0))
    assert first_high == 14
    sup, bf = _supervisor()
    bf.beta[:] = 1e-5
    q_hat = bf.q_hat.copy()
    fired = []
    for k in range(1, 60):
        bf.P[:] *= 0.5  # a filter that grows ever more confident
        ids = _interval(sup, bf, [100.0 * NIS_HEALTHY, 1.0 * NIS_HEALTHY])
        if ids.size:
            fired.append((k, ids.tolist()))
            np.testing.assert_array_equal(bf.P[0], sup.P_reset)
    assert fired == [(16, [0]), (46, [0])]
    assert sup.count.tolist() == [2, 0]
    # the reset P: P0 with the gyro-bias block at 30 deg/h; the estimates are kept
    P0 = EnvConfig().filter.initial_P()
    assert np.allclose(np.diag(sup.P_reset)[3:6], (30.0 * DEG_H) ** 2)
    np.testing.assert_array_equal(np.diag(sup.P_reset)[[0, 1, 2, 6, 7, 8]], np.diag(P0)[[0, 1, 2, 6, 7, 8]])
    np.testing.assert_array_equal(bf.q_hat, q_hat)
    assert np.all(bf.beta == 1e-5)
    assert np.isclose(sup.nis_slow[0], slow[58]) and np.isclose(sup.nis_slow[1], 0.0)


def test_a_faulty_field_magnitude_blocks_the_reset_until_the_filter_was_below_the_trigger():
    sup, bf = _supervisor(n=1)
    b_ref = np.tile([30000.0, 0.0, 0.0], (N_SAMPLES + 1, 1))
    y = b_ref.copy()
    y[1401:1501, 0] += 9000.0  # a magnetometer fault on interval 15 (|y| - |B_ref| = 9000 nT), the trigger on since 14
    sup.install([0], 0, y, b_ref)
    fired = []
    for k in range(1, 45):  # lost throughout: the latch, set by the fault, never clears
        if _interval(sup, bf, [100.0 * NIS_HEALTHY]).size:
            fired.append(k)
    assert fired == []
    for _ in range(45, 60):  # healthy: below the trigger, the latch clears
        _interval(sup, bf, [NIS_HEALTHY])
    assert not sup.faulty[0] and sup.nis_slow[0] < math.log10(30.0)
    for k in range(60, 120):
        if _interval(sup, bf, [100.0 * NIS_HEALTHY]).size:
            fired.append(k)
    assert fired and all(k < 120 for k in fired)


def test_a_missing_sample_counts_as_a_faulty_field():
    sup, bf = _supervisor(n=1, nis_ratio=1.0, for_s=0.0, cooldown_s=0.0)
    b_ref = np.tile([30000.0, 0.0, 0.0], (N_SAMPLES + 1, 1))
    y = b_ref.copy()
    y[150] = np.nan  # in the second interval (samples 101-200)
    sup.install([0], 0, y, b_ref)
    assert _interval(sup, bf, [10.0 * NIS_HEALTHY]).tolist() == [0]
    assert _interval(sup, bf, [10.0 * NIS_HEALTHY]).tolist() == []


def test_lost_reset_config_is_off_by_default_and_checks_its_ranges():
    assert not EnvConfig().lost_reset.enabled
    assert env_config_from(os.path.join(REPO, "configs", "scenarios", "train.yaml")).lost_reset == LostResetConfig()
    with pytest.raises(ConfigError, match="nis_ratio"):
        env_config_from({"lost_reset": {"enabled": True, "nis_ratio": 0.5}})
    with pytest.raises(ConfigError, match="gyro_bias_sigma"):
        env_config_from({"lost_reset": {"gyro_bias_sigma_deg_h": 0.0}})


def test_train_lost_reset_yaml_differs_from_train_yaml_only_in_the_reset():
    cfg = env_config_from(os.path.join(REPO, "configs", "scenarios", "train_lost_reset.yaml"))
    assert cfg.lost_reset == LostResetConfig(enabled=True)
    assert dataclasses.replace(cfg, lost_reset=LostResetConfig()) == EnvConfig()


def _r_mismatch_episode(lost_reset: LostResetConfig, seed: int = 9329):
    """The best constant on the development episode of r_mismatch whose acquisition it loses
    (benchmarks/lost_reset.py's seed 9000 + 100 x 3 + 29)."""
    from raukf_gym.evaluation import load_suite, run_episodes, run_metrics, scenario_env_config
    from raukf_gym.policies import ConstantPolicy

    suite = load_suite(os.path.join(REPO, "configs", "scenarios", "validation.yaml"))
    sc = next(s for s in suite.scenarios if s.name == "r_mismatch")
    cfg = scenario_env_config(suite, sc, dataclasses.replace(EnvConfig(), lost_reset=lost_reset))
    values = json.load(open(os.path.join(REPO, "results", "tuning", "best_constant.json")))["values"]
    core, recs = run_episodes(cfg, ConstantPolicy(env_cfg=cfg, **values), [seed])
    return cfg, values, core, recs, run_metrics(sc, core, recs)[0]


def test_a_reset_ends_a_lost_acquisition_and_a_trigger_that_never_fires_changes_nothing():
    _, _, core_off, rec_off, off = _r_mismatch_episode(LostResetConfig())
    _, _, core_never, rec_never, never = _r_mismatch_episode(LostResetConfig(enabled=True, nis_ratio=1e6))
    cfg, values, core_on, rec_on, on = _r_mismatch_episode(LostResetConfig(enabled=True))
    assert core_off.lost_reset is None and off["lost_resets"] == 0
    np.testing.assert_array_equal(rec_never[0], rec_off[0])  # bit for bit
    assert never["lost_resets"] == 0
    assert on["lost_resets"] == 2 == core_on.info_dict(0)["lost_resets"]
    assert off["attitude_rmse_deg"] > 20.0 and on["attitude_rmse_deg"] < 0.2 * off["attitude_rmse_deg"]
    # the tuner's episodes run the same supervisor between the same intervals
    from agents.tune import EpisodeSet

    tune_cfg = dataclasses.replace(cfg, record=False)
    rmse = EpisodeSet(tune_cfg, [9329]).rmse(values)[0]
    assert rmse == pytest.approx(on["attitude_rmse_deg"], rel=5e-3)


def test_no_reset_before_after_s_nor_within_field_lookback_s_of_a_faulty_field():
    # the trigger alone would fire after interval 16 (test above)
    sup, bf = _supervisor(n=1, after_s=2500.0)
    fired = [k for k in range(1, 40) if _interval(sup, bf, [100.0 * NIS_HEALTHY]).size]
    assert fired == [25]  # the first interval ending at or after 2500 s
    sup, bf = _supervisor(n=1, field_lookback_s=1000.0)
    b_ref = np.tile([30000.0, 0.0, 0.0], (N_SAMPLES + 1, 1))
    y = b_ref.copy()
    y[1101:1201, 0] += 9000.0  # faulty on interval 12, before the trigger (14): the latch does not hold it
    sup.install([0], 0, y, b_ref)
    fired = [k for k in range(1, 40) if _interval(sup, bf, [100.0 * NIS_HEALTHY]).size]
    assert fired == [22]  # 1000 s of healthy field after interval 12
