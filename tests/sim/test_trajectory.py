"""Truth trajectories: reproducibility, paired noise, sensor statistics, initial error, npz files."""

from __future__ import annotations

import dataclasses
import os
import re

import numpy as np
import pytest
from conftest import short_scenario
from scipy.spatial.transform import Rotation

from raukf_gym.quaternion import error_rotation_vector, quat_mult_conj
from raukf_gym.sim.attitude import integrate_attitude
from raukf_gym.sim.faults import DEG_H_TO_RAD_S, FAULT_CODES, FaultConfig
from raukf_gym.sim.scenario import ScenarioConfig
from raukf_gym.sim.trajectory import (
    TRAJECTORY_ARRAYS,
    Trajectory,
    generate_batch,
    generate_trajectory,
    rotate_batch,
)

PAPER_FAULT = FaultConfig(kind="mag_bias_step", axis="x", t_start_s=1000.0, duration_s=200.0, size=20000.0)


def fields(tr: Trajectory):
    return [f.name for f in dataclasses.fields(tr)]


def A_of(q):
    # A(q) is scipy's matrix transposed (test_quaternion.py); works row-wise for q: (N, 4)
    return np.swapaxes(Rotation.from_quat(q).as_matrix(), -1, -2)


from raukf_gym.sim.trajectory import rk4_substeps  # noqa: E402


def mean_rates(sc: ScenarioConfig, tr: Trajectory) -> np.ndarray:
    """Re-run the truth integrator to get the interval mean rates (not stored in the trajectory)."""
    o = sc.orbit
    orbit_p = np.array(
        [o.radius_km, o.mean_motion_rad_s, np.radians(o.inclination_deg), np.radians(o.raan_deg), np.radians(o.arg_latitude_deg)]
    )
    n = sc.n_steps
    q = np.empty((n + 1, 4))
    w = np.empty((n + 1, 3))
    wm = np.empty((n, 3))
    integrate_attitude(
        tr.q_BI_true[0, 0].copy(), np.array(sc.spacecraft.initial_rate_rad_s, float), np.array(sc.spacecraft.inertia_kg_m2, float),
        sc.dt_s, n, rk4_substeps(sc, np.array(sc.spacecraft.initial_rate_rad_s, float)), orbit_p,
        sc.spacecraft.gravity_gradient, q, w, wm,
    )
    np.testing.assert_array_equal(q, tr.q_BI_true[0])  # same truth
    return wm


# ---------------------------------------------------------------------------------------------
# reproducibility and pairing
# ---------------------------------------------------------------------------------------------


def test_bit_for_bit_reproducible():
    sc = short_scenario(2000.0, [PAPER_FAULT, FaultConfig(kind="mag_noise", axis="all", t_start_s=1500.0, duration_s=100.0, size=500.0)])
    a = generate_trajectory(sc, 7)
    b = generate_trajectory(sc, 7)
    for name in fields(a):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), name  # bit for bit (NaN-safe)


def test_different_seeds_differ():
    sc = short_scenario(2000.0)
    a = generate_trajectory(sc, 7)
    b = generate_trajectory(sc, 8)
    for name in ("gyro_rad_s", "mag_nT", "gyro_bias_true_rad_s"):
        x, y = getattr(a, name)[0], getattr(b, name)[0]
        assert np.all(x[-1] != y[-1]), name
        assert np.mean(x == y) < 0.01, name
    # the truth with an LVLH start and the field do not depend on the seed
    np.testing.assert_array_equal(a.q_BI_true, b.q_BI_true)
    np.testing.assert_array_equal(a.b_ref_I_nT, b.b_ref_I_nT)
    assert a.seed[0] == 7 and b.seed[0] == 8


def test_random_initial_attitude_depends_on_seed_only():
    sc = dataclasses.replace(short_scenario(200.0), spacecraft=dataclasses.replace(ScenarioConfig().spacecraft, initial_attitude="random"))
    a, b, c = (generate_trajectory(sc, s) for s in (1, 1, 2))
    np.testing.assert_array_equal(a.q_BI_true, b.q_BI_true)
    assert not np.allclose(a.q_BI_true[0, 0], c.q_BI_true[0, 0])
    assert abs(np.linalg.norm(a.q_BI_true[0, 0]) - 1.0) < 1e-15 and a.q_BI_true[0, 0, 3] >= 0.0


