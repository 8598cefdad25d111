"""Geomagnetic field: numba IGRF evaluator vs ppigrf, independent potential/dipole checks, orbit cache,
coefficients, and the ECI/ECEF handling."""

from __future__ import annotations

import dataclasses
import datetime as dt
import math

import numpy as np
import pytest
from scipy.special import lpmv

from raukf_gym.sim.field import (
    IGRF_REFERENCE_RADIUS_KM,
    field_ecef_nT,
    igrf_coefficients,
    orbit_field_eci_nT,
)
from raukf_gym.sim.orbit import (
    OMEGA_EARTH_RAD_S,
    R_EARTH_KM,
    OrbitParams,
    eci_to_ecef_angle_rad,
    gmst_rad,
    orbit_positions_eci_km,
    rotate_z,
)

EPOCH = dt.datetime(2025, 1, 1)


def random_points(rng, n, alt_lo=300.0, alt_hi=1500.0, polar=True):
    """ECEF points [km] at 300-1500 km altitude, uniform on the sphere plus near-polar colatitudes."""
    r = R_EARTH_KM + rng.uniform(alt_lo, alt_hi, n)
    colat = np.degrees(np.arccos(rng.uniform(-1.0, 1.0, n)))
    if polar:
        # near (not at) the poles: 1e-3 .. 1 deg from either pole
        k = n // 4
        near = 10.0 ** rng.uniform(-3.0, 0.0, k)
        colat[:k] = np.where(rng.random(k) < 0.5, near, 180.0 - near)
    lon = rng.uniform(-180.0, 180.0, n)
    th, ph = np.radians(colat), np.radians(lon)
    return np.stack([r * np.sin(th) * np.cos(ph), r * np.sin(th) * np.sin(ph), r * np.cos(th)], axis=-1)


def spherical_components(x, b):
    """(B_r, B_theta, B_phi) of ECEF vectors b at ECEF positions x."""
    r = np.linalg.norm(x, axis=1)
    th = np.arccos(x[:, 2] / r)
    ph = np.arctan2(x[:, 1], x[:, 0])
    st, ct, sp, cp = np.sin(th), np.cos(th), np.sin(ph), np.cos(ph)
    e_r = np.stack([st * cp, st * sp, ct], -1)
    e_t = np.stack([ct * cp, ct * sp, -st], -1)
    e_p = np.stack([-sp, cp, np.zeros_like(sp)], -1)
    return np.sum(b * e_r, 1), np.sum(b * e_t, 1), np.sum(b * e_p, 1)


# ---------------------------------------------------------------------------------------------
# numba evaluator vs ppigrf
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["igrf", "dipole"])
@pytest.mark.parametrize("date", [EPOCH, dt.datetime(2023, 6, 15, 12), dt.datetime(1965, 3, 1)])
def test_numba_matches_ppigrf_backend(model, date):
    x = random_points(np.random.default_rng(1), 400)
    a = field_ecef_nT(x, date, model, "numba")
    b = field_ecef_nT(x, date, model, "ppigrf")
    assert np.all(np.isfinite(a))
    assert np.max(np.abs(a - b)) < 1e-6
    assert np.max(np.linalg.norm(a, axis=1)) > 1e4  # a real field, not two zero arrays


@pytest.mark.parametrize("degree", [13, 1])
def test_numba_matches_ppigrf_spherical_components(degree):
    """Against ppigrf.igrf_gc directly (not through field.py's own spherical -> ECEF conversion)."""
    import ppigrf

    x = random_points(np.random.default_rng(2), 200)
    model = "igrf" if degree == 13 else "dipole"
    b = field_ecef_nT(x, EPOCH, model, "numba")
    r = np.linalg.norm(x, axis=1)
    theta = np.degrees(np.arccos(x[:, 2] / r))
    phi = np.degrees(np.arctan2(x[:, 1], x[:, 0]))
    br, bt, bp = (c[0] for c in ppigrf.igrf_gc(r, theta, phi, EPOCH, max_degree=degree))
    mr, mt, mp = spherical_components(x, b)
    np.testing.assert_allclose(mr, br, rtol=0, atol=1e-6)
    np.testing.assert_allclose(mt, bt, rtol=0, atol=1e-6)
    np.testing.assert_allclose(mp, bp, rtol=0, atol=1e-6)


