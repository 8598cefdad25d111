"""Geomagnetic reference field along the orbit.

* ``igrf``: IGRF-14, Gauss coefficients from the ``ppigrf`` package (its ``IGRF14.shc`` file,
  linearly interpolated in time to the epoch, as ``ppigrf`` does). Two evaluators:
  ``backend="numba"`` (default, a compiled spherical-harmonic sum) and ``backend="ppigrf"``
  (``ppigrf.igrf_gc`` itself). ``tests/sim/test_field.py`` shows they agree to 1e-6 nT.
* ``dipole``: the tilted centred dipole (the degree-1 terms of the same model). Used on the filter
  side as a model-mismatch option.

The field is evaluated at the epoch's coefficients for the whole episode: secular variation is
about 100 nT per year, 0.1 nT over a 40000 s run, far below the 300 nT sensor noise.
Results are cached per orbit (same orbit, grid and model -> same array).
"""

from __future__ import annotations

import datetime as _dt
import functools

import numpy as np
from numba import njit

from raukf_gym.sim.orbit import OrbitParams, eci_to_ecef_angle_rad, orbit_positions_eci_km, rotate_z

IGRF_REFERENCE_RADIUS_KM = 6371.2
IGRF_MAX_DEGREE = 13
FIELD_MODELS = ("igrf", "dipole")
FIELD_BACKENDS = ("numba", "ppigrf")


def _seconds(t: _dt.datetime) -> float:
    """Seconds since 1970-01-01 of a naive (UTC) datetime."""
    return (t - _dt.datetime(1970, 1, 1)).total_seconds()


@functools.lru_cache(maxsize=1)
def _shc_table():
    import ppigrf

    g, h = ppigrf.ppigrf.read_shc()
    times = np.array([_seconds(t) for t in g.index.to_pydatetime()])
    return times, list(g.columns), g.values.astype(float), h.values.astype(float)


def igrf_coefficients(date: _dt.datetime, max_degree: int = IGRF_MAX_DEGREE):
    """Schmidt semi-normalised Gauss coefficients ``g, h: (N+1, N+1)`` [nT] at ``date`` (naive UTC)."""
    times, keys, gv, hv = _shc_table()
    ts = _seconds(date)
    if not times[0] <= ts <= times[-1]:
        first = _dt.datetime(1970, 1, 1) + _dt.timedelta(seconds=float(times[0]))
        last = _dt.datetime(1970, 1, 1) + _dt.timedelta(seconds=float(times[-1]))
        raise ValueError(
            f"epoch {date.isoformat()} outside the IGRF-14 coefficient range [{first.date()}, {last.date()}]"
        )
    j = int(np.clip(np.searchsorted(times, ts, side="right") - 1, 0, len(times) - 2))
    w = (ts - times[j]) / (times[j + 1] - times[j])
    gi = gv[j] + w * (gv[j + 1] - gv[j])
    hi = hv[j] + w * (hv[j + 1] - hv[j])
    g = np.zeros((max_degree + 1, max_degree + 1))
    h = np.zeros((max_degree + 1, max_degree + 1))
    for c, (n, m) in enumerate(keys):
        if n <= max_degree:
            g[n, m] = gi[c]
            h[n, m] = hi[c]
    return g, h


@njit(cache=True)
def _schmidt_legendre(theta_rad, nmax, P, dP):
    """Schmidt semi-normalised P_nm(cos theta) and dP_nm/dtheta, same recursion as ppigrf."""
    st = np.sin(theta_rad)
    ct = np.cos(theta_rad)
    for n in range(nmax + 1):
        for m in range(nmax + 1):
            P[n, m] = 0.0
            dP[n, m] = 0.0
    P[0, 0] = 1.0
    for n in range(1, nmax + 1):
        for m in range(n + 1):
            if n == m:
                P[n, n] = st * P[n - 1, m - 1]
                dP[n, n] = st * dP[n - 1, m - 1] + ct * P[n - 1, n - 1]
            elif n == 1:
                P[n, m] = ct * P[n - 1, m]
                dP[n, m] = ct * dP[n - 1, m] - st * P[n - 1, m]
            else:
                k = ((n - 1) ** 2 - m**2) / ((2.0 * n - 1.0) * (2.0 * n - 3.0))
                P[n, m] = ct * P[n - 1, m] - k * P[n - 2, m]
                dP[n, m] = ct * dP[n - 1, m] - st * P[n - 1, m] - k * dP[n - 2, m]
    # Schmidt normalisation factors
    S = np.zeros((nmax + 1, nmax + 1))
    S[0, 0] = 1.0
    for n in range(1, nmax + 1):
        S[n, 0] = S[n - 1, 0] * (2.0 * n - 1.0) / n
        for m in range(1, n + 1):
            f = 2.0 if m == 1 else 1.0
            S[n, m] = S[n, m - 1] * np.sqrt((n - m + 1.0) * f / (n + m))
    for n in range(1, nmax + 1):
        for m in range(n + 1):
            P[n, m] *= S[n, m]
            dP[n, m] *= S[n, m]