def test_generate_batch_stacks_single_runs():
    sc = short_scenario(300.0)
    batch = generate_batch(sc, [3, 4])
    assert batch.n_traj == 2 and batch.n_steps == 300
    for i, s in enumerate((3, 4)):
        single = generate_trajectory(sc, s)
        for name in fields(batch):
            np.testing.assert_array_equal(getattr(batch, name)[i], getattr(single, name)[0])
    with pytest.raises(ValueError):
        generate_batch([sc], [1, 2])


def test_fault_scenario_is_paired_with_healthy_one():
    healthy = short_scenario(2000.0)
    faulty = short_scenario(2000.0, [PAPER_FAULT])
    a = generate_trajectory(healthy, 5)
    b = generate_trajectory(faulty, 5)
    t = a.t_s[0]
    inside = (t >= 1000.0) & (t < 1200.0)
    assert inside.sum() == 200
    ma, mb = a.mag_nT[0], b.mag_nT[0]
    np.testing.assert_array_equal(mb[~inside], ma[~inside])
    np.testing.assert_array_equal(mb[inside, 1:], ma[inside, 1:])
    d = mb[inside, 0] - ma[inside, 0]
    np.testing.assert_allclose(d, 20000.0, rtol=0, atol=1e-8)  # exact up to the rounding of the addition
    # every other array is identical, including the gyro and the noise-free truth
    for name in ("gyro_rad_s", "gyro_bias_true_rad_s", "q_BI_true", "omega_BI_B_rad_s", "b_ref_I_nT", "q_BI_est0"):
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name), err_msg=name)
    # the fault marks
    np.testing.assert_array_equal(b.fault_code[0], np.where(inside, FAULT_CODES["mag_bias_step"], 0))
    np.testing.assert_array_equal(b.fault_mask[0], inside)
    assert not a.fault_mask.any() and not a.fault_code.any()


def test_random_fault_does_not_change_sensor_noise():
    healthy = short_scenario(2000.0)
    noisy = short_scenario(2000.0, [FaultConfig(kind="mag_noise", axis="y", t_start_s=500.0, duration_s=300.0, size=1000.0)])
    a = generate_trajectory(healthy, 9)
    b = generate_trajectory(noisy, 9)
    t = a.t_s[0]
    inside = (t >= 500.0) & (t < 800.0)
    np.testing.assert_array_equal(b.mag_nT[0][~inside], a.mag_nT[0][~inside])
    np.testing.assert_array_equal(b.mag_nT[0][inside][:, [0, 2]], a.mag_nT[0][inside][:, [0, 2]])
    np.testing.assert_array_equal(b.gyro_rad_s, a.gyro_rad_s)


# ---------------------------------------------------------------------------------------------
# sensor statistics
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "dt, duration, sigma_v, sigma_u",
    [
        (1.0, 5000.0, ScenarioConfig().gyro.sigma_v_rad_s05, ScenarioConfig().gyro.sigma_u_rad_s15),  # defaults
        (1.0, 5000.0, 1e-6, np.sqrt(12.0) * 1e-6),  # the sigma_u^2 dt / 12 term is half the variance
        (10.0, 50000.0, 1e-6, 1e-6),  # dt != 1: sigma_v^2/dt = 1e-13, sigma_u^2 dt/12 = 8.3e-13
    ],
)
def test_gyro_noise_statistics(dt, duration, sigma_v, sigma_u):
    sc = dataclasses.replace(
        short_scenario(duration),
        dt_s=dt,
        gyro=dataclasses.replace(ScenarioConfig().gyro, sigma_v_rad_s05=sigma_v, sigma_u_rad_s15=sigma_u),
    )
    tr = generate_trajectory(sc, 31)
    beta = tr.gyro_bias_true_rad_s[0]
    wm = mean_rates(sc, tr)
    res = tr.gyro_rad_s[0] - wm - 0.5 * (beta[:-1] + beta[1:])
    expected = np.sqrt(sigma_v**2 / dt + sigma_u**2 * dt / 12.0)
    n = res.size
    assert abs(np.std(res) / expected - 1.0) < 0.04  # std error ~ 1/sqrt(2 n) = 0.6 %
    for k in range(3):
        assert abs(np.std(res[:, k]) / expected - 1.0) < 0.06
    assert abs(np.mean(res)) < 5.0 * expected / np.sqrt(n)
    # white: lag-1 autocorrelation ~ 0
    rho = np.sum(res[1:] * res[:-1]) / np.sum(res * res)
    assert abs(rho) < 5.0 / np.sqrt(n)
    # bias random walk: increments of std sigma_u sqrt(dt), starting at the configured bias
    np.testing.assert_allclose(beta[0], np.array(sc.gyro.initial_bias_deg_h) * DEG_H_TO_RAD_S, rtol=1e-15)
    inc = np.diff(beta, axis=0)
    assert abs(np.std(inc) / (sigma_u * np.sqrt(dt)) - 1.0) < 0.04
    assert abs(np.mean(inc)) < 5.0 * sigma_u * np.sqrt(dt) / np.sqrt(inc.size)
    # the increments are independent of the reading noise
    c = np.corrcoef(inc.ravel(), res.ravel())[0, 1]
    assert abs(c) < 5.0 / np.sqrt(n)


