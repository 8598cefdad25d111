"""Fault isolation and the process-fault response (raukf_gym/filter/process_fault.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import short_scenario
from reference_usque import ReferenceFaultIsolation, ReferenceRAUKF

from raukf_gym.filter import kernel as K
from raukf_gym.filter import process_fault as PF
from raukf_gym.filter.batch import BatchFilter
from raukf_gym.filter.config import FilterConfig, ProcessFaultConfig
from raukf_gym.sim.faults import FaultConfig
from raukf_gym.sim.trajectory import generate_batch


def _gyro_step(t0, size, axis="y", dur=100000.0):
    return FaultConfig(kind="gyro_bias_step", axis=axis, t_start_s=t0, duration_s=dur, size=size)


GLR_ONLY = {"glr": True, "threshold": 1e9, "glr_threshold": 30.0, "glr_margin": 2.0}  # the windows cannot fire: every detection is the GLR's


# the reference has no bias-model rule (isolation_zp); off here, it would hold back a crossing at 1778 s
SINGLE_AXIS = {"single_axis_level": 0.25, "isolation_zp": 1e9}
FIRST_DETECTION_S = 1280  # the windows' detector on this step


def _single_axis_sums(ps: np.ndarray, j: int, a: int) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's window ``j`` without magnetometer axis ``a``: (M (3, 3), g (3,)), from its sums."""
    m6 = ps[PF.PS_M + 6 * j : PF.PS_M + 6 * j + 6] - ps[PF.PS_SA_M + 18 * j + 6 * a : PF.PS_SA_M + 18 * j + 6 * a + 6]
    g = ps[PF.PS_G + 3 * j : PF.PS_G + 3 * j + 3] - ps[PF.PS_SA_G + 9 * j + 3 * a : PF.PS_SA_G + 9 * j + 3 * a + 3]
    xx, yy, zz, xy, xz, yz = m6
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]), g


@pytest.mark.parametrize(
    "variant,extra",
    [("raukf", {}), ("raukf_pf", {}), ("raukf", GLR_ONLY), ("raukf_pf", GLR_ONLY), ("raukf_pf", SINGLE_AXIS)],
)
def test_statistics_detector_and_bump_match_a_numpy_reference(variant, extra):
    """Kernel against tests/reference_usque.py step by step through a 60 deg/h gyro-bias step, with
    the detector started early so that it fires and (raukf_pf) bumps P in the short run; with the
    windows' detector, with the bias-step GLR alone, and with the single-axis isolation (the
    kernel's windows without each axis, kept as what that axis adds and taken off through the
    Schur complement of S^-1, against the reference's own 2 x 2 covariance of the other two axes).
    This pitch-axis step puts its evidence on the magnetometer's x axis alone until the field has
    turned (the window without x stays near 0 while the others pass 27 at 1280 s), so the
    single-axis rule holds the detection back by hundreds of seconds: the cost of the rule."""
    pfc = ProcessFaultConfig(start_s=600.0, **extra)
    cfg = FilterConfig(process_fault=pfc)
    sc = short_scenario(2500.0, [_gyro_step(1200.0, 60.0)])
    traj = generate_batch(sc, [5])
    bf = BatchFilter(1, cfg, sc.dt_s)
    bf.reset([0], traj.q_BI_est0, variant)
    ref = ReferenceRAUKF(
        traj.q_BI_est0[0],
        cfg.initial_P(),
        bf.Q[0].copy(),
        cfg.R(),
        cfg.sigma_point_lambda,
        sc.dt_s,
        True,
        True,
        cfg.gamma,
        cfg.chi2_threshold,
        cfg.mu,
        tuple(cfg.q_floor.array()),
    )
    iso = ReferenceFaultIsolation(pfc, sc.dt_s, on=variant == "raukf_pf")
    fired = bumps = 0
    first = None
    worst = {"z": 0.0, "r": 0.0, "P": 0.0}
    for k in range(sc.n_steps):
        rec = bf.run(traj, 1, record=True).rec[0, 0]
        ref.step(traj.gyro_rad_s[0, k], traj.mag_nT[0, k + 1], traj.b_ref_filter_I_nT[0, k + 1])
        L = ref.last
        o = iso.step(k + 1, L["have_meas"], L.get("e"), L.get("S"), L.get("y_hat"), L["bm_prior"], L["y"], L["b_ref"], L["dx"], ref.P, L.get("K"), L.get("w"))
        z = rec[K.REC_PF_Z : K.REC_PF_Z + 3]
        worst["z"] = max(worst["z"], np.max(np.abs(z - o["z"]) / np.maximum(1.0, np.abs(o["z"]))))
        worst["z"] = max(worst["z"], abs(rec[K.REC_PF_GLR] - o["glr"]) / max(1.0, abs(o["glr"])))
        worst["r"] = max(worst["r"], abs(rec[K.REC_R] - o["r"]))
        assert bool(rec[K.REC_PF_FIRED]) == o["fired"], f"detection differs at {k + 1} s"
        assert bool(rec[K.REC_PF_LOCKED]) == o["locked"], f"lockout differs at {k + 1} s"
        np.testing.assert_allclose(rec[K.REC_PF_BUMP], o["bump"], rtol=1e-6, atol=1e-15)
        d = np.sqrt(np.abs(np.diag(ref.P)))
        worst["P"] = max(worst["P"], np.max(np.abs(bf.P[0] - ref.P) / np.outer(d, d)))
        if pfc.single_axis_level > 0:
            for j in range(3):
                for a in range(3):
                    m, g = _single_axis_sums(bf.pf_state[0], j, a)
                    scale_m, scale_g = max(1.0, np.abs(iso.Ma[j, a]).max()), max(1.0, np.abs(iso.ga[j, a]).max())
                    worst["sa"] = max(worst.get("sa", 0.0), np.abs(m - iso.Ma[j, a]).max() / scale_m, np.abs(g - iso.ga[j, a]).max() / scale_g)
        fired += o["fired"]
        bumps += o["bump"] > 0
        first = first if first is not None or not o["fired"] else k + 1
    assert all(v < 1e-6 for v in worst.values()), worst
    assert fired >= 1 and bumps == (fired if variant == "raukf_pf" else 0)
    if not extra:
        assert first == FIRST_DETECTION_S
    if extra is SINGLE_AXIS:
        assert worst["sa"] < 1e-6 and first > FIRST_DETECTION_S + 300


