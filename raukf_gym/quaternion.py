"""Quaternion and generalized-Rodrigues-parameter (GRP) helpers, compiled with numba.

Conventions (Shuster / Markley, scalar last):

* ``q = [rho, q4] = [q1, q2, q3, q4]``, unit norm.
* ``A(q) = (q4^2 - |rho|^2) I + 2 rho rho^T - 2 q4 [rho x]`` maps reference-frame vectors to the
  body frame: ``b_B = A(q_BI) b_I``.
* ``q (x) p = [q4 p_v + p4 q_v - q_v x p_v ; q4 p4 - q_v . p_v]``, so ``A(q (x) p) = A(q) A(p)``.
* Attitude error ``dq = q_est (x) q_true^-1``; its rotation vector (body frame) gives the roll
  (x), pitch (y) and yaw (z) errors.
* GRP with ``a = 1, f = 2 (a + 1) = 4``: ``dp = f dq_v / (a + dq4)``, which is the rotation angle
  to first order.

Every function works on 1-D float64 arrays and writes into ``out`` where given, so that the
filter kernel calls them in its hot loop without allocating.
"""

from __future__ import annotations

import numpy as np
from numba import njit

GRP_A = 1.0
GRP_F = 4.0


@njit(cache=True, inline="always")
def quat_mult(q, p, out):
    """``out = q (x) p`` (scalar last, ``A(q (x) p) = A(q) A(p)``)."""
    q1, q2, q3, q4 = q[0], q[1], q[2], q[3]
    p1, p2, p3, p4 = p[0], p[1], p[2], p[3]
    # q_v x p_v
    c1 = q2 * p3 - q3 * p2
    c2 = q3 * p1 - q1 * p3
    c3 = q1 * p2 - q2 * p1
    out[0] = q4 * p1 + p4 * q1 - c1
    out[1] = q4 * p2 + p4 * q2 - c2
    out[2] = q4 * p3 + p4 * q3 - c3
    out[3] = q4 * p4 - (q1 * p1 + q2 * p2 + q3 * p3)


@njit(cache=True, inline="always")
def quat_mult_conj(q, p, out):
    """``out = q (x) p^-1`` for unit ``p``."""
    q1, q2, q3, q4 = q[0], q[1], q[2], q[3]
    p1, p2, p3, p4 = -p[0], -p[1], -p[2], p[3]
    c1 = q2 * p3 - q3 * p2
    c2 = q3 * p1 - q1 * p3
    c3 = q1 * p2 - q2 * p1
    out[0] = q4 * p1 + p4 * q1 - c1
    out[1] = q4 * p2 + p4 * q2 - c2
    out[2] = q4 * p3 + p4 * q3 - c3
    out[3] = q4 * p4 - (q1 * p1 + q2 * p2 + q3 * p3)


@njit(cache=True, inline="always")
def attitude_matrix(q, out):
    """``out = A(q)`` (3x3), reference -> body."""
    q1, q2, q3, q4 = q[0], q[1], q[2], q[3]
    d = q4 * q4 - (q1 * q1 + q2 * q2 + q3 * q3)
    out[0, 0] = d + 2.0 * q1 * q1
    out[0, 1] = 2.0 * (q1 * q2 + q4 * q3)
    out[0, 2] = 2.0 * (q1 * q3 - q4 * q2)
    out[1, 0] = 2.0 * (q1 * q2 - q4 * q3)
    out[1, 1] = d + 2.0 * q2 * q2
    out[1, 2] = 2.0 * (q2 * q3 + q4 * q1)
    out[2, 0] = 2.0 * (q1 * q3 + q4 * q2)
    out[2, 1] = 2.0 * (q2 * q3 - q4 * q1)
    out[2, 2] = d + 2.0 * q3 * q3


@njit(cache=True, inline="always")
def rotate(q, v, out):
    """``out = A(q) v`` without forming the matrix."""
    q1, q2, q3, q4 = q[0], q[1], q[2], q[3]
    d = q4 * q4 - (q1 * q1 + q2 * q2 + q3 * q3)
    rv = q1 * v[0] + q2 * v[1] + q3 * v[2]
    # rho x v
    cx = q2 * v[2] - q3 * v[1]
    cy = q3 * v[0] - q1 * v[2]
    cz = q1 * v[1] - q2 * v[0]
    out[0] = d * v[0] + 2.0 * rv * q1 - 2.0 * q4 * cx
    out[1] = d * v[1] + 2.0 * rv * q2 - 2.0 * q4 * cy
    out[2] = d * v[2] + 2.0 * rv * q3 - 2.0 * q4 * cz


@njit(cache=True, inline="always")
def grp_to_quat(dp, out):
    """GRP (a=1, f=4) -> error quaternion (spec section 1)."""
    a = GRP_A
    f = GRP_F
    n2 = dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2]
    dq4 = (-a * n2 + f * np.sqrt(f * f + (1.0 - a * a) * n2)) / (f * f + n2)
    s = (a + dq4) / f
    out[0] = s * dp[0]
    out[1] = s * dp[1]
    out[2] = s * dp[2]
    out[3] = dq4