def test_gyro_without_noise_is_mean_rate_plus_bias():
    sc = dataclasses.replace(
        short_scenario(1000.0), gyro=dataclasses.replace(ScenarioConfig().gyro, sigma_v_rad_s05=0.0, sigma_u_rad_s15=0.0)
    )
    tr = generate_trajectory(sc, 2)
    b0 = np.array(sc.gyro.initial_bias_deg_h) * DEG_H_TO_RAD_S
    np.testing.assert_array_equal(tr.gyro_bias_true_rad_s[0], np.tile(b0, (1001, 1)))
    np.testing.assert_allclose(tr.gyro_rad_s[0], mean_rates(sc, tr) + b0, rtol=0, atol=1e-18)


@pytest.mark.parametrize("sigma", [300.0, 50.0])
def test_magnetometer_noise_statistics(sigma):
    sc = dataclasses.replace(short_scenario(5000.0), magnetometer=dataclasses.replace(ScenarioConfig().magnetometer, sigma_nT=sigma))
    tr = generate_trajectory(sc, 17)
    bias = np.array(sc.magnetometer.bias_nT)
    np.testing.assert_array_equal(tr.mag_bias_true_nT[0], bias)
    # A(q_true) b_ref computed here with scipy, not with the module's rotate_batch
    q = tr.q_BI_true[0]
    b_ref = tr.b_ref_I_nT[0]
    pred = np.einsum("kij,kj->ki", A_of(q), b_ref)
    np.testing.assert_allclose(rotate_batch(q, b_ref), pred, rtol=0, atol=1e-8)
    res = tr.mag_nT[0] - pred - bias
    n = res.size
    assert abs(np.std(res) / sigma - 1.0) < 0.03
    for k in range(3):
        assert abs(np.std(res[:, k]) / sigma - 1.0) < 0.05
    assert np.max(np.abs(np.mean(res, axis=0))) < 5.0 * sigma / np.sqrt(res.shape[0])
    rho = np.sum(res[1:] * res[:-1]) / np.sum(res * res)
    assert abs(rho) < 5.0 / np.sqrt(n)
    # the reading is of the field magnitude scale: |B| in LEO
    assert 15000.0 < np.min(np.linalg.norm(b_ref, axis=1))


def test_filter_reference_field_with_model_mismatch():
    sc = short_scenario(500.0)
    same = generate_trajectory(sc, 1)
    np.testing.assert_array_equal(same.b_ref_filter_I_nT, same.b_ref_I_nT)
    mm = dataclasses.replace(sc, field=dataclasses.replace(sc.field, filter_model="dipole"))
    tr = generate_trajectory(mm, 1)
    np.testing.assert_array_equal(tr.b_ref_I_nT, same.b_ref_I_nT)
    np.testing.assert_array_equal(tr.mag_nT, same.mag_nT)  # the readings come from the truth model
    d = np.linalg.norm(tr.b_ref_filter_I_nT[0] - tr.b_ref_I_nT[0], axis=1)
    assert np.min(d) > 10.0 and np.max(d) < 30000.0


# ---------------------------------------------------------------------------------------------
# initial estimate
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("angles_deg", [(0.5, -0.3, 0.2), (-1.0, 2.0, -0.5)])
def test_initial_estimate_small_error_is_rotation_vector(angles_deg):
    r, p, y = angles_deg
    sc = dataclasses.replace(
        short_scenario(100.0),
        initial_error=dataclasses.replace(ScenarioConfig().initial_error, roll_deg=r, pitch_deg=p, yaw_deg=y),
    )
    tr = generate_trajectory(sc, 1)
    v = np.empty(3)
    angle = error_rotation_vector(tr.q_BI_est0[0], tr.q_BI_true[0, 0], v)
    e = np.radians(angles_deg)
    assert np.linalg.norm(v - e) < np.dot(e, e)  # second-order agreement
    assert abs(angle - np.linalg.norm(e)) < np.dot(e, e)


