"""Fault isolation in the filter itself: the magnitude gate (``filter.process_fault.magnitude_gate_sigma``,
:func:`raukf_gym.filter.process_fault.pf_magnitude_gate`) drops a magnetometer sample from the update
where the field-magnitude residual, which no attitude explains, says the sensor is off. Run on the
constants and on ``innovation_select.py``'s pair, on development seeds only: the seed sets A-D of
``benchmarks/jump_guard.py``, all in the filter with the flat-line check (the twenty-ninth pass of issue 11).

    python benchmarks/magnitude_gate.py    # -> results/magnitude_gate.md (about 6 minutes on 2 cores)

Why: where the pair's filters disagree in a magnetometer fault, the one that followed the faulty
measurement has the smaller innovations, and the choice by innovations believes it
(``innovation_select.md``, ``referee_select.md``). A sample that neither filter takes cannot pull
either, so the two should agree through the fault and the choice should not matter there. The gate
reads the normalised magnitude residual ``r`` of the detector (spec section 9) and its exponential
window over :data:`GATE` ``magnitude_gate_horizon_s``; it opens a run only while the filter's slow mean
NIS is healthy (a lost filter's residual is off through its own bias estimate), and drops at most
``magnitude_gate_longest_s`` of samples between clean stretches of that length.

Each episode runs each filter once without and once with the gate; the pairs (the re-tuned constant
first, the guarded shipped constant second, 0.2 deg, the choice by innovations over 1000 s) are those
runs with the output chosen sample by sample. Two tables per seed set: against the constants without
the gate (what the gate changes, the constants' included), and in the filter with the gate against
the constants with it (the target's comparison, if the gate were the filter); each with the paired
test and its chance on a 10-seed campaign. Then the share of samples the gate dropped, and how often
the pair's choice believed the better filter where its filters disagree, in both filters.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from benchmarks.campaign_args import dev_command, parse_dev_args  # noqa: E402
from benchmarks.flatline import N_TEST_DRAWS, PAIR_TOLERANCE_DEG, paired_episode_text  # noqa: E402
from benchmarks.innovation_select import (  # noqa: E402
    CHOSEN_WINDOW_S,
    FILTERS,
    accuracy_cells,
    accuracy_table,
    choice_accuracy,
    flatline_env,
    innovation_choice,
    pair_label,
    pair_records,
    seed_set_section,
    summed_accuracy,
)
from benchmarks.jump_guard import SEED_SETS, suite_for  # noqa: E402

#: the gate's settings (``filter.process_fault``): 5 sigmas, the defaults otherwise
GATE = {"magnitude_gate_sigma": 5.0}
GATED = ", with the gate"
PAIR_LABEL = pair_label(CHOSEN_WINDOW_S)


def gated_env(suite, sc):
    """The env of scenario ``sc`` in the filter with the flat-line check and the gate :data:`GATE`."""
    cfg = flatline_env(suite, sc)
    pf = dataclasses.replace(cfg.filter.process_fault, **GATE)
    return dataclasses.replace(cfg, filter=dataclasses.replace(cfg.filter, process_fault=pf))


def gated_samples(recs: list[np.ndarray], scenarios, n_samples: int, dt_s: float) -> tuple[int, int, int]:
    """(samples in a magnetometer fault's window (start to end) that the gate dropped, samples in those windows with a
    measurement) over the episodes: a dropped sample has no innovation but the gate's residual
    (``REC_R``), a missing one neither."""
    from raukf_gym.evaluation import nan_padded
    from raukf_gym.filter import kernel as K
    from raukf_gym.sim.faults import GYRO_FAULT_KINDS

    t_s = (np.arange(n_samples) + 1) * dt_s
    gated = in_fault = 0
    for rec, scen in zip(recs, scenarios, strict=True):
        r = nan_padded(rec, n_samples)
        window = np.zeros(n_samples, bool)
        for f in scen.faults:
            if f.kind not in GYRO_FAULT_KINDS:
                window |= f.window(t_s)
        have = window & np.isfinite(r[:, K.REC_R])
        in_fault += int(have.sum())
        gated += int((have & np.isnan(r[:, K.REC_INNOV])).sum())
    return gated, in_fault


def run_cell(scenario: str, n_seeds: int, base_seed: int, extra: bool) -> list[dict]:
    """:data:`FILTERS` and the pair on one scenario's first ``n_seeds`` seeds, without and with the gate."""
    from raukf_gym.evaluation import policy_from_spec, run_episodes, run_metrics, scenario_draw
    from raukf_gym.filter import kernel as K

    suite = suite_for(base_seed, extra)
    sc = next(s for s in suite.scenarios if s.name == scenario)
    seeds = suite.scenario_seeds(scenario, n_seeds)
    out = []
    for suffix, cfg in (("", flatline_env(suite, sc)), (GATED, gated_env(suite, sc))):
        dt_s = cfg.scenario.dt_s
        records = {}
        for lab, spec in FILTERS.items():
            core, recs = run_episodes(cfg, policy_from_spec(spec, cfg), seeds, scenario_draw(cfg, sc.faults))
            rows = run_metrics(sc, core, recs)
            gated, in_fault = gated_samples(recs, core.scenarios, core.n_samples, dt_s)
            out.append(
                {
                    "label": lab + suffix,
                    "scenario": scenario,
                    "rmse": [r["attitude_rmse_deg"] for r in rows],
                    "fw_max": [r["fault_window_max_deg"] for r in rows],
                    "gated": (int(core.bf.counters[:, K.CNT_GATED].sum()), gated, in_fault, core.n_samples * len(recs)),
                }
            )
            if lab in ("re-tuned constant", "guarded constant"):
                records[lab] = recs
            del recs
        first, second = records.pop("re-tuned constant"), records.pop("guarded constant")
        believe = [innovation_choice(a, b, core.n_samples, int(round(CHOSEN_WINDOW_S / dt_s))) for a, b in zip(first, second, strict=True)]
        counts = [choice_accuracy(a, b, core.n_samples, c, s.faults, dt_s, sc.fault_tail_s) for a, b, c, s in zip(first, second, believe, core.scenarios, strict=True)]
        rows = run_metrics(sc, core, [pair_records(a, b, core.n_samples, c) for a, b, c in zip(first, second, believe, strict=True)])
        out.append(
            {
                "label": PAIR_LABEL + suffix,
                "scenario": scenario,
                "rmse": [r["attitude_rmse_deg"] for r in rows],
                "fw_max": [r["fault_window_max_deg"] for r in rows],
                "accuracy": summed_accuracy(counts),
            }
        )
        del first, second
    return out


