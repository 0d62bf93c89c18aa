"""The controller binding: the lower layer the simulator and the host tools both build on.

The firmware's C++ core through its C ABI (avc.native loads it): the controller and its
configuration, the tables it takes, the mapping of its error codes to exceptions, the
board's speed sources, and what its identification is asked for. Nothing here imports a
host tool or the simulator; the simulator imports only this layer and avc.native
(tests/python/test_layers.py checks both)."""

from .controller import (
    Algorithm,
    ConfigError,
    Controller,
    ControllerConfig,
    ControllerStatus,
    Fault,
    Gearbox,
    NativeTable,
    State,
    algorithm_code,
    default_settings,
    raise_for_code,
)
from .identify_settings import IdentifySettings
from .speed_source import SOURCES, SPEED_SCHEMA, SpeedSource, bench_source, dbc_signal, load_dbc

__all__ = [
    "SOURCES",
    "SPEED_SCHEMA",
    "Algorithm",
    "ConfigError",
    "Controller",
    "ControllerConfig",
    "ControllerStatus",
    "Fault",
    "Gearbox",
    "IdentifySettings",
    "NativeTable",
    "SpeedSource",
    "State",
    "algorithm_code",
    "bench_source",
    "dbc_signal",
    "default_settings",
    "load_dbc",
    "raise_for_code",
]
