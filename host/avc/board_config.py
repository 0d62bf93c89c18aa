"""Board configuration files for `avc config set`: TOML with a [board] section (rates,
channel map: avc_board_config_t fields) and a [controller] section (ControllerConfig
fields, as in scenario files). Fields not given keep the board's running values
(board) or the core's defaults (controller). Tables come from an FRF npz.
"""

from __future__ import annotations

import dataclasses
import difflib
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .controller import ConfigError, ControllerConfig
from .link.protocol import to_dict
from .native import ffi

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

BOARD_FIELDS = [name for name, _ in ffi.typeof("avc_board_config_t").fields if not name.startswith("reserved")]
CONTROLLER_FIELDS = [f.name for f in dataclasses.fields(ControllerConfig)]


class BoardConfigError(ValueError):
    pass


def _unknown(section: str, key: str, known: list[str]) -> BoardConfigError:
    close = difflib.get_close_matches(key, known, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return BoardConfigError(f"[{section}] {key}: unknown setting{hint}; known: {', '.join(known)}")


def load(path: str | Path, running: Any) -> Any:
    """An avc_msg_config_t from the file, on top of the running one (from get_config)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise BoardConfigError(f"{path}: {exc}") from None
    for section in data:
        if section not in ("board", "controller"):
            raise BoardConfigError(f"{path}: unknown section [{section}]; use [board] and [controller]")
    msg = ffi.new("avc_msg_config_t *")
    ffi.memmove(msg, ffi.buffer(running), ffi.sizeof("avc_msg_config_t"))
    board = data.get("board", {})
    for key, value in board.items():
        if key not in BOARD_FIELDS:
            raise _unknown("board", key, BOARD_FIELDS)
        try:
            if key == "sensor_channel":
                for i, ch in enumerate(value):
                    msg.board.sensor_channel[i] = int(ch)
            else:
                setattr(msg.board, key, value)
        except (TypeError, OverflowError, IndexError, ValueError) as exc:
            raise BoardConfigError(f"{path}: [board] {key} = {value!r}: {exc}") from None
    settings = data.get("controller")
    if settings is not None:
        for key in settings:
            if key not in CONTROLLER_FIELDS:
                raise _unknown("controller", key, CONTROLLER_FIELDS)
        settings = dict(settings)
        settings.setdefault("fs_hz", float(msg.board.fs_hz))
        try:
            c = ControllerConfig(**settings).to_c()
        except ConfigError as exc:
            raise BoardConfigError(f"{path}: [controller] {exc}") from None
        ffi.memmove(ffi.addressof(msg.controller), c, ffi.sizeof("avc_config_t"))
    return msg


def describe(config: Any) -> dict[str, Any]:
    """A get_config answer as plain data (JSON-ready)."""
    out = to_dict(config)
    out["configured"] = bool(out.pop("flags"))
    out["board"].pop("reserved", None)
    return out


def load_table(
    path: str | Path, sensors: list[str] | None = None, actuators: list[str] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(freqs_hz, H (F, rows, cols)) from an npz: `avc identify`'s (key H) or `avc frf`'s,
    or the simulator's export (key secondary, (F, points, candidates), pick names)."""
    with np.load(path, allow_pickle=False) as z:
        freqs = np.asarray(z["freqs_hz"], dtype=float)
        if "H" in z:
            return freqs, np.asarray(z["H"])
        if "secondary" not in z:
            raise BoardConfigError(f"{path}: no H or secondary array")
        points = [str(p) for p in z["point_names"]]
        cands = [str(c) for c in z["candidate_names"]]
        sec = np.asarray(z["secondary"])
    if not sensors or not actuators:
        raise BoardConfigError(f"{path}: an export needs --sensors and --actuators to pick its rows and columns")
    try:
        rows = [points.index(s) for s in sensors]
        cols = [cands.index(a) for a in actuators]
    except ValueError as exc:
        raise BoardConfigError(f"{path}: {exc}") from None
    return freqs, sec[:, rows][:, :, cols]
