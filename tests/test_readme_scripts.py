"""The README's benchmark scripts and Python snippets, each in a working directory holding a copy
of ``results/`` and no ``configs/``, on the tiny budgets of ``readme_commands.py``; the
``raukf-gym`` commands are in ``test_readme.py``."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys

import pytest
from readme_commands import REPO, is_script, readme_blocks, readme_commands, tiny_args


@pytest.mark.slow
@pytest.mark.parametrize("cmd", [c for c in readme_commands() if is_script(c)])
def test_readme_script_runs(cmd, readme_workdir, tiny_env_config):
    words = shlex.split(cmd)
    mode = [w for w in words[2:3] if not w.startswith("-")]  # a script with modes (rollout_veto.py train | dev | suite): one output each
    out = readme_workdir / ".".join([os.path.basename(words[1]), *mode, "md"])
    # the scripts' own default output is the repository's results/: a test writes elsewhere
    r = subprocess.run([sys.executable, os.path.join(REPO, words[1]), *words[2:], *tiny_args(words[1:], tiny_env_config), "--out", str(out)],
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert out.exists()


@pytest.mark.slow
@pytest.mark.parametrize("i", range(len(readme_blocks("python"))))
def test_readme_python_snippet_runs(i, readme_workdir):
    code = readme_blocks("python")[i]
    r = subprocess.run([sys.executable, "-c", code], cwd=readme_workdir, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