@njit(cache=True, nogil=True)
def sh_field_ecef_nT(r_ecef_km, g, h, out):
    """Internal field ``B_E`` [nT] at ECEF positions ``r_ecef_km: (N, 3)`` -> ``out: (N, 3)``."""
    nmax = g.shape[0] - 1
    P = np.zeros((nmax + 1, nmax + 1))
    dP = np.zeros((nmax + 1, nmax + 1))
    cosm = np.zeros(nmax + 1)
    sinm = np.zeros(nmax + 1)
    a = IGRF_REFERENCE_RADIUS_KM
    for i in range(r_ecef_km.shape[0]):
        x, y, z = r_ecef_km[i, 0], r_ecef_km[i, 1], r_ecef_km[i, 2]
        r = np.sqrt(x * x + y * y + z * z)
        theta = np.arccos(z / r)
        phi = np.arctan2(y, x)
        _schmidt_legendre(theta, nmax, P, dP)
        for m in range(nmax + 1):
            cosm[m] = np.cos(m * phi)
            sinm[m] = np.sin(m * phi)
        br = 0.0
        bt = 0.0
        bp = 0.0
        ar = a / r
        arn = ar * ar  # (a/r)^(n+2) starts at n = 0
        for n in range(1, nmax + 1):
            arn *= ar
            for m in range(n + 1):
                gc = g[n, m] * cosm[m] + h[n, m] * sinm[m]
                br += arn * (n + 1) * P[n, m] * gc
                bt -= arn * dP[n, m] * gc
                bp -= arn * m * P[n, m] * (h[n, m] * cosm[m] - g[n, m] * sinm[m])
        st = np.sin(theta)
        bp /= st
        ct = np.cos(theta)
        cp = np.cos(phi)
        sp = np.sin(phi)
        out[i, 0] = br * st * cp + bt * ct * cp - bp * sp
        out[i, 1] = br * st * sp + bt * ct * sp + bp * cp
        out[i, 2] = br * ct - bt * st


def field_ecef_nT(
    r_ecef_km: np.ndarray,
    date: _dt.datetime,
    model: str = "igrf",
    backend: str = "numba",
    max_degree: int = IGRF_MAX_DEGREE,
) -> np.ndarray:
    """Geomagnetic field [nT] in ECEF at ECEF positions ``(N, 3)`` [km]."""
    if model not in FIELD_MODELS:
        raise ValueError(f"field model {model!r} not in {FIELD_MODELS}")
    if backend not in FIELD_BACKENDS:
        raise ValueError(f"field backend {backend!r} not in {FIELD_BACKENDS}")
    degree = 1 if model == "dipole" else int(max_degree)
    r_ecef_km = np.ascontiguousarray(r_ecef_km, dtype=float)
    if backend == "ppigrf":
        import ppigrf

        r = np.linalg.norm(r_ecef_km, axis=1)
        theta = np.degrees(np.arccos(r_ecef_km[:, 2] / r))
        phi = np.degrees(np.arctan2(r_ecef_km[:, 1], r_ecef_km[:, 0]))
        br, bt, bp = (c[0] for c in ppigrf.igrf_gc(r, theta, phi, date, max_degree=degree))
        th, ph = np.radians(theta), np.radians(phi)
        st, ct, sp, cp = np.sin(th), np.cos(th), np.sin(ph), np.cos(ph)
        return np.stack(
            [br * st * cp + bt * ct * cp - bp * sp, br * st * sp + bt * ct * sp + bp * cp, br * ct - bt * st],
            axis=-1,
        )
    g, h = igrf_coefficients(date, degree)
    out = np.empty_like(r_ecef_km)
    sh_field_ecef_nT(r_ecef_km, g, h, out)
    return out


@functools.lru_cache(maxsize=32)
def _orbit_field_cached(orbit: OrbitParams, n_samples: int, dt_s: float, model: str, backend: str, degree: int):
    t = np.arange(n_samples) * dt_s
    r_eci = orbit_positions_eci_km(orbit, t)
    theta = eci_to_ecef_angle_rad(orbit, t)
    r_ecef = rotate_z(r_eci, theta)
    b_ecef = field_ecef_nT(r_ecef, orbit.epoch_datetime(), model, backend, degree)
    b_eci = rotate_z(b_ecef, -theta)
    r_eci.setflags(write=False)
    b_eci.setflags(write=False)
    return r_eci, b_eci


def orbit_field_eci_nT(
    orbit: OrbitParams,
    n_samples: int,
    dt_s: float,
    model: str = "igrf",
    backend: str = "numba",
    max_degree: int = IGRF_MAX_DEGREE,
):
    """Positions [km] and field [nT], both in ``I``, at ``t = k dt`` for ``k < n_samples``.

    Cached per (orbit, grid, model); the returned arrays are read-only.
    """
    return _orbit_field_cached(orbit, int(n_samples), float(dt_s), model, backend, int(max_degree))
