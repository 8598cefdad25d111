"""The compiled batch kernel against the plain NumPy reference (tests/reference_usque.py)."""

from __future__ import annotations

import numpy as np
import pytest
from reference_usque import ReferenceRAUKF

from raukf_gym.filter import kernel as K
from raukf_gym.filter.batch import VARIANTS, BatchFilter

N_STEPS = 1000


def _scaled_err(P, P_ref):
    d = np.sqrt(np.abs(np.diag(P_ref)))
    return np.max(np.abs(P - P_ref) / np.outer(d, d))


def _run_pair(sc, traj, cfg, variant, n_steps=N_STEPS, row=0):
    bf = BatchFilter(1, cfg, sc.dt_s)
    bf.reset([0], traj.q_BI_est0[row : row + 1], variant, traj_idx=[row], scenario=sc)
    q_ad, r_ad = VARIANTS[variant]
    ref = ReferenceRAUKF(
        traj.q_BI_est0[row], cfg.initial_P(), bf.Q[0].copy(), cfg.R(), cfg.sigma_point_lambda, sc.dt_s,
        q_adapt=q_ad, r_adapt=r_ad, gamma=cfg.gamma, threshold=cfg.chi2_threshold, mu=cfg.mu,
        floors=tuple(cfg.q_floor.array()), ceilings=cfg.q_ceiling_ratio * np.diag(cfg.initial_q.matrix()),
    )
    worst = {"q": 0.0, "beta": 0.0, "bm": 0.0, "P": 0.0, "Q": 0.0, "nis": 0.0}
    flags = []
    for k in range(n_steps):
        out = bf.run(traj, 1, record=True)
        ref.step(traj.gyro_rad_s[row, k], traj.mag_nT[row, k + 1], traj.b_ref_filter_I_nT[row, k + 1])
        q = bf.q_hat[0] * np.sign(bf.q_hat[0] @ ref.q)
        worst["q"] = max(worst["q"], np.max(np.abs(q - ref.q)))
        worst["beta"] = max(worst["beta"], np.max(np.abs(bf.beta[0] - ref.beta)) / 1e-6)  # relative to 1e-6 rad/s
        worst["bm"] = max(worst["bm"], np.max(np.abs(bf.bm[0] - ref.bm)) / 1e3)  # relative to 1000 nT
        worst["P"] = max(worst["P"], _scaled_err(bf.P[0], ref.P))
        worst["Q"] = max(worst["Q"], np.max(np.abs(np.diag(bf.Q[0]) - np.diag(ref.Q)) / np.abs(np.diag(ref.Q))))
        if np.isfinite(ref.nis):
            worst["nis"] = max(worst["nis"], abs(out.rec[0, 0, K.REC_NIS] - ref.nis) / max(1.0, ref.nis))
        flags.append((bool(out.rec[0, 0, K.REC_FAULT]), ref.fault))
    return worst, flags, bf


@pytest.mark.parametrize("variant", ["ukf", "oracle"])
def test_kernel_matches_numpy_reference_without_adaptation(short_traj, filter_cfg, variant):
    sc, traj = short_traj
    worst, flags, _ = _run_pair(sc, traj, filter_cfg, variant)
    assert all(a == b for a, b in flags)
    for key, v in worst.items():
        assert v < 1e-9, f"{variant}: {key} differs by {v:.3g} over {N_STEPS} steps"


@pytest.mark.parametrize("variant", ["aukf", "raukf"])
def test_kernel_matches_numpy_reference_with_adaptation(fault_traj, filter_cfg, variant):
    # First 1000 steps: the start-up transient, where Q adaptation, the floors and (for the
    # RAUKF) R scaling are all active. Feedback through Q loosens the bound to 1e-7.
    sc, traj = fault_traj
    worst, flags, _ = _run_pair(sc, traj, filter_cfg, variant)
    assert all(a == b for a, b in flags)
    assert sum(a for a, _ in flags) > 0, "the transient should fire the fault test"
    for key, v in worst.items():
        assert v < 1e-7, f"{variant}: {key} differs by {v:.3g} over {N_STEPS} steps"


