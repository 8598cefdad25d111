"""A plain, per-filter NumPy USQUE/RAUKF written from the spec, for testing the compiled kernel.

It uses matrix forms (Omega(w) as a 4x4 matrix, A(q) as a 3x3 matrix, numpy.linalg) and shares
no code with ``raukf_gym.filter.kernel``.
"""

from __future__ import annotations

import numpy as np


def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def attitude_matrix(q):
    rho, q4 = q[:3], q[3]
    return (q4**2 - rho @ rho) * np.eye(3) + 2.0 * np.outer(rho, rho) - 2.0 * q4 * skew(rho)


def qmul(q, p):
    qv, q4, pv, p4 = q[:3], q[3], p[:3], p[3]
    return np.concatenate([q4 * pv + p4 * qv - np.cross(qv, pv), [q4 * p4 - qv @ pv]])


def qinv(q):
    return np.array([-q[0], -q[1], -q[2], q[3]])


def grp_to_quat(dp, a=1.0, f=4.0):
    n2 = dp @ dp
    dq4 = (-a * n2 + f * np.sqrt(f**2 + (1 - a**2) * n2)) / (f**2 + n2)
    return np.concatenate([(a + dq4) * dp / f, [dq4]])


def quat_to_grp(dq, a=1.0, f=4.0):
    if dq[3] < 0:
        dq = -dq
    return f * dq[:3] / (a + dq[3])


def omega_matrix(w, dt):
    wn = np.linalg.norm(w)
    psi = np.sin(0.5 * wn * dt) * w / wn
    c = np.cos(0.5 * wn * dt)
    O = np.zeros((4, 4))
    O[:3, :3] = c * np.eye(3) - skew(psi)
    O[:3, 3] = psi
    O[3, :3] = -psi
    O[3, 3] = c
    return O


class ReferenceRAUKF:
    """One filter. ``q_adapt``/``r_adapt`` pick the variant (both False = UKF)."""

    def __init__(self, q, P, Q, R, lam, dt, q_adapt=False, r_adapt=False, gamma=0.01, threshold=11.34, mu=15, floors=(1e-16, 1e-22, 1e-6)):
        self.q = np.array(q, float)
        self.beta = np.zeros(3)
        self.bm = np.zeros(3)
        self.P = np.array(P, float)
        self.Q = np.array(Q, float)
        self.R = np.array(R, float)
        self.lam, self.dt = lam, dt
        self.q_adapt, self.r_adapt = q_adapt, r_adapt
        self.gamma, self.threshold, self.mu = gamma, threshold, mu
        self.floors = floors
        self.innovations: list[np.ndarray] = []
        self.nis = np.nan
        self.fault = False

    def step(self, w_meas, y, b_ref):
        n = 9
        W = np.full(2 * n + 1, 0.5 / (n + self.lam))
        W[0] = self.lam / (n + self.lam)
        M = (n + self.lam) * (0.5 * (self.P + self.P.T) + self.Q)
        L = np.linalg.cholesky(M)
        x_hat = np.concatenate([np.zeros(3), self.beta, self.bm])
        X = np.column_stack([x_hat] + [x_hat + L[:, i] for i in range(n)] + [x_hat - L[:, i] for i in range(n)])
        qs = []
        for i in range(2 * n + 1):
            qi = qmul(grp_to_quat(X[:3, i]), self.q)
            qs.append(omega_matrix(w_meas - X[3:6, i], self.dt) @ qi)
        Xp = X.copy()
        for i in range(2 * n + 1):
            Xp[:3, i] = quat_to_grp(qmul(qs[i], qinv(qs[0])))
        xm = Xp @ W
        D = Xp - xm[:, None]
        Pm = D @ np.diag(W) @ D.T + self.Q
        self.nis, self.fault = np.nan, False
        if not np.all(np.isfinite(y)):
            xp, Pp, dx = xm, Pm, np.zeros(n)
        else:
            Y = np.column_stack([attitude_matrix(qs[i]) @ b_ref + Xp[6:9, i] for i in range(2 * n + 1)])
            ym = Y @ W
            DY = Y - ym[:, None]
            Pyy = DY @ np.diag(W) @ DY.T
            Pxy = D @ np.diag(W) @ DY.T
            e = y - ym
            self.nis = float(e @ np.linalg.solve(Pyy + self.R, e))
            self.fault = self.nis > self.threshold
            self.innovations.append(e)
            R_eff = self.R
            if self.r_adapt and self.fault:
                win = self.innovations[-self.mu :]
                C = sum(np.outer(v, v) for v in win) / len(win)
                S_R = (C - Pyy) @ np.linalg.inv(self.R)
                s = np.maximum(1.0, np.diag(S_R))
                R_eff = np.diag(s) @ self.R  # R is diagonal in these tests
            S = Pyy + R_eff
            K = Pxy @ np.linalg.inv(S)
            dx = K @ e
            xp = xm + dx
            Pp = Pm - K @ S @ K.T
            Pp = 0.5 * (Pp + Pp.T)
            if self.q_adapt:
                Qs = np.outer(dx, dx) + Pp - Pm + self.Q  # Q*, spec section 2
                Qn = self.gamma * Qs + (1 - self.gamma) * self.Q
                Qp = np.zeros((9, 9))
                for i in range(9):
                    Qp[i, i] = max(Qn[i, i], self.floors[i // 3])
                for i in range(3):
                    bound = np.sqrt(Qp[i, i] * Qp[i + 3, i + 3])
                    c = np.clip(0.5 * (Qn[i, i + 3] + Qn[i + 3, i]), -bound, bound)
                    Qp[i, i + 3] = Qp[i + 3, i] = c
                self.Q = Qp
        qn = qmul(grp_to_quat(xp[:3]), qs[0])
        self.q = qn / np.linalg.norm(qn)
        self.beta = xp[3:6]
        self.bm = xp[6:9]
        self.P = Pp