@njit(cache=True, inline="always")
def quat_to_grp(dq, out):
    """Error quaternion -> GRP (a=1, f=4). Uses the sign with ``dq4 >= 0`` (shortest rotation)."""
    s = 1.0
    if dq[3] < 0.0:
        s = -1.0
    k = GRP_F / (GRP_A + s * dq[3])
    out[0] = s * k * dq[0]
    out[1] = s * k * dq[1]
    out[2] = s * k * dq[2]


@njit(cache=True, inline="always")
def propagate_quat(q, w, dt, out):
    """Closed-form discrete kinematics ``out = Omega(w) q`` for a constant body rate ``w`` [rad/s]."""
    wn = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    half = 0.5 * wn * dt
    c = np.cos(half)
    if wn > 1e-300:
        k = np.sin(half) / wn
    else:
        k = 0.5 * dt
    psi = np.empty(4)
    psi[0] = k * w[0]
    psi[1] = k * w[1]
    psi[2] = k * w[2]
    psi[3] = c
    quat_mult(psi, q, out)


@njit(cache=True, inline="always")
def error_rotation_vector(q_est, q_true, out):
    """Rotation vector [rad] of ``dq = q_est (x) q_true^-1`` (body frame); returns the angle [rad]."""
    q1, q2, q3, q4 = q_est[0], q_est[1], q_est[2], q_est[3]
    p1, p2, p3, p4 = -q_true[0], -q_true[1], -q_true[2], q_true[3]
    d1 = q4 * p1 + p4 * q1 - (q2 * p3 - q3 * p2)
    d2 = q4 * p2 + p4 * q2 - (q3 * p1 - q1 * p3)
    d3 = q4 * p3 + p4 * q3 - (q1 * p2 - q2 * p1)
    d4 = q4 * p4 - (q1 * p1 + q2 * p2 + q3 * p3)
    if d4 < 0.0:
        d1, d2, d3, d4 = -d1, -d2, -d3, -d4
    vn = np.sqrt(d1 * d1 + d2 * d2 + d3 * d3)
    angle = 2.0 * np.arctan2(vn, d4)
    k = angle / vn if vn > 1e-300 else 2.0
    out[0] = k * d1
    out[1] = k * d2
    out[2] = k * d3
    return angle


# ---------------------------------------------------------------------------------------------
# NumPy (array) versions used outside hot loops: set-up, metrics, tests.
# ---------------------------------------------------------------------------------------------


def quat_from_euler321(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Quaternion of the 3-2-1 (yaw, pitch, roll) rotation, scalar last.

    ``A(q) = R_x(roll) R_y(pitch) R_z(yaw)`` (passive rotations), so for small angles the
    rotation vector of ``q`` is ``[roll, pitch, yaw]``.
    """

    def axis_quat(axis: int, angle: float) -> np.ndarray:
        q = np.zeros(4)
        q[axis] = np.sin(angle / 2.0)
        q[3] = np.cos(angle / 2.0)
        return q

    out = np.empty(4)
    tmp = np.empty(4)
    quat_mult(axis_quat(0, roll_rad), axis_quat(1, pitch_rad), tmp)
    quat_mult(tmp, axis_quat(2, yaw_rad), out)
    return out


def quat_from_matrix(A: np.ndarray) -> np.ndarray:
    """Quaternion (scalar last, q4 >= 0) of an attitude matrix ``A`` (reference -> body)."""
    A = np.asarray(A, dtype=float)
    tr = np.trace(A)
    # Shepperd's method: pick the largest of (tr, A11, A22, A33) for conditioning.
    cand = np.array([A[0, 0], A[1, 1], A[2, 2], tr])
    i = int(np.argmax(cand))
    q = np.empty(4)
    if i == 3:
        q[3] = 0.5 * np.sqrt(1.0 + tr)
        k = 0.25 / q[3]
        q[0] = (A[1, 2] - A[2, 1]) * k
        q[1] = (A[2, 0] - A[0, 2]) * k
        q[2] = (A[0, 1] - A[1, 0]) * k
    else:
        j, m = (i + 1) % 3, (i + 2) % 3
        q[i] = 0.5 * np.sqrt(1.0 + 2.0 * A[i, i] - tr)
        k = 0.25 / q[i]
        q[3] = (A[j, m] - A[m, j]) * k
        q[j] = (A[i, j] + A[j, i]) * k
        q[m] = (A[i, m] + A[m, i]) * k
    if q[3] < 0:
        q = -q
    return q / np.linalg.norm(q)


@njit(cache=True, inline="always")
def error_angles_batch(q_est, q_true, angle_out, rotvec_out):
    """Batched attitude error: ``q_est, q_true: (N, 4)`` -> angle [rad] ``(N,)``, rotation vector ``(N, 3)``."""
    v = np.empty(3)
    for i in range(q_est.shape[0]):
        angle_out[i] = error_rotation_vector(q_est[i], q_true[i], v)
        rotvec_out[i, 0] = v[0]
        rotvec_out[i, 1] = v[1]
        rotvec_out[i, 2] = v[2]
