"""Bad input for every command: each must give one line ``error: ...``, exit 2, and write nothing.

Used by ``tests/test_bad_inputs.py`` (every case, asserted) and by ``benchmarks/soak.py`` (the
table in results/reliability.md). ``prepare(tmp, run_dir)`` makes the files the cases point at
(an empty config, a file where a directory is expected, a non-empty directory, run directories
with a corrupt, tampered or code-running file) from a trained run ``run_dir``.
"""

from __future__ import annotations

import contextlib
import io
import os
import pickle
import shutil
import sys

#: (command line with {placeholders}, words the error must contain)
CASES: list[tuple[str, tuple[str, ...]]] = [
    ("benchmark --set filter.gamma=3", ("filter.gamma = 3", "0 < gamma <= 1")),
    ("benchmark --set filter.gama=0.1", ("filter.gama", "unknown key", "gamma")),
    ("benchmark --set filter.gamma=[1", ("--set", "not valid YAML")),
    ("benchmark --set filtergamma", ("--set 'filtergamma'", "key.path=value")),
    ("benchmark --config {empty_yaml}", ("is empty",)),
    ("benchmark --config {tmp}/missing.yaml", ("missing.yaml", "not found")),
    ("benchmark --config {broken_yaml}", ("not valid YAML",)),
    ("benchmark --config {list_yaml}", ("must hold a mapping",)),
    ("benchmark --set benchmark.metrics.steady_state_s=[10000,50000]", ("benchmark.metrics.steady_state_s", "scenario.duration_s = 40000")),
    ("benchmark --set benchmark.metrics.q_median_last_s=90000", ("benchmark.metrics.q_median_last_s", "scenario.duration_s")),
    ("benchmark --seeds 0", ("benchmark.seeds = 0", "1 <= seeds")),
    ("benchmark --seeds -1", ("benchmark.seeds = -1",)),
    ("benchmark --seeds abc", ("--seeds", "invalid int value")),
    ("benchmark --seeds 200 --set scenario.duration_s=1000000", ("GiB of memory", "available")),
    ("benchmark --set benchmark.variants=[]", ("benchmark.variants", "at least one")),
    ("benchmark --set benchmark.variants=[ekf]", ("benchmark.variants[0] = 'ekf'", "raukf")),
    ("benchmark --out {a_file}", ("--out", "is a file")),
    ("benchmark --out {a_file}/sub", ("--out", "is a file")),
    ("benchmark --out {full_dir}", ("not empty", "--force")),
    ("simulate --seed -1 --out {tmp}/t.npz", ("--seed -1", "0 <= seed")),
    ("simulate --seed 1 --out {a_file}/t.npz", ("--out", "is a file")),
    ("simulate --seed 1 --out {tmp} ", ("--out", "is a directory")),
    ("simulate --seed 1 --out {tmp}/t.npz --scenario nope", ("--scenario 'nope'", "fault", "nominal")),
    ("check-config --set filter.mu=100", ("filter.mu = 100", "mu_max = 64")),
    ("train --set algo=dqn", ("algo = 'dqn'", "'ppo', 'sac', 'recurrent_ppo'")),
    ("train --set seed=-1", ("seed = -1", ">= 0")),
    ("train --set n_env=4", ("n_env", "unknown key", "n_envs")),
    ("train --set total_timesteps=abc", ("total_timesteps = 'abc'", "int")),
    ("train --set name=a/b", ("name = 'a/b'",)),
    ("train --set 'algo_kwargs={{nsteps: 8}}'", ("algo_kwargs", "PPO rejects them")),
    ("train --set env_config={tmp}/missing.yaml", ("missing.yaml", "not found")),
    ("train --config {empty_yaml}", ("is empty",)),
    ("train --resume {tmp}/no_run", ("--resume", "not a run directory")),
    ("train --resume {run_dir} --out {tmp}/x", ("--resume", "leave out --out")),
    ("train --out {a_file}", ("--out", "is a file")),
    ("train --out {full_dir}", ("not empty", "--force")),
    ("tune --set n_trials=0", ("n_trials = 0", ">= 1")),
    ("tune --set env_config={broken_yaml}", ("not valid YAML",)),
    ("tune --set env_config={tmp}/missing.yaml", ("missing.yaml", "not found")),
    ("evaluate --policies paper greedy", ("policy 'greedy' is not known", "constant:gamma=G")),
    ("evaluate --policies model:{tmp}/no_run", ("model", "no_run", "no such run directory")),
    ("evaluate --policies model:{run_dir}@worst", ("@worst is not allowed", "@best")),
    ("evaluate --policies model:", ("needs a run directory",)),
    ("evaluate --policies model:{run_dir}@best,fallback_nis=1", ("fallback_nis = 1 is out of range", "1 < fallback_nis <= 1e+06")),
    ("evaluate --policies model:{run_dir}@best,fallback=10", ("'fallback=10' is not an option", "fallback_nis=R")),
    ("evaluate --policies model:{tmp}/lr=3,seed=1", ("'seed=1' is not an option", "end it with /")),
    ("evaluate --policies model:{run_dir},fallback_nis=ten", ("fallback_nis = 'ten' is not a number",)),
    ("evaluate --policies model:{run_dir}@best,fallback_nis=10,recover_nis=10", ("fallback_nis and recover_nis are alternatives",)),
    ("evaluate --policies best_constant,recover_nis=0.5", ("recover_nis = 0.5 is out of range", "1 < recover_nis <= 1e+06")),
    ("evaluate --policies best_constant,fallback_nis=10", ("'fallback_nis=10' is not an option", "recover_nis=R")),
    ("evaluate --policies best_constant,recover_nis=10,recover_latched_nis=10", ("recover_nis and recover_latched_nis are alternatives",)),
    ("evaluate --policies constant:gamma=abc,chi2_threshold=3", ("gamma = 'abc' is not a number",)),
    ("evaluate --policies constant:gamma=0.1", ("needs chi2_threshold",)),
    ("evaluate --policies constant:gamma=5,chi2_threshold=3", ("gamma = 5.0 outside the action range",)),
    ("evaluate --policies constant:gamma=0.1,thr=3", ("'thr=3' must be gamma=G",)),
    ("evaluate --policies best_constant:{tmp}/missing.json", ("best_constant", "not found")),
    ("evaluate --policies best_constant:{empty_yaml}", ("not a best-constant file",)),
    ("evaluate --policies model:{corrupt_model_run}", ("model.zip is not a loadable PPO model",)),
    ("evaluate --policies model:{corrupt_vecnorm_run}", ("vecnormalize.pkl is not a VecNormalize pickle",)),
    ("evaluate --policies model:{tampered_run}", ("vecnormalize.pkl does not match its SHA-256",)),
    ("evaluate --policies model:{truncated_run}", ("model.zip does not match its SHA-256",)),
    ("evaluate --policies model:{no_manifest_run}", ("no manifest.json", "unpickles code")),
    ("evaluate --policies model:{missing_vecnorm_run}", ("vecnormalize.pkl is missing",)),
    ("evaluate --policies paper paper", ("--policies", "named twice", "same table name")),
    ("evaluate --suite {tmp}/missing.yaml", ("missing.yaml", "not found")),
    ("evaluate --suite {empty_yaml}", ("is empty",)),
    ("evaluate --seeds 0", ("--seeds 0", "1 <= seeds")),
    ("evaluate --scenarios gyro_bias_step nominal", ("--scenarios 'nominal' is not a scenario of configs/scenarios/test.yaml", "allowed ['paper_nominal'")),
    ("evaluate --policies paper --seeds 1001", ("--seeds 1001", "at most 1000", "scenario_seed_stride")),
    ("evaluate --workers 0", ("--workers 0", "1 <= workers")),
    ("evaluate --out {a_file}", ("--out", "is a file")),
    ("select {tmp}/no_run", ("RUN_DIR", "no_run", "not a training run")),
    ("select {run_dir} --seeds 0", ("--seeds 0", "1 <= seeds")),
    ("select {run_dir} --tolerance -1", ("--tolerance -1.0", "0 <= tolerance")),
    ("select {run_dir} --suite {tmp}/missing.yaml", ("missing.yaml", "not found")),
    ("select {run_dir} --workers 0", ("--workers 0", "1 <= workers")),
    ("frobnicate", ("invalid choice: 'frobnicate'",)),
]

