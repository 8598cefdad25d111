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

    def __init__(self, q, P, Q, R, lam, dt, q_adapt=False, r_adapt=False, gamma=0.01, threshold=11.34, mu=15, floors=(1e-16, 1e-22, 1e-6), ceilings=None):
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
        self.ceilings = np.full(9, np.inf) if ceilings is None else np.asarray(ceilings, float)  # of diag Q
        self.innovations: list[np.ndarray] = []
        self.nis = np.nan
        self.fault = False
        self.last = {}  # what the fault-isolation reference needs of the last step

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
        self.last = {"have_meas": bool(np.all(np.isfinite(y))), "bm_prior": self.bm.copy(), "y": y, "b_ref": b_ref}
        if not np.all(np.isfinite(y)):
            xp, Pp, dx = xm, Pm, np.zeros(n)
        else:
            Y = np.column_stack([attitude_matrix(qs[i]) @ b_ref + Xp[6:9, i] for i in range(2 * n + 1)])
            ym = Y @ W
            DY = Y - ym[:, None]
            Pyy = DY @ np.diag(W) @ DY.T
            Pxy = D @ np.diag(W) @ DY.T
            e = y - ym
            self.last.update(e=e, S=Pyy + self.R, y_hat=ym)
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
            self.last.update(K=K, w=w_meas - self.beta)  # the rate with the prior bias estimate, as the kernel
            xp = xm + dx
            Pp = Pm - K @ S @ K.T
            Pp = 0.5 * (Pp + Pp.T)
            if self.q_adapt:
                Qs = np.outer(dx, dx) + Pp - Pm + self.Q  # Q*, spec section 2
                Qn = self.gamma * Qs + (1 - self.gamma) * self.Q
                Qp = np.zeros((9, 9))
                for i in range(9):
                    Qp[i, i] = max(min(Qn[i, i], self.ceilings[i]), self.floors[i // 3])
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
        self.last["dx"] = dx


class ReferenceFaultIsolation:
    """The fault-isolation statistics, detector and bump of spec section 9 written from the
    formulas in plain NumPy (explicit H = [b x], numpy.linalg.solve), for one filter.

    ``step(k1, have_meas, e, S, y_hat, bm_prior, y, b_ref, dx, P)`` after the filter's update:
    ``S`` the innovation covariance with the nominal R, ``bm_prior`` the magnetometer-bias
    estimate before the update, ``dx`` the update's correction, ``P`` the committed covariance
    (bumped in place when ``on``). Returns a dict of what the step reports.
    """

    def __init__(self, cfg, dt, on):
        self.c, self.dt, self.on = cfg, dt, on
        self.lam = np.array([1.0 - dt / h for h in cfg.horizons_s])
        self.g = np.zeros((3, 3))
        self.M = np.zeros((3, 3, 3))
        self.M1 = np.zeros((3, 3, 3))
        self.ga = np.zeros((3, 3, 3))  # single-axis isolation: per horizon and magnetometer axis left out
        self.Ma = np.zeros((3, 3, 3, 3))
        self.d = np.zeros((3, 3))
        self.gp = np.zeros(3)
        self.mp = np.zeros(3)
        self.s2 = 1.0
        self.lock_until = 0
        self.next_ok = 0
        self.armed = -1
        self.suspect = False
        self.bank = {}  # the bias-step GLR's onset hypotheses by slot
        self.glr_armed = -1

    def _clear(self):
        self.g[:] = 0
        self.M[:] = 0
        self.M1[:] = 0
        self.ga[:] = 0
        self.Ma[:] = 0
        self.d[:] = 0
        self.armed = -1
        self.bank = {}
        self.glr_armed = -1

    def _glr(self, k1, b, Si, e, K, w, sig):
        """The bias-step GLR: every onset hypothesis carries the state-error responses Gamma (9 x 3) to
        a unit gyro-bias step and to a unit magnetometer-bias step, propagated with
        Phi = [[I - dt [w x], -dt I, 0], [0, I, 0], [0, 0, I]], seen through H = [[b x], 0, I] and
        corrected with the filter's gain."""
        c, dt = self.c, self.dt
        spacing = max(round(c.glr_spacing_s / dt), 1)
        if k1 % spacing == 0:
            start = {"gyro": np.vstack([np.zeros((3, 3)), np.eye(3), np.zeros((3, 3))]), "mag": np.vstack([np.zeros((6, 3)), np.eye(3)])}
            self.bank[(k1 // spacing) % c.glr_onsets] = {"age": 0, **{f: {"G": G, "h": np.zeros(3), "C": np.zeros((3, 3))} for f, G in start.items()}}
        Phi = np.eye(9)
        Phi[:3, :3] -= dt * skew(w)
        Phi[:3, 3:6] = -dt * np.eye(3)
        H = np.hstack([skew(b), np.zeros((3, 3)), np.eye(3)])
        best, best_slot = 0.0, None
        for slot in sorted(self.bank):
            hyp = self.bank[slot]
            z = {}
            for f in ("gyro", "mag"):
                sgn = hyp[f]
                sgn["G"] = Phi @ sgn["G"]
                G = H @ sgn["G"]
                sgn["h"] = sgn["h"] + G.T @ Si @ e
                sgn["C"] = sgn["C"] + G.T @ Si @ G
                sgn["G"] = sgn["G"] - K @ G
                A = sgn["C"] + c.eps * np.trace(sgn["C"]) / 3.0 * np.eye(3)
                z[f] = sgn["h"] @ np.linalg.solve(A, sgn["h"]) / sig**2
            hyp["age"] += 1
            if hyp["age"] >= round(c.glr_min_age_s / dt) and z["gyro"] > best and z["gyro"] - z["mag"] > c.glr_margin:
                best, best_slot = z["gyro"], slot
        return best, best_slot

    def step(self, k1, have_meas, e, S, y_hat, bm_prior, y, b_ref, dx, P, K=None, w=None):
        c = self.c
        out = {"z": np.zeros(3), "r": np.nan, "fired": False, "locked": False, "bump": 0.0, "glr": 0.0}
        sig = np.sqrt(max(self.s2, 1.0))
        indicated = not have_meas
        if have_meas:
            b = y_hat - bm_prior
            u = b / np.linalg.norm(b)
            r = (np.linalg.norm(y - bm_prior) - np.linalg.norm(b_ref)) / np.sqrt(u @ S @ u)
            out["r"] = r
            indicated = indicated or not abs(r) <= c.lock_sigma * sig
            self.gp = self.lam * self.gp + r / sig
            self.mp = self.lam**2 * self.mp + 1.0
            if np.max(self.gp**2 / self.mp) > c.lock_sigma**2:
                indicated = True
            if not indicated:
                self.s2 += self.dt / c.noise_horizon_s * (r * r - self.s2)
        if indicated:
            self.lock_until = k1 + round(c.lockout_s / self.dt)
            self.suspect = False
        if k1 < self.lock_until:
            self._clear()
            out["locked"] = True
            return out
        if not have_meas:
            return out
        H = skew(b)
        Si = np.linalg.inv(S)
        J = H.T @ Si @ H
        h = H.T @ Si @ e
        z = np.zeros(3)
        for j in range(3):
            lam = self.lam[j]
            self.g[j] = lam * self.g[j] + h
            self.d[j] = lam * self.d[j] + (1 - lam) * dx[:3]
            self.M[j] = lam**2 * self.M[j] + J
            self.M1[j] = lam * self.M1[j] + J
            if c.single_axis_level > 0:
                for a in range(3):  # the other two axes' rows of H and their own 2 x 2 covariance
                    keep = [i for i in range(3) if i != a]
                    Ha, Sai = H[keep], np.linalg.inv(S[np.ix_(keep, keep)])
                    self.ga[j, a] = lam * self.ga[j, a] + Ha.T @ Sai @ e[keep]
                    self.Ma[j, a] = lam**2 * self.Ma[j, a] + Ha.T @ Sai @ Ha
            A = self.M[j] + c.eps * np.trace(self.M[j]) / 3.0 * np.eye(3)
            z[j] = self.g[j] @ np.linalg.solve(A, self.g[j]) / sig**2
        out["z"] = z
        jmax = int(np.argmax(z[c.detect_from_horizon :])) + c.detect_from_horizon
        zmax = z[jmax]
        thr = self.threshold
        if zmax > c.arm_fraction * thr:
            if self.armed < 0:
                self.armed = k1
        else:
            self.armed = -1
        zg, slot = self._glr(k1, b, Si, e, K, w, sig) if c.glr else (0.0, None)
        out["glr"] = zg
        if c.glr:
            if zg > c.arm_fraction * c.glr_threshold:
                if self.glr_armed < 0:
                    self.glr_armed = k1
            else:
                self.glr_armed = -1
        by_window, by_glr = zmax > thr, c.glr and zg > c.glr_threshold
        if k1 < round(c.start_s / self.dt) or k1 < self.next_ok or not (by_window or by_glr):
            return out
        armed = self.armed if by_window else self.glr_armed
        if k1 - armed < round(c.min_rise_s / self.dt) and not self.suspect:
            self.lock_until = k1 + round(c.suspect_lockout_s / self.dt)
            self.suspect = True
            self._clear()
            return out
        if c.single_axis_level > 0:
            for a in range(3):
                Aa = self.Ma[jmax, a] + c.eps * np.trace(self.Ma[jmax, a]) / 3.0 * np.eye(3)
                if self.ga[jmax, a] @ np.linalg.solve(Aa, self.ga[jmax, a]) / sig**2 < c.single_axis_level * thr:
                    return out
        self.suspect = False
        if not by_window:  # the GLR's response: sized from its estimate of the bias step
            hyp = self.bank[slot]["gyro"]
            beta_hat = np.linalg.solve(hyp["C"] + c.eps * np.trace(hyp["C"]) / 3.0 * np.eye(3), hyp["h"])
            err = hyp["G"] @ beta_hat
            sigma = min(c.bump_gain * np.linalg.norm(err[3:6]), c.bump_cap_deg_h * np.pi / 180 / 3600)
            out["fired"] = True
            self.next_ok = k1 + round(c.refractory_s / self.dt)
            if self.on and sigma > 0:
                P[:3, :3] += (c.attitude_bump_gain * np.linalg.norm(err[:3])) ** 2 * np.eye(3)
                P[3:6, 3:6] += sigma**2 * np.eye(3)
                out["bump"] = sigma
            self._clear()
            return out
        rate = np.linalg.norm(self.d[jmax]) / self.dt
        sigma = min(c.bump_gain * rate, c.bump_cap_deg_h * np.pi / 180 / 3600)
        out["fired"] = True
        self.next_ok = k1 + round(c.refractory_s / self.dt)
        if self.on and sigma > 0:
            A1 = self.M1[jmax] + c.eps * np.trace(self.M1[jmax]) / 3.0 * np.eye(3)
            th = np.linalg.solve(A1, self.g[jmax])
            drift = rate * self.dt / (1.0 - self.lam[jmax])
            s_att = c.attitude_bump_gain * np.sqrt(th @ th + drift**2)
            P[:3, :3] += s_att**2 * np.eye(3)
            P[3:6, 3:6] += sigma**2 * np.eye(3)
            out["bump"] = sigma
        self._clear()
        return out

    @property
    def threshold(self):
        return self.c.threshold
