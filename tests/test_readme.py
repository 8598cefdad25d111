"""Every command and Python snippet the README shows runs in a test, with the README's own flags
and defaults, on a tiny budget (extra flags appended after the README's: a later ``--set`` or
``--seeds`` wins; the budgets are in ``readme_commands.py``). Here: the ``raukf-gym`` commands,
in one working directory holding a copy of ``results/`` and no ``configs/``, in the README's
order (a ``--resume`` continues the run an earlier command started). The benchmark scripts are
in ``test_readme_scripts.py`` and ``test_readme_speed_scripts.py``, the snippets in the first. A
README command none of them knows fails."""

from __future__ import annotations

import os
import shlex

import pytest
from readme_commands import COVERED_ELSEWHERE, SPEED_SCRIPTS, is_script, readme_commands, script_commands, tiny_args


def test_the_readme_shows_the_commands_this_file_runs():
    cmds = readme_commands()
    assert "raukf-gym benchmark" in cmds, "the main job must be in the README"
    assert any(c.startswith("python -m pytest") for c in cmds)
    assert {shlex.split(c)[1] for c in script_commands(speed=True)} == set(SPEED_SCRIPTS), "a speed benchmark the README does not show"


@pytest.mark.slow
@pytest.mark.parametrize("cmd", [c for c in readme_commands() if not c.startswith(COVERED_ELSEWHERE) and not is_script(c)])
def test_readme_command_runs(cmd, readme_workdir, tiny_env_config, monkeypatch):
    from raukf_gym.cli import main

    words = shlex.split(cmd)
    monkeypatch.chdir(readme_workdir)
    if words[0] != "raukf-gym":
        raise AssertionError(f"README command {cmd!r}: tests/test_readme.py does not know how to run it")
    before = set(os.listdir(readme_workdir / "runs")) if (readme_workdir / "runs").exists() else set()
    extra = tiny_args(words[1:], tiny_env_config)
    assert main([*words[1:], *extra]) == 0, cmd
    out = next((words[i + 1] for i, w in enumerate(words) if w == "--out"), None)
    if words[1] in ("benchmark", "train", "tune", "evaluate") and "--resume" not in words:
        if out is None:  # the default: a new runs/<job>__<time> under the working directory
            new = set(os.listdir(readme_workdir / "runs")) - before
            assert len(new) == 1, new
        else:
            assert os.listdir(readme_workdir / out), out
