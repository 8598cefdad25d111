"""The README's commands and snippets, and the tiny budget each runs on in the README tests
(``test_readme.py``: the ``raukf-gym`` commands, which build on one another in one working
directory; ``test_readme_scripts.py``: the benchmark scripts and Python snippets). Two files, so
that ``pytest -n 2 --dist loadfile`` runs them on both cores."""

from __future__ import annotations

import os
import re
import shlex

from tiny import TINY_BENCHMARK, tiny_suite_file

#: the scenarios of the shipped suites (validation.yaml, test.yaml) a README ``evaluate`` command runs in the tests
TINY_EVALUATE_SCENARIOS = ("train_like_nominal", "gyro_bias_step")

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
        algo_kwargs = _tiny_algo_kwargs(words)
        tiny = [f"env_config={env_cfg}", f"eval_suite={tiny_suite_file(env_cfg)}", "n_envs=4", "total_timesteps=256",
                "eval_every_steps=128", "eval_seeds=2", "checkpoint_every_steps=128", f"algo_kwargs={algo_kwargs}"]  # fmt: skip
        return [a for t in tiny for a in ("--set", t)]
    if cmd == "tune":
        return [] if "--resume" in words else ["--set", f"env_config={env_cfg}", "--set", "n_trials=4", "--set", "episodes=2"]
    if cmd == "evaluate":  # a nominal scenario (the oracle section) and a fault one of the 11, both 20000 s
        return ["--seeds", "1", "--scenarios", *TINY_EVALUATE_SCENARIOS]
    if cmd == "select":
        return ["--seeds", "1"]
    scripts = {
        "benchmarks/perf_filter.py": ["--quick", "--filterpy-steps", "20"],
        "benchmarks/perf_env.py": ["--seconds", "0.2"],
        "benchmarks/sensitivity.py": ["--quick"],
        "benchmarks/gyro_step_tradeoff.py": ["--quick"],
        "benchmarks/soak.py": ["--quick"],
        "benchmarks/scaling.py": ["--quick", "--suite", tiny_suite_file(env_cfg)],
        "benchmarks/detector_sweep.py": ["--quick"],
        "benchmarks/q_ceiling.py": ["--quick"],
        "benchmarks/detection_bound.py": ["--quick"],
        "benchmarks/simd_prototype.py": ["--quick"],
        "benchmarks/suite_headroom.py": ["--quick"],
        "benchmarks/lost_rule_gates.py": ["--quick"],
        "benchmarks/target_resolution.py": ["--reps", "200"],
        "benchmarks/verdict_sensitivity.py": ["--quick"],
        "benchmarks/lost_reset.py": ["--quick"],
        "benchmarks/constant_tails.py": ["--quick"],
        "benchmarks/readiness.py": ["--quick"],
        "benchmarks/detection_triggered.py": ["--quick"],
        "benchmarks/rise_time.py": ["--quick"],
        "benchmarks/hindsight_bound.py": ["--quick"],
        "benchmarks/jump_guard.py": ["--quick"],
        "benchmarks/rollout_veto.py": ["--quick"],
        "benchmarks/onset_detections.py": ["--quick"],
        "benchmarks/perf_single_axis.py": ["--quick"],
        "benchmarks/flatline.py": ["--quick"],
        "benchmarks/innovation_select.py": ["--quick"],
        "benchmarks/referee_select.py": ["--quick"],
        "benchmarks/magnitude_gate.py": ["--quick"],
        "benchmarks/choice_headroom.py": ["--quick"],
        "benchmarks/dead_reckoning_select.py": ["--quick"],
        "benchmarks/learned_select.py": ["--quick"],
        "benchmarks/episode_headroom.py": ["--quick"],
        "benchmarks/episode_choice.py": ["--quick"],
        "benchmarks/constant_objective.py": ["--quick"],
        "benchmarks/candidates.py": [],
    }
    if cmd in scripts:
        return scripts[cmd]
    raise AssertionError(f"README command {' '.join(words)!r} has no tiny budget in tests/readme_commands.py")


def _tiny_algo_kwargs(words: list[str]) -> str:
    """``algo_kwargs`` for a README train command on 4 envs: PPO's rollout shortened; for ARS the
    config's own settings (obs_warmup, step sizes, policy) with 2 directions, so 4 candidates of 1 episode."""
    import yaml

    cfg = {}
    if "--config" in words:
        with open(os.path.join(REPO, words[words.index("--config") + 1])) as fh:
            cfg = yaml.safe_load(fh) or {}
    if cfg.get("algo") != "ars":
        return "{n_steps: 32, batch_size: 64, n_epochs: 2}"
    kw = dict(cfg.get("algo_kwargs") or {})
    kw.update(n_delta=2, n_top=min(int(kw.get("n_top", 2)), 2))
    return yaml.safe_dump(kw, default_flow_style=True, width=1000).strip()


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


def is_script(cmd: str) -> bool:
    """A README command that runs one of the benchmark scripts (``test_readme_scripts.py``, the
    speed benchmarks in ``test_readme_speed_scripts.py``)."""
    return cmd.startswith("python benchmarks/")


#: the speed benchmarks among the scripts: their own test file, so that the two README script
#: files run on both cores (on a fresh clone, 2026-12-25: 78 s for these, 188 s for the others
#: with the kernel's compile, both run by ``script_server.py``)
SPEED_SCRIPTS = ("benchmarks/perf_filter.py", "benchmarks/perf_env.py", "benchmarks/scaling.py", "benchmarks/simd_prototype.py", "benchmarks/perf_single_axis.py")


def script_commands(speed: bool) -> list[str]:
    """The README's benchmark-script commands: the speed benchmarks, or the others."""
    return [c for c in readme_commands() if is_script(c) and (shlex.split(c)[1] in SPEED_SCRIPTS) == speed]


def run_script(cmd: str, workdir, env_cfg: str, server) -> None:
    """Run a README script command on its tiny budget, as ``python SCRIPT ...`` in a fork of
    ``server`` (a ``script_server.ScriptServer``), its output in ``workdir`` (the scripts' own
    default output is the repository's results/: a test writes elsewhere)."""
    words = shlex.split(cmd)
    mode = [w for w in words[2:3] if not w.startswith("-")]  # a script with modes (rollout_veto.py train | dev | suite): one output each
    out = workdir / ".".join([os.path.basename(words[1]), *mode, "md"])
    r = server.run([os.path.join(REPO, words[1]), *words[2:], *tiny_args(words[1:], env_cfg), "--out", str(out)], cwd=os.getcwd(), timeout_s=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert out.exists()
