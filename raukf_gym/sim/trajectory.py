"""Whole-episode truth trajectories from (scenario, seed), reproducible bit for bit.

The truth does not depend on the filter, so an episode is generated in one go at reset. A
:class:`Trajectory` holds ``T`` episodes of ``N`` intervals (``N + 1`` samples, ``t_k = k dt``)
with a leading batch axis; the filter kernel reads rows of it directly.

Random streams: ``SeedSequence(seed)`` spawns independent streams for the initial attitude, the
gyro, the magnetometer and the faults, so two scenarios that differ only in their faults get the
same sensor noise for the same seed (paired Monte-Carlo).
"""

from __future__ import annotations

import dataclasses
import io
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from raukf_gym.atomic import write_bytes_atomic
from raukf_gym.quaternion import quat_from_euler321, quat_mult, rotate
from raukf_gym.sim.attitude import integrate_attitude
from raukf_gym.sim.faults import DEG_H_TO_RAD_S, apply_mag_faults, gyro_bias_offsets
from raukf_gym.sim.field import orbit_field_eci_nT
from raukf_gym.sim.orbit import lvlh_quaternion, orbit_constants
from raukf_gym.sim.scenario import ScenarioConfig

#: Arrays of a trajectory file, with shapes (no batch axis), units and frames (README table).
TRAJECTORY_ARRAYS = {
    "t_s": ("(N+1,)", "s", "sample times t_k = k dt"),
    "q_BI_true": ("(N+1, 4)", "-", "true attitude quaternion, body B relative to inertial I, scalar last"),
    "omega_BI_B_rad_s": ("(N+1, 3)", "rad/s", "true body rate relative to I, in B"),
    "r_I_km": ("(N+1, 3)", "km", "satellite position in I"),
    "b_ref_I_nT": ("(N+1, 3)", "nT", "true geomagnetic field at the satellite, in I"),
    "b_ref_filter_I_nT": ("(N+1, 3)", "nT", "reference field the filter uses (differs only with model mismatch)"),
    "gyro_rad_s": ("(N, 3)", "rad/s", "gyro reading for the interval [t_k, t_k+1], in B"),
    "mag_nT": ("(N+1, 3)", "nT", "magnetometer reading at t_k, in B, faults applied (NaN = dropped)"),
    "gyro_bias_true_rad_s": ("(N+1, 3)", "rad/s", "true gyro bias, in B (gyro faults included)"),
    "mag_bias_true_nT": ("(3,)", "nT", "true constant magnetometer bias, in B"),
    "fault_code": ("(N+1,)", "-", "0 healthy, else the code of the active fault (sim.faults.FAULT_CODES)"),
    "fault_mask": ("(N+1,)", "-", "True where any fault is active"),
    "q_BI_est0": ("(4,)", "-", "the filter's initial attitude estimate"),
    "seed": ("()", "-", "the seed that generated the trajectory"),
}


#: bytes of truth per sample and episode: 26 float64 entries and two one-byte flags
TRUTH_BYTES_PER_SAMPLE = 26 * 8 + 2


def available_memory_bytes() -> int | None:
    """Memory the kernel reports as available (``MemAvailable``), or None where unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def check_fits_in_memory(n_bytes: float, what: str, share: float = 0.8) -> None:
    """Raise :class:`~raukf_gym.validation.ConfigError` when ``n_bytes`` exceed ``share`` of the
    available memory: a run that cannot hold its truth fails before it starts, not after minutes
    of generation or with the machine swapping."""
    from raukf_gym.validation import ConfigError

    avail = available_memory_bytes()
    if avail is not None and n_bytes > share * avail:
        raise ConfigError(
            f"{what} needs about {n_bytes / 2**30:.1f} GiB of memory, but {avail / 2**30:.1f} GiB are available: use fewer envs or seeds, or shorter episodes"
        )


@dataclass
class Trajectory:
    """``T`` episodes of ``N`` intervals; every array has the leading batch axis ``T``."""

    t_s: np.ndarray
    q_BI_true: np.ndarray
    omega_BI_B_rad_s: np.ndarray
    r_I_km: np.ndarray
    b_ref_I_nT: np.ndarray
    b_ref_filter_I_nT: np.ndarray
    gyro_rad_s: np.ndarray
    mag_nT: np.ndarray
    gyro_bias_true_rad_s: np.ndarray
    mag_bias_true_nT: np.ndarray
    fault_code: np.ndarray
    fault_mask: np.ndarray
    q_BI_est0: np.ndarray
    seed: np.ndarray

    @property
    def n_traj(self) -> int:
        return int(self.q_BI_true.shape[0])

    @property
    def n_steps(self) -> int:
        return int(self.gyro_rad_s.shape[1])

    def row(self, i: int) -> dict[str, np.ndarray]:
        """Episode ``i`` as a dict of arrays without the batch axis."""
        return {f.name: np.asarray(getattr(self, f.name)[i]) for f in dataclasses.fields(self)}

    @staticmethod
    def stack(trajs: Sequence[Trajectory]) -> Trajectory:
        return Trajectory(
            **{f.name: np.concatenate([getattr(t, f.name) for t in trajs]) for f in dataclasses.fields(Trajectory)}
        )

    def save_npz(self, path: str, i: int = 0) -> None:
        """Write episode ``i`` to ``path`` atomically (whole file or nothing)."""
        save_npz_atomic(path, **self.row(i))


def save_npz_atomic(path: str, **arrays) -> None:
    """Write ``arrays`` to ``path`` as a compressed npz, whole or not at all."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_bytes_atomic(path, buf.getvalue())


