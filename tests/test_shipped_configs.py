"""Every shipped config file passes the validation its command applies, and configs/README.md lists it."""

from __future__ import annotations

import dataclasses
import glob
import os

import pytest

from raukf_gym.config import load_config, read_yaml
from raukf_gym.envs.config import env_config_from
from raukf_gym.evaluation import load_suite
from raukf_gym.paths import CONFIG_DIR, resolve_input

SHIPPED = sorted(os.path.relpath(p, CONFIG_DIR) for p in glob.glob(os.path.join(CONFIG_DIR, "**", "*.yaml"), recursive=True))


def test_the_shipped_configs_are_found():
    assert "paper.yaml" in SHIPPED and "scenarios/test.yaml" in SHIPPED and "agents/ppo_q_cost.yaml" in SHIPPED


@pytest.mark.parametrize("rel", SHIPPED)
def test_shipped_config_validates(rel):
    path = os.path.join(CONFIG_DIR, rel)
    data = read_yaml(path)
    if rel == "paper.yaml":
        load_config(path)
    elif rel.startswith("scenarios/") and "scenarios" in data:  # a suite (raukf-gym evaluate --suite)
        suite = load_suite(path)
        env_config_from(resolve_input(suite.env_config))
    elif rel.startswith("scenarios/"):  # an EnvConfig (training env)
        env_config_from(path)
    elif rel.startswith("agents/tune"):  # tune.yaml and its variants (raukf-gym tune)
        from raukf_gym.agents.tune import Args

        args = Args(**data)
        args.check()
        env_config_from(resolve_input(args.env_config))
    else:
        from raukf_gym.agents.common import load_args
        from raukf_gym.agents.train import Args

        args = load_args(Args, path, [])
        env_config_from(resolve_input(args.env_config))
        load_suite(resolve_input(args.eval_suite))


def test_configs_readme_lists_every_shipped_config():
    readme = os.path.join(CONFIG_DIR, "README.md")
    if not os.path.exists(readme):
        pytest.skip("configs/README.md is not installed with the wheel")
    text = open(readme).read()
    missing = [rel for rel in SHIPPED if f"`{rel}`" not in text]
    assert not missing, f"configs/README.md does not list {missing}"


@pytest.mark.parametrize(
    "plain, flat",
    [("train.yaml", "train_flatline.yaml"), ("train_rmse_gain_cost_2_wide_gyro.yaml", "train_rmse_gain_cost_2_wide_gyro_flatline.yaml")],
)
def test_flatline_envs_differ_from_theirs_only_in_the_check(plain, flat):
    """The twenty-first pass's envs: the plain env with filter.flatline_samples 5, nothing else."""
    a = env_config_from(os.path.join(CONFIG_DIR, "scenarios", plain))
    b = env_config_from(os.path.join(CONFIG_DIR, "scenarios", flat))
    assert a.filter.flatline_samples == 0 and b.filter.flatline_samples == 5
    assert dataclasses.replace(a, filter=dataclasses.replace(a.filter, flatline_samples=5)) == b


def test_the_retuned_training_env_differs_from_its_source_only_in_the_centres():
    """The twenty-second pass's training env: action 0 is the constant re-tuned in the filter with
    the flat-line check (results/tuning_flatline/best_constant.json), nothing else changed."""
    import json

    a = env_config_from(os.path.join(CONFIG_DIR, "scenarios", "train_rmse_gain_cost_2_wide_gyro_flatline.yaml"))
    b = env_config_from(os.path.join(CONFIG_DIR, "scenarios", "train_rmse_gain_cost_2_retuned_flatline.yaml"))
    with open(resolve_input("results/tuning_flatline/best_constant.json")) as fh:
        retuned = json.load(fh)["values"]
    assert {k: b.centers()[k] for k in retuned} == retuned
    moved = dataclasses.replace(a.action, **{k: dataclasses.replace(getattr(a.action, k), center=v) for k, v in retuned.items()})
    assert dataclasses.replace(a, action=moved) == b
