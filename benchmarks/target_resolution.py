"""Can ten test seeds per scenario tell a 5 % loss from a gain? Issue 11's per-scenario target
("no scenario more than 5 % worse than the best constant") against the episode-to-episode spread
of an evaluation campaign that ran both policies on many paired seeds.

    python benchmarks/target_resolution.py    # -> results/target_resolution.md (seconds)

It reads a campaign's ``runs.csv`` (default: ``results/validation_holdout``, 50 validation seeds
per scenario that checkpoint selection never scored) and, per scenario and for each learned
policy against the baseline:

- the ratio of the learned policy's mean RMSE (each episode's mean over the training runs, as the
  paired tables take it) to the baseline's, with a paired bootstrap 95 % CI over episodes
  (resampling episodes, both policies together);
- for a test campaign of ``--test-seeds`` (10) episodes drawn from the same population: the
  probability that the scenario passes (RMSE ratio and fault-window-maximum ratio both <= 1.05),
  and the 2.5-97.5 % range of its RMSE ratio;
- the probability that every scenario passes, the product over scenarios (each scenario draws its
  own seeds, so they are independent).

The bootstrap treats the campaign's episodes as the population, so it shows how much of a
verdict on ten seeds is the draw; it does not say which policy is better.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from raukf_gym.across_seeds import METRIC_COLUMNS, bootstrap_ratios, collapse_runs  # noqa: E402
from raukf_gym.across_seeds import SCENARIO_TOLERANCE as TOLERANCE  # noqa: E402

CAMPAIGN = os.path.join(REPO, "results", "validation_holdout")


def read_campaign(path: str) -> dict[str, dict[str, dict[int, tuple[float, float]]]]:
    """scenario -> policy -> seed -> (RMSE, fault-window max), each the mean over training runs
    (:func:`raukf_gym.across_seeds.collapse_runs`, as the paired tables take it)."""
    with open(os.path.join(path, "runs.csv")) as fh:
        rows = [{**r, "seed": int(r["seed"]), **{m: float(r[m]) for m in METRIC_COLUMNS}} for r in csv.DictReader(fh)]
    out: dict = {}
    for r in collapse_runs(rows):
        out.setdefault(r["scenario"], {}).setdefault(r["policy"], {})[r["seed"]] = (r["attitude_rmse_deg"], r["fault_window_max_deg"])
    return out


def resolution(learned: np.ndarray, baseline: np.ndarray, test_seeds: int, reps: int, rng: np.random.Generator) -> dict:
    """``learned``, ``baseline``: (episodes, 2) paired RMSE and fault-window max (NaN: no fault window).

    Returns the campaign's RMSE ratio with its paired bootstrap 95 % CI, and for draws of
    ``test_seeds`` episodes the probability of passing (every defined ratio <= TOLERANCE) and the
    2.5-97.5 % range of the RMSE ratio."""
    n = len(baseline)
    has_fw = bool(np.all(np.isfinite(baseline[:, 1])))
    cols = [0, 1] if has_fw else [0]
    full = bootstrap_ratios(learned[:, cols], baseline[:, cols], n, reps, rng)
    small = bootstrap_ratios(learned[:, cols], baseline[:, cols], test_seeds, reps, rng)
    return {
        "episodes": n,
        "ratio": float(learned[:, 0].mean() / baseline[:, 0].mean()),
        "ratio_ci": tuple(float(x) for x in np.percentile(full[:, 0], [2.5, 97.5])),
        "fw_ratio": float(learned[:, 1].mean() / baseline[:, 1].mean()) if has_fw else math.nan,
        "p_pass": float(np.mean(np.all(small <= TOLERANCE, axis=1))),
        "small_range": tuple(float(x) for x in np.percentile(small[:, 0], [2.5, 97.5])),
    }


def _fail(message: str) -> None:
    """Bad input: one line on stderr, exit status 2, nothing written."""
    print(message, file=sys.stderr)
    raise SystemExit(2)


def resolution_cells(r: dict) -> list[str]:
    """The table cells of a :func:`resolution` result: the RMSE ratio with its CI, the
    fault-window-maximum ratio (``-`` without a fault window), P(pass) and the ratio range."""
    fw = "-" if math.isnan(r["fw_ratio"]) else f"{r['fw_ratio']:.3f}"
    return [f"{r['ratio']:.3f} [{r['ratio_ci'][0]:.3f}, {r['ratio_ci'][1]:.3f}]", fw, f"{r['p_pass']:.2f}", f"{r['small_range'][0]:.3f}-{r['small_range'][1]:.3f}"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--campaign", default=CAMPAIGN, metavar="DIR", help="an evaluation directory with runs.csv (default: %(default)s)")
    ap.add_argument("--baseline", default="best_constant", help="the baseline policy's table name (default: %(default)s)")
    ap.add_argument("--policies", nargs="+", default=None, metavar="NAME", help="the policies to judge, by table name (default: every learned one)")
    ap.add_argument("--test-seeds", type=int, default=10, help="episodes per scenario of the test campaign the target is judged on (default: %(default)s)")
    ap.add_argument("--reps", type=int, default=4000, help="bootstrap resamples (default: %(default)s)")
    ap.add_argument("--out", default=os.path.join(REPO, "results", "target_resolution.md"))
    ns = ap.parse_args()
    if not os.path.isfile(os.path.join(ns.campaign, "runs.csv")):
        _fail(f"error: --campaign {ns.campaign}: no runs.csv there (an evaluate --out directory)")
    if not 2 <= ns.test_seeds <= 10000 or not 100 <= ns.reps <= 10**6:
        _fail("error: --test-seeds must be 2-10000 and --reps 100-1000000")
    t0 = time.time()
    data = read_campaign(ns.campaign)
    names = sorted({p for pols in data.values() for p in pols})
    policies = ns.policies or [p for p in names if p.startswith("learned")]
    unknown = [p for p in policies if p not in names]
    if unknown:
        _fail(f"error: --policies {' '.join(unknown)}: not in {ns.campaign}/runs.csv; allowed: {', '.join(names)}")
    if not policies or any(ns.baseline not in pols for pols in data.values()):
        _fail(f"error: --campaign {ns.campaign}: needs learned policies (or --policies) and --baseline {ns.baseline} in every scenario")
    rng = np.random.default_rng(0)
    rel = os.path.relpath(ns.campaign, REPO)
    policies_arg = (" --policies " + " ".join(ns.policies)) if ns.policies else ""
    out_arg = f" --out {os.path.relpath(ns.out, REPO)}" if os.path.abspath(ns.out) != os.path.join(REPO, "results", "target_resolution.md") else ""
    lines = [
        "# Can ten test seeds resolve the per-scenario target?",
        "",
        f"Made by `python benchmarks/target_resolution.py --campaign {rel}{policies_arg} --test-seeds {ns.test_seeds}{out_arg}` on {time.strftime('%Y-%m-%d')} "
        f"(seconds). Campaign: `{rel}/runs.csv`; baseline `{ns.baseline}`; {ns.reps} bootstrap resamples of its paired episodes. "
        "Ratio: learned mean RMSE (each episode's mean over the training runs) / the baseline's, with its paired bootstrap 95 % CI. "
        f"P(pass): how often a test campaign of {ns.test_seeds} episodes drawn from this campaign's would find the scenario "
        f"within {TOLERANCE:.2f} x on RMSE and on the fault-window maximum (where the scenario has a fault); "
        f"range: the 2.5-97.5 % range of its RMSE ratio on {ns.test_seeds} episodes. "
        "The last row multiplies P(pass) over the scenarios (each draws its own seeds).",
        "",
    ]
    for pol in policies:
        n = ns.test_seeds
        head = f"| scenario | episodes | RMSE ratio [95 % CI] | fault-window max ratio | P(pass) on {n} seeds | RMSE ratio range on {n} seeds |"
        lines += [f"## {pol}", "", head, "|---|---|---|---|---|---|"]
        p_all = 1.0
        for sc, pols in data.items():
            seeds = sorted(pols[ns.baseline])
            if pol not in pols or sorted(pols[pol]) != seeds:
                _fail(f"error: --campaign {ns.campaign}: {pol} and {ns.baseline} are not paired on scenario {sc}")
            r = resolution(np.array([pols[pol][s] for s in seeds]), np.array([pols[ns.baseline][s] for s in seeds]), ns.test_seeds, ns.reps, rng)
            p_all *= r["p_pass"]
            lines.append("| " + " | ".join([sc, str(r["episodes"]), *resolution_cells(r)]) + " |")
        lines += [f"| every scenario | | | | {p_all:.3f} | |", ""]
    from raukf_gym.atomic import write_text_atomic

    write_text_atomic(ns.out, "\n".join(lines))
    print(f"wrote {ns.out} in {time.time() - t0:.1f} s")


if __name__ == "__main__":
    main()