def test_the_response_off_leaves_the_filter_bit_identical():
    """The detector never changes a filter whose response is off, at any threshold; raukf_pf with
    a threshold it never reaches is the RAUKF bit for bit."""
    sc = short_scenario(3000.0, [_gyro_step(1500.0, 60.0)])
    traj = generate_batch(sc, [7, 8])
    outs = []
    for variant, thr in (("raukf", 25.0), ("raukf", 3.0), ("raukf_pf", 1e300)):
        cfg = FilterConfig(process_fault=ProcessFaultConfig(threshold=thr, start_s=500.0))
        bf = BatchFilter(2, cfg, 1.0)
        bf.reset(slice(None), traj.q_BI_est0, variant)
        rec = bf.run(traj, sc.n_steps, record=True).rec
        outs.append((rec[:, :, : K.REC_PF_Z].copy(), bf.P.copy(), bf.q_hat.copy(), bf.counters[:, K.CNT_PF_FIRED].copy()))
    for o in outs[1:]:
        for a, b in zip(outs[0][:3], o[:3]):
            np.testing.assert_array_equal(a, b)
    assert outs[1][3].sum() > outs[0][3].sum()  # the low threshold fired more, and changed nothing


def test_isolation_fires_on_gyro_bias_steps_and_not_on_magnetometer_bias_steps():
    """Converged filters (paper scenario), a fault at 20000 s on x, y or z by seed: the detector
    fires within 4000 s on gyro-bias steps of 20 and 60 deg/h (12 of 12 each), and while a 1000 nT
    magnetometer bias step is held (2000 s) it fires in at most 1 of 12: that innovation is the
    size a 20 deg/h step's attitude error produces after a few hundred seconds. Not asserted, and
    reported in results/benchmark: a 1-sigma (300 nT) bias step it cannot tell from a gyro-bias
    step until the field has turned, and the end of a bias step, which the filter's bias estimate
    has partly absorbed, can set it off."""
    from raukf_gym.config import load_config

    cfg = load_config()
    base = dataclasses.replace(cfg.scenario, duration_s=24000.0)
    seeds = list(range(400, 412))

    def detected(fault):
        scs = [dataclasses.replace(base, faults=(dataclasses.replace(fault, axis="xyz"[s % 3]),)) for s in seeds]
        tr = generate_batch(scs, seeds)
        bf = BatchFilter(len(seeds), cfg.filter, 1.0)
        bf.reset(slice(None), tr.q_BI_est0, "raukf")
        rec = bf.run(tr, base.n_steps, record=True).rec
        assert rec[:, 3999:19999, K.REC_PF_FIRED].sum() == 0  # no false detection on the healthy part
        inside = slice(19999, 19999 + int(fault.duration_s))
        return int((rec[:, inside, K.REC_PF_FIRED].sum(axis=1) > 0).sum())

    assert detected(_gyro_step(20000.0, 60.0, dur=4000.0)) == 12
    assert detected(_gyro_step(20000.0, 20.0, dur=4000.0)) == 12
    assert detected(FaultConfig(kind="mag_bias_step", t_start_s=20000.0, duration_s=2000.0, size=1000.0)) <= 1
    assert detected(FaultConfig(kind="mag_bias_step", t_start_s=20000.0, duration_s=300.0, size=20000.0)) == 0  # the paper's fault size


