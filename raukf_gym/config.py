"""Top-level configuration files: scenario + filter + benchmark, loaded from YAML and validated.

``load_config(path)`` reads a YAML file, checks every key and value (an unknown key or an
out-of-range value raises :class:`ConfigError` naming the dotted key and the allowed range) and
returns a frozen :class:`ExperimentConfig`. Nothing runs before the whole file is valid.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import yaml

from raukf_gym.filter.batch import VARIANTS
from raukf_gym.filter.config import FilterConfig
from raukf_gym.metrics import MetricWindows
from raukf_gym.paths import config_file, resolve_input
from raukf_gym.sim.faults import FaultConfig
from raukf_gym.sim.scenario import ScenarioConfig
from raukf_gym.validation import ConfigError, from_mapping, param, set_path, to_mapping

DEFAULT_CONFIG = config_file("paper.yaml")


BENCH_GROUPS = ("paper", "robustness")


@dataclass(frozen=True)
class BenchScenario:
    """A named benchmark scenario: the base scenario with these faults (and optionally another
    true magnetometer noise), on the benchmark's paired seeds."""

    faults: tuple[FaultConfig, ...] = param(default_factory=tuple, doc="fault list (empty = nominal)")
    group: str = param("paper", choices=BENCH_GROUPS, doc="paper: the paper's claims and figures; robustness: the robustness tables")
    label: str = param("", doc="what the scenario varies, for the tables")
    mag_sigma_nT: float | None = param(
        None,
        lo=0.0,
        lo_open=True,
        hi=1e6,
        doc="[nT] true magnetometer noise; the filter's R stays filter.measurement_sigma_nT (an R mismatch); null: the base scenario's",
    )
    fault_axis_per_seed: bool = param(False, doc="the faults' axis cycles x, y, z over the seeds (seed mod 3), so every axis is tested")
    metrics: MetricWindows | None = param(None, doc="metric windows of this scenario (null: benchmark.metrics)")


def _gyro_step(size: float) -> BenchScenario:
    return BenchScenario(
        faults=(FaultConfig(kind="gyro_bias_step", axis="x", t_start_s=20000.0, duration_s=20000.0, size=size),),
        group="robustness",
        label=f"gyro-bias step {size:g} deg/h at 20000 s (axis x, y, z by seed)",
        fault_axis_per_seed=True,
        metrics=MetricWindows(steady_state_s=(20000.0, 40000.0), fault_window_s=(20000.0, 40000.0), false_alarm_window_s=(10000.0, 20000.0)),
    )


def _r_mismatch(sigma_nT: float) -> BenchScenario:
    return BenchScenario(group="robustness", label=f"true magnetometer noise {sigma_nT:g} nT, filter R for 300 nT", mag_sigma_nT=sigma_nT)


def _default_bench_scenarios() -> dict[str, BenchScenario]:
    scale = FaultConfig(kind="mag_scale", axis="x", t_start_s=30000.0, duration_s=1000.0, size=0.3)
    return {
        "nominal": BenchScenario(),
        "fault": BenchScenario(faults=(FaultConfig(),)),
        **{f"gyro_step_{s:g}": _gyro_step(float(s)) for s in (1, 5, 20, 60)},
        **{f"r_mismatch_{s:g}": _r_mismatch(float(s)) for s in (150, 600, 900)},
        "mag_bias_300": BenchScenario(
            faults=(FaultConfig(kind="mag_bias_step", axis="x", t_start_s=20000.0, duration_s=2000.0, size=300.0),),
            group="robustness",
            label="magnetometer bias step 300 nT (1 sigma) for 2000 s at 20000 s (axis x, y, z by seed)",
            fault_axis_per_seed=True,
            metrics=MetricWindows(steady_state_s=(20000.0, 40000.0), fault_window_s=(20000.0, 23500.0), false_alarm_window_s=(10000.0, 20000.0)),
        ),
        "mag_scale": BenchScenario(
            faults=(scale,),
            group="robustness",
            label="magnetometer scale fault +30 % for 1000 s at 30000 s (axis x, y, z by seed)",
            fault_axis_per_seed=True,
            metrics=MetricWindows(steady_state_s=(30000.0, 40000.0), fault_window_s=(30000.0, 32500.0), false_alarm_window_s=(10000.0, 30000.0)),
        ),
    }


@dataclass(frozen=True)
class BenchmarkConfig:
    """Paired Monte-Carlo campaign of the paper benchmark."""

    seeds: int = param(20, lo=1, hi=100000, doc="Monte-Carlo seeds (base_seed, base_seed + 1, ...)")
    base_seed: int = param(1, lo=0, hi=2**31 - 1, doc="first Monte-Carlo seed")
    display_seed: int = param(0, lo=0, hi=2**31 - 1, doc="seed of the figures (not among the Monte-Carlo seeds by default)")
    variants: tuple[str, ...] = param(("ukf", "aukf", "rukf", "raukf", "oracle", "raukf_pf"), choices=tuple(VARIANTS), doc="filters to run")
    scenarios: dict[str, BenchScenario] = param(default_factory=_default_bench_scenarios, doc="named scenarios")
    metrics: MetricWindows = param(default_factory=MetricWindows)
    out_dir: str | None = param(None, doc="output folder, relative to the working directory (null: a new runs/benchmark__<time>)")

    def check(self, where: str) -> None:
        if not self.variants:
            raise ConfigError(f"{where}.variants must name at least one variant of {sorted(VARIANTS)}")
        if not self.scenarios:
            raise ConfigError(f"{where}.scenarios must hold at least one scenario")


