"""USQUE on filterpy's ``UnscentedKalmanFilter``: an independent reference and a speed baseline.

filterpy is a test/benchmark dependency only (``pip install .[test]``). The error state, the
sigma points (``JulierSigmaPoints`` with ``kappa = lambda``: same weights and the same Cholesky
columns as the kernel) and the update are filterpy's; USQUE's attitude handling lives in ``fx``
and ``hx``:

* before ``predict`` the filter's P is set to ``P + Q`` (USQUE draws its sigma points from
  P + Q and adds Q again to P-, spec section 1);
* ``fx`` is called on the sigma points in order, the mean point first: it propagates
  ``q_i = dq(dp_i) (x) q_hat`` with ``w_meas - beta_i`` and returns the GRP relative to the
  propagated mean point;
* ``hx`` rebuilds ``q_i+`` from that GRP and predicts ``A(q_i+) b_ref + b_m,i``;
* after ``update`` the attitude is reset, ``dp <- 0``.

filterpy's ``predict`` re-draws the sigma points from the predicted (x, P) before ``update``
uses them (``UKF.py``: ``self.sigmas_f = self.points_fn.sigma_points(self.x, self.P)``); USQUE
predicts the measurements from the propagated points. So ``step`` calls filterpy's own
``compute_process_sigmas`` and ``unscented_transform`` and keeps the propagated points.

Adaptation is not reproduced here (it is checked against the NumPy reference in the tests).
"""

from __future__ import annotations

import numpy as np

from raukf_gym.quaternion import attitude_matrix, grp_to_quat, propagate_quat, quat_mult, quat_mult_conj, quat_to_grp


class FilterpyUSQUE:
    """One USQUE filter (UKF variant, fixed Q) built on filterpy."""

    def __init__(self, q0: np.ndarray, P0: np.ndarray, Q: np.ndarray, R: np.ndarray, lam: float, dt: float):
        from filterpy.kalman import JulierSigmaPoints, UnscentedKalmanFilter

        self.dt = dt
        self.q_hat = np.array(q0, dtype=float)
        self.q0p = np.empty(4)
        self._w = np.zeros(3)
        self._b_ref = np.zeros(3)
        self._first = True
        points = JulierSigmaPoints(9, kappa=lam)
        self.ukf = UnscentedKalmanFilter(dim_x=9, dim_z=3, dt=dt, hx=self._hx, fx=self._fx, points=points)
        self.ukf.x = np.zeros(9)
        self.ukf.P = np.array(P0, dtype=float)
        self.ukf.Q = np.array(Q, dtype=float)
        self.ukf.R = np.array(R, dtype=float)
        self._tmp = np.empty(4)
        self._tmp2 = np.empty(4)
        self._dp = np.empty(3)

    def _fx(self, x, dt):
        grp_to_quat(np.ascontiguousarray(x[:3]), self._tmp)
        quat_mult(self._tmp, self.q_hat, self._tmp2)
        qp = np.empty(4)
        propagate_quat(self._tmp2, self._w - x[3:6], dt, qp)
        out = np.array(x, dtype=float)
        if self._first:
            self.q0p[:] = qp
            self._first = False
            out[:3] = 0.0
        else:
            quat_mult_conj(qp, self.q0p, self._tmp)
            quat_to_grp(self._tmp, self._dp)
            out[:3] = self._dp
        return out

    def _hx(self, x):
        grp_to_quat(np.ascontiguousarray(x[:3]), self._tmp)
        quat_mult(self._tmp, self.q0p, self._tmp2)
        A = np.empty((3, 3))
        attitude_matrix(self._tmp2, A)
        return A @ self._b_ref + x[6:9]

    def step(self, w_meas: np.ndarray, y: np.ndarray, b_ref: np.ndarray) -> None:
        ukf = self.ukf
        self._w = np.asarray(w_meas, dtype=float)
        self._b_ref = np.asarray(b_ref, dtype=float)
        from filterpy.kalman import unscented_transform

        ukf.P = ukf.P + ukf.Q
        self._first = True
        ukf.compute_process_sigmas(self.dt, self._fx)
        sig = ukf.sigmas_f.copy()
        ukf.x, ukf.P = unscented_transform(sig, ukf.Wm, ukf.Wc, ukf.Q, ukf.x_mean, ukf.residual_x)
        ukf.sigmas_f = sig
        if np.all(np.isfinite(y)):
            ukf.update(np.asarray(y, dtype=float))
        grp_to_quat(np.ascontiguousarray(ukf.x[:3]), self._tmp)
        quat_mult(self._tmp, self.q0p, self._tmp2)
        self.q_hat = self._tmp2 / np.linalg.norm(self._tmp2)
        ukf.x[:3] = 0.0

    @property
    def beta(self) -> np.ndarray:
        return self.ukf.x[3:6]

    @property
    def bm(self) -> np.ndarray:
        return self.ukf.x[6:9]

    @property
    def P(self) -> np.ndarray:
        return self.ukf.P