def test_batch_isolation_with_the_response_on():
    """A filter that bumps its P, or breaks, changes no other filter of the batch."""
    cfg = FilterConfig(process_fault=ProcessFaultConfig(start_s=500.0))
    sc = short_scenario(3000.0, [_gyro_step(1500.0, 60.0)])
    traj = generate_batch(sc, [11, 12, 13])
    alone = BatchFilter(1, cfg, 1.0)
    alone.reset([0], traj.q_BI_est0[1:2], "raukf_pf", traj_idx=[1])
    ra = alone.run(traj, sc.n_steps, record=True).rec
    bf = BatchFilter(3, cfg, 1.0)
    bf.reset(slice(None), traj.q_BI_est0, ["raukf_pf", "raukf_pf", "raukf"], traj_idx=[0, 1, 2])
    bf.set_params([0], pf_threshold=3.0)  # filter 0 bumps often
    bf.P[2] = -np.eye(9)  # filter 2 breaks at once
    rb = bf.run(traj, sc.n_steps, record=True).rec
    assert bf.counters[0, K.CNT_PF_BUMPS] > bf.counters[1, K.CNT_PF_BUMPS] and bf.diverged[2]
    np.testing.assert_array_equal(rb[1], ra[0])
    np.testing.assert_array_equal(bf.P[1], alone.P[0])


def test_settings_change_between_calls_and_are_checked():
    bf = BatchFilter(2, FilterConfig(), 1.0)
    bf.set_params([1], pf_on=True, pf_threshold=12.0, pf_cap_deg_h=10.0, pf_refractory_s=250.0)
    np.testing.assert_array_equal(bf.pf_param[:, PF.PP_ON], [0.0, 1.0])
    assert bf.pf_param[1, PF.PP_THRESHOLD] == 12.0 and bf.pf_param[1, PF.PP_REFRACTORY] == 250.0
    assert bf.pf_param[1, PF.PP_CAP] == pytest.approx(10.0 * np.pi / 180 / 3600)
    with pytest.raises(ValueError, match="process-fault setting"):
        bf.set_params(pf_threshold=0.0)


def test_statistics_are_chi_square_on_healthy_data():
    """z (2-3 dof) and zp (1 dof) near their healthy means after the acquisition; r about N(0, 1)."""
    from raukf_gym.config import load_config

    cfg = load_config()
    tr = generate_batch(cfg.scenario, [500, 501, 502, 503])
    bf = BatchFilter(4, cfg.filter, 1.0)
    bf.reset(slice(None), tr.q_BI_est0, "raukf")
    rec = bf.run(tr, cfg.scenario.n_steps, record=True).rec[:, 10000:]
    r = rec[:, :, K.REC_R]
    assert abs(np.nanmean(r)) < 0.05 and 0.9 < np.nanvar(r) < 1.1
    z = rec[:, :, K.REC_PF_Z : K.REC_PF_Z + 3]
    m = np.nanmean(z[rec[:, :, K.REC_PF_LOCKED] < 0.5], axis=0)
    assert np.all((m > 1.0) & (m < 3.5)), m  # chi-square 2-3 dof; the filter's feedback makes it a bit smaller