def _random_quaternion(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


@njit(cache=True, nogil=True)
def _rotate_rows(q, v, out):
    for k in range(q.shape[0]):
        rotate(q[k], v[k], out[k])


def rotate_batch(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``A(q_k) v_k`` row-wise for ``q: (M, 4)``, ``v: (M, 3)``."""
    out = np.empty((q.shape[0], 3))
    _rotate_rows(np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(v, dtype=float), out)
    return out


def rk4_substeps(sc: ScenarioConfig, w0: np.ndarray) -> int:
    """RK4 steps per sample: at least ``spacecraft.substeps``, and enough that |w0| h / 2 <= 0.005
    rad, which keeps the unnormalised quaternion's norm drift (about (|w| h / 2)^6 / 72 per step)
    below 1e-11 over 40000 s."""
    need = int(np.ceil(np.linalg.norm(w0) * sc.dt_s / 0.01 - 1e-12))
    return max(sc.spacecraft.substeps, need, 1)


def generate_trajectory(sc: ScenarioConfig, seed: int) -> Trajectory:
    """One episode (batch axis of length 1) from scenario ``sc`` and ``seed``."""
    n = sc.n_steps
    dt = sc.dt_s
    t = np.arange(n + 1) * dt
    rng_att, rng_gyro, rng_mag, rng_fault = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4))

    f = sc.field
    r_I, b_truth = orbit_field_eci_nT(sc.orbit, n + 1, dt, f.truth_model, f.backend, f.max_degree)
    if f.filter_model == f.truth_model:
        b_filter = b_truth
    else:
        _, b_filter = orbit_field_eci_nT(sc.orbit, n + 1, dt, f.filter_model, f.backend, f.max_degree)

    # initial attitude and rigid-body truth
    if sc.spacecraft.initial_attitude == "lvlh":
        q0 = lvlh_quaternion(r_I[0], r_I[1] - r_I[0])  # only the velocity direction matters
    else:
        q0 = _random_quaternion(rng_att)
    w0 = np.array(sc.spacecraft.initial_rate_rad_s, dtype=float)
    J = np.array(sc.spacecraft.inertia_kg_m2, dtype=float)
    orbit_p, _ = orbit_constants(sc.orbit)
    q_true = np.empty((n + 1, 4))
    w_true = np.empty((n + 1, 3))
    w_mean = np.empty((n, 3))
    integrate_attitude(q0, w0, J, dt, n, rk4_substeps(sc, w0), orbit_p, sc.spacecraft.gravity_gradient, q_true, w_true, w_mean)

    # gyro: Farrenkopf model, discrete form of spec section 1
    g = sc.gyro
    beta = np.empty((n + 1, 3))
    beta[0] = np.array(g.initial_bias_deg_h) * DEG_H_TO_RAD_S
    beta[1:] = beta[0] + np.cumsum(g.sigma_u_rad_s15 * np.sqrt(dt) * rng_gyro.standard_normal((n, 3)), axis=0)
    sd = np.sqrt(g.sigma_v_rad_s05**2 / dt + g.sigma_u_rad_s15**2 * dt / 12.0)
    step = gyro_bias_offsets(sc.faults, t)
    gyro = w_mean + 0.5 * (beta[:-1] + beta[1:]) + step[:-1] + sd * rng_gyro.standard_normal((n, 3))
    beta += step

    # magnetometer
    m = sc.magnetometer
    bm = np.array(m.bias_nT, dtype=float)
    mag_clean = rotate_batch(q_true, b_truth) + bm + m.sigma_nT * rng_mag.standard_normal((n + 1, 3))
    mag, code = apply_mag_faults(sc.faults, t, mag_clean, rng_fault)

    # the filter's initial estimate: q_est = q_err (x) q_true
    e = sc.initial_error
    q_err = quat_from_euler321(np.radians(e.roll_deg), np.radians(e.pitch_deg), np.radians(e.yaw_deg))
    q_est0 = np.empty(4)
    quat_mult(q_err, q_true[0], q_est0)

    one = lambda a: a[None]  # noqa: E731
    copy = lambda a: np.array(a)[None]  # noqa: E731  (the field cache is read-only)
    return Trajectory(
        t_s=one(t),
        q_BI_true=one(q_true),
        omega_BI_B_rad_s=one(w_true),
        r_I_km=copy(r_I),
        b_ref_I_nT=copy(b_truth),
        b_ref_filter_I_nT=copy(b_filter),
        gyro_rad_s=one(gyro),
        mag_nT=one(mag),
        gyro_bias_true_rad_s=one(beta),
        mag_bias_true_nT=one(bm),
        fault_code=one(code),
        fault_mask=one(code != 0),
        q_BI_est0=one(q_est0),
        seed=np.array([seed], dtype=np.int64),
    )


def generate_batch(sc: ScenarioConfig | Sequence[ScenarioConfig], seeds: Sequence[int]) -> Trajectory:
    """Episodes for ``seeds`` (one scenario for all, or one scenario per seed; same ``N``)."""
    scs = [sc] * len(seeds) if isinstance(sc, ScenarioConfig) else list(sc)
    if len(scs) != len(seeds):
        raise ValueError(f"{len(scs)} scenarios for {len(seeds)} seeds")
    return Trajectory.stack([generate_trajectory(s, int(k)) for s, k in zip(scs, seeds)])
