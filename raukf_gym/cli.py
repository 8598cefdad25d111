"""Command line: ``raukf-gym benchmark | simulate | check-config | train | tune | evaluate | select``.

Every command checks its whole input (config files, ``--set`` overrides, policy specs, saved
models, output directory) before it runs or writes anything. Bad input prints one line,
``error: <what> ...`` naming the input and the allowed values, and exits with status 2, with no
traceback and no file written. Outputs follow :mod:`raukf_gym.paths`: ``--out`` is relative to the
working directory, the default is a new ``runs/<job>__<time>``, and a non-empty directory is
written into only with ``--force``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from raukf_gym.validation import ConfigError

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``error: raukf-gym train: ... (see raukf-gym train --help)``."""

    def error(self, message: str):
        print(f"error: {self.prog}: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default=None, metavar="FILE", help="experiment YAML (default: the shipped configs/paper.yaml; raukf-gym check-config prints it)")
    from raukf_gym.config import add_set_argument

    add_set_argument(p, "filter.gamma=0.02 (a dotted config key)")


def cmd_benchmark(args: argparse.Namespace) -> int:
    from raukf_gym.benchmark import run_benchmark, write_results
    from raukf_gym.config import check_metric_windows, load_config
    from raukf_gym.paths import check_out_dir, default_out

    overrides = list(args.overrides)
    if args.seeds is not None:
        overrides.append(f"benchmark.seeds={args.seeds}")
    cfg = load_config(args.config, overrides)
    check_metric_windows(cfg)
    out = check_out_dir(args.out or cfg.benchmark.out_dir or default_out("benchmark"), force=args.force)
    command = "raukf-gym " + " ".join(sys.argv[1:]) if args.command_text is None else args.command_text
    t0 = time.perf_counter()
    res = run_benchmark(cfg, progress=not args.quiet, command=command)
    res.timings_s["total"] = time.perf_counter() - t0
    paths = write_results(res, out, figures=not args.no_figures)
    for c in res.claims:
        mark = {True: "PASS", False: "FAIL", None: "n/a "}[c["passed"]]
        print(f"[{mark}] {c['claim']}: {c['measured']}")
    print(f"wrote {len(paths)} files to {out} in {res.timings_s['total']:.1f} s")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    import dataclasses

    from raukf_gym.config import load_config
    from raukf_gym.sim.trajectory import TRUTH_BYTES_PER_SAMPLE, check_fits_in_memory, generate_trajectory

    if not 0 <= args.seed <= 2**31 - 1:
        raise ConfigError(f"--seed {args.seed} is out of range: allowed 0 <= seed <= {2**31 - 1}")
    out = os.path.abspath(args.out)
    if os.path.isdir(out):
        raise ConfigError(f"--out {args.out}: is a directory; name the .npz file to write")
    parent = os.path.dirname(out)
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise ConfigError(f"--out {args.out}: {parent} is a file, so no file can be written under it")
    cfg = load_config(args.config, args.overrides)
    sc = cfg.scenario
    if args.scenario is not None:
        if args.scenario not in cfg.benchmark.scenarios:
            raise ConfigError(f"--scenario {args.scenario!r} is not a benchmark scenario: allowed {sorted(cfg.benchmark.scenarios)}")
        sc = dataclasses.replace(sc, faults=cfg.benchmark.scenarios[args.scenario].faults)
    check_fits_in_memory((sc.n_steps + 1) * TRUTH_BYTES_PER_SAMPLE, f"a trajectory of {sc.duration_s:g} s")
    traj = generate_trajectory(sc, args.seed)
    traj.save_npz(args.out)
    print(f"wrote {args.out}: {traj.n_steps} intervals of {sc.dt_s} s, seed {args.seed}, {len(sc.faults)} fault(s)")
    return 0


def cmd_check_config(args: argparse.Namespace) -> int:
    from raukf_gym.config import dump_config, load_config

    cfg = load_config(args.config, args.overrides)
    print(dump_config(cfg), end="")
    return 0


def _agent(name: str):
    import importlib

    return importlib.import_module(f"raukf_gym.agents.{name}")


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="raukf-gym", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")

    b = sub.add_parser(
        "benchmark",
        help="paper benchmark: all variants, nominal and fault, paired seeds",
        description="The paper benchmark: every variant on the nominal and fault scenarios, paired seeds; claims, tables and Figs. 2-5.",
    )
    _add_config_args(b)
    b.add_argument("--seeds", type=int, default=None, help="Monte-Carlo seeds (default from the config: 20)")
    b.add_argument("--out", default=None, metavar="DIR", help="output directory, relative to the working directory (default: a new runs/benchmark__<time>)")
    b.add_argument("--force", action="store_true", help="write into --out even if it is not empty (its other files stay)")
    b.add_argument("--no-figures", action="store_true", help="skip the figures")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.add_argument("--command-text", default=None, help=argparse.SUPPRESS)
    b.set_defaults(func=cmd_benchmark)

    s = sub.add_parser(
        "simulate", help="write one truth trajectory (npz; arrays documented in the README)", description="Write one truth trajectory (npz) of the config's scenario."
    )
    _add_config_args(s)
    s.add_argument("--seed", type=int, required=True, help="trajectory seed, 0 <= seed < 2^31")
    s.add_argument("--out", required=True, metavar="FILE", help="output .npz path, relative to the working directory")
    s.add_argument("--scenario", default=None, help="apply the faults of this benchmark scenario (e.g. fault)")
    s.set_defaults(func=cmd_simulate)

    for name, help_ in (
        ("train", "train an SB3 agent that sets gamma and the fault threshold online"),
        ("tune", "find the best constant gamma and threshold with Optuna"),
        ("evaluate", "paired-seed evaluation of policies over a scenario suite"),
        ("select", "pick a run's best model again from its checkpoints, on more validation seeds"),
    ):
        mod = _agent({"select": "select_best"}.get(name, name))
        a = sub.add_parser(name, help=help_, description=mod.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(a)
        a.set_defaults(func=lambda ns, mod=mod, name=name: mod.run(ns, command=f"raukf-gym {name} " + " ".join(ns.argv)))

    c = sub.add_parser(
        "check-config",
        help="validate a config and print it with every default filled in",
        description="Validate an experiment config and print it with every default filled in.",
    )
    _add_config_args(c)
    c.set_defaults(func=cmd_check_config)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv[1:]
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("error: interrupted; every file written so far is whole", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
