"""Which filter of a cross-checked pair to believe where the two disagree, by the gyro alone: the
one of the two whose attitude estimate is nearer a dead reckoning, the gyro's rates less a bias
estimate integrated from an estimate both filters' records held before the disagreement, against
the choice by innovations (``,select_window_s=1000``, the twenty-second pass), on development
seeds only: the seed sets A-D of ``benchmarks/jump_guard.py``, all in the filter with the flat-line
check, as ``benchmarks/referee_select.py`` (the thirty-first pass of issue 11).

    python benchmarks/dead_reckoning_select.py    # -> results/dead_reckoning_select.md (about 6.5-7.5 minutes on 2 cores)

Why the gyro: ``choice_headroom.md`` shows that on sets A and B a choice believing the better
filter at every sample would meet both targets, while every choice tried reads something the
magnetometer moves: innovations (the filter that followed a faulty measurement has the smaller
ones), and the referees of ``referee_select.md``, which are filters of the same magnetometer and
follow it the same way. A dead reckoning reads no magnetometer sample after its anchor, so a
magnetometer fault cannot move it; over a span T its error grows with the bias estimate's error
(about T x that error) and the gyro's noise. In a gyro fault it follows the faulty gyro and sides
with the filter that trusts it: so besides the choice wherever the two disagree, the rows try
ways to keep it to the magnetometer faults, each added after the run before it (:data:`CHOICES`).

- *where they disagree*: each run of disagreeing samples, dead-reckoned from the last sample on
  which the two agreed (the first filter's attitude and gyro-bias estimates there, ``REC_Q_HAT``
  and ``REC_GB_HAT``), for at most :data:`LONGEST_S` s.
- *in a flag of the second filter* (or *of both at once*): from a flag's detection to its end,
  dead-reckoned from the sample before its start (the pair's estimates there, by innovations):
  where a magnetometer fault shows in the field magnitude, which no attitude or gyro error moves
  (the flags of ``innovation_select.py``'s twenty-sixth and twenty-seventh passes).
- where they disagree, and the referee only within 0.5 or 0.25 x the pair's distance of one of
  them (a gyro fault's dead reckoning runs away from both); or not from a process-fault detection
  on (:func:`spans_before_detections`); or only from a magnetometer jump on
  (:func:`magnetometer_jumps`, :func:`spans_after_jumps`); or until its predicted measurement
  drifts from the measurement (:func:`drift_latched`); or not from the first decision interval on
  in which the second filter's NIS-jump guard is on (its chi-square threshold at the top of its
  range: the guard read a NIS jump with a healthy field magnitude as a process fault).

Each choice is taken sample by sample (the first where its estimate is no farther from the dead
reckoning than the second's), two also over the last :data:`SMOOTH_S` s, by ``referee_select.py``'s
:func:`~benchmarks.referee_select.referee_choice`; a dead reckoning farther from the nearer of the
two than they are apart sides with neither, and where there is none the choice by innovations
holds. Each episode runs each filter once; the gyro's rates and the magnetometer's samples are the
episode's measurements and the reference field the filters' own model (what the filters read; no
truth). Tables as in ``referee_select.md``, then the share of 10-seed draws meeting the targets as
in ``choice_headroom.md``.
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from benchmarks.campaign_args import dev_command, parse_dev_args  # noqa: E402
from benchmarks.choice_headroom import PER_SCENARIO_LIMIT, SUITE_LIMIT, campaign_draws, draw_targets  # noqa: E402
from benchmarks.flatline import N_TEST_DRAWS, PAIR_TOLERANCE_DEG, TEST_SEEDS_PER_SCENARIO, paired_episode_text  # noqa: E402
from benchmarks.innovation_select import (  # noqa: E402
    CHOSEN_WINDOW_S,
    FILTERS,
    MAG_FLAG_FROM_S,
    MAG_FLAG_LONGEST_S,
    MAG_FLAG_OFF_SIGMA,
    MAG_FLAG_ON_SIGMA,
    MAG_FLAG_SAMPLES,
    accuracy_cells,
    accuracy_table,
    choice_accuracy,
    common_flags,
    disagreement,
    flatline_env,
    innovation_choice,
    magnitude_flags,
    pair_label,
    pair_records,
    seed_set_section,
    summed_accuracy,
)
from benchmarks.jump_guard import SEED_SETS, suite_for  # noqa: E402
from benchmarks.referee_select import SMOOTH_S, referee_choice  # noqa: E402
from raukf_gym.filter.kernel import _rotation_quat  # noqa: E402  (the filters' own rotation over one sample)
from raukf_gym.quaternion import quat_mult  # noqa: E402

LONGEST_S = 3000.0  # [s] the longest dead reckoning where they disagree (a flag's is MAG_FLAG_LONGEST_S)
DETECTION_BEFORE_S = 600.0  # [s] a process-fault detection this long before a disagreement leaves it to the innovations
#: the third run's magnetometer jump: a step in each filter's innovation from one sample to the next beyond JUMP_SIGMA
#: x the RMS of those steps over the JUMP_WINDOW_S before it, in both at the same sample. A magnetometer fault that starts at once (a bias or scale step,
#: a zeroed axis) jumps the measurement; a gyro fault moves the innovations smoothly (the attitude error grows with time)
JUMP_SIGMA = 6.0
JUMP_WINDOW_S = 1000.0  # [s]
JUMP_BEFORE_S = 600.0  # [s] a jump this long before a disagreement began, or during it, opens the dead reckoning from the jump on
#: the fourth run's drift latch. In a gyro fault the dead reckoning drifts from the (true) field: its predicted measurement
#: A(q_dr) b_ref + b_m (the anchor's b_m estimate) leaves the measurement by more every second, from about the noise at the
#: anchor. In a magnetometer fault the dead reckoning stays with the truth, and that residual is the fault: large from the
#: disagreement's start (the filters part because of it), back to the noise when it ends. So the referee stands in a span until
#: its residual exceeds DRIFT_GROWTH x the larger of its mean over the span's first DRIFT_INITIAL_S and the innovations' RMS
#: over the CHOSEN_WINDOW_S before the anchor (the second filter's), and is out for the rest of the span from then on.
DRIFT_GROWTH = 3.0
DRIFT_INITIAL_S = 10.0  # [s]
#: the fifth run's cut: the second filter's NIS-jump guard (``,nis_jump=6.3``) takes a NIS jump with a healthy field magnitude for
#: a process fault and holds its chi-square threshold at the top of its range. Its trigger is a reading of the fault's kind made
#: from the observations (no truth), so from the first decision interval it is on (or GUARD_BEFORE_S before a disagreement) the
#: rest of the disagreement is left to the innovations
GUARD_BEFORE_S = 600.0  # [s]
FRESH_SEEDS = 32  # seeds per scenario of a fresh set (--fresh-base-seed), as set B
INNOVATIONS_LABEL = pair_label(CHOSEN_WINDOW_S)
#: where the dead reckoning is the referee: every disagreement, a flag of the second filter, flags of both at once
SPANS = ("where they disagree", "in a magnitude-residual flag of the second filter", "in magnitude-residual flags of both filters at once")
#: the choices: (span, smoothing window [s] or None, sides_within, a process-fault detection leaves the rest of a span to the innovations).
#: The first run of this pass had the first six; in the gyro faults the dead reckoning follows the faulty gyro and sides with the
#: filter that trusts it, so the second run added two ways to keep it out there: a referee that must be much nearer one filter than
#: they are apart (a gyro fault's dead reckoning runs away from both), and the detectors' detections of a gyro-bias step.
#: The third run added the next two: the dead reckoning only where a magnetometer jump came shortly before or during the disagreement;
#: the fourth the next two: the drift latch (the sixth element); the fifth the last two: the fourth element "guard", the cut at the
#: second filter's guard instead of at the detections.
CHOICES = (
    (SPANS[0], None, 1.0, False, False, False),
    (SPANS[0], SMOOTH_S, 1.0, False, False, False),
    (SPANS[1], None, 1.0, False, False, False),
    (SPANS[1], SMOOTH_S, 1.0, False, False, False),
    (SPANS[2], None, 1.0, False, False, False),
    (SPANS[2], SMOOTH_S, 1.0, False, False, False),
    (SPANS[0], None, 0.5, False, False, False),
    (SPANS[0], None, 0.25, False, False, False),
    (SPANS[0], None, 1.0, True, False, False),
    (SPANS[0], None, 0.5, True, False, False),
    (SPANS[0], None, 1.0, False, True, False),
    (SPANS[0], None, 0.5, False, True, False),
    (SPANS[0], None, 1.0, False, False, True),
    (SPANS[0], None, 0.5, False, False, True),
    (SPANS[0], None, 1.0, "guard", False, False),
    (SPANS[0], None, 1.0, "guard", False, True),
)


def dead_reckoning_label(span: str, smooth_s: float | None, sides_within: float = 1.0, detections: bool | str = False, jumps: bool = False, drift: bool = False) -> str:
    how = "sample by sample" if smooth_s is None else f"over the last {smooth_s:g} s"
    near = "" if sides_within == 1.0 else f", within {sides_within:g} x their distance of one"
    detected = {
        False: "",
        True: f", none from a process-fault detection on (or {DETECTION_BEFORE_S:g} s before)",
        "guard": f", none from the second filter's guard on (or {GUARD_BEFORE_S:g} s before)",
    }[detections]
    jumped = f", only from a magnetometer jump on (or {JUMP_BEFORE_S:g} s before)" if jumps else ""
    drifted = f", out once its measurement residual grows {DRIFT_GROWTH:g} x" if drift else ""
    return f"pair, the one nearer the gyro's dead reckoning {span} ({how}{near}{detected}{jumped}{drifted})"


def magnetometer_jumps(innovation_nT: np.ndarray, window: int, sigma: float) -> np.ndarray:
    """Sample indices k (sorted) where the step of the innovation ``innovation_nT (n, 3)`` from sample
    k - 1 to k has a squared norm beyond ``sigma``^2 x the mean squared norm of those steps over the
    ``window`` samples before k (:func:`raukf_gym.evaluation.trailing_mean_square`; NaN steps, where
    either sample has no measurement, are neither jumps nor in the mean)."""
    from raukf_gym.evaluation import trailing_mean_square

    step = np.concatenate([np.full((1, 3), np.nan), np.diff(np.asarray(innovation_nT, float), axis=0)])
    sq, ms = np.sum(step**2, axis=1), trailing_mean_square(step, window)
    return np.flatnonzero(np.isfinite(sq) & np.isfinite(ms) & (sq > sigma**2 * ms))


def first_event(events: np.ndarray, lo: int, end: int) -> int | None:
    """The first of the sorted sample indices ``events`` in ``lo .. end - 1``, or None."""
    i = np.searchsorted(events, lo)
    return int(events[i]) if i < len(events) and events[i] < end else None


def spans_after_jumps(spans: list[tuple[int, int, int]], jumps: np.ndarray, before: int) -> list[tuple[int, int, int]]:
    """Each span ``(anchor, first, end)`` from its first magnetometer jump (sample indices ``jumps``,
    sorted) at or after ``anchor - before`` on (a jump before its first sample: from its first
    sample); a span without one is dropped."""
    out = []
    for anchor, first, end in spans:
        jump = first_event(jumps, anchor - before, end)
        if jump is not None:
            out.append((anchor, max(first, jump), end))
    return out


@njit(cache=True)
def dead_reckoned(q_anchor: np.ndarray, beta_rad_s: np.ndarray, gyro_rad_s: np.ndarray, anchor: int, end: int, dt_s: float, out: np.ndarray) -> None:
    """``out[anchor] = q_anchor``, then ``out[j] = rot((gyro[j] - beta) dt) (x) out[j - 1]`` for
    ``j = anchor + 1 .. end - 1``: the filters' propagation (record row j is the estimate after the
    propagation by ``gyro_rad_s[j]``) with the bias held and no update."""
    rate, dq, q = np.empty(3), np.empty(4), np.empty(4)
    for i in range(4):
        out[anchor, i] = q_anchor[i]
    for j in range(anchor + 1, end):
        for i in range(3):
            rate[i] = gyro_rad_s[j, i] - beta_rad_s[i]
        _rotation_quat(rate, dt_s, dq)
        quat_mult(dq, out[j - 1], q)
        for i in range(4):
            out[j, i] = q[i]


def disagreement_spans(disagree: np.ndarray, longest: int) -> list[tuple[int, int, int]]:
    """``(anchor, first, end)`` per run of disagreeing samples ``first .. end - 1`` that follows a
    sample on which the two agreed (``anchor = first - 1``; a run after a sample without both
    estimates, or from sample 0, has none), cut at ``longest`` samples after the anchor. ``disagree``
    is False where either has no estimate, so the sample before a run agreed where both have one."""
    d = np.concatenate([[False], disagree, [False]]).astype(np.int8)
    starts, ends = np.flatnonzero(np.diff(d) == 1), np.flatnonzero(np.diff(d) == -1)
    return [(int(s) - 1, int(s), int(min(e, s - 1 + longest))) for s, e in zip(starts, ends, strict=True) if s > 0]


def dead_reckoning_referee(rec_anchor: np.ndarray, gyro_rad_s: np.ndarray, spans: list[tuple[int, int, int]], n_samples: int, dt_s: float) -> np.ndarray:
    """``(n_samples, 4)``: in each span ``(anchor, first, end)``, rows ``first .. end - 1`` dead-
    reckoned from ``rec_anchor``'s attitude and gyro-bias estimates at ``anchor``; NaN elsewhere
    (and for a span whose anchor has no estimate)."""
    from raukf_gym.filter import kernel as K

    out, work = np.full((n_samples, 4), np.nan), np.empty((n_samples, 4))
    for anchor, first, end in spans:
        row = rec_anchor[anchor]
        q0, beta = row[K.REC_Q_HAT : K.REC_Q_HAT + 4], row[K.REC_GB_HAT : K.REC_GB_HAT + 3]
        if first < end and np.all(np.isfinite(q0)) and np.all(np.isfinite(beta)):
            dead_reckoned(np.ascontiguousarray(q0), np.ascontiguousarray(beta), gyro_rad_s, anchor, end, dt_s, work)
            out[first:end] = work[first:end]
    return out


def spans_before_detections(spans: list[tuple[int, int, int]], detected: np.ndarray, before: int) -> list[tuple[int, int, int]]:
    """Each span ``(anchor, first, end)`` cut at the first process-fault detection (sample indices
    ``detected``, sorted) from ``anchor - before`` on: the referee up to it (what a choice could know
    then), the innovations from it; a span with a detection at or before its first sample is dropped."""
    out = []
    for anchor, first, end in spans:
        cut = first_event(detected, anchor - before, end)
        cut = end if cut is None else cut
        if cut > first:
            out.append((anchor, first, cut))
    return out


def predicted_residual_nT(q: np.ndarray, b_ref_nT: np.ndarray, bm_nT: np.ndarray, mag_nT: np.ndarray) -> np.ndarray:
    """``(m,)``: ``|y - (A(q) b_ref + b_m)|`` per row of the attitudes ``q (m, 4)`` (scalar last), the
    filters' reference field ``b_ref_nT (m, 3)`` (inertial), one magnetometer-bias estimate ``bm_nT (3,)``
    and the measurements ``mag_nT (m, 3)`` (NaN without one): the measurement model of the kernel."""
    from raukf_gym.sim.trajectory import rotate_batch

    return np.linalg.norm(mag_nT - rotate_batch(q, b_ref_nT) - bm_nT, axis=1)


def drift_latched(
    referee: np.ndarray,
    rec_anchor: np.ndarray,
    spans: list[tuple[int, int, int]],
    mag_nT: np.ndarray,
    b_ref_nT: np.ndarray,
    floor_nT: np.ndarray,
    initial: int,
    growth: float,
) -> np.ndarray:
    """The referee (:func:`dead_reckoning_referee`) NaN in each span from the first row on which its
    predicted measurement's residual (:func:`predicted_residual_nT`, ``rec_anchor``'s b_m estimate at the
    anchor; ``mag_nT`` and ``b_ref_nT`` per record row) exceeds ``growth`` x the larger of its mean over
    the span's first ``initial`` rows and ``floor_nT[anchor]``; a row without a measurement decides nothing."""
    from raukf_gym.filter import kernel as K

    out = referee.copy()
    for anchor, first, end in spans:
        if not np.all(np.isfinite(referee[first:end])):
            continue
        r = predicted_residual_nT(referee[first:end], b_ref_nT[first:end], rec_anchor[anchor, K.REC_MB_HAT : K.REC_MB_HAT + 3], mag_nT[first:end])
        level = growth * np.nanmax([np.nanmean(r[:initial]) if np.isfinite(r[:initial]).any() else np.nan, floor_nT[anchor]])
        over = np.flatnonzero(r > level)  # NaN compares False
        if len(over):
            out[first + over[0] : end] = np.nan
    return out


