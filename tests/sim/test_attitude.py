"""Rigid-body truth (raukf_gym.sim.attitude.integrate_attitude): norm drift, conservation laws,
an independent high-accuracy reference (scipy DOP853), the mean-rate output and the gravity-gradient
equilibrium."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from raukf_gym.quaternion import error_angles_batch
from raukf_gym.sim.attitude import integrate_attitude
from raukf_gym.sim.orbit import MU_EARTH_KM3_S2, OrbitParams, lvlh_quaternion, orbit_positions_eci_km
from raukf_gym.sim.scenario import ScenarioConfig
from raukf_gym.sim.trajectory import generate_trajectory

J_DEFAULT = np.array([0.055, 0.055, 0.017])
J_TRIAXIAL = np.array([0.030, 0.050, 0.017])


def orbit_vector(o: OrbitParams) -> np.ndarray:
    return np.array(
        [o.radius_km, o.mean_motion_rad_s, np.radians(o.inclination_deg), np.radians(o.raan_deg), np.radians(o.arg_latitude_deg)]
    )


def lvlh_q0(o: OrbitParams) -> np.ndarray:
    r = orbit_positions_eci_km(o, np.array([0.0, 1.0]))
    return lvlh_quaternion(r[0], r[1] - r[0])


def run(q0, w0, J, n, dt=1.0, substeps=1, gg=True, orbit=None):
    orbit = orbit or OrbitParams()
    q = np.empty((n + 1, 4))
    w = np.empty((n + 1, 3))
    wm = np.empty((n, 3))
    integrate_attitude(
        np.asarray(q0, float), np.asarray(w0, float), np.asarray(J, float), float(dt), int(n), int(substeps),
        orbit_vector(orbit), bool(gg), q, w, wm,
    )
    return q, w, wm


def A_of(q):
    rho, q4 = q[:3], q[3]
    sk = np.array([[0.0, -rho[2], rho[1]], [rho[2], 0.0, -rho[0]], [-rho[1], rho[0], 0.0]])
    return (q4 * q4 - rho @ rho) * np.eye(3) + 2.0 * np.outer(rho, rho) - 2.0 * q4 * sk


def reference(q0, w0, J, n, dt=1.0, gg=True, orbit=None):
    """The equations of the attitude.py docstring, written independently, integrated by DOP853.

    State [q (4), omega (3), integral of omega (3)]; returns samples at t = k dt.
    """
    orbit = orbit or OrbitParams()
    J = np.asarray(J, float)

    def rhs(t, y):
        q, w = y[:4], y[4:7]
        tau = -np.cross(w, J * w)
        if gg:
            r_I = orbit_positions_eci_km(orbit, np.array([t]))[0]
            rn = np.linalg.norm(r_I)
            n_B = A_of(q) @ r_I / rn
            tau = tau + 3.0 * MU_EARTH_KM3_S2 / rn**3 * np.cross(n_B, J * n_B)
        # q_dot = 1/2 [w; 0] (x) q with (x) as in quaternion.py
        qv, q4 = q[:3], q[3]
        qd = 0.5 * np.concatenate([q4 * w - np.cross(w, qv), [-(w @ qv)]])
        return np.concatenate([qd, tau / J, w])

    y0 = np.concatenate([q0, w0, np.zeros(3)])
    sol = solve_ivp(rhs, (0.0, n * dt), y0, method="DOP853", rtol=1e-12, atol=1e-14, t_eval=np.arange(n + 1) * dt)
    assert sol.success
    y = sol.y.T
    return y[:, :4], y[:, 4:7], np.diff(y[:, 7:], axis=0) / dt


Q_GENERIC = np.array([0.1, -0.3, 0.5, 0.8]) / np.linalg.norm([0.1, -0.3, 0.5, 0.8])


# ---------------------------------------------------------------------------------------------
# norm drift
# ---------------------------------------------------------------------------------------------


def test_norm_drift_default_scenario_40000s():
    sc = ScenarioConfig()
    assert sc.duration_s == 40000.0 and sc.dt_s == 1.0 and sc.spacecraft.substeps == 1
    q = generate_trajectory(sc, 1).q_BI_true[0]
    assert q.shape == (40001, 4)
    assert np.max(np.abs(np.linalg.norm(q, axis=1) - 1.0)) < 1e-9


@pytest.mark.parametrize(
    "w0, substeps",
    [((0.001, -0.0011, 0.002), 1), ((0.01, 0.01, 0.01), 1), ((0.02, 0.02, 0.02), 2)],
)
def test_norm_drift_tumbling_40000s(w0, substeps):
    q, _, _ = run(lvlh_q0(OrbitParams()), w0, J_DEFAULT, 40000, substeps=substeps)
    drift = np.abs(np.linalg.norm(q, axis=1) - 1.0)
    assert np.max(drift) < 1e-9


def test_trajectory_picks_enough_substeps_for_a_fast_tumble():
    """integrate_attitude at substeps = 1 drifts ~1e-8 for 0.02 rad/s per axis (RK4 without
    renormalisation); generate_trajectory raises the substeps with the initial rate."""
    q, _, _ = run(lvlh_q0(OrbitParams()), (0.02, 0.02, 0.02), J_DEFAULT, 40000, substeps=1)
    assert np.max(np.abs(np.linalg.norm(q, axis=1) - 1.0)) > 1e-9
    import dataclasses

    from raukf_gym.sim.scenario import ScenarioConfig, SpacecraftConfig
    from raukf_gym.sim.trajectory import generate_trajectory, rk4_substeps

    sc = dataclasses.replace(ScenarioConfig(), spacecraft=SpacecraftConfig(initial_rate_rad_s=(0.02, 0.02, 0.02)))
    assert rk4_substeps(sc, np.array(sc.spacecraft.initial_rate_rad_s)) == 4
    tr = generate_trajectory(sc, 0)
    assert np.max(np.abs(np.linalg.norm(tr.q_BI_true[0], axis=1) - 1.0)) < 1e-9


# ---------------------------------------------------------------------------------------------
# torque-free conservation laws
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "J, w0, substeps, tol",
    [
        (J_DEFAULT, (0.001, -0.0011, 0.002), 1, 1e-12),
        (J_TRIAXIAL, (0.001, -0.0011, 0.002), 1, 1e-12),
        (J_DEFAULT, (0.02, 0.02, 0.02), 4, 1e-10),
        (J_TRIAXIAL, (0.01, -0.005, 0.03), 4, 1e-10),
    ],
)
def test_torque_free_conserves_energy_and_inertial_momentum(J, w0, substeps, tol):
    q, w, _ = run(Q_GENERIC, w0, J, 5000, substeps=substeps, gg=False)
    T = 0.5 * np.sum(J * w**2, axis=1)
    assert np.max(np.abs(T / T[0] - 1.0)) < tol
    # H_I = A(q)^T J w
    H = np.array([A_of(q[k]).T @ (J * w[k]) for k in range(0, q.shape[0], 25)])
    assert np.max(np.linalg.norm(H - H[0], axis=1)) / np.linalg.norm(H[0]) < 10 * tol
    # the motion is not trivial: the body rates change (except for an axisymmetric body, w3 is constant)
    assert np.ptp(w[:, 0]) > 1e-4 * np.linalg.norm(w0)


def test_gravity_gradient_changes_the_motion():
    q_gg, w_gg, _ = run(Q_GENERIC, (0.001, -0.0011, 0.002), J_TRIAXIAL, 3000, gg=True)
    q_free, w_free, _ = run(Q_GENERIC, (0.001, -0.0011, 0.002), J_TRIAXIAL, 3000, gg=False)
    assert np.max(np.abs(w_gg - w_free)) > 1e-5
    T = 0.5 * np.sum(J_TRIAXIAL * w_gg**2, axis=1)
    assert np.ptp(T) / T[0] > 1e-3  # torque does work


# ---------------------------------------------------------------------------------------------
# independent reference
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "q0, w0, J, substeps, gg, tol",
    [
        ("lvlh", (0.0, -0.0011, 0.0), J_DEFAULT, 1, True, 1e-9),  # the default scenario
        (Q_GENERIC, (0.001, -0.0011, 0.002), J_DEFAULT, 1, True, 1e-9),
        (Q_GENERIC, (0.001, -0.0011, 0.002), J_TRIAXIAL, 1, True, 1e-9),
        (Q_GENERIC, (0.02, 0.02, 0.02), J_TRIAXIAL, 2, True, 1e-8),
        (Q_GENERIC, (0.02, -0.01, 0.015), J_TRIAXIAL, 2, False, 1e-8),
    ],
)
def test_matches_dop853_reference(q0, w0, J, substeps, gg, tol):
    orbit = OrbitParams()
    q0 = lvlh_q0(orbit) if isinstance(q0, str) else q0
    n = 2000
    q, w, _ = run(q0, w0, J, n, substeps=substeps, gg=gg)
    q_ref, w_ref, _ = reference(q0, np.array(w0, float), J, n, gg=gg)
    assert np.max(np.abs(q - q_ref)) < tol
    assert np.max(np.abs(w - w_ref)) < tol * 0.1


def test_rk4_global_order():
    """Halving the step divides the error by ~2^4."""
    n = 2000
    w0 = np.array([0.02, 0.02, 0.02])
    q_ref, _, _ = reference(Q_GENERIC, w0, J_TRIAXIAL, n, gg=True)
    e1 = np.max(np.abs(run(Q_GENERIC, w0, J_TRIAXIAL, n, substeps=1)[0] - q_ref))
    e2 = np.max(np.abs(run(Q_GENERIC, w0, J_TRIAXIAL, n, substeps=2)[0] - q_ref))
    assert 10.0 < e1 / e2 < 25.0


def test_substeps_and_dt_agree():
    """dt = 1 s with 4 substeps equals dt = 0.25 s sampled every 4th step."""
    w0 = (0.01, -0.02, 0.005)
    qa, wa, wma = run(Q_GENERIC, w0, J_TRIAXIAL, 500, dt=1.0, substeps=4)
    qb, wb, wmb = run(Q_GENERIC, w0, J_TRIAXIAL, 2000, dt=0.25, substeps=1)
    np.testing.assert_allclose(qa, qb[::4], rtol=0, atol=1e-13)
    np.testing.assert_allclose(wa, wb[::4], rtol=0, atol=1e-15)
    np.testing.assert_allclose(wma, wmb.reshape(500, 4, 3).mean(axis=1), rtol=0, atol=1e-15)


# ---------------------------------------------------------------------------------------------
# mean rate over each interval
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "w0, J, substeps, tol",
    [
        ((0.0, -0.0011, 0.0), J_DEFAULT, 1, 1e-12),
        ((0.001, -0.0011, 0.002), J_TRIAXIAL, 1, 1e-11),
        ((0.02, 0.02, 0.02), J_TRIAXIAL, 1, 2e-8),  # still 1 % of the 3e-7 rad/s gyro noise
        ((0.02, 0.02, 0.02), J_TRIAXIAL, 4, 5e-10),
    ],
)
def test_mean_rate_is_interval_average(w0, J, substeps, tol):
    n = 2000
    w0 = np.array(w0, float)
    q0 = lvlh_q0(OrbitParams())
    _, w, wm = run(q0, w0, J, n, substeps=substeps)
    _, w_ref, wm_ref = reference(q0, w0, J, n)
    assert wm.shape == (n, 3)
    err = np.max(np.abs(wm - wm_ref))
    assert err < tol
    # not just the trapezoid of the sampled rates when the rate changes within an interval
    trap = np.max(np.abs(0.5 * (w[1:] + w[:-1]) - wm_ref))
    if trap > 1e-9:
        assert err < trap / 100.0


def test_mean_rate_against_fine_step_integral():
    """Independent of scipy: a 1/64 s RK4 run, its rates averaged by the trapezoid rule per interval."""
    n = 300
    w0 = np.array([0.02, -0.015, 0.01])
    _, _, wm = run(Q_GENERIC, w0, J_TRIAXIAL, n, dt=1.0, substeps=1)
    _, wf, _ = run(Q_GENERIC, w0, J_TRIAXIAL, n * 64, dt=1.0 / 64.0, substeps=1)
    trap = 0.5 * (wf[1:] + wf[:-1])
    fine = trap.reshape(n, 64, 3).mean(axis=1)
    np.testing.assert_allclose(wm, fine, rtol=0, atol=2e-8)


def test_mean_rate_converges_with_substeps():
    """The quadrature error falls at least as h^3 (measured: ~h^3; the stage rates used as
    'midpoint' rates are first-order RK stages, so it is not Simpson's h^4)."""
    n = 2000
    w0 = np.array([0.02, 0.02, 0.02])
    q0 = lvlh_q0(OrbitParams())
    _, _, wm_ref = reference(q0, w0, J_TRIAXIAL, n)
    e = [np.max(np.abs(run(q0, w0, J_TRIAXIAL, n, substeps=s)[2] - wm_ref)) for s in (1, 2, 4)]
    assert e[0] / e[1] > 6.0 and e[1] / e[2] > 6.0


# ---------------------------------------------------------------------------------------------
# gravity-gradient physics
# ---------------------------------------------------------------------------------------------


def _lvlh_series(orbit, n):
    r = orbit_positions_eci_km(orbit, np.arange(n + 2, dtype=float))
    return np.array([lvlh_quaternion(r[k], r[k + 1] - r[k]) for k in range(n + 1)])


def test_lvlh_quaternion_axes():
    """Body x along the velocity, y opposite the orbit normal, z to nadir (rows of A are body axes in I)."""
    orbit = OrbitParams()
    t = np.array([123.0, 124.0])
    r = orbit_positions_eci_km(orbit, t)
    q = lvlh_quaternion(r[0], r[1] - r[0])
    A = A_of(q)
    # velocity of the circular orbit, by central difference of the analytic position
    h = 1e-3
    rr = orbit_positions_eci_km(orbit, np.array([123.0 - h, 123.0 + h]))
    v = (rr[1] - rr[0]) / (2 * h)
    np.testing.assert_allclose(A @ (v / np.linalg.norm(v)), [1.0, 0.0, 0.0], atol=1e-8)
    np.testing.assert_allclose(A @ (-r[0] / np.linalg.norm(r[0])), [0.0, 0.0, 1.0], atol=1e-14)
    nrm = np.cross(r[0], v)
    np.testing.assert_allclose(A @ (nrm / np.linalg.norm(nrm)), [0.0, -1.0, 0.0], atol=1e-8)
    assert abs(np.linalg.det(A) - 1.0) < 1e-13


def test_lvlh_at_orbit_rate_is_gravity_gradient_equilibrium():
    """Minimum inertia along nadir, turning at -n about body y: the body stays aligned with LVLH."""
    orbit = OrbitParams()
    n = 6000
    ql = _lvlh_series(orbit, n)
    q, w, _ = run(ql[0], (0.0, -orbit.mean_motion_rad_s, 0.0), J_DEFAULT, n, gg=True)
    ang = np.empty(n + 1)
    rv = np.empty((n + 1, 3))
    error_angles_batch(q, ql, ang, rv)
    assert np.max(ang) < 1e-9
    np.testing.assert_allclose(w, np.tile([0.0, -orbit.mean_motion_rad_s, 0.0], (n + 1, 1)), rtol=0, atol=1e-13)


def test_default_rate_librates_in_pitch_under_gravity_gradient():
    """The default initial rate (0, -0.0011, 0) is 5e-6 rad/s off the orbit rate at 550 km: with the
    gravity-gradient torque the pitch error stays bounded (stable libration); without it, it grows."""
    sc = ScenarioConfig()
    orbit = sc.orbit
    n = 12000
    ql = _lvlh_series(orbit, n)
    w0 = np.array(sc.spacecraft.initial_rate_rad_s)
    J = np.array(sc.spacecraft.inertia_kg_m2)
    ang = np.empty(n + 1)
    rv = np.empty((n + 1, 3))
    q_gg, _, _ = run(ql[0], w0, J, n, gg=True)
    error_angles_batch(q_gg, ql, ang, rv)
    assert np.max(ang) < np.radians(0.3)
    assert np.max(np.abs(rv[:, [0, 2]])) < 1e-9  # pure pitch
    q_free, _, _ = run(ql[0], w0, J, n, gg=False)
    error_angles_batch(q_free, ql, ang, rv)
    expected = abs(w0[1] + orbit.mean_motion_rad_s) * n  # free drift at the rate offset
    assert abs(ang[-1] - expected) < 1e-3 * expected


def test_default_trajectory_uses_these_equations():
    """generate_trajectory's truth equals a direct call with the scenario's parameters."""
    sc = dataclasses.replace(ScenarioConfig(), duration_s=500.0)
    tr = generate_trajectory(sc, 3)
    q, w, _ = run(lvlh_q0(sc.orbit), sc.spacecraft.initial_rate_rad_s, sc.spacecraft.inertia_kg_m2, 500)
    np.testing.assert_array_equal(tr.q_BI_true[0], q)
    np.testing.assert_array_equal(tr.omega_BI_B_rad_s[0], w)
