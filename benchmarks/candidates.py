"""Every learned candidate that a campaign scored against issue 11's targets, in one table.

    python benchmarks/candidates.py      # -> results/candidates.md

Reads the ``## Targets`` table of every ``results/*/summary.md`` (the campaigns on RAUKF-v2 with
independent draws per scenario; ``results/evaluation_history/`` holds older env versions and is
left out) and writes one row per learned policy: the suite and its seeds, the suite mean against
the best constant with its paired p, the worst scenario against the best constant, and which of
the four targets passed. Where a campaign also runs a second static setting (``constant:...``), a
candidate passes the 0.85 x and the per-scenario target only if it passes them against both.
Each cell is the campaign's own ``summary.md``, except one: which way the paired test's signed
ranks point against each static setting (the summaries before the twenty-fourth pass do not say,
and a two-sided p under a lower mean can come from a policy worse on most episodes), recomputed
from the campaign's ``runs.csv`` with the summary's own pairing (:func:`raukf_gym.across_seeds.collapse_runs`,
:func:`raukf_gym.evaluation.overall`). A 0.85 x PASS whose ranks point against the policy counts as
a FAIL.
"""

from __future__ import annotations

import argparse
import glob
import os
import re
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

#: the four targets of a summary's ``## Targets`` table, by the start of their text
TARGETS = {
    "paper": "suite mean RMSE, IQM over training runs, <= 0.6 x paper",
    "constant": "suite mean RMSE, IQM over training runs, <= 0.85 x best_constant",
    "per_scenario": "no scenario more than 5 % worse than best_constant",
    "fw_paper": "never worse than paper on the fault-window maximum",
}
#: the same two targets against a second static setting of the campaign (``constant:...``, e.g. a
#: constant re-tuned in the suite's filter): a candidate passes a target only against both
SECOND_CONSTANT = {
    "constant": "suite mean RMSE, IQM over training runs, <= 0.85 x constant:",
    "per_scenario": "no scenario more than 5 % worse than constant:",
}
_MADE = re.compile(r"Made by `([^`]*)`.*?\((\d{4}-\d{2}-\d{2})\)")
_RATIO = re.compile(
    r"ratio ([\d.]+) \(CI of the IQM ([\d.e+-]+)-([\d.e+-]+)\), Wilcoxon p = ([\d.e+-]+) over (\d+) paired episodes"
    r"(?: \(signed ranks (?:for|against) it: [^)]*\))?, (\d+) training run"
)
_WORST = re.compile(r"worst: (\S+) (RMSE|fault-window max) ratio ([\d.]+)")
_ABOVE = re.compile(r"(\d+) of (\d+) scenarios above")


def _option(command: str, flag: str) -> str | None:
    m = re.search(rf"{flag} (\S+)", command)
    return m.group(1) if m else None


def seed_role(suite_file: str) -> str:
    """What a suite's seeds may decide (results/README.md): the selection seeds of ``validation*``,
    a holdout of ``validation_holdout*``, or the test suite."""
    if suite_file.startswith("validation_holdout"):
        return "holdout"
    if suite_file.startswith("validation"):
        return "selection"
    return "test" if suite_file.startswith("test") else "other"