def test_initial_estimate_default_error_is_321_angles():
    sc = short_scenario(100.0)
    e = sc.initial_error
    assert (e.roll_deg, e.pitch_deg, e.yaw_deg) == (25.0, 30.0, 25.0)
    tr = generate_trajectory(sc, 4)
    q_est, q_true = tr.q_BI_est0[0], tr.q_BI_true[0, 0]
    assert abs(np.linalg.norm(q_est) - 1.0) < 1e-14
    dq = np.empty(4)
    quat_mult_conj(q_est, q_true, dq)
    # dq's attitude matrix is R_x(roll) R_y(pitch) R_z(yaw) (passive): scipy's intrinsic ZYX of the active form
    yaw, pitch, roll = np.degrees(Rotation.from_quat(dq).as_euler("ZYX"))
    np.testing.assert_allclose([roll, pitch, yaw], [25.0, 30.0, 25.0], rtol=0, atol=1e-10)
    # total error angle, from error_rotation_vector and from the trace of the error matrix
    v = np.empty(3)
    angle = error_rotation_vector(q_est, q_true, v)
    D = A_of(q_est) @ A_of(q_true).T
    assert abs(angle - np.arccos((np.trace(D) - 1.0) / 2.0)) < 1e-10
    assert abs(np.degrees(angle) - 42.2486) < 1e-3  # the 25/30/25 deg 3-2-1 rotation is a 42.25 deg rotation
    # the initial error does not depend on the seed
    tr2 = generate_trajectory(sc, 5)
    np.testing.assert_array_equal(tr2.q_BI_est0, tr.q_BI_est0)


# ---------------------------------------------------------------------------------------------
# npz files
# ---------------------------------------------------------------------------------------------


def _shape(doc: str, n: int) -> tuple[int, ...]:
    inner = doc.strip()[1:-1]
    dims = [d.strip() for d in inner.split(",") if d.strip()]
    out = []
    for d in dims:
        if d == "N+1":
            out.append(n + 1)
        elif d == "N":
            out.append(n)
        else:
            assert re.fullmatch(r"\d+", d), doc
            out.append(int(d))
    return tuple(out)


def test_save_npz_keys_and_shapes(tmp_path):
    sc = short_scenario(400.0, [FaultConfig(kind="mag_dropout", axis="z", t_start_s=100.0, duration_s=10.0)])
    batch = generate_batch(sc, [1, 2])
    path = tmp_path / "sub" / "traj.npz"
    batch.save_npz(str(path), i=1)
    assert set(TRAJECTORY_ARRAYS) == set(fields(batch))
    with np.load(path) as z:
        assert sorted(z.files) == sorted(TRAJECTORY_ARRAYS)
        for key, (shape_doc, _unit, _desc) in TRAJECTORY_ARRAYS.items():
            assert z[key].shape == _shape(shape_doc, 400), key
            np.testing.assert_array_equal(z[key], getattr(batch, key)[1], err_msg=key)  # NaN-equal
        assert int(z["seed"]) == 2
        assert np.isnan(z["mag_nT"][100:110, 2]).all()
    assert os.listdir(path.parent) == ["traj.npz"]  # no temporary file left


def test_save_npz_overwrites_atomically(tmp_path):
    tr = generate_trajectory(short_scenario(50.0), 1)
    path = tmp_path / "t.npz"
    path.write_bytes(b"old")
    tr.save_npz(str(path))
    with np.load(path) as z:
        assert int(z["seed"]) == 1
    assert os.listdir(tmp_path) == ["t.npz"]


def test_save_npz_failure_in_serialisation_leaves_nothing(tmp_path, monkeypatch):
    tr = generate_trajectory(short_scenario(50.0), 1)
    path = tmp_path / "t.npz"

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError, match="disk full"):
        tr.save_npz(str(path))
    assert not path.exists()
    assert os.listdir(tmp_path) == []


def test_save_npz_failure_while_writing_keeps_old_file_and_no_temp(tmp_path, monkeypatch):
    import raukf_gym.atomic as atomic

    tr = generate_trajectory(short_scenario(50.0), 1)
    path = tmp_path / "t.npz"
    path.write_bytes(b"old")

    def boom(src, dst):
        raise OSError("rename failed")

    monkeypatch.setattr(atomic.os, "replace", boom)
    with pytest.raises(OSError, match="rename failed"):
        tr.save_npz(str(path))
    assert path.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["t.npz"]


def test_save_npz_to_unusable_directory_raises_and_writes_nothing(tmp_path):
    tr = generate_trajectory(short_scenario(50.0), 1)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OSError):
        tr.save_npz(str(blocker / "t.npz"))  # the parent is a regular file
    assert os.listdir(tmp_path) == ["file"]
