"""Circular orbit and Earth rotation.

Frames: ``I`` is an Earth-centred inertial frame (mean equator and equinox of the epoch, to the
accuracy a GMST rotation gives); ``E`` is Earth-fixed (ECEF). The satellite position is analytic,
so any time (RK4 stages included) can be evaluated exactly.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass

import numpy as np
from numba import njit

from raukf_gym.validation import ConfigError, param

MU_EARTH_KM3_S2 = 398600.4418
R_EARTH_KM = 6378.137
OMEGA_EARTH_RAD_S = 7.2921150e-5


@dataclass(frozen=True)
class OrbitParams:
    """Circular orbit.

    altitude_km: [km] above the equatorial radius 6378.137 km.
    inclination_deg: [deg].
    raan_deg: [deg] right ascension of the ascending node at the epoch.
    arg_latitude_deg: [deg] argument of latitude at the epoch.
    epoch: ISO-8601 UTC time of t = 0 (sets GMST and the IGRF coefficients, 1900-2030).
    """

    altitude_km: float = param(550.0, lo=200.0, hi=2000.0, doc="[km] circular-orbit altitude")
    inclination_deg: float = param(97.6, lo=0.0, hi=180.0, doc="[deg] inclination")
    raan_deg: float = param(0.0, lo=-360.0, hi=360.0, doc="[deg] RAAN at the epoch")
    arg_latitude_deg: float = param(0.0, lo=-360.0, hi=360.0, doc="[deg] argument of latitude at the epoch")
    epoch: str = param("2025-01-01T00:00:00", doc="ISO-8601 UTC epoch of t = 0")

    def check(self, where: str) -> None:
        try:
            t = parse_epoch(self.epoch)
        except ValueError:
            raise ConfigError(f"{where}.epoch = {self.epoch!r} is not an ISO-8601 time") from None
        if not (_dt.datetime(1900, 1, 1) <= t <= _dt.datetime(2030, 1, 1)):
            raise ConfigError(f"{where}.epoch = {self.epoch!r} is out of range: allowed 1900-01-01 <= epoch <= 2030-01-01 (IGRF-14)")

    @property
    def radius_km(self) -> float:
        return R_EARTH_KM + self.altitude_km

    @property
    def mean_motion_rad_s(self) -> float:
        return float(np.sqrt(MU_EARTH_KM3_S2 / self.radius_km**3))

    @property
    def period_s(self) -> float:
        return 2.0 * np.pi / self.mean_motion_rad_s

    def epoch_datetime(self) -> _dt.datetime:
        return parse_epoch(self.epoch)

    def gmst0_rad(self) -> float:
        return gmst_rad(self.epoch_datetime())


def parse_epoch(epoch: str) -> _dt.datetime:
    t = _dt.datetime.fromisoformat(epoch.replace("Z", ""))
    if t.tzinfo is not None:
        t = t.astimezone(_dt.UTC).replace(tzinfo=None)
    return t


def gmst_rad(t_utc: _dt.datetime) -> float:
    """Greenwich mean sidereal time [rad] (IAU 1982, UT1 taken as UTC)."""
    j2000 = _dt.datetime(2000, 1, 1, 12, 0, 0)
    d = (t_utc - j2000).total_seconds() / 86400.0
    T = d / 36525.0
    deg = 280.46061837 + 360.98564736629 * d + 0.000387933 * T**2 - T**3 / 38710000.0
    return float(np.radians(deg % 360.0))


def orbit_constants(orbit: OrbitParams) -> tuple[np.ndarray, np.ndarray]:
    """``orbit_p = (radius_km, n_rad_s, incl_rad, raan_rad, u0_rad)`` and ``trig = (cos i, sin i,
    cos RAAN, sin RAAN)`` for :func:`position_eci_km`."""
    i, om = np.radians(orbit.inclination_deg), np.radians(orbit.raan_deg)
    orbit_p = np.array([orbit.radius_km, orbit.mean_motion_rad_s, i, om, np.radians(orbit.arg_latitude_deg)])
    return orbit_p, np.array([np.cos(i), np.sin(i), np.cos(om), np.sin(om)])


@njit(cache=True, inline="always")
def position_eci_km(t, orbit_p, trig, out):
    """Satellite position in ``I`` [km] at time ``t`` [s] (compiled; the angle terms of the
    inclination and RAAN precomputed in ``trig``, see :func:`orbit_constants`)."""
    u = orbit_p[4] + orbit_p[1] * t
    cu = np.cos(u)
    su = np.sin(u)
    r = orbit_p[0]
    out[0] = r * (trig[2] * cu - trig[3] * su * trig[0])
    out[1] = r * (trig[3] * cu + trig[2] * su * trig[0])
    out[2] = r * (su * trig[1])


def orbit_positions_eci_km(orbit: OrbitParams, t_s: np.ndarray) -> np.ndarray:
    """Positions ``(N, 3)`` [km] in ``I`` at times ``t_s`` ``(N,)``."""
    u = np.radians(orbit.arg_latitude_deg) + orbit.mean_motion_rad_s * np.asarray(t_s, float)
    i = np.radians(orbit.inclination_deg)
    om = np.radians(orbit.raan_deg)
    r = orbit.radius_km
    cu, su = np.cos(u), np.sin(u)
    return r * np.stack(
        [
            np.cos(om) * cu - np.sin(om) * su * np.cos(i),
            np.sin(om) * cu + np.cos(om) * su * np.cos(i),
            su * np.sin(i),
        ],
        axis=-1,
    )


def eci_to_ecef_angle_rad(orbit: OrbitParams, t_s: np.ndarray) -> np.ndarray:
    """Earth rotation angle ``theta(t)`` [rad]: ``r_E = R3(theta) r_I``."""
    return orbit.gmst0_rad() + OMEGA_EARTH_RAD_S * np.asarray(t_s, float)


def rotate_z(v: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Passive rotation ``R3(angle) v`` applied row-wise: ``v: (N, 3)``, ``angle: (N,)``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    out = np.empty_like(v)
    out[:, 0] = c * v[:, 0] + s * v[:, 1]
    out[:, 1] = -s * v[:, 0] + c * v[:, 1]
    out[:, 2] = v[:, 2]
    return out


def lvlh_quaternion(r_eci_km: np.ndarray, v_eci_km_s: np.ndarray) -> np.ndarray:
    """Quaternion of the LVLH frame (x along track, y opposite the orbit normal, z nadir)."""
    from raukf_gym.quaternion import quat_from_matrix

    z = -r_eci_km / np.linalg.norm(r_eci_km)
    y = -np.cross(r_eci_km, v_eci_km_s)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return quat_from_matrix(np.stack([x, y, z]))  # rows: body axes in I
