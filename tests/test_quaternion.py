"""Property tests for raukf_gym.quaternion (scalar-last quaternions, A(q) reference -> body, GRP a=1 f=4).

Every expected value is computed here independently (explicit formulas, scipy's Rotation), not by
calling another helper of the module under test.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from raukf_gym.quaternion import (
    GRP_A,
    GRP_F,
    attitude_matrix,
    error_angles_batch,
    error_rotation_vector,
    grp_to_quat,
    propagate_quat,
    quat_from_euler321,
    quat_from_matrix,
    quat_mult,
    quat_mult_conj,
    quat_to_grp,
    rotate,
)

SETTINGS = settings(max_examples=200, deadline=None)

_comp = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@st.composite
def unit_quats(draw):
    v = np.array([draw(_comp) for _ in range(4)])
    n = np.linalg.norm(v)
    if n < 1e-3:
        v = np.array([0.0, 0.0, 0.0, 1.0])
        n = 1.0
    return v / n


@st.composite
def vectors(draw, lo=-10.0, hi=10.0):
    return np.array([draw(st.floats(lo, hi, allow_nan=False, allow_infinity=False)) for _ in range(3)])


@st.composite
def unit_axes(draw):
    v = np.array([draw(_comp) for _ in range(3)])
    n = np.linalg.norm(v)
    if n < 1e-3:
        return np.array([1.0, 0.0, 0.0])
    return v / n


def A_of(q):
    out = np.empty((3, 3))
    attitude_matrix(np.ascontiguousarray(q, dtype=float), out)
    return out


def qmul(q, p):
    out = np.empty(4)
    quat_mult(np.ascontiguousarray(q, float), np.ascontiguousarray(p, float), out)
    return out


def conj(q):
    return np.array([-q[0], -q[1], -q[2], q[3]])


def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def A_formula(q):
    """Shuster's A(q) = (q4^2 - |rho|^2) I + 2 rho rho^T - 2 q4 [rho x], written independently."""
    rho, q4 = q[:3], q[3]
    return (q4 * q4 - rho @ rho) * np.eye(3) + 2.0 * np.outer(rho, rho) - 2.0 * q4 * skew(rho)


def same_rotation(q, p, atol):
    """q and p represent the same rotation (q == +-p)."""
    return min(np.max(np.abs(q - p)), np.max(np.abs(q + p))) < atol


# ---------------------------------------------------------------------------------------------
# attitude matrix, product, rotate
# ---------------------------------------------------------------------------------------------


@SETTINGS
@given(unit_quats())
def test_attitude_matrix_matches_shuster_formula(q):
    np.testing.assert_allclose(A_of(q), A_formula(q), atol=1e-14)


@SETTINGS
@given(unit_quats(), unit_quats())
def test_product_composes_attitude_matrices(q, p):
    np.testing.assert_allclose(A_of(qmul(q, p)), A_of(q) @ A_of(p), atol=1e-13)


@SETTINGS
@given(unit_quats(), unit_quats())
def test_product_matches_explicit_formula(q, p):
    qv, q4, pv, p4 = q[:3], q[3], p[:3], p[3]
    expected = np.concatenate([q4 * pv + p4 * qv - np.cross(qv, pv), [q4 * p4 - qv @ pv]])
    np.testing.assert_allclose(qmul(q, p), expected, atol=1e-15)
    # unit quaternions are closed under the product
    assert abs(np.linalg.norm(qmul(q, p)) - 1.0) < 1e-14


@SETTINGS
@given(unit_quats())
def test_attitude_matrix_is_proper_orthonormal(q):
    A = A_of(q)
    np.testing.assert_allclose(A @ A.T, np.eye(3), atol=1e-14)
    assert abs(np.linalg.det(A) - 1.0) < 1e-13
    # q and -q give the same attitude, q^-1 gives the transpose
    np.testing.assert_allclose(A_of(-q), A, atol=1e-15)
    np.testing.assert_allclose(A_of(conj(q)), A.T, atol=1e-15)


