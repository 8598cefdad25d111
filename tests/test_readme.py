"""Every command and Python snippet the README shows runs here, with the README's own flags and
defaults, on a tiny budget (extra flags appended after the README's: a later ``--set`` or
``--seeds`` wins). They run in a fresh working directory holding a copy of ``results/`` (the
README's commands read shipped models from there) and no ``configs/`` (the shipped configs must
be found from anywhere). A README command this file does not know fails the test."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys

import pytest
from tiny import TINY_BENCHMARK, tiny_suite_file

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(REPO, "README.md")



def tiny_args(words: list[str], env_cfg: str) -> list[str]:
    """The tiny-budget flags for a README command (its words after ``raukf-gym`` or the script)."""
    cmd = words[0]
    if cmd == "benchmark":
        return ["--seeds", "1", *TINY_BENCHMARK]
    if cmd in ("simulate", "check-config"):
        return []
    if cmd == "train":
        if "--resume" in words:
            return ["--set", "total_timesteps=384"]
        tiny = [f"env_config={env_cfg}", f"eval_suite={tiny_suite_file(env_cfg)}", "n_envs=4", "total_timesteps=256",
                "eval_every_steps=128", "eval_seeds=2", "checkpoint_every_steps=128",
                "algo_kwargs={n_steps: 32, batch_size: 64, n_epochs: 2}"]  # fmt: skip
        return [a for t in tiny for a in ("--set", t)]
    if cmd == "tune":
        return [] if "--resume" in words else ["--set", f"env_config={env_cfg}", "--set", "n_trials=4", "--set", "episodes=2"]
    if cmd in ("evaluate", "select"):
        return ["--seeds", "1"]
    scripts = {
        "benchmarks/perf_filter.py": ["--quick", "--filterpy-steps", "20"],
        "benchmarks/perf_env.py": ["--seconds", "0.2"],
        "benchmarks/sensitivity.py": ["--seeds", "1"],
        "benchmarks/gyro_step_tradeoff.py": ["--seeds", "1"],
        "benchmarks/soak.py": ["--quick"],
        "benchmarks/scaling.py": ["--quick"],
        "benchmarks/detector_sweep.py": ["--quick"],
        "benchmarks/q_ceiling.py": ["--quick"],
        "benchmarks/detection_bound.py": ["--quick"],
        "benchmarks/simd_prototype.py": ["--quick"],
        "benchmarks/suite_headroom.py": ["--quick"],
    }
    if cmd in scripts:
        return scripts[cmd]
    raise AssertionError(f"README command {' '.join(words)!r} has no tiny budget in tests/test_readme.py")


def readme_blocks(lang: str) -> list[str]:
    text = open(README).read()
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


def readme_commands() -> list[str]:
    """Every command line of the README's bash blocks, continuations joined, comments dropped."""
    cmds = []
    for block in readme_blocks("bash"):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split(" #")[0].strip()
            if line.startswith("#") or not line:
                continue
            cmds += [c.strip() for c in line.split("&&")]
    return cmds


#: set-up commands that other tests cover: CI runs the test command itself, tests/test_wheel.py installs
COVERED_ELSEWHERE = ("python -m pip install", "python -m pytest")


def test_the_readme_shows_the_commands_this_file_runs():
    cmds = readme_commands()
    assert "raukf-gym benchmark" in cmds, "the main job must be in the README"
    assert any(c.startswith("python -m pytest") for c in cmds)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("readme")
    shutil.copytree(os.path.join(REPO, "results"), d / "results")
    return d


@pytest.mark.slow
@pytest.mark.parametrize("cmd", [c for c in readme_commands() if not c.startswith(COVERED_ELSEWHERE)])
def test_readme_command_runs(cmd, workdir, tiny_env_config, monkeypatch):
    from raukf_gym.cli import main

    words = shlex.split(cmd)
    monkeypatch.chdir(workdir)
    if words[0] == "raukf-gym":
        before = set(os.listdir(workdir / "runs")) if (workdir / "runs").exists() else set()
        extra = tiny_args(words[1:], tiny_env_config)
        assert main([*words[1:], *extra]) == 0, cmd
        out = next((words[i + 1] for i, w in enumerate(words) if w == "--out"), None)
        if words[1] in ("benchmark", "train", "tune", "evaluate") and "--resume" not in words:
            if out is None:  # the default: a new runs/<job>__<time> under the working directory
                new = set(os.listdir(workdir / "runs")) - before
                assert len(new) == 1, new
            else:
                assert os.listdir(workdir / out), out
    elif words[0] == "python" and words[1].startswith("benchmarks/"):
        out = workdir / (os.path.basename(words[1]) + ".md")
        # the scripts' own default output is the repository's results/: a test writes elsewhere
        r = subprocess.run([sys.executable, os.path.join(REPO, words[1]), *words[2:], *tiny_args(words[1:], tiny_env_config), "--out", str(out)],
                           capture_output=True, text=True, timeout=600)  # fmt: skip
        assert r.returncode == 0, r.stderr[-3000:]
        assert out.exists()
    else:
        raise AssertionError(f"README command {cmd!r}: tests/test_readme.py does not know how to run it")


@pytest.mark.slow
@pytest.mark.parametrize("i", range(len(readme_blocks("python"))))
def test_readme_python_snippet_runs(i, workdir):
    code = readme_blocks("python")[i]
    r = subprocess.run([sys.executable, "-c", code], cwd=workdir, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