@pytest.mark.parametrize("ratio", [0.5, 1.0, 3.0])
def test_q_ceiling_matches_reference(fault_traj, filter_cfg, ratio):
    """The Q ceiling (q_max_ratio x Q0's diagonal) against the reference's min(., ceiling), through
    the transient where the uncapped adaptation grows Q."""
    import dataclasses

    sc, traj = fault_traj
    cfg = dataclasses.replace(filter_cfg, q_max_ratio=ratio)
    worst, flags, bf = _run_pair(sc, traj, cfg, "raukf")
    assert all(a == b for a, b in flags)
    for key, v in worst.items():
        assert v < 1e-7, f"ratio {ratio}: {key} differs by {v:.3g} over {N_STEPS} steps"
    assert bf.counters[0, K.CNT_Q_CEILING] > 0, "the ceiling should have been reached"
    assert np.all(np.diag(bf.Q[0]) <= ratio * np.diag(filter_cfg.initial_q.matrix()) * (1 + 1e-15))


def test_no_ceiling_is_the_paper_filter_bit_for_bit(fault_traj, filter_cfg):
    """q_max_ratio null (the paper), inf set at run time and a ceiling never reached give the
    same filter to the last bit."""
    sc, traj = fault_traj
    outs = []
    for ratio in (None, np.inf, 1e12):
        bf = BatchFilter(1, filter_cfg, sc.dt_s)
        bf.reset([0], traj.q_BI_est0[:1], "raukf", traj_idx=[0])
        if ratio is not None:
            bf.set_params(q_max_ratio=ratio)
        bf.run(traj, 3000)
        assert bf.counters[0, K.CNT_Q_CEILING] == 0
        outs.append((bf.q_hat.copy(), bf.P.copy(), bf.Q.copy()))
    for o in outs[1:]:
        for a, b in zip(outs[0], o):
            assert np.array_equal(a, b)


def test_r_scaling_matches_reference_through_the_fault(fault_traj, filter_cfg):
    """RAUKF from 4900 s through the 5000-5200 s fault: kernel state handed to the reference."""
    sc, traj = fault_traj
    bf = BatchFilter(1, filter_cfg, sc.dt_s)
    bf.reset([0], traj.q_BI_est0[:1], "raukf", traj_idx=[0])
    bf.run(traj, 4900)
    ref = ReferenceRAUKF(
        bf.q_hat[0], bf.P[0], bf.Q[0], filter_cfg.R(), filter_cfg.sigma_point_lambda, sc.dt_s,
        q_adapt=True, r_adapt=True, gamma=filter_cfg.gamma, threshold=filter_cfg.chi2_threshold, mu=filter_cfg.mu,
        floors=tuple(filter_cfg.q_floor.array()),
    )
    ref.beta, ref.bm = bf.beta[0].copy(), bf.bm[0].copy()
    mu_max = bf.innov_buf.shape[1]
    cnt = int(bf.innov_count[0])
    ref.innovations = [bf.innov_buf[0, (cnt - 1 - r) % mu_max].copy() for r in range(filter_cfg.mu)][::-1]
    scaled = 0
    for k in range(4900, 5400):
        out = bf.run(traj, 1, record=True)
        ref.step(traj.gyro_rad_s[0, k], traj.mag_nT[0, k + 1], traj.b_ref_filter_I_nT[0, k + 1])
        scaled += out.rec[0, 0, K.REC_RSCALE] > 1.0
        assert bool(out.rec[0, 0, K.REC_FAULT]) == ref.fault
        assert np.max(np.abs(bf.bm[0] - ref.bm)) < 1e-6  # nT
        assert _scaled_err(bf.P[0], ref.P) < 1e-7
    assert scaled >= 190  # the fault lasts 200 samples


def test_dropped_sample_skips_update(short_traj, filter_cfg):
    sc, traj = short_traj
    mag = traj.mag_nT.copy()
    mag[0, 50:60, 1] = np.nan
    import dataclasses

    t2 = dataclasses.replace(traj, mag_nT=mag)
    worst, flags, _ = _run_pair(sc, t2, filter_cfg, "ukf", n_steps=200)
    for key, v in worst.items():
        assert v < 1e-9, f"{key} differs by {v:.3g}"
