"""A wheel built from the repository works from any directory: it installs only ``raukf_gym``
(agents and configs inside it), runs the benchmark and makes the env outside the repository.

The wheel goes into a new virtual environment that sees this interpreter's packages (so the test
needs no download of torch and friends: ``--system-site-packages`` where this interpreter is the
system one, and a ``.pth`` file naming its site-packages where it is itself a venv, as on a fresh
CI machine, since ``--system-site-packages`` then reaches the base interpreter's only) and is
installed with ``--no-deps``; the test checks that ``raukf_gym`` is imported from that venv, not
from the source tree (a path in a ``.pth`` file is not a site directory: the source tree's
editable-install hook there is not run).
"""

from __future__ import annotations

import glob
import os
import subprocess
import sys
import sysconfig
import zipfile

import pytest
from tiny import N_OBS, TINY_BENCHMARK

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", REPO, "-w", str(tmp / "dist")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    (whl,) = glob.glob(str(tmp / "dist" / "*.whl"))
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    parent = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    (site_dir,) = glob.glob(str(venv / "lib" / "python*" / "site-packages"))
    with open(os.path.join(site_dir, "_raukf_test_parent.pth"), "w") as fh:
        fh.write("".join(f"{p}\n" for p in parent))
    r = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--no-deps", whl], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    outside = tmp / "elsewhere"
    outside.mkdir()
    return whl, venv, outside


@pytest.mark.slow
def test_the_wheel_holds_one_top_level_package_with_its_configs(wheel_venv):
    whl, _, _ = wheel_venv
    names = zipfile.ZipFile(whl).namelist()
    assert {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")} == {"raukf_gym"}  # no top-level 'agents'
    for f in ("raukf_gym/configs/paper.yaml", "raukf_gym/configs/scenarios/train.yaml", "raukf_gym/configs/scenarios/test.yaml",
              "raukf_gym/configs/agents/ppo.yaml", "raukf_gym/agents/train.py"):  # fmt: skip
        assert f in names, f


@pytest.mark.slow
def test_the_installed_wheel_runs_outside_the_repository(wheel_venv):
    _, venv, outside = wheel_venv
    py = str(venv / "bin" / "python")
    code = (
        "import importlib.util, gymnasium as gym, raukf_gym\n"
        f"assert raukf_gym.__file__.startswith({str(venv)!r}), raukf_gym.__file__\n"
        "assert importlib.util.find_spec('agents') is None\n"
        "env = gym.make('raukf_gym/RAUKF-v2'); obs, _ = env.reset(seed=0); env.step(env.action_space.sample())\n"
        "print(obs.shape, env.unwrapped.core.max_steps)\n"
    )
    r = subprocess.run([py, "-c", code], cwd=outside, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.split() == [f"({N_OBS},)", "200"]
    exe = str(venv / "bin" / "raukf-gym")
    r = subprocess.run([exe, "train", "--help"], cwd=outside, capture_output=True, text=True)
    assert r.returncode == 0 and "usage: raukf-gym train" in r.stdout and "total_timesteps" in r.stdout
    out = outside / "bench"
    tiny = ["--seeds", "1", *TINY_BENCHMARK]
    r = subprocess.run([exe, "benchmark", "--out", str(out), "--quiet", *tiny], cwd=outside, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert (out / "summary.md").exists() and (out / "fig2_pitch_nominal.png").exists()
    r = subprocess.run([exe, "check-config", "--config", "configs/scenarios/../paper.yaml"], cwd=outside, capture_output=True, text=True)
    assert r.returncode == 0 and "gamma: 0.01" in r.stdout  # a configs/... path resolves to the shipped file