def gated_cell(counts: tuple[int, int, int, int]) -> str:
    """A gated-share cell: of all samples; of the magnetometer faults' samples with a measurement (where the scenario has such faults)."""
    total, in_fault_gated, in_fault, n = counts
    return f"{total / n:.4f}" + (f", {in_fault_gated / in_fault:.3f} of {in_fault}" if in_fault else "")


def gated_as_reference(res: list[dict]) -> list[dict]:
    """The runs with the gate under the plain labels, so that the tables read the constants with the gate as the references."""
    return [r | {"label": r["label"].removesuffix(GATED)} for r in res if r["label"].endswith(GATED)]


def main() -> None:
    ap, args = parse_dev_args(
        __doc__.split("\n\n")[0],
        os.path.join(REPO, "results", "magnitude_gate.md"),
        "a smoke run (tests): 2 seeds of one scenario of the first seed set; not the benchmark",
    )
    from raukf_gym.atomic import write_text_atomic

    seed_sets = [(SEED_SETS[0][0], 2, SEED_SETS[0][2], False)] if args.quick else SEED_SETS
    plain = [*FILTERS, PAIR_LABEL]
    labels = [*plain, *(lab + GATED for lab in plain)]
    n_draws = 20 if args.quick else N_TEST_DRAWS
    t0 = time.perf_counter()
    sections, gated_rows, accuracy_rows = [], [], []
    with ProcessPoolExecutor(args.workers) as pool:
        for name, n, base, extra in seed_sets:
            scenarios = ["large_bias_step"] if args.quick else [s.name for s in suite_for(base, extra).scenarios]
            res = [r for f in [pool.submit(run_cell, sc, n, base, extra) for sc in scenarios] for r in f.result()]
            set_id = name.split(":")[0]
            sections += seed_set_section(f"{name}: against the constants without the gate", n, res, scenarios, labels, n_draws)
            sections += seed_set_section(f"{name}: in the filter with the gate, against the constants with it", n, gated_as_reference(res), scenarios, plain, n_draws)
            by = {(r["label"], r["scenario"]): r for r in res}
            for lab in FILTERS:
                gated_rows.append(f"| {set_id} | {lab} | " + " | ".join(f"`{sc}` {gated_cell(by[(lab + GATED, sc)]['gated'])}" for sc in scenarios) + " |")
            for sc in scenarios:
                for suffix in ("", GATED):
                    cells = accuracy_cells(by[(PAIR_LABEL + suffix, sc)]["accuracy"])
                    accuracy_rows.append(f"| {set_id} | `{sc}` | {PAIR_LABEL.removeprefix('pair, ')}{suffix} | {cells} |")
    el = time.perf_counter() - t0
    gate_text = ", ".join(f"`{k}` {v:g}" for k, v in GATE.items())
    lines = [
        "# The magnitude gate: fault isolation in the filter, on the constants and the pair (development seeds)",
        "",
        f"Made by `{dev_command(ap, args, 'magnitude_gate.py')}` on {time.strftime('%Y-%m-%d')} in {el:.0f} s. In the filter with the flat-line check, "
        f"as `innovation_select.md`, without and with the magnitude gate (`filter.process_fault`: {gate_text}, the other gate settings their defaults): "
        "the shipped constant, the re-tuned one and the guarded shipped constant, and the cross-checked pair "
        f"({PAIR_TOLERANCE_DEG:g} deg; the re-tuned constant first, the guarded shipped constant second) that believes, where the two estimates "
        f"disagree, the filter whose innovations had the smaller mean square over the last {CHOSEN_WINDOW_S:g} s (the twenty-second pass). "
        "Cells: the mean RMSE / the reference's, then the mean fault-window maximum / the reference's where the scenario has a fault; against the "
        "shipped constant, then against the re-tuned one; in each seed set's first table the references are the constants without the gate, in its "
        "second the constants with it (every row there runs with the gate). " + paired_episode_text(n_draws) + " Development seeds only, in no "
        "suite (the seed sets of `results/jump_guard.md`).",
        *sections,
        "",
        "## The share of samples the gate dropped",
        "",
        "Of all the samples of the scenario's episodes; then, where it has magnetometer faults, of the samples with a measurement in their "
        "windows (start to end), of that many.",
        "",
        "| seed set | filter | scenarios |",
        "|---|---|---|",
        *gated_rows,
        *accuracy_table("## How often the pair's choice believed the better filter where they disagree, without and with the gate", accuracy_rows),
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({el:.0f} s)")


if __name__ == "__main__":
    main()