def test_dipole_matches_cartesian_dipole_formula():
    """Degree 1: B = a^3 (3 (m.r^) r^ - m) / r^3 with m = (g11, h11, g10); independent of any Legendre code."""
    g, h = igrf_coefficients(EPOCH, 1)
    a = IGRF_REFERENCE_RADIUS_KM
    m = np.array([g[1, 1], h[1, 1], g[1, 0]])
    x = random_points(np.random.default_rng(3), 300)
    r = np.linalg.norm(x, axis=1, keepdims=True)
    u = x / r
    expected = a**3 * (3.0 * (u @ m)[:, None] * u - m) / r**3
    # 1e-6 nT: the spherical form divides by sin(colatitude), which costs digits 1e-3 deg from a pole
    np.testing.assert_allclose(field_ecef_nT(x, EPOCH, "dipole"), expected, rtol=0, atol=1e-6)


def test_degree13_is_minus_gradient_of_potential():
    """B = -grad V, V = a sum (a/r)^(n+1) (g cos m phi + h sin m phi) P_n^m (Schmidt, via scipy.special.lpmv)."""
    g, h = igrf_coefficients(EPOCH)
    a = IGRF_REFERENCE_RADIUS_KM

    def V(p):
        r = np.linalg.norm(p)
        ct = p[2] / r
        ph = math.atan2(p[1], p[0])
        s = 0.0
        for n in range(1, 14):
            for m in range(n + 1):
                P = lpmv(m, n, ct) * (-1.0) ** m  # remove the Condon-Shortley phase
                if m > 0:
                    P *= math.sqrt(2.0 * math.factorial(n - m) / math.factorial(n + m))
                s += a * (a / r) ** (n + 1) * (g[n, m] * math.cos(m * ph) + h[n, m] * math.sin(m * ph)) * P
        return s

    x = random_points(np.random.default_rng(4), 8, polar=False)
    b = field_ecef_nT(x, EPOCH)
    step = 1e-3  # km
    for i in range(x.shape[0]):
        grad = np.array([(V(x[i] + step * e) - V(x[i] - step * e)) / (2 * step) for e in np.eye(3)])
        np.testing.assert_allclose(b[i], -grad, rtol=0, atol=2e-3)


def test_field_falls_off_with_altitude_like_dipole():
    """Along a radial line, |B| ~ r^-3 to within the non-dipole part."""
    u = np.array([0.3, -0.5, 0.6])
    u /= np.linalg.norm(u)
    x = np.outer(R_EARTH_KM + np.array([300.0, 1500.0]), u)
    b = np.linalg.norm(field_ecef_nT(x, EPOCH), axis=1)
    ratio = b[0] / b[1]
    dipole_ratio = ((R_EARTH_KM + 1500.0) / (R_EARTH_KM + 300.0)) ** 3
    assert abs(ratio / dipole_ratio - 1.0) < 0.1


# ---------------------------------------------------------------------------------------------
# coefficients and epoch range
# ---------------------------------------------------------------------------------------------


def test_igrf14_coefficients_2025():
    g, h = igrf_coefficients(EPOCH)
    assert g.shape == h.shape == (14, 14)
    assert abs(g[1, 0] - (-29350.0)) < 30.0
    assert abs(g[1, 1] - (-1410.3)) < 30.0
    assert abs(h[1, 1] - 4545.5) < 30.0
    assert np.all(h[:, 0] == 0.0)
    assert np.all(np.triu(g, 1) == 0.0) and np.all(np.triu(h, 1) == 0.0)  # m <= n only
    assert np.all(g[1:, 0] != 0.0)
    g1, h1 = igrf_coefficients(EPOCH, 1)
    assert g1.shape == (2, 2)
    np.testing.assert_array_equal(g1, g[:2, :2])


def test_igrf_coefficients_linear_in_time():
    g0, _ = igrf_coefficients(dt.datetime(2020, 1, 1))
    g1, _ = igrf_coefficients(dt.datetime(2025, 1, 1))
    mid = dt.datetime(2020, 1, 1) + (dt.datetime(2025, 1, 1) - dt.datetime(2020, 1, 1)) / 2
    gm, _ = igrf_coefficients(mid)
    np.testing.assert_allclose(gm, 0.5 * (g0 + g1), rtol=0, atol=1e-9)
    # secular variation of g10 is about +10 nT / yr in this epoch
    assert 0.0 < (g1[1, 0] - g0[1, 0]) / 5.0 < 20.0