def test_a_fast_gyro_step_under_strong_r_scaling_waits_out_the_suspect_lockout():
    """The rise-time rule and the large gyro-bias steps (results/rise_time.md). With the best
    constant's settings (chi-square threshold 1.97: R scaled up on most samples of a fault), a
    120 deg/h step drives the 100-s statistic from the arming level to the threshold faster than
    ``min_rise_s`` = 20 s allows a gyro fault to: the detector takes it for a measurement fault and
    locks itself out for ``suspect_lockout_s`` (1000 s: no answer in the 1500 s after the step).
    A 500-s lockout answers it when the lockout ends; with the rule off it is answered at once.
    (On other seeds a magnitude indication during the lockout renews it, and 500 s does not help:
    rise_time.md's development table, 0.72 x on 120 deg/h steps against 0.53 x with the rule off.)"""
    settings = {"gamma": 0.0427, "chi2_threshold": 1.97, "q_max_ratio": 7.34, "pf_on": True, "pf_threshold": 26.6, "pf_cap_deg_h": 65.5, "pf_refractory_s": 474.0}
    onset_s = 2500.0
    sc = short_scenario(onset_s + 1500.0, [_gyro_step(onset_s, 120.0)])
    traj = generate_batch(sc, [21])

    def run(**pf_changes):
        """(first detection, start of the first lockout), in s after the onset (inf: none)."""
        cfg = FilterConfig(process_fault=ProcessFaultConfig(start_s=1000.0, **pf_changes))
        bf = BatchFilter(1, cfg, sc.dt_s)
        bf.reset([0], traj.q_BI_est0, "raukf_pf")
        bf.set_params(**settings)
        rec = bf.run(traj, sc.n_steps, record=True).rec[0]
        after_s = (np.arange(sc.n_steps) + 1) * sc.dt_s - onset_s
        fired_s = after_s[rec[:, K.REC_PF_FIRED] > 0.5]
        locked_s = after_s[(rec[:, K.REC_PF_LOCKED] > 0.5) & (after_s > 0.0)]
        assert not np.any(fired_s <= 0.0)  # no detection before the step
        return (fired_s[0] if fired_s.size else np.inf), (locked_s[0] if locked_s.size else np.inf)

    first_shipped, lock_shipped = run()
    assert lock_shipped < 100.0 and first_shipped == np.inf
    first_500, lock_500 = run(suspect_lockout_s=500.0)
    assert lock_500 == lock_shipped and lock_500 + 490.0 <= first_500 <= lock_500 + 510.0
    first_off, lock_off = run(min_rise_s=0.0)
    assert first_off < 100.0 and first_off < lock_off


def test_the_single_axis_rule_keeps_a_stuck_axis_quiet_and_finds_a_pitch_step_later():
    """Short runs, detector from 600 s, seeds 5-8. A magnetometer x axis stuck from 1200 s for
    400 s: the shipped detector takes it for a gyro-bias step in every run (by 1700 s), the
    single-axis rule (level 0.25) in none. A 60 deg/h pitch-axis step at 1200 s: the shipped detector finds it
    before 1600 s in three runs; the rule still finds it, but only after 1800 s: its price."""
    seeds = [5, 6, 7, 8]

    def first_detections(fault, **extra):
        sc = short_scenario(2500.0, [fault])
        traj = generate_batch([sc] * len(seeds), seeds)
        bf = BatchFilter(len(seeds), FilterConfig(process_fault=ProcessFaultConfig(start_s=600.0, **extra)), sc.dt_s)
        bf.reset(slice(None), traj.q_BI_est0, "raukf_pf")
        rec = bf.run(traj, sc.n_steps, record=True).rec
        return [[int(k) + 1 for k in np.nonzero(rec[i, 1200:, K.REC_PF_FIRED])[0] + 1200] for i in range(len(seeds))]

    stuck = FaultConfig(kind="mag_stuck", axis="x", t_start_s=1200.0, duration_s=400.0, size=0.0)
    assert all(d and d[0] < 1700 for d in first_detections(stuck))
    assert not any(first_detections(stuck, single_axis_level=0.25))
    shipped = first_detections(_gyro_step(1200.0, 60.0))
    rule = first_detections(_gyro_step(1200.0, 60.0), single_axis_level=0.25)
    assert sum(bool(d) and d[0] < 1600 for d in shipped) == 3
    assert any(rule) and all(d[0] > 1800 for d in rule if d)


def _gate_constants(level=5.0, horizon_s=10.0, longest=3, nis_level=6.0, start_s=0.0) -> np.ndarray:
    pf = ProcessFaultConfig(
        start_s=start_s, magnitude_gate_sigma=level, magnitude_gate_horizon_s=horizon_s, magnitude_gate_longest_s=float(longest), magnitude_gate_nis_level=nis_level
    )
    return pf.constants(1.0)


