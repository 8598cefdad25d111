"""What the scripts that re-run some episodes of a campaign share (``readiness.py``,
``detection_triggered.py``, ``rise_time.py``, ``hindsight_bound.py``): the command line (workers,
seeds per scenario at most the campaign's, the output file, a smoke mode for the tests; without
the seeds for the development scripts ``flatline.py``, ``innovation_select.py``, ``learned_select.py``), one
scenario's episodes, the best constant's values, the check that those episodes are the
campaign's own, the rows of a table of rules against the constant, and the runs of an
``--inner`` run set (``jump_guard.py``, ``rollout_veto.py``)."""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from collections.abc import Callable, Iterable, Sequence

import numpy as np


def parse_campaign_args(
    description: str, default_out: str, quick_help: str, max_seeds: int = 20, add_arguments: Callable[[argparse.ArgumentParser], None] | None = None
) -> argparse.Namespace:
    """Parse ``--workers --seeds --out --quick`` (and what ``add_arguments`` adds); ``--seeds``
    outside 1..max_seeds exits 2 with one line. Sets ``RAUKF_GYM_THREADS=1`` (one process per core)
    unless it is set."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=max_seeds, help=f"seeds per scenario (the campaign's {max_seeds})")
    ap.add_argument("--out", default=default_out)
    ap.add_argument("--quick", action="store_true", help=quick_help)
    if add_arguments is not None:
        add_arguments(ap)
    args = ap.parse_args()
    if not 1 <= args.seeds <= max_seeds:
        ap.exit(2, f"error: --seeds {args.seeds}: 1 to {max_seeds} (the campaign it is checked against has {max_seeds} per scenario)\n")
    os.environ.setdefault("RAUKF_GYM_THREADS", "1")
    return args


def parse_dev_args(
    description: str, default_out: str, quick_help: str, add_arguments: Callable[[argparse.ArgumentParser], None] | None = None
) -> tuple[argparse.ArgumentParser, argparse.Namespace]:
    """The development scripts' ``--workers --out`` (what ``add_arguments`` adds) ``--quick``, and
    the parser (for its defaults); ``--workers`` below 1 or an ``--out`` that is a folder exits 2
    with one line. Sets ``RAUKF_GYM_THREADS=1`` (one process per core) unless it is set."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=default_out)
    if add_arguments is not None:
        add_arguments(ap)
    ap.add_argument("--quick", action="store_true", help=quick_help)
    args = ap.parse_args()
    if args.workers < 1:
        ap.exit(2, f"error: --workers {args.workers}: at least 1\n")
    if os.path.isdir(args.out):
        ap.exit(2, f"error: --out {args.out}: a folder; give a file\n")
    os.environ.setdefault("RAUKF_GYM_THREADS", "1")
    return ap, args


def dev_command(ap: argparse.ArgumentParser, args: argparse.Namespace, script: str, options: str = "") -> str:
    """The command that made a development script's file, for its header: ``python
    benchmarks/SCRIPT``, then ``options`` (the script's own flags as given, each with a leading
    space), ``--quick`` if set and ``--out`` where it is not the default (relative to the repository)."""
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cmd = f"python benchmarks/{script}{options}" + (" --quick" if args.quick else "")
    return cmd + (f" --out {os.path.relpath(args.out, repo)}" if args.out != ap.get_default("out") else "")


def scenario_episodes(suite_path: str, scenario: str, n_seeds: int):
    """The suite, its scenario named ``scenario`` and that scenario's first ``n_seeds`` seeds."""
    from raukf_gym.evaluation import load_suite

    suite = load_suite(suite_path)
    return suite, next(s for s in suite.scenarios if s.name == scenario), suite.scenario_seeds(scenario, n_seeds)


def fail(message: str) -> None:
    """One line on stderr and exit status 2 (bad input; nothing written)."""
    print(message, file=sys.stderr)
    raise SystemExit(2)


def run_set_specs(inner: str, flag: str = "--inner") -> dict[int | None, str]:
    """Training seed -> that run's spec (``model:RUN_DIR`` and ``inner``'s options as written) of
    the training runs of ``inner`` (``model:RUN_SET[,option=value]``, a script's ``--inner`` or ``flag``), in
    training-seed order; a ConfigError naming it when it is no such directory or holds no run."""
    from raukf_gym.evaluation import _run_seed, run_dirs_of, split_model_spec
    from raukf_gym.paths import resolve_input
    from raukf_gym.validation import ConfigError

    if not inner.startswith("model:"):
        raise ConfigError(f"{flag} {inner!r}: allowed model:RUN_SET[,option=value] (a multi-seed training)")
    path, _, _ = split_model_spec(inner)
    if not os.path.isdir(resolve_input(path)):
        raise ConfigError(f"{flag} {inner!r}: {path}: no such run directory")
    runs = run_dirs_of(resolve_input(path))
    if not runs:
        raise ConfigError(f"{flag} {inner!r}: {path} holds no training run (no config.yaml)")
    suffix = inner[6 + len(path) :]  # @best and the options, as written
    return {_run_seed(r): f"model:{r}{suffix}" for r in runs}


def constant_values(path: str) -> dict[str, float]:
    """The best constant's values in a ``raukf-gym tune`` result (``best_constant.json``)."""
    with open(path) as fh:
        return json.load(fh)["values"]


def check_campaign_episodes(runs_csv: str, policy: str, results: Iterable[tuple[str, list[int], list[float]]], what: str) -> None:
    """Exit with one line, before anything is written, unless every (scenario, seeds, RMSEs) of
    ``results`` equals ``policy``'s attitude RMSE in the campaign's ``runs_csv`` to 1e-6: the
    control that these are the campaign's episodes. ``what`` names the runs in the message."""
    with open(runs_csv) as fh:
        ref = {(r["scenario"], int(r["seed"])): float(r["attitude_rmse_deg"]) for r in csv.DictReader(fh) if r["policy"] == policy}
    for scenario, seeds, rmse in results:
        for s, v in zip(seeds, rmse):
            want = ref[(scenario, s)]
            if abs(v - want) > 1e-6 * max(1.0, want):
                raise SystemExit(f"error: {what} on {scenario} seed {s} gives {v!r} deg, evaluate's runs.csv {want!r}; nothing written")


def ratio_rows(by: dict, labels: Sequence[str], scenarios: Sequence[str], on_digits: int | None = 2) -> list[str]:
    """Markdown rows, one per label: the suite mean RMSE [deg] and its ratio to ``constant``'s,
    then per scenario the mean RMSE / the constant's, the mean fault-window maximum / the
    constant's where the scenario has a fault, and the share of decisions the rule was on (none
    with ``on_digits`` None).
    ``by[(label, scenario)]`` holds ``rmse``, ``fw_max`` (per episode) and ``on``."""
    const_sum = sum(np.mean(by[("constant", sc)]["rmse"]) for sc in scenarios)
    rows = []
    for lab in labels:
        s = sum(np.mean(by[(lab, sc)]["rmse"]) for sc in scenarios)
        cells = [f"{s / len(scenarios):.4g} ({s / const_sum:.3f})"]
        for sc in scenarios:
            r, c = by[(lab, sc)], by[("constant", sc)]
            cell = f"{np.mean(r['rmse']) / np.mean(c['rmse']):.3f}"
            if np.all(np.isfinite(c["fw_max"])):
                cell += f", {np.mean(r['fw_max']) / np.mean(c['fw_max']):.3f}"
            cells.append(cell if on_digits is None else cell + f"; on {r['on']:.{on_digits}f}")
        rows.append("| " + " | ".join([lab, *cells]) + " |")
    return rows
