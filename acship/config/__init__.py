"""The run configuration: typed, documented dataclasses loaded from TOML and checked at load.

- :mod:`fields`: ``opt`` (a documented field) and per-field validation;
- :mod:`schema`: the sections (``RunConfig`` and its tables);
- :mod:`checks`: cross-field checks, and ``register_check`` for the layers above;
- :mod:`load`: files, ``base =``, ``--set`` overrides, presets (package data), TOML out;
- :mod:`docs`: the generated config table (docs/CONFIG.md).
"""

from ..errors import ConfigError
from .checks import register_check
from .docs import describe_schema, schema_markdown
from .fields import opt, sub
from .load import (
    PRESETS,
    apply_overrides,
    config_from_dict,
    config_to_dict,
    config_to_toml,
    load_config,
    load_raw,
    merge,
    parse_value,
    preset_names,
    preset_path,
    validate_config,
)
from .schema import (
    ControllerConfig,
    DisturbanceConfig,
    EstimatorConfig,
    InitialConfig,
    LearnerConfig,
    LogConfig,
    MetricsConfig,
    PathConfig,
    PlantConfig,
    RecordConfig,
    RunConfig,
    SensorConfig,
    SimConfig,
)

__all__ = [
    "ConfigError", "ControllerConfig", "DisturbanceConfig", "EstimatorConfig", "InitialConfig", "LearnerConfig",
    "LogConfig", "MetricsConfig", "PRESETS", "PathConfig", "PlantConfig", "RecordConfig", "RunConfig",
    "SensorConfig", "SimConfig", "apply_overrides", "config_from_dict", "config_to_dict", "config_to_toml",
    "describe_schema", "load_config", "load_raw", "merge", "opt", "parse_value", "preset_names", "preset_path",
    "register_check", "schema_markdown", "sub", "validate_config",
]
