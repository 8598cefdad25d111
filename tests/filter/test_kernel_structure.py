"""The kernel reads like the spec: named stages of bounded size, named layouts, results that do not
depend on the number of threads."""

from __future__ import annotations

import ast
import dataclasses
import os
import re

import numpy as np
import pytest

from raukf_gym.filter import batch
from raukf_gym.filter.batch import BatchFilter
from raukf_gym.filter.config import FilterConfig
from raukf_gym.sim.scenario import ScenarioConfig
from raukf_gym.sim.trajectory import generate_batch

PKG = os.path.join(os.path.dirname(__file__), "..", "..", "raukf_gym")
COMPILED = ["filter/kernel.py", "filter/process_fault.py", "envs/post.py"]


def _functions(path):
    tree = ast.parse(open(os.path.join(PKG, path)).read())
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef):
            body = node.body
            has_doc = isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) and len(body) > 1
            start = body[1].lineno if has_doc else body[0].lineno
            yield node.name, node.end_lineno - start + 1, len(node.args.args)


@pytest.mark.parametrize("path", COMPILED)
def test_compiled_functions_are_short_with_few_parameters(path):
    big = [(name, lines, args) for name, lines, args in _functions(path) if lines > 80 or args > 11]
    assert not big, f"{path}: functions over 80 lines or 11 parameters: {big}"


def test_no_bare_observation_or_memory_index_in_post():
    src = open(os.path.join(PKG, "envs/post.py")).read()
    assert not re.search(r"\bo\[\d", src), "an observation entry indexed by a bare number"
    assert not re.search(r"\bmem(ory)?\[(b, )?\d", src), "a memory column indexed by a bare number"


def test_layout_tables_match_the_spaces():
    from raukf_gym.envs import layout
    from raukf_gym.envs.core import OBS_SPEC

    assert layout.N_OBS == len(OBS_SPEC) == len(layout.OBS_LOW) == len({e.name for e in layout.OBS_TABLE})
    assert all(e.low < e.high and e.scale > 0 for e in layout.OBS_TABLE)
    assert layout.N_MEMORY == sum(m.width for m in layout.MEMORY_TABLE)
    assert layout.OBS_TABLE[layout.O_PF_Z + 2].name == "pf_z_300" and layout.OBS_TABLE[layout.O_FIELD].scale == 50000.0


@pytest.fixture(scope="module")
def short_trajectories():
    sc = dataclasses.replace(ScenarioConfig(), duration_s=3000.0)
    return generate_batch(sc, list(range(5)))


def _run(traj, threads, variants):
    bf = BatchFilter(len(variants), FilterConfig(), 1.0, threads=threads)
    idx = np.arange(len(variants)) % traj.n_traj
    bf.reset(slice(None), traj.q_BI_est0[idx], variants, traj_idx=idx, scenario=ScenarioConfig())
    outs = [bf.run(traj, n, record=True) for n in (1200, 1800)]
    return outs, bf


def test_results_do_not_depend_on_the_thread_count(short_trajectories):
    variants = ["ukf", "aukf", "rukf", "raukf", "oracle", "raukf_pf", "raukf"]
    (o1, b1), (o2, b2) = _run(short_trajectories, 1, variants), _run(short_trajectories, 2, variants)
    for a, b in zip(o1, o2):
        np.testing.assert_array_equal(a.stats, b.stats)
        np.testing.assert_array_equal(a.rec, b.rec)
    for name in ("q_hat", "P", "Q", "counters", "pf_state", "step"):
        np.testing.assert_array_equal(getattr(b1, name), getattr(b2, name))


def test_thread_setting_is_checked(monkeypatch):
    monkeypatch.setenv(batch.THREADS_ENV, "3")
    assert batch.filter_threads() == 3
    monkeypatch.setenv(batch.THREADS_ENV, "0")
    with pytest.raises(ValueError, match="RAUKF_GYM_THREADS=0 is out of range"):
        batch.filter_threads()
    monkeypatch.setenv(batch.THREADS_ENV, "two")
    with pytest.raises(ValueError, match="not an integer"):
        batch.filter_threads()
    with pytest.raises(ValueError, match="threads = 0"):
        BatchFilter(2, FilterConfig(), 1.0, threads=0)


def test_out_of_range_row_runs_nothing_in_any_chunk(short_trajectories):
    bf = BatchFilter(8, FilterConfig(), 1.0, threads=2)
    bf.reset(slice(None), short_trajectories.q_BI_est0[np.arange(8) % 5], "raukf", traj_idx=np.arange(8) % 5)
    bf.traj_idx[7] = 99
    with pytest.raises(ValueError, match="traj_idx out of range"):
        bf.run(short_trajectories, 2000)
    assert np.all(bf.step == 0)


def test_vector_env_is_the_same_on_one_and_two_threads(monkeypatch):
    """Batched resets generate truths on the filter threads; the episodes must not change."""
    from raukf_gym.envs.vector_env import RAUKFVectorEnv

    runs = []
    for threads in ("1", "2"):
        monkeypatch.setenv(batch.THREADS_ENV, threads)
        venv = RAUKFVectorEnv(4, max_episode_steps=3)
        obs, _ = venv.reset(seed=7)
        rng = np.random.default_rng(0)
        seen = [obs]
        for _ in range(7):  # two autoresets of every slot
            obs, reward, term, trunc, _ = venv.step(rng.uniform(-1, 1, venv.action_space.shape).astype(np.float32))
            seen += [obs, reward[:, None], (term | trunc)[:, None].astype(float)]
        runs.append(np.concatenate(seen, axis=1))
    np.testing.assert_array_equal(runs[0], runs[1])