#: written by the pickle in ``code_run``'s vecnormalize.pkl if it were ever unpickled
PWNED = "pwned.txt"


class _RunsCode:
    """Unpickling this runs ``open(path, 'w')``: a stand-in for a crafted pickle running os.system."""

    def __init__(self, path: str):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def _copy_run(run_dir: str, dst: str) -> str:
    shutil.copytree(run_dir, dst)
    return dst


def prepare(tmp: str, run_dir: str) -> dict[str, str]:
    """The files and directories the cases name; returns the placeholders."""
    from raukf_gym.atomic import write_json_atomic
    from raukf_gym.policy_io import MANIFEST, _read_manifest, sha256

    os.makedirs(tmp, exist_ok=True)
    p = {"tmp": tmp, "run_dir": run_dir}
    p["empty_yaml"] = os.path.join(tmp, "empty.yaml")
    open(p["empty_yaml"], "w").close()
    p["broken_yaml"] = os.path.join(tmp, "broken.yaml")
    open(p["broken_yaml"], "w").write("filter: {gamma: [1\n")
    p["list_yaml"] = os.path.join(tmp, "list.yaml")
    open(p["list_yaml"], "w").write("- 1\n- 2\n")
    p["a_file"] = os.path.join(tmp, "a_file")
    open(p["a_file"], "w").write("not a directory\n")
    p["full_dir"] = os.path.join(tmp, "full_dir")
    os.makedirs(p["full_dir"], exist_ok=True)
    open(os.path.join(p["full_dir"], "other_run.txt"), "w").write("another run's file\n")

    def rehash(run: str) -> None:  # a consistent manifest for files that are themselves broken
        m = _read_manifest(run)
        for pol in m["policies"].values():
            pol["files"] = {n: sha256(open(os.path.join(run, n), "rb").read()) for n in pol["files"]}
        write_json_atomic(os.path.join(run, MANIFEST), m)

    r = p["corrupt_model_run"] = _copy_run(run_dir, os.path.join(tmp, "corrupt_model_run"))
    open(os.path.join(r, "model.zip"), "wb").write(b"PK\x03\x04 this is not a zip file")
    rehash(r)
    r = p["corrupt_vecnorm_run"] = _copy_run(run_dir, os.path.join(tmp, "corrupt_vecnorm_run"))
    open(os.path.join(r, "vecnormalize.pkl"), "wb").write(b"\x80\x04garbage")
    rehash(r)
    r = p["tampered_run"] = _copy_run(run_dir, os.path.join(tmp, "tampered_run"))
    open(os.path.join(r, "vecnormalize.pkl"), "wb").write(pickle.dumps(_RunsCode(os.path.join(tmp, PWNED))))
    r = p["truncated_run"] = _copy_run(run_dir, os.path.join(tmp, "truncated_run"))
    open(os.path.join(r, "model.zip"), "wb").close()
    r = p["no_manifest_run"] = _copy_run(run_dir, os.path.join(tmp, "no_manifest_run"))
    os.unlink(os.path.join(r, MANIFEST))
    r = p["missing_vecnorm_run"] = _copy_run(run_dir, os.path.join(tmp, "missing_vecnorm_run"))
    os.unlink(os.path.join(r, "vecnormalize.pkl"))
    return p


def snapshot(root: str) -> dict[str, tuple[int, float]]:
    out = {}
    for d, _, files in os.walk(root):
        for f in files:
            path = os.path.join(d, f)
            st = os.stat(path)
            out[path] = (st.st_size, st.st_mtime)
    return out


def run_case(argv: list[str], cwd: str) -> tuple[int, str]:
    """``raukf-gym argv`` in-process with working directory ``cwd``: (exit status, stderr)."""
    from raukf_gym.cli import main

    err = io.StringIO()
    old = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                rc = main(argv)
            except SystemExit as exc:  # argparse
                rc = int(exc.code or 0)
    finally:
        os.chdir(old)
    return rc, err.getvalue()


def expand(case: str, placeholders: dict[str, str]) -> list[str]:
    import shlex

    return shlex.split(case.format(**placeholders))


if __name__ == "__main__":
    sys.exit("run benchmarks/soak.py (it writes the table), or python -m pytest tests/test_bad_inputs.py")
