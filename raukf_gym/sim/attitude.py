"""Rigid-body attitude truth: Euler's equations with gravity-gradient torque, RK4.

State: ``q_BI`` (body relative to inertial, scalar last) and ``omega_BI_B`` [rad/s].

    J omega_dot = -omega x (J omega) + tau_gg,   tau_gg = 3 mu / |r|^3 (n_B x J n_B),
    q_dot = 1/2 [omega; 0] (x) q,                n_B = A(q) r_I / |r_I|

The quaternion is integrated with the rates in the same RK4 step and never renormalised, so its
norm drift measures the integrator (``tests/sim/test_attitude.py``: below 1e-9 over 40000 s).
The gyro needs the mean rate over each sample interval; it is the RK4 quadrature of omega.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from raukf_gym.sim.orbit import MU_EARTH_KM3_S2, position_eci_km


@njit(cache=True)
def _derivs(q, w, J, r, gg, dq, dw):
    # dq = 1/2 [w; 0] (x) q
    q1, q2, q3, q4 = q[0], q[1], q[2], q[3]
    w1, w2, w3 = w[0], w[1], w[2]
    dq[0] = 0.5 * (w1 * q4 - (w2 * q3 - w3 * q2))
    dq[1] = 0.5 * (w2 * q4 - (w3 * q1 - w1 * q3))
    dq[2] = 0.5 * (w3 * q4 - (w1 * q2 - w2 * q1))
    dq[3] = -0.5 * (w1 * q1 + w2 * q2 + w3 * q3)
    Jw1, Jw2, Jw3 = J[0] * w1, J[1] * w2, J[2] * w3
    t1 = -(w2 * Jw3 - w3 * Jw2)
    t2 = -(w3 * Jw1 - w1 * Jw3)
    t3 = -(w1 * Jw2 - w2 * Jw1)
    if gg:
        rn = np.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
        # n_B = A(q) r / |r| with A(q) as in raukf_gym.quaternion.rotate
        d = q4 * q4 - (q1 * q1 + q2 * q2 + q3 * q3)
        rv = q1 * r[0] + q2 * r[1] + q3 * r[2]
        cx = q2 * r[2] - q3 * r[1]
        cy = q3 * r[0] - q1 * r[2]
        cz = q1 * r[1] - q2 * r[0]
        n1 = (d * r[0] + 2.0 * rv * q1 - 2.0 * q4 * cx) / rn
        n2 = (d * r[1] + 2.0 * rv * q2 - 2.0 * q4 * cy) / rn
        n3 = (d * r[2] + 2.0 * rv * q3 - 2.0 * q4 * cz) / rn
        # mu in km^3/s^2 and r in km: 3 mu / r^3 has units 1/s^2
        k = 3.0 * MU_EARTH_KM3_S2 / (rn * rn * rn)
        Jn1, Jn2, Jn3 = J[0] * n1, J[1] * n2, J[2] * n3
        t1 += k * (n2 * Jn3 - n3 * Jn2)
        t2 += k * (n3 * Jn1 - n1 * Jn3)
        t3 += k * (n1 * Jn2 - n2 * Jn1)
    dw[0] = t1 / J[0]
    dw[1] = t2 / J[1]
    dw[2] = t3 / J[2]


@njit(cache=True, nogil=True)
def integrate_attitude(q0, w0, J, dt, n_steps, substeps, orbit_p, gg, q_out, w_out, w_mean_out):
    """RK4 over ``n_steps`` intervals of ``dt`` [s] (``substeps`` RK4 steps each).

    q0: (4,), w0: (3,) [rad/s], J: (3,) principal inertia [kg m^2],
    orbit_p: (radius_km, n_rad_s, incl_rad, raan_rad, u0_rad), gg: gravity gradient on/off.
    Writes q_out (n_steps+1, 4), w_out (n_steps+1, 3) and w_mean_out (n_steps, 3), the mean rate
    over each interval.
    """
    q = q0.copy()
    w = w0.copy()
    h = dt / substeps
    k1q = np.empty(4)
    k2q = np.empty(4)
    k3q = np.empty(4)
    k4q = np.empty(4)
    k1w = np.empty(3)
    k2w = np.empty(3)
    k3w = np.empty(3)
    k4w = np.empty(3)
    qs = np.empty(4)
    ws = np.empty(3)
    trig = np.empty(4)
    trig[0] = np.cos(orbit_p[2])
    trig[1] = np.sin(orbit_p[2])
    trig[2] = np.cos(orbit_p[3])
    trig[3] = np.sin(orbit_p[3])
    r0 = np.empty(3)
    rh = np.empty(3)
    r1 = np.empty(3)
    position_eci_km(0.0, orbit_p, trig, r0)
    for i in range(4):
        q_out[0, i] = q[i]
    for i in range(3):
        w_out[0, i] = w[i]
    for k in range(n_steps):
        acc0 = 0.0
        acc1 = 0.0
        acc2 = 0.0
        for s in range(substeps):
            t = k * dt + s * h
            if gg:
                position_eci_km(t + 0.5 * h, orbit_p, trig, rh)
                position_eci_km(t + h, orbit_p, trig, r1)
            _derivs(q, w, J, r0, gg, k1q, k1w)
            for i in range(4):
                qs[i] = q[i] + 0.5 * h * k1q[i]
            for i in range(3):
                ws[i] = w[i] + 0.5 * h * k1w[i]
            _derivs(qs, ws, J, rh, gg, k2q, k2w)
            w2a, w2b, w2c = ws[0], ws[1], ws[2]
            for i in range(4):
                qs[i] = q[i] + 0.5 * h * k2q[i]
            for i in range(3):
                ws[i] = w[i] + 0.5 * h * k2w[i]
            _derivs(qs, ws, J, rh, gg, k3q, k3w)
            w3a, w3b, w3c = ws[0], ws[1], ws[2]
            for i in range(4):
                qs[i] = q[i] + h * k3q[i]
            for i in range(3):
                ws[i] = w[i] + h * k3w[i]
            _derivs(qs, ws, J, r1, gg, k4q, k4w)
            wn0 = w[0] + h / 6.0 * (k1w[0] + 2.0 * k2w[0] + 2.0 * k3w[0] + k4w[0])
            wn1 = w[1] + h / 6.0 * (k1w[1] + 2.0 * k2w[1] + 2.0 * k3w[1] + k4w[1])
            wn2 = w[2] + h / 6.0 * (k1w[2] + 2.0 * k2w[2] + 2.0 * k3w[2] + k4w[2])
            # Simpson quadrature of omega over the substep (stage rates at the midpoint)
            acc0 += h / 6.0 * (w[0] + 2.0 * w2a + 2.0 * w3a + wn0)
            acc1 += h / 6.0 * (w[1] + 2.0 * w2b + 2.0 * w3b + wn1)
            acc2 += h / 6.0 * (w[2] + 2.0 * w2c + 2.0 * w3c + wn2)
            for i in range(4):
                q[i] = q[i] + h / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i])
            w[0] = wn0
            w[1] = wn1
            w[2] = wn2
            for i in range(3):
                r0[i] = r1[i]
        for i in range(4):
            q_out[k + 1, i] = q[i]
        for i in range(3):
            w_out[k + 1, i] = w[i]
        w_mean_out[k, 0] = acc0 / dt
        w_mean_out[k, 1] = acc1 / dt
        w_mean_out[k, 2] = acc2 / dt
