"""Command line: ``raukf-gym benchmark | simulate | check-config | train | tune | evaluate``.

Every command validates its whole configuration before it runs anything; an invalid config
prints ``error: <key> ...`` and exits with status 2 without writing a file.
"""

from __future__ import annotations

import argparse
import sys
import time

from raukf_gym.validation import ConfigError


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default=None, help="experiment YAML (default: configs/paper.yaml)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set filter.gamma=0.02 (repeatable)",
    )


def cmd_benchmark(args: argparse.Namespace) -> int:
    from raukf_gym.benchmark import run_benchmark, write_results
    from raukf_gym.config import load_config

    overrides = list(args.overrides)
    if args.seeds is not None:
        overrides.append(f"benchmark.seeds={args.seeds}")
    if args.out is not None:
        overrides.append(f"benchmark.out_dir={args.out}")
    cfg = load_config(args.config, overrides)
    command = "raukf-gym " + " ".join(sys.argv[1:]) if args.command_text is None else args.command_text
    t0 = time.perf_counter()
    res = run_benchmark(cfg, progress=not args.quiet, command=command)
    res.timings_s["total"] = time.perf_counter() - t0
    paths = write_results(res, figures=not args.no_figures)
    for c in res.claims:
        mark = {True: "PASS", False: "FAIL", None: "n/a "}[c["passed"]]
        print(f"[{mark}] {c['claim']}: {c['measured']}")
    print(f"wrote {len(paths)} files to {cfg.benchmark.out_dir} in {res.timings_s['total']:.1f} s")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    import dataclasses

    from raukf_gym.config import load_config
    from raukf_gym.sim.trajectory import generate_trajectory

    cfg = load_config(args.config, args.overrides)
    sc = cfg.scenario
    if args.scenario is not None:
        if args.scenario not in cfg.benchmark.scenarios:
            raise ConfigError(f"--scenario {args.scenario!r}: allowed {sorted(cfg.benchmark.scenarios)}")
        sc = dataclasses.replace(sc, faults=cfg.benchmark.scenarios[args.scenario].faults)
    traj = generate_trajectory(sc, args.seed)
    traj.save_npz(args.out)
    print(f"wrote {args.out}: {traj.n_steps} intervals of {sc.dt_s} s, seed {args.seed}, {len(sc.faults)} fault(s)")
    return 0


def cmd_check_config(args: argparse.Namespace) -> int:
    from raukf_gym.config import dump_config, load_config

    cfg = load_config(args.config, args.overrides)
    print(dump_config(cfg), end="")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="raukf-gym", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)

    b = sub.add_parser("benchmark", help="paper benchmark: all variants, nominal and fault, paired seeds")
    _add_config_args(b)
    b.add_argument("--seeds", type=int, default=None, help="Monte-Carlo seeds (default from the config: 20)")
    b.add_argument("--out", default=None, help="output folder (default from the config: results/benchmark)")
    b.add_argument("--no-figures", action="store_true", help="skip the figures")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.add_argument("--command-text", default=None, help=argparse.SUPPRESS)
    b.set_defaults(func=cmd_benchmark)

    s = sub.add_parser("simulate", help="write one truth trajectory (npz; arrays documented in the README)")
    _add_config_args(s)
    s.add_argument("--seed", type=int, required=True)
    s.add_argument("--out", required=True, help="output .npz path")
    s.add_argument("--scenario", default=None, help="apply the faults of this benchmark scenario (e.g. fault)")
    s.set_defaults(func=cmd_simulate)

    for name, help_ in (
        ("train", "train an SB3 agent (agents/train.py; --config configs/agents/ppo.yaml)"),
        ("tune", "find the best constant gamma and threshold with Optuna (agents/tune.py)"),
        ("evaluate", "paired-seed evaluation of policies over a suite (agents/evaluate.py)"),
    ):
        sub.add_parser(name, help=help_, add_help=False)  # dispatched in main()

    c = sub.add_parser("check-config", help="validate a config and print it with every default filled in")
    _add_config_args(c)
    c.set_defaults(func=cmd_check_config)
    return p


AGENT_COMMANDS = ("train", "tune", "evaluate")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in AGENT_COMMANDS:
        # the agent scripts parse their own arguments (raukf-gym train --help, ...)
        import importlib

        try:
            return int(importlib.import_module(f"agents.{argv[0]}").main(argv[1:]) or 0)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
