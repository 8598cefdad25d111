"""Config loading: every key and value checked before anything runs."""

from __future__ import annotations

import pytest
import yaml

from raukf_gym.config import DEFAULT_CONFIG, ExperimentConfig, load_config
from raukf_gym.validation import ConfigError, from_mapping


def test_paper_config_loads_with_documented_values():
    cfg = load_config()
    assert cfg.scenario.magnetometer.bias_nT == (1400.0, 190.0, 3700.0)
    assert cfg.scenario.duration_s == 40000.0
    assert cfg.filter.gamma == 0.01 and cfg.filter.mu == 15
    assert cfg.filter.chi2_threshold == pytest.approx(11.3449, abs=1e-3)
    (f,) = cfg.benchmark.scenarios["fault"].faults
    assert (f.kind, f.axis, f.t_start_s, f.duration_s, f.size) == ("mag_bias_step", "x", 30000.0, 200.0, 20000.0)


def test_defaults_equal_the_paper_file():
    """The dataclass defaults and configs/paper.yaml describe the same experiment."""
    assert load_config() == ExperimentConfig()


def test_the_fast_yaml_loader_builds_what_pyyaml_does_on_every_shipped_file():
    """read_yaml and the runs' config.yaml go through safe_load_yaml (libyaml where PyYAML has it):
    on every YAML file of configs/ and results/ it must give yaml.safe_load's document, and a bad
    file still raises yaml.YAMLError (read_yaml turns that into one line)."""
    import glob
    import os

    from raukf_gym.config import safe_load_yaml

    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    files = glob.glob(os.path.join(repo, "configs", "**", "*.yaml"), recursive=True)
    files += glob.glob(os.path.join(repo, "results", "**", "*.yaml"), recursive=True)
    assert len(files) > 50
    for f in files:
        with open(f) as a, open(f) as b:
            assert safe_load_yaml(a) == yaml.safe_load(b), f
    assert safe_load_yaml("a: [1, 2.5e-3, .inf, null, yes]") == {"a": [1, 2.5e-3, float("inf"), None, True]}
    with pytest.raises(yaml.YAMLError):
        safe_load_yaml("a: [1, 2")
    with pytest.raises(yaml.constructor.ConstructorError):  # safe: no Python objects
        safe_load_yaml("!!python/object/apply:os.getcwd []")


def _write(tmp_path, data):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    return str(p)


@pytest.mark.parametrize(
    "data, words",
    [
        ({"filter": {"gama": 0.1}}, ["filter.gama", "unknown key", "gamma"]),
        ({"filter": {"gamma": 2.0}}, ["filter.gamma", "out of range", "0 < gamma <= 1"]),
        ({"filter": {"gamma": 0.0}}, ["filter.gamma", "0 < gamma <= 1"]),
        ({"filter": {"alpha": 1.0}}, ["filter.alpha", "alpha < 1"]),
        ({"filter": {"mu": 100}}, ["filter.mu", "mu_max = 64"]),
        ({"filter": {"mu": 2.5}}, ["filter.mu", "integer"]),
        ({"filter": {"gamma": "fast"}}, ["filter.gamma", "must be a number"]),
        ({"filter": {"initial_q": {"q_qgb_rad2_s": -1e-6}}}, ["filter.initial_q.q_qgb_rad2_s", "PSD"]),
        ({"scenario": {"dt_s": 0.0}}, ["scenario.dt_s", "0.01 <= dt_s <= 60"]),
        ({"scenario": {"duration_s": 100.5}}, ["scenario.duration_s", "whole number"]),
        ({"scenario": {"orbit": {"epoch": "2040-01-01"}}}, ["scenario.orbit.epoch", "IGRF"]),
        ({"scenario": {"magnetometer": {"bias_nT": [1, 2]}}}, ["scenario.magnetometer.bias_nT", "3 entries"]),
        ({"scenario": {"spacecraft": {"initial_attitude": "up"}}}, ["scenario.spacecraft.initial_attitude", "lvlh"]),
        ({"scenario": {"faults": [{"kind": "bogus"}]}}, ["scenario.faults[0].kind", "mag_bias_step"]),
        ({"scenario": {"faults": [{"t_start_s": 50000.0}]}}, ["scenario.faults[0].t_start_s", "duration_s"]),
        ({"benchmark": {"variants": ["ukf", "ekf"]}}, ["benchmark.variants[1]", "raukf"]),
        ({"benchmark": {"seeds": 0}}, ["benchmark.seeds", "1 <= seeds"]),
        ({"benchmark": {"scenarios": {"f": {"faults": [{"t_start_s": 1e6}]}}}}, ["benchmark.scenarios.f.faults[0].t_start_s"]),
        ({"benchmark": {"metrics": {"steady_state_s": [3.0, 1.0]}}}, ["benchmark.metrics.steady_state_s", "start < end"]),
    ],
)
def test_invalid_values_name_the_key_and_the_allowed_range(tmp_path, data, words):
    with pytest.raises(ConfigError) as exc:
        load_config(_write(tmp_path, data))
    msg = str(exc.value)
    for w in words:
        assert w in msg, f"{w!r} not in {msg!r}"


def test_overrides_are_validated_together():
    cfg = load_config(None, ["scenario.duration_s=100", "benchmark.scenarios={nominal: {faults: []}}"])
    assert cfg.scenario.duration_s == 100.0 and list(cfg.benchmark.scenarios) == ["nominal"]
    with pytest.raises(ConfigError, match="filter.gamma"):
        load_config(None, ["filter.gamma=5"])
    with pytest.raises(ConfigError, match="key.path=value"):
        load_config(None, ["filter.gamma"])


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(str(tmp_path / "missing.yaml"))
    p = tmp_path / "bad.yaml"
    p.write_text("filter: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(str(p))
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(str(p))


def test_from_mapping_is_strict_about_types():
    from raukf_gym.sim.faults import FaultConfig

    with pytest.raises(ConfigError, match="must be true or false"):
        from_mapping(ExperimentConfig, {"scenario": {"spacecraft": {"gravity_gradient": "yes"}}})
    with pytest.raises(ConfigError, match="probability"):
        from_mapping(FaultConfig, {"probability": 2.0}, "fault")
    assert DEFAULT_CONFIG.endswith("paper.yaml")
