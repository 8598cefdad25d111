"""The README's benchmark scripts other than the speed benchmarks (those are in
``test_readme_speed_scripts.py``) and its Python snippets, each in a working directory holding a
copy of ``results/`` and no ``configs/``, on the tiny budgets of ``readme_commands.py``; the
``raukf-gym`` commands are in ``test_readme.py``."""

from __future__ import annotations

import pytest
from readme_commands import readme_blocks, run_script, script_commands


@pytest.mark.slow
@pytest.mark.parametrize("cmd", script_commands(speed=False))
def test_readme_script_runs(cmd, readme_workdir, tiny_env_config, script_server):
    run_script(cmd, readme_workdir, tiny_env_config, script_server)


@pytest.mark.slow
@pytest.mark.parametrize("i", range(len(readme_blocks("python"))))
def test_readme_python_snippet_runs(i, readme_workdir, script_server):
    code = readme_blocks("python")[i]
    r = script_server.run(["-c", code], cwd=readme_workdir, timeout_s=600)
    assert r.returncode == 0, r.stderr[-3000:]
