"""AVC toolkit: active vibration control of gear whine.

The controller here is the firmware's own C++ core, loaded as a native library. Its
names load on first use: the `avc` command starts (and answers Ctrl-C) before the
native library is opened.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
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


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(import_module(".binding", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