@pytest.mark.parametrize("date", [dt.datetime(1899, 12, 31), dt.datetime(2030, 1, 2), dt.datetime(2100, 1, 1)])
def test_epoch_outside_range_raises(date):
    with pytest.raises(ValueError, match="outside"):
        igrf_coefficients(date)
    x = random_points(np.random.default_rng(0), 3)
    with pytest.raises(ValueError):
        field_ecef_nT(x, date)


def test_orbit_with_out_of_range_epoch_raises():
    orbit = dataclasses.replace(OrbitParams(), epoch="2031-06-01T00:00:00")
    with pytest.raises(ValueError):
        orbit_field_eci_nT(orbit, 10, 1.0)


@pytest.mark.parametrize("date", [dt.datetime(1900, 1, 1), dt.datetime(2030, 1, 1)])
def test_epoch_range_end_points_accepted(date):
    g, _ = igrf_coefficients(date)
    assert -32000.0 < g[1, 0] < -29000.0


def test_unknown_model_or_backend_raises():
    x = random_points(np.random.default_rng(0), 2)
    with pytest.raises(ValueError, match="model"):
        field_ecef_nT(x, EPOCH, model="quadrupole")
    with pytest.raises(ValueError, match="backend"):
        field_ecef_nT(x, EPOCH, backend="fortran")


# ---------------------------------------------------------------------------------------------
# along the orbit: magnitude, cache, ECI/ECEF
# ---------------------------------------------------------------------------------------------


def test_field_magnitude_along_default_orbit_is_leo_like():
    orbit = OrbitParams()
    n = int(2 * orbit.period_s)
    r, b = orbit_field_eci_nT(orbit, n, 1.0)
    assert r.shape == b.shape == (n, 3)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), R_EARTH_KM + 550.0, rtol=1e-12)
    mag = np.linalg.norm(b, axis=1)
    assert 15000.0 < mag.min() and mag.max() < 60000.0
    # a near-polar orbit passes both the weak equatorial field and the strong polar field
    assert mag.max() > 1.6 * mag.min()
    # the dipole model is the bulk of the field (up to ~50 % off over the South Atlantic anomaly)
    _, bd = orbit_field_eci_nT(orbit, n, 1.0, model="dipole")
    ratio = np.linalg.norm(bd, axis=1) / mag
    assert abs(np.mean(ratio) - 1.0) < 0.1
    assert np.max(np.abs(ratio - 1.0)) < 0.6


def test_orbit_field_cache_returns_same_read_only_arrays():
    orbit = dataclasses.replace(OrbitParams(), altitude_km=611.0)
    r1, b1 = orbit_field_eci_nT(orbit, 500, 2.0)
    r2, b2 = orbit_field_eci_nT(dataclasses.replace(OrbitParams(), altitude_km=611.0), 500, 2.0)  # equal, new object
    assert r1 is r2 and b1 is b2
    assert not r1.flags.writeable and not b1.flags.writeable
    with pytest.raises(ValueError):
        b1[0, 0] = 0.0
    # another grid, orbit or model is another entry
    _, b3 = orbit_field_eci_nT(orbit, 500, 1.0)
    _, b4 = orbit_field_eci_nT(dataclasses.replace(orbit, altitude_km=612.0), 500, 2.0)
    _, b5 = orbit_field_eci_nT(orbit, 500, 2.0, model="dipole")
    assert b3 is not b1 and b4 is not b1 and b5 is not b1
    assert not np.array_equal(b3, b1) and not np.array_equal(b4, b1) and not np.array_equal(b5, b1)
    # the grid is t = k dt: sample 2k at dt = 1 is sample k at dt = 2
    np.testing.assert_allclose(b3[::2], b1[:250], rtol=0, atol=1e-9)


def test_orbit_field_cache_backends_agree():
    orbit = dataclasses.replace(OrbitParams(), altitude_km=1200.0, inclination_deg=51.6)
    _, bn = orbit_field_eci_nT(orbit, 300, 10.0, backend="numba")
    _, bp = orbit_field_eci_nT(orbit, 300, 10.0, backend="ppigrf")
    assert np.max(np.abs(bn - bp)) < 1e-6


