"""Scenario configuration: everything the truth simulation needs, validated on load."""

from __future__ import annotations

import math
from dataclasses import dataclass

from raukf_gym.sim.faults import FaultConfig
from raukf_gym.sim.field import FIELD_BACKENDS, FIELD_MODELS, IGRF_MAX_DEGREE
from raukf_gym.sim.orbit import OrbitParams
from raukf_gym.validation import ConfigError, param

SQRT10 = math.sqrt(10.0)


@dataclass(frozen=True)
class FieldConfig:
    """Geomagnetic field models for the truth and for the filter's reference vector."""

    truth_model: str = param("igrf", choices=FIELD_MODELS, doc="field that produces the readings")
    filter_model: str = param(
        "igrf", choices=FIELD_MODELS, doc="field the filter predicts with; 'dipole' = model mismatch"
    )
    backend: str = param("numba", choices=FIELD_BACKENDS, doc="IGRF evaluator (both use ppigrf's IGRF-14 coefficients)")
    max_degree: int = param(IGRF_MAX_DEGREE, lo=1, hi=IGRF_MAX_DEGREE, doc="highest IGRF degree")


@dataclass(frozen=True)
class SpacecraftConfig:
    """Rigid body and its initial state."""

    inertia_kg_m2: tuple[float, ...] = param(
        (0.055, 0.055, 0.017), lo=0.0, lo_open=True, hi=1e4, length=3, doc="[kg m^2] principal inertia"
    )
    initial_attitude: str = param(
        "lvlh", choices=("lvlh", "random"), doc="body aligned with LVLH at t = 0, or uniformly random per seed"
    )
    # Assumed (paper silent): nadir pointing, body aligned with LVLH at t = 0 and turning at about
    # the orbit rate (-1.1e-3 rad/s about body y; n = 1.0948e-3 rad/s at 550 km, so the body
    # librates within ~0.2 deg of LVLH under gravity gradient). Sensitivity
    # (results/benchmark/sensitivity.md): with a slow tumble (0.001, -0.0011, 0.002) rad/s the
    # UKF and RAUKF barely change, but the oracle (tiny analytic Q, no inflation) becomes
    # overconfident in the 30 deg start-up and converges to a wrong magnetometer bias.
    initial_rate_rad_s: tuple[float, ...] = param(
        (0.0, -0.0011, 0.0), lo=-1.0, hi=1.0, length=3, doc="[rad/s] omega_BI_B at t = 0"
    )
    gravity_gradient: bool = param(True, doc="gravity-gradient torque on/off")
    substeps: int = param(1, lo=1, hi=1000, doc="RK4 steps per sample interval")


@dataclass(frozen=True)
class GyroConfig:
    """Farrenkopf gyro model: w_meas = w + beta + eta_v, beta_dot = eta_u."""

    # Assumed: the OCR is unreadable; Crassidis & Markley (2003) values.
    sigma_v_rad_s05: float = param(SQRT10 * 1e-7, lo=0.0, hi=1e-2, doc="[rad/s^(1/2)] angle random walk")
    sigma_u_rad_s15: float = param(SQRT10 * 1e-10, lo=0.0, hi=1e-4, doc="[rad/s^(3/2)] bias random walk")
    # Assumed: about 0.1 deg/h per axis.
    initial_bias_deg_h: tuple[float, ...] = param(
        (0.1, 0.1, 0.1), lo=-3600.0, hi=3600.0, length=3, doc="[deg/h] true gyro bias at t = 0"
    )


@dataclass(frozen=True)
class MagnetometerConfig:
    """Magnetometer: B_meas = A(q) B_ref + b_m + eta_m."""

    sigma_nT: float = param(300.0, lo=0.0, lo_open=True, hi=1e5, doc="[nT] white noise (paper)")
    # Paper digits [0.14 0.019 0.37] x 10^4 nT; the power of ten is assumed (spec section 5).
    bias_nT: tuple[float, ...] = param((1400.0, 190.0, 3700.0), lo=-1e5, hi=1e5, length=3, doc="[nT] constant bias")


@dataclass(frozen=True)
class InitialErrorConfig:
    """Initial attitude-estimate error (3-2-1 angles of q_est (x) q_true^-1)."""

    roll_deg: float = param(25.0, lo=-180.0, hi=180.0, doc="[deg] about body x")
    pitch_deg: float = param(30.0, lo=-180.0, hi=180.0, doc="[deg] about body y")
    yaw_deg: float = param(25.0, lo=-180.0, hi=180.0, doc="[deg] about body z")


@dataclass(frozen=True)
class ScenarioConfig:
    """One simulated episode: orbit, field, spacecraft, sensors, initial error and faults."""

    duration_s: float = param(40000.0, lo=0.0, lo_open=True, hi=1e7, doc="[s] episode length")
    dt_s: float = param(1.0, lo=0.01, hi=60.0, doc="[s] sample time (gyro and magnetometer)")
    orbit: OrbitParams = param(default_factory=OrbitParams)
    field: FieldConfig = param(default_factory=FieldConfig)
    spacecraft: SpacecraftConfig = param(default_factory=SpacecraftConfig)
    gyro: GyroConfig = param(default_factory=GyroConfig)
    magnetometer: MagnetometerConfig = param(default_factory=MagnetometerConfig)
    initial_error: InitialErrorConfig = param(default_factory=InitialErrorConfig)
    faults: tuple[FaultConfig, ...] = param(default_factory=tuple, doc="fault list (sim/faults.py)")

    @property
    def n_steps(self) -> int:
        """Number of sample intervals N (N + 1 samples, t = 0 .. duration)."""
        return int(round(self.duration_s / self.dt_s))

    def check(self, where: str) -> None:
        n = self.duration_s / self.dt_s
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ConfigError(
                f"{where}.duration_s = {self.duration_s} must be a whole number of dt_s = {self.dt_s} samples"
            )
        for i, f in enumerate(self.faults):
            if f.t_start_s >= self.duration_s:
                raise ConfigError(
                    f"{where}.faults[{i}].t_start_s = {f.t_start_s} is out of range: allowed 0 <= t_start_s < "
                    f"duration_s = {self.duration_s}"
                )
