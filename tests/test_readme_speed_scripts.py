"""The README's speed benchmarks (``readme_commands.SPEED_SCRIPTS``), each in a working directory
holding a copy of ``results/`` and no ``configs/``, on the tiny budgets of ``readme_commands.py``;
the other scripts are in ``test_readme_scripts.py``."""

from __future__ import annotations

import pytest
from readme_commands import run_script, script_commands


@pytest.mark.slow
@pytest.mark.parametrize("cmd", script_commands(speed=True))
def test_readme_speed_script_runs(cmd, readme_workdir, tiny_env_config, script_server):
    run_script(cmd, readme_workdir, tiny_env_config, script_server)