def flag_spans(flags: list[tuple[int, int, int]]) -> list[tuple[int, int, int]]:
    """``(anchor, first, end)`` of each flag ``(start, detected, end)``: from its detection (what a
    choice could know then) to its end, anchored on the sample before its start."""
    return [(start - 1, detected, end) for start, detected, end in flags if start >= 1]


def episode_spans(rec_first: np.ndarray, rec_second: np.ndarray, n_samples: int, dt_s: float) -> dict[str, tuple[list[tuple[int, int, int]], bool]]:
    """:data:`SPANS` label -> (spans, anchored on the first filter (True) or on the pair's estimate by innovations)."""
    from raukf_gym.evaluation import nan_padded
    from raukf_gym.filter import kernel as K

    first_flag, flag_longest, longest = (int(round(s / dt_s)) for s in (MAG_FLAG_FROM_S, MAG_FLAG_LONGEST_S, LONGEST_S))
    fa, fb = (
        magnitude_flags(nan_padded(r, n_samples)[:, K.REC_R], MAG_FLAG_SAMPLES, MAG_FLAG_ON_SIGMA, MAG_FLAG_OFF_SIGMA, first_flag, flag_longest)
        for r in (rec_first, rec_second)
    )
    return {
        SPANS[0]: (disagreement_spans(disagreement(rec_first, rec_second, n_samples), longest), True),
        SPANS[1]: (flag_spans(fb), False),
        SPANS[2]: (flag_spans(common_flags(fa, fb)), False),
    }