def signed_ranks(runs_csv: str, labels: list[str]) -> dict[str, dict[str, tuple[float, float]]]:
    """Per learned label, per static setting of the campaign (``best_constant``, ``constant:...``):
    the paired test's rank sums where the label's RMSE is the lower and where it is the higher,
    over ``runs_csv``'s episodes (training runs averaged per episode, as the summary pairs them)."""
    import csv

    from raukf_gym.across_seeds import METRIC_COLUMNS, collapse_runs, static_baselines
    from raukf_gym.evaluation import overall

    with open(runs_csv, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r |= {m: float(r[m]) if r.get(m) not in (None, "") else float("nan") for m in METRIC_COLUMNS if m in r}
        r |= {k: r.get(k) == "True" for k in ("lost", "diverged")} | {"seed": int(r["seed"])}
    flat = collapse_runs(rows)
    statics = static_baselines(dict.fromkeys(r["policy"] for r in flat))
    return {lab: {b: ((o := overall(flat, lab, b))["w_lower"], o["w_higher"]) for b in statics} for lab in labels}


def parse_summary(path: str) -> list[dict]:
    """One dict per learned policy of ``path``'s targets table (empty without one)."""
    text = open(path, encoding="utf-8").read()
    if "## Targets" not in text:
        return []
    made = _MADE.search(text)
    command, date = (made.group(1), made.group(2)) if made else ("", "")
    models = re.findall(r"(model:\S+)", command)
    rows: dict[str, dict] = {}
    block = text.split("## Targets", 1)[1].split("\n## ", 1)[0]
    for line in block.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 4 or cells[2] not in ("PASS", "FAIL"):
            continue
        label, target, verdict, measured = cells
        key = next((k for k, t in TARGETS.items() if target.startswith(t)), None)
        second = next((k for k, t in SECOND_CONSTANT.items() if target.startswith(t)), None)
        if key is None and second is None:
            continue
        row = rows.setdefault(label, {"label": label})
        if second is not None:
            seen = row.setdefault("second", {})
            seen[second] = seen.get(second, "PASS") if verdict == "PASS" else "FAIL"  # every second constant must pass
            continue
        row[key] = verdict
        if key == "constant" and (m := _RATIO.search(measured)):
            row |= {"ratio": float(m.group(1)), "p": m.group(4), "episodes": int(m.group(5)), "runs": int(m.group(6))}
        if key == "per_scenario" and (m := _WORST.search(measured)):
            row |= {"worst": f"{m.group(1)} ({'RMSE' if m.group(2) == 'RMSE' else 'fw max'}) {m.group(3)}"}
            if a := _ABOVE.search(measured):
                row["above"] = f"{a.group(1)} of {a.group(2)}"
    script = re.match(r"python (benchmarks/\S+\.py)", command)
    runs_csv = os.path.join(os.path.dirname(path), "runs.csv")
    ranks = signed_ranks(runs_csv, list(rows)) if rows and os.path.exists(runs_csv) else {}
    out = []
    for label, row in rows.items():
        row["ranks"] = ranks.get(label, {})
        if any(lower <= higher for lower, higher in row["ranks"].values()) and row.get("constant") == "PASS":
            row["constant"] = "FAIL"  # a lower mean and p < 0.01 with the ranks against the policy
        for key, verdict in row.get("second", {}).items():
            if verdict == "FAIL":
                row[key] = "FAIL"
        if label.startswith("learned:"):
            spec = label.partition(":")[2]
        elif len(models) == 1:
            spec = models[0].partition(":")[2]
        else:
            spec = f"{label} of {script.group(1)}" if script else label
        spec = spec.removeprefix("results/runs/")
        out.append(
            row
            | {
                "campaign": os.path.basename(os.path.dirname(path)),
                "date": date,
                "suite": (suite := os.path.basename(_option(command, "--suite") or "test.yaml")),
                "role": seed_role(suite),
                "seeds": _option(command, "--seeds") or "",
                "policy": spec,
            }
        )
    return out


def table(rows: list[dict]) -> list[str]:
    head = [
        "| campaign | made | suite, seeds per scenario | seeds | learned policy | runs | suite mean x best constant (paired p) "
        "| signed ranks: for or against it (lower / higher) | worst scenario x best constant | scenarios above 1.05 | targets passed |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    body = []
    for r in sorted(rows, key=lambda r: (r["date"], r["campaign"], r["policy"])):
        passed = [k for k in TARGETS if r.get(k) == "PASS"]
        verdict = "**all four**" if len(passed) == len(TARGETS) else f"{len(passed)} of {len(TARGETS)}"
        failed_second = [k for k, v in r.get("second", {}).items() if v == "FAIL"]
        if failed_second:
            verdict += f" (fails {' and '.join('the 0.85 x' if k == 'constant' else 'the per-scenario' for k in failed_second)} target against the second constant)"
        ranks = "; ".join(
            f"{'best constant' if b == 'best_constant' else 'second constant'}: {'for' if lo > hi else 'against'} ({lo:.0f} / {hi:.0f})"
            for b, (lo, hi) in r.get("ranks", {}).items()
        )
        body.append(
            f"| `{r['campaign']}` | {r['date']} | `{r['suite']}`, {r['seeds']} | {r['role']} | `{r['policy']}` | {r.get('runs', '')} | "
            f"{r['ratio']:.3f} (p = {r['p']}) | {ranks} | {r.get('worst', '')} | {r.get('above', '')} | {verdict} |"
            if "ratio" in r
            else f"| `{r['campaign']}` | {r['date']} | `{r['suite']}`, {r['seeds']} | {r['role']} | `{r['policy']}` | | | {ranks} | | | {verdict} |"
        )
    return head + body


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", default=os.path.join(REPO, "results"), help="the folder whose */summary.md are read")
    ap.add_argument("--out", default=os.path.join(REPO, "results", "candidates.md"))
    args = ap.parse_args()
    from benchmarks.campaign_args import fail
    from raukf_gym.atomic import write_text_atomic

    if not os.path.isdir(args.results):
        fail(f"error: --results {args.results}: no such folder")
    if os.path.isdir(args.out):
        fail(f"error: --out {args.out}: a folder; give a file")
    rows = [r for path in sorted(glob.glob(os.path.join(args.results, "*", "summary.md"))) for r in parse_summary(path)]
    if not rows:
        fail(f"error: --results {args.results}: no summary.md with a targets table in its folders")
    n_all = sum(all(r.get(k) == "PASS" for k in TARGETS) for r in rows)
    lines = [
        "# Every learned candidate scored against issue 11's targets",
        "",
        f"Made by `python benchmarks/candidates.py` on {time.strftime('%Y-%m-%d')} from the `## Targets` table of every `results/*/summary.md` ({len(rows)} "
        f"learned policies in {len({r['campaign'] for r in rows})} campaigns; {n_all} pass all four targets on the seeds of their "
        "campaign). Each cell is its campaign's summary but the signed ranks, recomputed from its `runs.csv` as the summary pairs the episodes: "
        "which way the paired test points against each static setting (a 0.85 x PASS with the ranks against the policy counts as a FAIL). "
        "Targets: the suite mean (IQM over training runs) at "
        "most 0.6 x paper and 0.85 x the best constant, each with paired p < 0.01; no scenario more than 5 % worse than the best "
        "constant (RMSE and fault-window maximum), and against a second constant too where the campaign runs one (`constant:...`); "
        "never worse than paper on the fault-window maximum. Which suite may decide what is "
        "in `results/README.md`: `validation.yaml` (the selection seeds) chose and rejected candidates, the holdouts "
        "(`validation_holdout*.yaml`) decided between candidates on seeds selection never scored, and `test.yaml` "
        "(`evaluation/`) was run once on the final policies. A candidate that passes on the seeds that chose it and fails on the "
        "next ones is the pattern of this table.",
        "",
        *table(rows),
    ]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({len(rows)} learned policies)")


if __name__ == "__main__":
    main()
