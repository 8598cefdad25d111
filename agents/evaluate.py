"""Paired-seed evaluation of policies over a scenario suite.

    raukf-gym evaluate --suite configs/scenarios/test.yaml \\
        --policies paper ukf q_only r_only oracle best_constant model:RUN_DIR \\
        --seeds 10 --out DIR --workers 2 [--backend ray [--ray-address auto]] \\
        [--scenarios NAME ...]

Policies: ``paper``, ``ukf``, ``q_only``, ``r_only``, ``oracle``, ``random``,
``constant:gamma=G,chi2_threshold=T``, ``best_constant[:FILE]`` (default
results/tuning/best_constant.json) and ``model:RUN_DIR[@best]`` (a run's saved SB3 model with its
VecNormalize statistics, verified against the run's manifest, acting through the action mapping
it was trained with; ``,fallback_nis=R`` after it hands control to action 0 while the slow mean NIS
is at least R times its healthy value, :class:`raukf_gym.evaluation.FallbackPolicy`;
``,recover_nis=R`` after it or after ``best_constant`` sets gamma and the threshold to the tops of
their ranges while the slow mean NIS is at least R times healthy and the field magnitude looks
healthy, :class:`raukf_gym.evaluation.RecoverPolicy`; ``,recover_latched_nis=R`` the same with
the field magnitude healthy on every interval since the filter was last below the trigger;
``,nis_jump=J`` after either, alone or with one of those, sets the threshold to the top of its
range for 1000 s once the interval mean NIS has been at least J times its own slow mean on two
intervals with the field magnitude healthy, :class:`raukf_gym.evaluation.JumpGuardPolicy`;
``,nis_jump_locked=J`` instead the same guard whose trigger also needs the process-fault
detector's measurement-fault lockout on in that interval; ``,crosscheck_deg=T`` after a ``model:``
spec runs a second filter, ``best_constant`` with the spec's guard, on the same measurements and
reports the learned filter's estimate while the two are within T deg, the second's otherwise
(with ``,select_window_s=W`` after it: the one whose innovations had the smaller mean square over
the W s before), :class:`raukf_gym.evaluation.CrossCheckedPair`). ``model:DIR`` of a multi-seed training (``raukf-gym train --seeds``) is one
policy with a run per training seed. Every spec is checked, and every model loaded, before any
episode runs. Writes ``--out`` (default ``runs/evaluate__<time>``): ``runs.csv`` (one row per
scenario, policy run and seed), ``summary.md`` / ``summary.json`` (mean, 95 % CI, paired
difference from the paper policy with a Wilcoxon test, lost runs; for learned policies the
across-seeds IQM and mean with stratified-bootstrap CIs, the probability of improvement over each
baseline and the targets), ``fig_<scenario>.png`` and ``fig_probability_of_improvement.png``;
then prints the suite table. The suite format: configs/README.md.
"""

from __future__ import annotations

import argparse
import sys
import time

DEFAULT_POLICIES = ["paper", "ukf", "q_only", "r_only", "oracle", "best_constant"]


def evaluate(
    suite_path: str,
    policies: list[str],
    seeds: int | None,
    out: str,
    workers: int,
    command: str,
    progress: bool = True,
    backend: str = "local",
    ray_address: str | None = None,
    scenarios: list[str] | None = None,
) -> tuple[list[str], dict]:
    from raukf_gym.evaluation import expand_specs, load_suite, policy_from_spec, policy_labels, run_campaign, scenario_env_config, suite_table, write_outputs
    from raukf_gym.validation import ConfigError

    suite = load_suite(suite_path)
    chosen = chosen_scenarios(suite, suite_path, scenarios)
    try:
        policy_labels(policies)
    except ValueError as exc:
        raise ConfigError(f"--policies: {exc}") from None
    # check every policy run before any episode runs (a missing or corrupt model fails here, not mid-run)
    runs = expand_specs(policies)
    for sc in suite.scenarios:
        if sc.name not in chosen:
            continue
        env_cfg = scenario_env_config(suite, sc)
        for run in runs:
            policy_from_spec(run.spec, env_cfg)
    t0 = time.time()
    report: dict = {}
    rows = run_campaign(suite, policies, seeds=seeds, workers=workers, progress=progress, backend=backend, ray_address=ray_address, report=report, scenarios=chosen)
    paths = write_outputs(rows, suite, out, command, time.time() - t0, campaign=report, scenarios=chosen)
    if progress and rows:
        print(suite_table(rows))
    print(f"evaluated {len(policies)} policies x {len(chosen)} scenarios x {seeds or suite.seeds} seeds in {time.time() - t0:.0f} s -> {out}")
    print(
        f"campaign: {report['jobs']} jobs on {report['backend']} ({report['workers']} workers): "
        f"{report['completed']} completed, {report['retried']} retried, {len(report['failed'])} failed"
    )
    return paths, report


