"""AVC toolkit: active vibration control of gear whine.

The controller here is the firmware's own C++ core, loaded as a native library.
"""

from .binding import (
    Algorithm,
    ConfigError,
    Controller,
    ControllerConfig,
    ControllerStatus,
    Fault,
    Gearbox,
    State,
    default_settings,
)

__version__ = "0.1.0"

__all__ = [
    "Algorithm",
    "ConfigError",
    "Controller",
    "ControllerConfig",
    "ControllerStatus",
    "Fault",
    "Gearbox",
    "State",
    "__version__",
    "default_settings",
]