def run_cell(scenario: str, n_seeds: int, base_seed: int, extra: bool) -> list[dict]:
    """:data:`FILTERS` and the pairs on one scenario's first ``n_seeds`` seeds, in the filter with the check."""
    from raukf_gym.evaluation import nan_padded, policy_from_spec, run_episodes, run_metrics, scenario_draw, trailing_mean_square
    from raukf_gym.filter import kernel as K

    suite = suite_for(base_seed, extra)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    cfg = flatline_env(suite, sc)
    seeds = suite.scenario_seeds(scenario, n_seeds)
    dt_s = cfg.scenario.dt_s
    window, smooth = int(round(CHOSEN_WINDOW_S / dt_s)), int(round(SMOOTH_S / dt_s))

    def result(lab: str, recs: list[np.ndarray], counts: list | None = None) -> dict:
        rows = run_metrics(sc, core, recs)
        res = {"label": lab, "scenario": scenario, "rmse": [r["attitude_rmse_deg"] for r in rows], "fw_max": [r["fault_window_max_deg"] for r in rows]}
        return res | ({"accuracy": summed_accuracy(counts)} if counts is not None else {})

    core, out, records, thresholds = None, [], {}, []
    for lab, spec in FILTERS.items():
        on_step = (lambda c: thresholds.append(c.params["chi2_threshold"].copy())) if lab == "guarded constant" else None  # in force, per interval
        run_core, recs = run_episodes(cfg, policy_from_spec(spec, cfg), seeds, scenario_draw(cfg, sc.faults), on_step=on_step)
        core = run_core if core is None else core  # the same episodes (seeds, draws): one core's gyro for all
        del run_core
        out.append(result(lab, recs))
        if lab in ("re-tuned constant", "guarded constant"):
            records[lab] = [nan_padded(r, core.n_samples) for r in recs]
        del recs
    first, second = records["re-tuned constant"], records["guarded constant"]
    n = core.n_samples
    gyro = [np.ascontiguousarray(core.traj.gyro_rad_s[i]) for i in range(len(seeds))]

    def pair(lab: str, believe: list[np.ndarray], recs: list[np.ndarray] | None = None) -> None:
        counts = [choice_accuracy(a, b, n, c, s.faults, dt_s, sc.fault_tail_s) for a, b, c, s in zip(first, second, believe, core.scenarios, strict=True)]
        out.append(result(lab, recs or [pair_records(a, b, n, c) for a, b, c in zip(first, second, believe, strict=True)], counts))

    by_innovations = [innovation_choice(a, b, n, window) for a, b in zip(first, second, strict=True)]
    innovation_records = [pair_records(a, b, n, c) for a, b, c in zip(first, second, by_innovations, strict=True)]  # also the flags' anchors
    pair(INNOVATIONS_LABEL, by_innovations, innovation_records)
    before, guard_before = int(round(DETECTION_BEFORE_S / dt_s)), int(round(GUARD_BEFORE_S / dt_s))
    guard_on = np.asarray(thresholds) >= 0.999 * cfg.action.chi2_threshold.hi  # (intervals, seeds): the guard holds the top of the range
    jump_window, jump_before, drift_initial = (int(round(x / dt_s)) for x in (JUMP_WINDOW_S, JUMP_BEFORE_S, DRIFT_INITIAL_S))
    # record row j is the estimate after the update by sample j + 1's measurement, with sample j + 1's reference field
    mag_rows, b_ref_rows = core.traj.mag_nT[:, 1:], core.traj.b_ref_filter_I_nT[:, 1:]
    referees = {c[:1] + c[3:]: [] for c in CHOICES}  # (span, cut at detections, after jumps, drift latch) -> per episode
    for i, (a, b, innovations_rec) in enumerate(zip(first, second, innovation_records, strict=True)):
        detected = np.flatnonzero((a[:, K.REC_PF_FIRED] > 0.5) | (b[:, K.REC_PF_FIRED] > 0.5))  # either filter's detector
        # a jump of the measurement shows in both filters' innovations at once; one filter's own large update (a guard's Q bump) in its own only
        jumps = np.intersect1d(*(magnetometer_jumps(r[:, K.REC_INNOV : K.REC_INNOV + 3], jump_window, JUMP_SIGMA) for r in (a, b)))
        spans_of = episode_spans(a, b, n, dt_s)
        floor_nT = np.sqrt(trailing_mean_square(b[:, K.REC_INNOV : K.REC_INNOV + 3], window))
        reckoned = {}  # (span, cut, jumped) -> (spans, anchor records, referee): the drift latch's rows reuse its dead reckoning
        for key in referees:
            span, cut, jumped, drift = key
            if key[:3] not in reckoned:
                spans, on_first = spans_of[span]
                if cut == "guard":  # from the first sample of each interval the guard was on in
                    spans = spans_before_detections(spans, np.flatnonzero(guard_on[:, i]) * cfg.interval_steps, guard_before)
                elif cut:
                    spans = spans_before_detections(spans, detected, before)
                spans = spans_after_jumps(spans, jumps, jump_before) if jumped else spans
                anchor_rec = a if on_first else innovations_rec
                reckoned[key[:3]] = (spans, anchor_rec, dead_reckoning_referee(anchor_rec, gyro[i], spans, n, dt_s))
            spans, anchor_rec, referee = reckoned[key[:3]]
            if drift:
                referee = drift_latched(referee, anchor_rec, spans, mag_rows[i], b_ref_rows[i], floor_nT, drift_initial, DRIFT_GROWTH)
            referees[key].append(referee)
    for choice in CHOICES:
        span, smooth_s, sides_within = choice[:3]
        sm = None if smooth_s is None else smooth
        believe = [referee_choice(a, b, r, n, f, sm, sides_within) for a, b, r, f in zip(first, second, referees[choice[:1] + choice[3:]], by_innovations, strict=True)]
        pair(dead_reckoning_label(*choice), believe)
    return out