def chosen_scenarios(suite, suite_path: str, names: list[str] | None) -> list[str]:
    """The suite's scenarios that ``--scenarios`` names, in the suite's order (all where it names none)."""
    from raukf_gym.validation import ConfigError

    allowed = [s.name for s in suite.scenarios]
    for n in names or ():
        if n not in allowed:
            raise ConfigError(f"--scenarios {n!r} is not a scenario of {suite_path}: allowed {allowed}")
    return [n for n in allowed if not names or n in names]


def add_arguments(p: argparse.ArgumentParser) -> None:
    from raukf_gym.campaign import add_backend_arguments

    p.add_argument("--suite", default="configs/scenarios/test.yaml", metavar="FILE", help="scenario suite (format: configs/README.md; default: %(default)s)")
    p.add_argument("--policies", nargs="+", default=DEFAULT_POLICIES, metavar="SPEC", help="policies to compare on paired seeds (default: %(default)s); forms: "
                   "paper, ukf, q_only, r_only, oracle, process_fault, random, constant:gamma=G,chi2_threshold=T, "
                   "best_constant[:FILE][,recover_nis=R | ,recover_latched_nis=R][,nis_jump=J | ,nis_jump_locked=J], "
                   "model:RUN_DIR[@best][,fallback_nis=R | ,recover_nis=R | ,recover_latched_nis=R][,nis_jump=J | ,nis_jump_locked=J] "
                   "(a multi-seed training directory: one policy, a run per seed)")  # fmt: skip
    p.add_argument("--seeds", type=int, default=None, help="paired seeds per scenario (default: the suite's)")
    p.add_argument("--scenarios", nargs="+", default=None, metavar="NAME",
                   help="run only these scenarios of the suite, each on the seeds it has in the whole suite, so that the rows pair with "
                   "a whole-suite run's (default: all); the suite mean and the targets are then over these scenarios")  # fmt: skip
    p.add_argument("--out", default=None, metavar="DIR", help="output directory, relative to the working directory (default: a new runs/evaluate__<time>)")
    p.add_argument("--force", action="store_true", help="write into --out even if it is not empty")
    add_backend_arguments(p, 2, "worker processes or Ray CPUs; one (scenario, policy) job each (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no table at the end")


def run(ns: argparse.Namespace, command: str) -> int:
    from raukf_gym.paths import check_out_dir, default_out
    from raukf_gym.validation import ConfigError

    if ns.seeds is not None and not 1 <= ns.seeds <= 10000:
        raise ConfigError(f"--seeds {ns.seeds} is out of range: allowed 1 <= seeds <= 10000")
    from raukf_gym.campaign import check_backend_arguments

    check_backend_arguments(ns)
    out = check_out_dir(ns.out or default_out("evaluate"), force=ns.force)
    _, report = evaluate(ns.suite, ns.policies, ns.seeds, out, ns.workers, command, progress=not ns.quiet, backend=ns.backend, ray_address=ns.ray_address,
                         scenarios=ns.scenarios)  # fmt: skip
    if report["failed"]:
        print(f"warning: {len(report['failed'])} job(s) failed twice and are missing from the tables: " + ", ".join(f["job"] for f in report["failed"]), file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    from raukf_gym.cli import main as cli_main

    return cli_main(["evaluate", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