@dataclass(frozen=True)
class ExperimentConfig:
    scenario: ScenarioConfig = param(default_factory=ScenarioConfig)
    filter: FilterConfig = param(default_factory=FilterConfig)
    benchmark: BenchmarkConfig = param(default_factory=BenchmarkConfig)

    def check(self, where: str) -> None:
        for name, s in self.benchmark.scenarios.items():
            for i, f in enumerate(s.faults):
                if f.t_start_s >= self.scenario.duration_s:
                    raise ConfigError(
                        f"benchmark.scenarios.{name}.faults[{i}].t_start_s = {f.t_start_s} is out of range: "
                        f"allowed 0 <= t_start_s < scenario.duration_s = {self.scenario.duration_s}"
                    )


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def check_metric_windows(cfg: ExperimentConfig) -> None:
    """The benchmark's metric windows must lie inside the episode (else its summaries and claims
    would be computed from empty windows). Checked by the benchmark, not on every load: a config
    used only to simulate may be shorter."""
    T = cfg.scenario.duration_s
    sets = [("benchmark.metrics", cfg.benchmark.metrics)]
    sets += [(f"benchmark.scenarios.{n}.metrics", s.metrics) for n, s in cfg.benchmark.scenarios.items() if s.metrics is not None]
    for where, m in sets:
        for name in ("steady_state_s", "fault_window_s", "false_alarm_window_s"):
            a, b = getattr(m, name)
            if not (0.0 <= a and b <= T):
                raise ConfigError(f"{where}.{name} = [{a:g}, {b:g}] is out of range: allowed 0 <= start < end <= scenario.duration_s = {T:g}")
        if m.q_median_last_s > T:
            raise ConfigError(f"{where}.q_median_last_s = {m.q_median_last_s:g} is out of range: allowed 0 < value <= scenario.duration_s = {T:g}")


#: libyaml's safe loader where PyYAML has it (about 7x faster on a run's config.yaml, which every
#: evaluation job reads), else PyYAML's own; both build the same documents
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def safe_load_yaml(stream: Any) -> Any:
    """``yaml.safe_load`` with libyaml's loader where available."""
    return yaml.load(stream, Loader=_SAFE_LOADER)


def read_yaml(path: str, allow_empty: bool = False) -> Mapping[str, Any]:
    """The mapping in YAML file ``path`` (relative paths as :func:`raukf_gym.paths.resolve_input`).

    An empty file is an error unless ``allow_empty``: an empty config silently meaning "the
    defaults" hides a wrong path or a failed write.
    """
    path = resolve_input(path)
    try:
        with open(path) as fh:
            data = safe_load_yaml(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file {path!r} not found") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {path!r} is a directory") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config file {path!r} is not a text file") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {path!r} is not valid YAML: {_one_line(exc)}") from None
    if data is None:
        if not allow_empty:
            raise ConfigError(f"config file {path!r} is empty; give a mapping of config keys (raukf-gym check-config prints a full one)")
        return {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"config file {path!r} must hold a mapping at the top level, got {type(data).__name__}")
    return data


def parse_override(text: str) -> tuple[str, Any]:
    """``'filter.gamma=0.1'`` -> ``('filter.gamma', 0.1)`` (the value is read as YAML)."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r} must look like key.path=value")
    key, value = text.split("=", 1)
    if not key.strip():
        raise ConfigError(f"--set {text!r}: the key before '=' is empty")
    try:
        return key.strip(), yaml.safe_load(value)
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {text!r}: the value is not valid YAML: {_one_line(exc)}") from None


def add_set_argument(parser, example: str) -> None:
    """The ``--set KEY=VALUE`` flag (repeatable, value read as YAML) of every command."""
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=f"override one value, read as YAML, e.g. --set {example} (repeatable)"
    )


def load_config(path: str | None = None, overrides: list[str] | None = None) -> ExperimentConfig:
    """Load and validate an experiment config (default ``configs/paper.yaml``).

    ``overrides``: ``key.path=value`` strings applied to the file's contents before validation.
    """
    path = path or DEFAULT_CONFIG
    data = dict(read_yaml(path))
    for o in overrides or []:
        k, v = parse_override(o)
        set_path(data, k, v)
    return from_mapping(ExperimentConfig, data)


def dump_config(cfg: Any) -> str:
    return yaml.safe_dump(to_mapping(cfg), sort_keys=False)
