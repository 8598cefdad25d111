"""The kernel's UKF against USQUE built on filterpy's UnscentedKalmanFilter (independent code)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("filterpy")

from raukf_gym.filter.batch import BatchFilter  # noqa: E402
from raukf_gym.filter.filterpy_reference import FilterpyUSQUE  # noqa: E402


def test_kernel_ukf_equals_filterpy_usque(short_traj, filter_cfg):
    sc, traj = short_traj
    bf = BatchFilter(1, filter_cfg, sc.dt_s)
    bf.reset([0], traj.q_BI_est0[:1], "ukf", traj_idx=[0])
    fp = FilterpyUSQUE(traj.q_BI_est0[0], filter_cfg.initial_P(), bf.Q[0], filter_cfg.R(), filter_cfg.sigma_point_lambda, sc.dt_s)
    for k in range(400):
        bf.run(traj, 1)
        fp.step(traj.gyro_rad_s[0, k], traj.mag_nT[0, k + 1], traj.b_ref_filter_I_nT[0, k + 1])
        q = bf.q_hat[0] * np.sign(bf.q_hat[0] @ fp.q_hat)
        assert np.max(np.abs(q - fp.q_hat)) < 1e-9
        assert np.max(np.abs(bf.bm[0] - fp.bm)) < 1e-6  # nT
        d = np.sqrt(np.diag(fp.P))
        assert np.max(np.abs(bf.P[0] - fp.P) / np.outer(d, d)) < 1e-9