def test_magnitude_gate_rules_by_hand():
    """pf_magnitude_gate on a hand-made residual: an off sample (|r| or the window beyond 5 sigma)
    is gated; at most ``longest`` (3) of them until 3 clean samples in a row; a run opens only while
    the slow mean NIS is under its level, and goes on once open; nothing before ``start_s``."""
    pc = _gate_constants()
    state = np.zeros((1, PF.N_PF_STATE))
    PF.pf_reset_state(state)
    ps = state[0]
    assert ps[PF.PS_GATE_NIS] == 3.0

    def gate(rs, nis=3.0, k0=0):
        return [bool(PF.pf_magnitude_gate(ps, pc, k0 + i, r, nis)) for i, r in enumerate(rs)]

    assert gate([0.0] * 5) == [False] * 5
    # 10 sigma for five samples: three gated, then the budget is spent while the residual stays off
    assert gate([10.0] * 5) == [True, True, True, False, False]
    # the window z = g^2 / M after the off samples: lam = 0.9, g decays by 0.9 a sample, M -> 1 / (1 - 0.81)
    lam = 0.9
    g, m = 0.0, 0.0
    for r in [0.0] * 5 + [10.0] * 5:
        g, m = lam * g + r, lam * lam * m + 1.0
    clean = []
    for _ in range(40):
        g, m = lam * g, lam * lam * m + 1.0
        clean.append(g * g / m <= 25.0)
    first_clean = clean.index(True)
    assert all(clean[first_clean:])
    out = gate([0.0] * 40)
    assert out == [False] * 40  # spent, then clean: none gated
    assert ps[PF.PS_GATE_CLEAN] == 40 - first_clean and ps[PF.PS_GATE_RUN] == 0.0  # 3 clean in a row reset the budget
    # a new fault: gated again from its first sample
    assert gate([-10.0, -10.0]) == [True, True]
    # while gated, the NIS is not averaged; after the fault it is, on the ungated samples
    nis_before = ps[PF.PS_GATE_NIS]
    gate([0.0] * 60)
    assert ps[PF.PS_GATE_NIS] == nis_before  # NIS 3 on every sample: the mean stays 3
    rate = pc[PF.PC_GATE_NIS_RATE]
    gate([0.0], nis=100.0)
    assert ps[PF.PS_GATE_NIS] == pytest.approx(3.0 + rate * 97.0)
    for _ in range(200):
        gate([0.0], nis=100.0)
    assert ps[PF.PS_GATE_NIS] > 6.0
    assert gate([10.0, 10.0]) == [False, False]  # a lost filter's residual opens no run

    late = _gate_constants(start_s=50.0)
    state2 = np.zeros((1, PF.N_PF_STATE))
    PF.pf_reset_state(state2)
    assert [bool(PF.pf_magnitude_gate(state2[0], late, k, 10.0, 3.0)) for k in (48, 49, 50, 51)] == [False, False, True, True]


def test_magnitude_gate_drops_the_paper_fault_as_nan_samples(fault_traj, filter_cfg):
    """The paper's fault (20000 nT on x, 5000-5200 s) with the gate at 5 sigma: the gated samples
    lie in the fault's window (and up to 50 s after it, while the 10-s window's statistic decays from
    the fault's 15-60 sigma: 35 s on these seeds) and
    cover at least 195 of its 200; the filter runs exactly as one given NaN for those samples
    (records equal but for the residual the gate keeps), and counts them, as skipped too.
    Before the fault (the first 5000 s, after the 4000-s start) no sample is gated."""
    sc, traj = fault_traj
    gate = dataclasses.replace(filter_cfg, process_fault=dataclasses.replace(filter_cfg.process_fault, magnitude_gate_sigma=5.0))

    def run(cfg, tr):
        bf = BatchFilter(tr.n_traj, cfg, sc.dt_s)
        bf.reset(slice(None), tr.q_BI_est0, "raukf", scenario=sc)
        return bf, bf.run(tr, sc.n_steps, record=True)

    bf, out = run(gate, traj)
    t = traj.t_s[0, 1:]
    gated = np.isnan(out.rec[:, :, K.REC_INNOV]) & np.isfinite(traj.mag_nT[:, 1:, 0])
    assert list(bf.counters[:, K.CNT_GATED]) == list(gated.sum(axis=1))
    for row in gated:
        assert (t[row] >= 5000.0).all() and (t[row] < 5250.0).all()
        assert ((t[row] >= 5000.0) & (t[row] < 5200.0)).sum() >= 195
    dropped = traj.mag_nT.copy()
    dropped[:, 1:][gated] = np.nan
    bf_nan, out_nan = run(filter_cfg, dataclasses.replace(traj, mag_nT=dropped))
    cols = [c for c in range(K.N_REC) if c != K.REC_R]
    np.testing.assert_array_equal(out.rec[:, :, cols], out_nan.rec[:, :, cols])
    np.testing.assert_array_equal(bf.q_hat, bf_nan.q_hat)
    np.testing.assert_array_equal(bf.counters[:, K.CNT_SKIPPED], bf_nan.counters[:, K.CNT_SKIPPED])
    assert np.isfinite(out.rec[:, :, K.REC_R][gated]).all()  # the gate's residual stays in the record
    _, out_off = run(filter_cfg, traj)
    assert not np.array_equal(out_off.rec[:, :, K.REC_ERR], out.rec[:, :, K.REC_ERR])