def main() -> None:
    def fresh_set(ap) -> None:
        ap.add_argument(
            "--fresh-base-seed",
            type=int,
            default=None,
            help=f"instead of sets A-D, one fresh set of the suite's scenarios on BASE + 1000 k + i, {FRESH_SEEDS} seeds per scenario",
        )

    ap, args = parse_dev_args(
        __doc__.split("\n\n")[0],
        os.path.join(REPO, "results", "dead_reckoning_select.md"),
        "a smoke run (tests): 2 seeds of one scenario of the first seed set; not the benchmark",
        fresh_set,
    )
    from raukf_gym.atomic import write_text_atomic

    base = args.fresh_base_seed
    if base is not None and not 0 <= base <= 2**31 - 1 - 1000 * 20 - FRESH_SEEDS:
        ap.exit(2, f"error: --fresh-base-seed {base}: 0 to {2**31 - 1 - 1000 * 20 - FRESH_SEEDS}\n")

    if base is not None:
        seed_sets = [(f"E: {base:,} + 1000 k + i, run after the thirty-first pass's choices were fixed", 2 if args.quick else FRESH_SEEDS, base, False)]
    else:
        seed_sets = [(SEED_SETS[0][0], 2, SEED_SETS[0][2], False)] if args.quick else SEED_SETS
    choices = [INNOVATIONS_LABEL, *(dead_reckoning_label(*c) for c in CHOICES)]
    labels = [*FILTERS, *choices]
    n_draws = 20 if args.quick else N_TEST_DRAWS
    t0 = time.perf_counter()
    sections, accuracy_rows, chance_rows = [], [], []
    with ProcessPoolExecutor(args.workers) as pool:
        for name, n, base, extra in seed_sets:
            scenarios = ["mag_scale_fault"] if args.quick else [s.name for s in suite_for(base, extra).scenarios]
            res = [r for f in [pool.submit(run_cell, sc, n, base, extra) for sc in scenarios] for r in f.result()]
            sections += seed_set_section(name, n, res, scenarios, labels, n_draws)
            by = {(r["label"], r["scenario"]): r for r in res}
            draws = campaign_draws(len(scenarios), n, n_draws)
            for lab in choices:
                cells = ", ".join(f"{x:.2f}" for x in draw_targets(res, scenarios, lab, draws, n))
                chance_rows.append(f"| {name.split(':')[0]} | {lab} | {cells} |")
            for sc in scenarios:
                for lab in choices:
                    accuracy_rows.append(f"| {name.split(':')[0]} | `{sc}` | {lab.removeprefix('pair, ')} | {accuracy_cells(by[(lab, sc)]['accuracy'])} |")
    el = time.perf_counter() - t0
    made_by = dev_command(ap, args, "dead_reckoning_select.py", "" if base is None else f" --fresh-base-seed {base}")
    lines = [
        "# Which filter of a cross-checked pair to believe where they disagree, by the gyro's dead reckoning (development seeds)",
        "",
        f"Made by `{made_by}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. In the filter with the "
        "flat-line check, as `referee_select.md`: the shipped constant, the re-tuned one and the guarded shipped constant; then the "
        f"cross-checked pair ({PAIR_TOLERANCE_DEG:g} deg; the re-tuned constant first, the guarded shipped constant second) that believes, where "
        f"the two estimates disagree, the filter whose innovations had the smaller mean square over the last {CHOSEN_WINDOW_S:g} s (the "
        "twenty-second pass), or the one whose attitude estimate is nearer a dead reckoning: the gyro's measured rates less a gyro-bias "
        "estimate, integrated from an attitude estimate of a sample before (no magnetometer sample after it), sample by sample or on the "
        f"mean distance difference over the last {SMOOTH_S:g} s; the dead reckoning runs over each disagreement from the last sample the two "
        f"agreed on (the first filter's estimates there, at most {LONGEST_S:g} s), or only in a magnetometer fault that a magnitude-residual "
        f"flag shows ({MAG_FLAG_SAMPLES}-sample mean beyond {MAG_FLAG_ON_SIGMA:g} sigma, until within {MAG_FLAG_OFF_SIGMA:g}; none before "
        f"{MAG_FLAG_FROM_S:g} s), of the second filter or of both at once, from the flag's detection, anchored on the sample before its start "
        "(the pair's estimates there). Where there is no dead reckoning, or it is farther from the nearer of the two than they are apart (or, "
        "where the row says so, than 0.5 or 0.25 x that), the choice by innovations; where the row says so, also from the first process-fault "
        f"detection of either filter on that came at most {DETECTION_BEFORE_S:g} s before the disagreement began or during it; only from the "
        f"first magnetometer jump on (a step of both filters' innovations beyond {JUMP_SIGMA:g} x the RMS of their steps over the last "
        f"{JUMP_WINDOW_S:g} s) that came at most {JUMP_BEFORE_S:g} s before or during it; or until the dead reckoning's predicted measurement "
        f"(the anchor's magnetometer-bias estimate) leaves the measurement by more than {DRIFT_GROWTH:g} x the larger of its mean over the "
        f"disagreement's first {DRIFT_INITIAL_S:g} s and the second filter's innovation RMS over the {CHOSEN_WINDOW_S:g} s before it (a gyro "
        f"fault's drift); or, where the row says so, from the first decision interval on in which the second filter's NIS-jump guard held "
        f"its chi-square threshold at the top (taking the NIS rise for a process fault) that began at most {GUARD_BEFORE_S:g} s before the "
        "disagreement or during it. Cells: the mean RMSE / the reference's, then the mean fault-window maximum / the reference's where the scenario has a "
        "fault; against the shipped constant, then against the re-tuned one. "
        + paired_episode_text(n_draws)
        + " Development seeds only, in no "
        + ("suite (the seed sets of `results/jump_guard.md`)." if base is None else "suite: a set no script had scored, run once after the choices were fixed."),
        *sections,
        "",
        f"## The chance of a {TEST_SEEDS_PER_SCENARIO}-seed campaign, against both constants at once",
        "",
        f"As `choice_headroom.md`: of {n_draws} draws of {TEST_SEEDS_PER_SCENARIO} seeds per scenario from the seed set's, the share on which "
        f"the suite target holds against both constants (ratio of means <= {SUITE_LIMIT:g}, p < 0.01, the mean and the signed ranks lower), "
        f"the share on which the per-scenario target holds against both (every scenario's mean RMSE and mean fault-window maximum at most "
        f"{PER_SCENARIO_LIMIT:g} x each constant's), and the share on which both hold (the per-sample hindsight bound's shares are in "
        "`choice_headroom.md`).",
        "",
        "| seed set | pair | suite target, per-scenario target, both |",
        "|---|---|---|",
        *chance_rows,
        *accuracy_table("## How often each choice believed the better filter where they disagree", accuracy_rows),
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