def test_attitude_matrix_identity_and_axis_rotation():
    np.testing.assert_array_equal(A_of(np.array([0.0, 0.0, 0.0, 1.0])), np.eye(3))
    # 90 deg about z: a reference vector along x appears along -y in the body (passive rotation)
    s = np.sqrt(0.5)
    A = A_of(np.array([0.0, 0.0, s, s]))
    np.testing.assert_allclose(A @ np.array([1.0, 0.0, 0.0]), [0.0, -1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(A @ np.array([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0], atol=1e-15)


@SETTINGS
@given(unit_quats(), vectors())
def test_rotate_equals_matrix_product(q, v):
    out = np.empty(3)
    rotate(q, v, out)
    np.testing.assert_allclose(out, A_of(q) @ v, atol=1e-13)


@SETTINGS
@given(unit_quats(), unit_quats())
def test_quat_mult_conj_is_product_with_inverse(q, p):
    out = np.empty(4)
    quat_mult_conj(q, p, out)
    np.testing.assert_allclose(out, qmul(q, conj(p)), atol=1e-15)
    np.testing.assert_allclose(A_of(out), A_of(q) @ A_of(p).T, atol=1e-13)


# ---------------------------------------------------------------------------------------------
# GRP (a = 1, f = 4)
# ---------------------------------------------------------------------------------------------


def test_grp_constants():
    assert GRP_A == 1.0 and GRP_F == 4.0


@SETTINGS
@given(unit_axes(), st.floats(0.0, 3.0))
def test_grp_to_quat_round_trip(axis, mag):
    dp = axis * mag
    dq = np.empty(4)
    grp_to_quat(dp, dq)
    assert abs(np.linalg.norm(dq) - 1.0) < 1e-14
    assert dq[3] >= 0.0
    # explicit inverse of dp = f dq_v / (a + dq4) with a = 1, f = 4
    np.testing.assert_allclose(4.0 * dq[:3] / (1.0 + dq[3]), dp, atol=1e-13)
    back = np.empty(3)
    quat_to_grp(dq, back)
    np.testing.assert_allclose(back, dp, atol=1e-13)


@SETTINGS
@given(unit_quats())
def test_quat_to_grp_round_trip_and_sign(dq):
    dp = np.empty(3)
    quat_to_grp(dq, dp)
    back = np.empty(4)
    grp_to_quat(dp, back)
    # the GRP picks the dq4 >= 0 representative: same rotation, back[3] >= 0
    canonical = dq if dq[3] >= 0.0 else -dq
    assert back[3] >= -1e-15  # dq4 = 0 (180 deg) is the only ambiguous case
    np.testing.assert_allclose(back, canonical, atol=1e-11)
    # -dq (same rotation) gives the same GRP
    dp_neg = np.empty(3)
    quat_to_grp(np.ascontiguousarray(-dq), dp_neg)
    if abs(dq[3]) > 1e-12:
        np.testing.assert_allclose(dp_neg, dp, atol=1e-12)
    # and the same attitude matrix
    np.testing.assert_allclose(A_of(back), A_of(dq), atol=1e-11)


@SETTINGS
@given(unit_axes(), st.floats(1e-6, np.pi))
def test_grp_is_four_tan_quarter_angle(axis, theta):
    dq = np.concatenate([np.sin(theta / 2.0) * axis, [np.cos(theta / 2.0)]])
    dp = np.empty(3)
    quat_to_grp(dq, dp)
    np.testing.assert_allclose(dp, 4.0 * np.tan(theta / 4.0) * axis, rtol=1e-12, atol=1e-15)


@SETTINGS
@given(unit_axes(), st.floats(1e-4, 0.3))
def test_grp_small_angle_is_rotation_vector(axis, theta):
    dq = np.concatenate([np.sin(theta / 2.0) * axis, [np.cos(theta / 2.0)]])
    dp = np.empty(3)
    quat_to_grp(dq, dp)
    err = np.linalg.norm(dp - theta * axis)
    # 4 tan(theta/4) = theta + theta^3 / 48 + O(theta^5)
    assert err <= theta**3 / 48.0 * 1.01 + 1e-15
    assert err >= theta**3 / 48.0 * 0.99 - 1e-15


# ---------------------------------------------------------------------------------------------
# kinematics
# ---------------------------------------------------------------------------------------------


@SETTINGS
@given(unit_quats(), vectors(-0.1, 0.1), st.floats(0.01, 20.0))
def test_propagate_quat_is_closed_form_rotation(q, w, dt):
    out = np.empty(4)
    propagate_quat(q, w, dt, out)
    assert abs(np.linalg.norm(out) - 1.0) < 1e-14
    wn = np.linalg.norm(w)
    if wn > 0:
        psi = np.concatenate([np.sin(wn * dt / 2.0) * w / wn, [np.cos(wn * dt / 2.0)]])
    else:
        psi = np.array([0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(out, qmul(psi, q), atol=1e-14)
    # independent of the quaternion algebra: A(q(t+dt)) = exp(-[w x] dt) A(q(t)), the body frame
    # turning by |w| dt about w (A_dot = -[w x] A); scipy's matrix of rotvec w dt is exp([w x] dt).
    expm = Rotation.from_rotvec(w * dt).as_matrix().T
    np.testing.assert_allclose(A_of(out), expm @ A_of(q), atol=1e-13)


@SETTINGS
@given(unit_quats(), vectors(-0.1, 0.1), st.floats(0.01, 20.0))
def test_propagate_quat_half_steps_compose(q, w, dt):
    full = np.empty(4)
    propagate_quat(q, w, dt, full)
    half = np.empty(4)
    two = np.empty(4)
    propagate_quat(q, w, dt / 2.0, half)
    propagate_quat(half, w, dt / 2.0, two)
    np.testing.assert_allclose(two, full, atol=1e-14)


def test_propagate_quat_zero_rate_is_identity():
    q = np.array([0.1, -0.2, 0.3, 0.9])
    q /= np.linalg.norm(q)
    out = np.empty(4)
    propagate_quat(q, np.zeros(3), 1.0, out)
    np.testing.assert_array_equal(out, q)


def test_propagate_quat_matches_derivative_formula():
    """(Omega(w, dt) q - Omega(w, -dt) q) / 2 dt -> 1/2 [w; 0] (x) q for dt -> 0 (the attitude ODE)."""
    q = np.array([0.3, -0.1, 0.5, 0.8])
    q /= np.linalg.norm(q)
    w = np.array([0.01, -0.02, 0.03])
    dt = 1e-2
    fwd = np.empty(4)
    bwd = np.empty(4)
    propagate_quat(q, w, dt, fwd)
    propagate_quat(q, w, -dt, bwd)
    np.testing.assert_allclose((fwd - bwd) / (2 * dt), 0.5 * qmul(np.concatenate([w, [0.0]]), q), rtol=0, atol=1e-10)


# ---------------------------------------------------------------------------------------------
# attitude error
# ---------------------------------------------------------------------------------------------


@SETTINGS
@given(unit_quats(), unit_quats())
def test_error_rotation_vector_angle(q_est, q_true):
    v = np.empty(3)
    angle = error_rotation_vector(q_est, q_true, v)
    expected = 2.0 * np.arccos(min(1.0, abs(float(q_est @ q_true))))
    assert abs(angle - expected) < 1e-7  # arccos is ill-conditioned near 1
    assert 0.0 <= angle <= np.pi + 1e-12
    assert abs(np.linalg.norm(v) - angle) < 1e-12
    # the rotation vector reproduces the error quaternion (up to sign)
    dq = Rotation.from_rotvec(v).as_quat()
    dq_ref = qmul(q_est, conj(q_true))
    assert same_rotation(dq, dq_ref, 1e-9)
    # symmetric in sign of either quaternion
    v2 = np.empty(3)
    assert abs(error_rotation_vector(np.ascontiguousarray(-q_est), q_true, v2) - angle) < 1e-12
    if angle < np.pi - 1e-6:
        np.testing.assert_allclose(v2, v, atol=1e-12)


@SETTINGS
@given(
    unit_quats(),
    st.floats(-0.02, 0.02),
    st.floats(-0.02, 0.02),
    st.floats(-0.02, 0.02),
)
def test_error_rotation_vector_small_euler(q_true, r, p, y):
    q_est = qmul(quat_from_euler321(r, p, y), q_true)
    v = np.empty(3)
    angle = error_rotation_vector(q_est, q_true, v)
    e = np.array([r, p, y])
    # first order: the rotation vector is [roll, pitch, yaw]; the 3-2-1 composition adds
    # second-order cross terms bounded by |e|^2
    assert np.linalg.norm(v - e) <= np.dot(e, e) + 1e-14
    assert abs(angle - np.linalg.norm(e)) <= np.dot(e, e) + 1e-14


def test_error_rotation_vector_identity_and_pi():
    q = np.array([0.2, 0.4, -0.4, 0.8])
    q /= np.linalg.norm(q)
    v = np.empty(3)
    assert error_rotation_vector(q, q, v) == 0.0
    np.testing.assert_array_equal(v, 0.0)
    # 180 deg about x
    q_est = qmul(np.array([1.0, 0.0, 0.0, 0.0]), q)
    assert abs(error_rotation_vector(q_est, q, v) - np.pi) < 1e-12
    np.testing.assert_allclose(np.abs(v), [np.pi, 0.0, 0.0], atol=1e-12)


def test_error_angles_batch_matches_scalar():
    rng = np.random.default_rng(5)
    qa = rng.standard_normal((50, 4))
    qa /= np.linalg.norm(qa, axis=1, keepdims=True)
    qb = rng.standard_normal((50, 4))
    qb /= np.linalg.norm(qb, axis=1, keepdims=True)
    ang = np.empty(50)
    rv = np.empty((50, 3))
    error_angles_batch(qa, qb, ang, rv)
    for i in range(50):
        v = np.empty(3)
        assert ang[i] == error_rotation_vector(qa[i], qb[i], v)
        np.testing.assert_array_equal(rv[i], v)


# ---------------------------------------------------------------------------------------------
# Euler angles and matrix -> quaternion
# ---------------------------------------------------------------------------------------------


def _Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def _Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def _Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


@SETTINGS
@given(st.floats(-np.pi, np.pi), st.floats(-1.5, 1.5), st.floats(-np.pi, np.pi))
def test_quat_from_euler321_is_passive_321(r, p, y):
    q = quat_from_euler321(r, p, y)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-14
    np.testing.assert_allclose(A_of(q), _Rx(r) @ _Ry(p) @ _Rz(y), atol=1e-13)
    # scipy: intrinsic Z-Y-X (yaw, pitch, roll) active rotation, transposed (see the scipy test)
    np.testing.assert_allclose(A_of(q), Rotation.from_euler("ZYX", [y, p, r]).as_matrix().T, atol=1e-13)


@SETTINGS
@given(unit_quats())
def test_quat_from_matrix_inverts_attitude_matrix(q):
    back = quat_from_matrix(A_of(q))
    assert back[3] >= 0.0
    assert abs(np.linalg.norm(back) - 1.0) < 1e-14
    assert same_rotation(back, q, 1e-12)


@pytest.mark.parametrize(
    "q",
    [
        [0.0, 0.0, 0.0, 1.0],
        [1.0, 0.0, 0.0, 0.0],  # 180 deg about each axis: trace = -1, the A_ii branches
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.5, 0.5, 0.5, 0.5],
        [0.7, -0.7, 0.1, 0.1],
    ],
)
def test_quat_from_matrix_branches(q):
    q = np.array(q, float)
    q /= np.linalg.norm(q)
    back = quat_from_matrix(A_of(q))
    assert same_rotation(back, q, 1e-14)


# ---------------------------------------------------------------------------------------------
# independent check against scipy.spatial.transform.Rotation
# ---------------------------------------------------------------------------------------------


def test_scipy_convention_mapping_is_transpose():
    """Determine the mapping rather than assume it: A(q) is scipy's matrix transposed."""
    q = np.array([0.1, 0.2, 0.3, 0.9])
    q /= np.linalg.norm(q)
    R = Rotation.from_quat(q).as_matrix()  # scipy: scalar last, active rotation matrix
    assert np.max(np.abs(A_of(q) - R)) > 0.1  # not the same matrix
    np.testing.assert_allclose(A_of(q), R.T, atol=1e-15)


@SETTINGS
@given(unit_quats(), unit_quats(), vectors())
def test_against_scipy_rotation(q, p, v):
    Rq, Rp = Rotation.from_quat(q), Rotation.from_quat(p)
    np.testing.assert_allclose(A_of(q), Rq.as_matrix().T, atol=1e-13)
    # A(q) v is the inverse (passive) application of scipy's rotation
    out = np.empty(3)
    rotate(q, v, out)
    np.testing.assert_allclose(out, Rq.apply(v, inverse=True), atol=1e-12)
    # A(q (x) p) = A(q) A(p)  <=>  R(q (x) p) = R(p) R(q): scipy's product p * q (same components)
    assert same_rotation(qmul(q, p), (Rp * Rq).as_quat(), 1e-13)
    # the error rotation vector is scipy's rotation vector of q_est (x) q_true^-1 = R(q_true)^-1 R(q_est)
    vec = np.empty(3)
    angle = error_rotation_vector(q, p, vec)
    rel = Rp.inv() * Rq
    assert abs(angle - rel.magnitude()) < 1e-7
    if angle < np.pi - 1e-6:
        np.testing.assert_allclose(vec, rel.as_rotvec(), atol=1e-9)
    # matrix -> quaternion agrees with scipy up to sign
    assert same_rotation(quat_from_matrix(Rq.as_matrix().T), q, 1e-12)