def test_earth_rotation_angle():
    orbit = OrbitParams()
    t = np.array([0.0, 1000.0, 86164.0905])
    th = eci_to_ecef_angle_rad(orbit, t)
    assert th[0] == orbit.gmst0_rad()
    np.testing.assert_allclose(th[1] - th[0], OMEGA_EARTH_RAD_S * 1000.0, rtol=1e-15)
    # one sidereal day is one turn
    assert abs((th[2] - th[0]) - 2.0 * np.pi) < 1e-6
    # GMST at J2000.0 is 280.46061837 deg (definition of the IAU 1982 expression)
    assert abs(gmst_rad(dt.datetime(2000, 1, 1, 12)) - np.radians(280.46061837)) < 1e-12


def test_gmst_against_iau2006_era_expression():
    """IAU 1982 GMST vs ERA-based GMST (IAU 2006): they differ by milliarcseconds."""
    for t in [dt.datetime(2025, 1, 1), dt.datetime(2010, 7, 4, 5, 6, 7), dt.datetime(1990, 12, 31, 23)]:
        d = (t - dt.datetime(2000, 1, 1, 12)).total_seconds() / 86400.0
        T = d / 36525.0
        era = 2.0 * np.pi * (0.7790572732640 + 1.00273781191135448 * d)
        gmst = era + np.radians((0.014506 + 4612.156534 * T + 1.3915817 * T**2) / 3600.0)
        diff = (gmst_rad(t) - gmst + np.pi) % (2.0 * np.pi) - np.pi
        assert abs(diff) < 2e-6


def test_rotate_z_is_passive_R3():
    ang = np.array([0.3, -1.2, 2.5])
    v = np.array([[1.0, 2.0, 3.0], [-0.5, 0.4, 0.1], [0.0, 1.0, -1.0]])
    out = rotate_z(v, ang)
    for k in range(3):
        c, s = np.cos(ang[k]), np.sin(ang[k])
        R3 = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        np.testing.assert_allclose(out[k], R3 @ v[k], atol=1e-15)
    np.testing.assert_allclose(rotate_z(out, -ang), v, atol=1e-15)


def test_eci_field_is_ecef_field_rotated_back():
    """At sample times, R3(theta) b_I equals the ECEF field at R3(theta) r_I (rotation written here)."""
    orbit = dataclasses.replace(OrbitParams(), raan_deg=40.0, arg_latitude_deg=15.0, epoch="2024-03-20T06:30:00")
    dt_s = 5.0
    n = 2000
    r_I, b_I = orbit_field_eci_nT(orbit, n, dt_s)
    idx = np.array([0, 1, 137, 999, 1999])
    t = idx * dt_s
    theta = orbit.gmst0_rad() + OMEGA_EARTH_RAD_S * t
    np.testing.assert_allclose(theta, eci_to_ecef_angle_rad(orbit, t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(r_I[idx], orbit_positions_eci_km(orbit, t), rtol=0, atol=1e-9)
    for k, th in zip(idx, theta):
        c, s = np.cos(th), np.sin(th)
        R3 = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        r_E = R3 @ r_I[k]
        b_E = field_ecef_nT(r_E[None], orbit.epoch_datetime(), backend="ppigrf")[0]
        np.testing.assert_allclose(R3 @ b_I[k], b_E, rtol=0, atol=1e-6)
        np.testing.assert_allclose(b_I[k], R3.T @ b_E, rtol=0, atol=1e-6)
    # the Earth turns under the orbit: ignoring the rotation would give a different field
    k = 1999
    b_wrong = field_ecef_nT(r_I[k][None], orbit.epoch_datetime())[0]
    assert np.linalg.norm(b_wrong - b_I[k]) > 1000.0


def test_orbit_positions_circular():
    orbit = dataclasses.replace(OrbitParams(), inclination_deg=51.6, raan_deg=30.0)
    t = np.linspace(0.0, orbit.period_s, 7)
    r = orbit_positions_eci_km(orbit, t)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), orbit.radius_km, rtol=1e-14)
    np.testing.assert_allclose(r[-1], r[0], atol=1e-8)  # one period closes the orbit
    # the orbit plane normal has the configured inclination
    nrm = np.cross(r[0], r[1])
    nrm /= np.linalg.norm(nrm)
    assert abs(np.degrees(np.arccos(nrm[2])) - 51.6) < 1e-9
    # ascending node direction at RAAN (arg. of latitude 0 at t = 0)
    np.testing.assert_allclose(r[0] / orbit.radius_km, [np.cos(np.radians(30.0)), np.sin(np.radians(30.0)), 0.0], atol=1e-14)
