"""Shared fixtures: short scenarios and their trajectories (session-cached)."""

from __future__ import annotations

import dataclasses
import hashlib
import os
import sys
import tempfile

import numpy as np
import pytest
import yaml

sys.path.insert(0, os.path.dirname(__file__))

from tiny import TINY_ENV, as_set, load_kernels, train_args  # noqa: E402

from raukf_gym.filter.config import FilterConfig  # noqa: E402
from raukf_gym.sim.faults import FaultConfig  # noqa: E402
from raukf_gym.sim.scenario import ScenarioConfig  # noqa: E402
from raukf_gym.sim.trajectory import generate_batch  # noqa: E402

#: the slowest test files, in the order the two workers take them (``--durations`` on 2 cores): the
#: test command's ``--dist loadfile --no-loadscope-reorder`` hands files out in collection order,
#: two to each worker at the start (the first and third to one, the second and fourth to the
#: other), then one at a time. The README scripts start on one worker and compile the filter
#: kernel into the checkout's numba cache (:func:`compiled_kernels`); the wheel test starts on the other (it compiles in its
#: own venv), so that the README commands after it find the kernel compiled instead of compiling it
#: a second time at once (about 45 s of a worker on a fresh clone). On a fresh clone the first
#: worker's two files took 281 s with that compile, the second's 157 s, before the rest (316 s) was
#: shared out (395 s in all, 2026-12-25, with the scripts run by ``script_server.py``). xdist's own order, the files with the most tests first, would
#: start the README files, which hold few but long tests, near the end.
SLOW_FILES_FIRST = (
    "test_readme_scripts.py", "test_wheel.py", "test_campaign.py", "test_readme_speed_scripts.py", "test_readme.py", "filter/test_process_fault.py",
)  # fmt: skip


#: held while one process compiles the checkout's kernels into its numba cache (keyed by the checkout)
COMPILE_LOCK = os.path.join(tempfile.gettempdir(), f"raukf_gym_numba_{hashlib.sha1(os.path.abspath(__file__).encode()).hexdigest()[:12]}.lock")
_compiled = False


@pytest.fixture(autouse=True)
def compiled_kernels(request):
    """Before a test's first use of the checkout's kernels, compile them once under a lock (one
    env reset and step: the trajectory, field and filter kernels), so that two workers, or a
    worker and the process pool it starts, never compile them at the same time from a cold
    cache: the second waits and loads the cache (about 5 s) instead of compiling it again (about
    80 s of a core each). The wheel test skips it: it compiles its own venv's copy, meanwhile."""
    global _compiled
    if _compiled or request.node.nodeid.startswith("tests/test_wheel.py"):
        yield
        return
    import fcntl

    with open(COMPILE_LOCK, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            load_kernels()
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    _compiled = True
    yield


@pytest.fixture(scope="session")
def script_server(tmp_path_factory):
    """The README tests' ``python SCRIPT ...`` runner (``script_server.py``): one per worker,
    started at its first script, after :func:`compiled_kernels`."""
    from script_server import ScriptServer

    server = ScriptServer(str(tmp_path_factory.mktemp("scripts")))
    yield server
    server.close()


def pytest_collection_modifyitems(config, items):
    rank = {f"tests/{name}": i for i, name in enumerate(SLOW_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))  # stable: a file keeps its own order


def short_scenario(duration_s: float = 3000.0, faults=()) -> ScenarioConfig:
    return dataclasses.replace(ScenarioConfig(), duration_s=duration_s, faults=tuple(faults))


@pytest.fixture(scope="session")
def filter_cfg() -> FilterConfig:
    return FilterConfig()


@pytest.fixture(scope="session")
def short_traj():
    sc = short_scenario(3000.0)
    return sc, generate_batch(sc, [11, 12, 13])


@pytest.fixture(scope="session")
def fault_traj():
    """8000 s run from a converged start with the paper's fault moved to 5000-5200 s."""
    sc = short_scenario(8000.0, [FaultConfig(kind="mag_bias_step", axis="x", t_start_s=5000.0, duration_s=200.0, size=20000.0)])
    return sc, generate_batch(sc, [21, 22])


def relative_close(a, b, rtol):
    a, b = np.asarray(a), np.asarray(b)
    scale = np.maximum(np.abs(b), 1e-300)
    return np.max(np.abs(a - b) / scale)


@pytest.fixture(scope="session")
def tiny_env_config(tmp_path_factory):
    from raukf_gym.envs.config import env_config_from
    from raukf_gym.validation import to_mapping

    p = tmp_path_factory.mktemp("cfg") / "env.yaml"
    p.write_text(yaml.safe_dump(to_mapping(env_config_from("configs/scenarios/train.yaml", **TINY_ENV))))
    return str(p)


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory, tiny_env_config):
    """A run of 256 steps with checkpoints at 128 and 256. Tests that change it work on a copy."""
    run = str(tmp_path_factory.mktemp("runs") / "tiny")
    from raukf_gym.cli import main as cli_main

    assert cli_main(["train", *as_set(train_args(tiny_env_config)), "--out", run, "--quiet"]) == 0
    return run


@pytest.fixture(scope="module")
def readme_workdir(tmp_path_factory):
    """A README test module's working directory: a copy of ``results/`` (the README's commands read
    shipped models from there) and no ``configs/`` (the shipped configs must be found from anywhere).
    One per module, so the two README test files never share it."""
    import shutil

    from readme_commands import REPO

    d = tmp_path_factory.mktemp("readme")
    shutil.copytree(os.path.join(REPO, "results"), d / "results")
    return d
